"""Hermite blend polynomials on u ∈ [0, 1]: the algebra behind every commander reference.

A *blend* is a correction δ(τ), τ = t - t0 ∈ [0, T], added to a simple kinematic "tail" (a quadratic
p + v τ + ½ a τ²) so that tail + δ starts exactly at the previous reference state (position, velocity,
acceleration, jerk, snap) and equals the tail from t0 + T on, with δ and its first four derivatives
zero there. The reference is therefore continuous up to snap at every re-plan (C⁴), which the
geometric controller needs: it differentiates A = -kx ex - kv ev - m̂ g e3 + m̂ ẍd twice (errata E12).

Level L of an axis says which derivatives the tail commands:

- L = 0 (position): δ⁽ᵏ⁾(0) given for k = 0..4 → the degree-9 two-point Hermite (minimum-snap)
  polynomial. A rest-to-rest move of length d in time T is d·s(u), s = 126u⁵ - 420u⁶ + 540u⁷ - 315u⁸ + 70u⁹.
- L = 1 (velocity): only δ⁽ᵏ⁾(0), k = 1..4 are given; δ'(τ) is the degree-7 Hermite polynomial of those,
  and δ(0) is *chosen* so that δ(T) = 0 without any catch-up motion (δ = -∫_τ^T δ'). A velocity step
  thus blends monotonically, without overshoot, and the position keeps integrating the velocity.
- L = 2 (acceleration): likewise with δ'' the degree-5 Hermite polynomial, δ'(0) and δ(0) chosen.

`basis(L, k)` is the polynomial B_{L,k}(u) (coefficients of u⁰..u⁹) such that
δ(τ) = Σ_{k ≥ L} d_k T^k B_{L,k}(τ/T) for given derivatives d_k = δ⁽ᵏ⁾(0). Computed exactly with
fractions once at import. Pure math, no state.
"""
from __future__ import annotations

from fractions import Fraction
from math import factorial
from operator import mul

N_DERIV = 5  # position, velocity, acceleration, jerk, snap
DEGREE = 2 * N_DERIV - 1  # 9
LEVELS = (0, 1, 2)


def _solve(A, b):
    """Gaussian elimination over Fractions (small, exact, import-time only)."""
    n = len(A)
    M = [list(row) + [bi] for row, bi in zip(A, b)]
    for col in range(n):
        piv = next(r for r in range(col, n) if M[r][col] != 0)
        M[col], M[piv] = M[piv], M[col]
        pv = M[col][col]
        M[col] = [x / pv for x in M[col]]
        for r in range(n):
            if r != col and M[r][col] != 0:
                f = M[r][col]
                M[r] = [x - f * y for x, y in zip(M[r], M[col])]
    return [M[r][n] for r in range(n)]


def _hermite(m: int, k: int) -> list:
    """Degree 2m-1 polynomial q with q^(j)(0) = [j == k] and q^(j)(1) = 0 for j < m (u-coefficients)."""
    n = 2 * m
    rows, rhs = [], []
    for j in range(m):  # at u = 0 only coefficient j contributes: q^(j)(0) = j! c_j
        rows.append([Fraction(factorial(j)) if i == j else Fraction(0) for i in range(n)])
        rhs.append(Fraction(1 if j == k else 0))
    for j in range(m):  # at u = 1: Σ_i c_i i!/(i-j)!
        rows.append([Fraction(factorial(i), factorial(i - j)) if i >= j else Fraction(0) for i in range(n)])
        rhs.append(Fraction(0))
    return _solve(rows, rhs)


def _integrate_from_one(c: list) -> list:
    """Antiderivative P with P(1) = 0 (so every derivative already zero at u = 1 stays so)."""
    P = [Fraction(0)] + [ci / (i + 1) for i, ci in enumerate(c)]
    P[0] = -sum(P)
    return P


def _basis_exact(L: int, k: int) -> list:
    q = _hermite(N_DERIV - L, k - L)
    for _ in range(L):
        q = _integrate_from_one(q)
    return q + [Fraction(0)] * (DEGREE + 1 - len(q))


def _deriv(c):
    """Coefficients of the derivative: c_i · i for i ≥ 1 (c_i · i == i · c_i bit for bit: IEEE products commute)."""
    return list(map(mul, c[1:], range(1, len(c))))


