"""Desired attitude Rd and its analytic derivatives Ωd, Ω̇d (seed eqs 5-7 corrected by errata E1, E12).

Given the thrust-direction vector A (NED, N) and its first two time derivatives, and the desired heading
b1d with its derivatives:

    b3c = -A/|A|                        (eq 5, sign per E1: at hover A = -m g e3, so b3c = e3)
    b2c = (b3c x b1d)/|b3c x b1d|       (eq 7)
    b1c = b2c x b3c,  Rd = [b1c, b2c, b3c]   (eq 6)
    Ωd  = (Rdᵀ Ṙd)^∨,  Ω̇d = (Rdᵀ R̈d - Ω̂d²)^∨   (E12)

Every unit vector is differentiated analytically (never numerically). Degenerate cases are guarded:
|A| → 0 (commanded free fall: no thrust direction) falls back to the given current body axis, and
b3c ∥ b1d falls back to a heading perpendicular to b3c; both are flagged and their derivatives set to 0.
"""
from __future__ import annotations

import math

# Below these norms the direction is considered undefined. |A| is a force (N); |b3 x b1| is unitless.
A_NORM_MIN = 1e-6
CROSS_NORM_MIN = 1e-6


def unit_vector_derivatives(q, q_dot, q_ddot):
    """u = q/|q| and its first two time derivatives, from q, q̇, q̈ (3-tuples)."""
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2]
    n = math.sqrt(n2)
    inv_n = 1.0 / n
    inv_n3 = inv_n / n2
    qqd = q[0] * q_dot[0] + q[1] * q_dot[1] + q[2] * q_dot[2]
    qdqd = q_dot[0] * q_dot[0] + q_dot[1] * q_dot[1] + q_dot[2] * q_dot[2]
    qqdd = q[0] * q_ddot[0] + q[1] * q_ddot[1] + q[2] * q_ddot[2]
    u = (q[0] * inv_n, q[1] * inv_n, q[2] * inv_n)
    c1 = qqd * inv_n3
    u_dot = (q_dot[0] * inv_n - q[0] * c1, q_dot[1] * inv_n - q[1] * c1, q_dot[2] * inv_n - q[2] * c1)
    # d/dt [q̇/n - q (q·q̇)/n³] = q̈/n - 2 q̇ (q·q̇)/n³ - q (q̇·q̇ + q·q̈)/n³ + 3 q (q·q̇)²/n⁵
    c2 = (qdqd + qqdd) * inv_n3 - 3.0 * qqd * qqd * inv_n3 / n2
    u_ddot = tuple(q_ddot[i] * inv_n - 2.0 * q_dot[i] * c1 - q[i] * c2 for i in range(3))
    return u, u_dot, u_ddot


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


ZERO3 = (0.0, 0.0, 0.0)


def desired_attitude(A, A_dot, A_ddot, b1d, b1d_dot, b1d_ddot, fallback_b3=(0.0, 0.0, 1.0)):
    """Rd, Ωd, Ω̇d from the thrust vector A and the heading b1d (errata E12).

    Returns ``(Rd, Omega_d, Omega_d_dot, degenerate)``: Rd as a tuple of rows, Ωd and Ω̇d body-frame
    3-tuples (rad/s, rad/s²), and ``degenerate`` = 0 (regular), 1 (|A| too small) or 2 (b3c ∥ b1d).
    """
    degenerate = 0
    nA = math.sqrt(A[0] * A[0] + A[1] * A[1] + A[2] * A[2])
    if nA > A_NORM_MIN:
        b3, b3_dot, b3_ddot = unit_vector_derivatives(
            (-A[0], -A[1], -A[2]), (-A_dot[0], -A_dot[1], -A_dot[2]), (-A_ddot[0], -A_ddot[1], -A_ddot[2]))
    else:
        degenerate = 1
        b3, b3_dot, b3_ddot = fallback_b3, ZERO3, ZERO3

    C = _cross(b3, b1d)
    nC = math.sqrt(C[0] * C[0] + C[1] * C[1] + C[2] * C[2])
    if nC > CROSS_NORM_MIN:
        b3d_x_b1d = _cross(b3_dot, b1d)
        b3_x_b1dd = _cross(b3, b1d_dot)
        C_dot = (b3d_x_b1d[0] + b3_x_b1dd[0], b3d_x_b1d[1] + b3_x_b1dd[1], b3d_x_b1d[2] + b3_x_b1dd[2])
        t1 = _cross(b3_ddot, b1d)
        t2 = _cross(b3_dot, b1d_dot)
        t3 = _cross(b3, b1d_ddot)
        C_ddot = (t1[0] + 2.0 * t2[0] + t3[0], t1[1] + 2.0 * t2[1] + t3[1], t1[2] + 2.0 * t2[2] + t3[2])
        b2, b2_dot, b2_ddot = unit_vector_derivatives(C, C_dot, C_ddot)
    else:
        # b1d along the thrust axis: pick any heading perpendicular to b3 (the axis it is least aligned with).
        degenerate = degenerate or 2
        ax = min(range(3), key=lambda i: abs(b3[i]))
        e = [0.0, 0.0, 0.0]
        e[ax] = 1.0
        C = _cross(b3, tuple(e))
        n = math.sqrt(_dot(C, C))
        b2, b2_dot, b2_ddot = (C[0] / n, C[1] / n, C[2] / n), ZERO3, ZERO3
        b3_dot = b3_ddot = ZERO3

    b1 = _cross(b2, b3)
    u1 = _cross(b2_dot, b3)
    u2 = _cross(b2, b3_dot)
    b1_dot = (u1[0] + u2[0], u1[1] + u2[1], u1[2] + u2[2])
    w1 = _cross(b2_ddot, b3)
    w2 = _cross(b2_dot, b3_dot)
    w3 = _cross(b2, b3_ddot)
    b1_ddot = (w1[0] + 2.0 * w2[0] + w3[0], w1[1] + 2.0 * w2[1] + w3[1], w1[2] + 2.0 * w2[2] + w3[2])

    Rd = ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))
    # (Rdᵀ Ṙd)_ij = b_i · ḃ_j; vee takes the (3,2), (1,3), (2,1) entries, averaged with their skew partners.
    W = (
        0.5 * (_dot(b3, b2_dot) - _dot(b2, b3_dot)),
        0.5 * (_dot(b1, b3_dot) - _dot(b3, b1_dot)),
        0.5 * (_dot(b2, b1_dot) - _dot(b1, b2_dot)),
    )
    # Rdᵀ R̈d - Ω̂² : the off-diagonal entries of Ω̂² = ΩΩᵀ - |Ω|²I are symmetric, so they cancel in the skew part.
    W_dot = (
        0.5 * (_dot(b3, b2_ddot) - _dot(b2, b3_ddot)),
        0.5 * (_dot(b1, b3_ddot) - _dot(b3, b1_ddot)),
        0.5 * (_dot(b2, b1_ddot) - _dot(b1, b2_ddot)),
    )
    return Rd, W, W_dot, degenerate
