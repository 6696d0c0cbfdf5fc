"""Inertial parameters as a point on P(4) (seed eqs 10-15, errata E5).

With the centre of mass at the body origin (h = 0) the pseudo-inertia matrix is block diagonal:

    P = [[Σ, 0], [0, m]],   Σ = ½ tr(J) 1 - J,   and back  J = tr(Σ) 1 - Σ.

P ≻ 0 ⇔ m > 0 and the principal moments of J are positive and satisfy the triangle inequality
(the eigenvalues of Σ are ½(J_j + J_k - J_i)). J̄ = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz] (eq 30) holds the
*entries* of the symmetric matrix J.
"""
from __future__ import annotations

import math

import numpy as np


def sigma_from_J(J):
    """Σ = ½ tr(J) 1 - J (eq 11)."""
    h = 0.5 * (J[0][0] + J[1][1] + J[2][2])
    return ((h - J[0][0], -J[0][1], -J[0][2]),
            (-J[1][0], h - J[1][1], -J[1][2]),
            (-J[2][0], -J[2][1], h - J[2][2]))


def J_from_sigma(S):
    """J = tr(Σ) 1 - Σ (inverse of eq 11)."""
    t = S[0][0] + S[1][1] + S[2][2]
    return ((t - S[0][0], -S[0][1], -S[0][2]),
            (-S[1][0], t - S[1][1], -S[1][2]),
            (-S[2][0], -S[2][1], t - S[2][2]))


def P_from(m, J):
    """The 4x4 pseudo-inertia P = [[Σ, 0], [0, m]] as a numpy array (for analysis, not the hot path)."""
    P = np.zeros((4, 4))
    P[:3, :3] = sigma_from_J(J)
    P[3, 3] = m
    return P


def m_J_from_P(P):
    """(m, J) from a block-diagonal P (h = 0)."""
    P = np.asarray(P, dtype=float)
    S = tuple(tuple(float(v) for v in row) for row in P[:3, :3])
    return float(P[3, 3]), J_from_sigma(S)


def J_bar(J):
    """J̄ = [Jxx, Jyy, Jzz, Jxy, Jxz, Jyz] (eq 30)."""
    return (J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2])


def J_from_bar(Jb):
    Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = Jb
    return ((Jxx, Jxy, Jxz), (Jxy, Jyy, Jyz), (Jxz, Jyz, Jzz))


def is_physically_consistent(m, J, tol=0.0) -> bool:
    """m > 0 and J symmetric with positive principal moments obeying the triangle inequality."""
    Jn = np.asarray(J, dtype=float)
    if not (m > tol) or not np.allclose(Jn, Jn.T, atol=1e-12):
        return False
    lam = np.linalg.eigvalsh(Jn)
    if lam[0] <= tol:
        return False
    a, b, c = lam
    return a + b > c + tol and a + c > b + tol and b + c > a + tol


def bregman_divergence(P, Q) -> float:
    """D_F(P || Q) = log(det Q / det P) + tr(Q⁻¹ P) - n  (seed eq 15), for P, Q ≻ 0."""
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = P.shape[0]
    sP, ldP = np.linalg.slogdet(P)
    sQ, ldQ = np.linalg.slogdet(Q)
    if sP <= 0 or sQ <= 0:
        return math.inf
    return float(ldQ - ldP + np.trace(np.linalg.solve(Q, P)) - n)


def geodesic_distance(P1, P2) -> float:
    """Affine-invariant distance on P(n): sqrt(Σ log² λ_i) with λ_i the eigenvalues of P1⁻¹ P2 (eq 13)."""
    lam = np.linalg.eigvals(np.linalg.solve(np.asarray(P1, float), np.asarray(P2, float))).real
    return float(np.sqrt(np.sum(np.log(lam) ** 2)))