def _polyval(c, u):
    acc = 0.0
    for ci in reversed(c):
        acc = acc * u + ci
    return acc


def _max_abs(c, n=4000):
    return max(abs(_polyval(c, i / n)) for i in range(n + 1))


_BASIS = {(L, k): [float(x) for x in _basis_exact(L, k)] for L in LEVELS for k in range(L, N_DERIV)}

# (i, B_i, k - i) for the nonzero coefficients of each basis polynomial, i ascending (blend_coefficients' hot loop)
_NONZERO = {(L, k): tuple((i, Bi, k - i) for i, Bi in enumerate(c) if Bi != 0.0) for (L, k), c in _BASIS.items()}

# ... and those with i < n, for each n (blend_coefficients' `n`: the loop needs no test of i then)
_NONZERO_UP_TO = {n: {key: tuple(t for t in terms if t[0] < n) for key, terms in _NONZERO.items()}
                  for n in range(DEGREE + 2)}

# Sup norms of B' and B'' on [0, 1] (grid maxima, inflated by 1 % to stay conservative), used for
# cheap sufficient checks of speed and acceleration limits without sampling a plan.
MAX_D1 = {key: 1.01 * _max_abs(_deriv(c)) for key, c in _BASIS.items()}
MAX_D2 = {key: 1.01 * _max_abs(_deriv(_deriv(c))) for key, c in _BASIS.items()}

# Rest-to-rest smooth step s(u) = B_{0,0}-complement: s = 1 - B_{0,0}; peak |s'| = 315/128, peak |s''|.
STEP_PEAK_VEL = 315.0 / 128.0
STEP_PEAK_ACC = MAX_D2[(0, 0)] / 1.01


def basis(L: int, k: int) -> list:
    """u-coefficients (u⁰..u⁹) of B_{L,k}; see the module docstring."""
    return _BASIS[(L, k)]


def blend_coefficients(L: int, d: tuple, T: float, n: int = DEGREE + 1) -> list:
    """τ-coefficients (τ⁰..τ⁹) of δ(τ) = Σ_{k≥L} d_k T^k B_{L,k}(τ/T) for derivatives d = (d0..d4).

    Entries d_k with k < L are ignored (they are outputs of the blend, not inputs). `n`: only the first n
    coefficients (the same values: each is summed over k in the same order), e.g. δ(0), δ'(0) for a stop.
    """
    out = [0.0] * n
    terms = _NONZERO_UP_TO[max(0, min(n, DEGREE + 1))]
    for k in range(L, N_DERIV):
        dk = d[k]
        if dk == 0.0:
            continue
        # δ(τ) = Σ_i B_i d_k T^k (τ/T)^i  →  coefficient of τ^i is B_i d_k T^(k-i), over the nonzero B_i with i < n
        for i, Bi, e in terms[(L, k)]:
            out[i] += Bi * dk * T ** e
    return out


def derivative_tables(c: list) -> tuple:
    """Coefficient lists of the polynomial and its first four derivatives."""
    if len(c) == DEGREE + 1:  # every blend's: `_deriv` four times, written out (c_i · i, the same products)
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = c
        d1 = [c1 * 1, c2 * 2, c3 * 3, c4 * 4, c5 * 5, c6 * 6, c7 * 7, c8 * 8, c9 * 9]
        e1, e2, e3, e4, e5, e6, e7, e8, e9 = d1
        d2 = [e2 * 1, e3 * 2, e4 * 3, e5 * 4, e6 * 5, e7 * 6, e8 * 7, e9 * 8]
        f1, f2, f3, f4, f5, f6, f7, f8 = d2
        d3 = [f2 * 1, f3 * 2, f4 * 3, f5 * 4, f6 * 5, f7 * 6, f8 * 7]
        g1, g2, g3, g4, g5, g6, g7 = d3
        return [c0, c1, c2, c3, c4, c5, c6, c7, c8, c9], d1, d2, d3, [g2 * 1, g3 * 2, g4 * 3, g5 * 4, g6 * 5, g7 * 6]
    tables = [list(c)]
    for _ in range(N_DERIV - 1):
        tables.append(_deriv(tables[-1]))
    return tuple(tables)
