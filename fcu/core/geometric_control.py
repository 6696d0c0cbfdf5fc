"""Lee's geometric tracking controller on SE(3) with estimated mass and inertia (seed eqs 1-9, 17-18).

Conventions: world NED, body FRD, e3 = (0, 0, 1) points down, gravity +g e3, thrust along -R e3.
Corrections applied (errata): E1/E2 (sign of b3d, no g on ẍd, m̂ in A), E12 (analytic Ωd, Ω̇d).

    e_x = x - x_d,  e_v = v - v_d                               (eqs 1, 2)
    A   = -k_x e_x - k_v e_v - m̂ g e3 + m̂ ẍ_d                   (E1, E2)
    f   = -A · R e3                                             (eq 17)
    e_R = ½ (Rdᵀ R - Rᵀ Rd)^∨,  e_Ω = Ω - Rᵀ Rd Ωd               (eqs 3, 4)
    α   = Ω̂ Rᵀ Rd Ωd - Rᵀ Rd Ω̇d                                 (below eq 29)
    M   = -k_R e_R - k_Ω e_Ω + Ω × ĴΩ - Ĵ α                      (eq 18)
"""
from __future__ import annotations

from typing import NamedTuple

from .desired_attitude import desired_attitude


class Gains(NamedTuple):
    kx: float
    kv: float
    kR: float
    kW: float  # k_Ω
    c1: float
    c2: float


class TrackingResult(NamedTuple):
    """Everything one evaluation of the control law produces (NED/FRD, SI)."""

    f: float  # collective thrust, N (along -b3)
    M: tuple  # body moment, N·m
    e_x: tuple
    e_v: tuple
    e_R: tuple
    e_W: tuple  # e_Ω
    Rd: tuple
    Omega_d: tuple
    Omega_d_dot: tuple
    alpha: tuple
    A: tuple
    degenerate: int


def geometric_control(x, v, R, Omega, ref, m_hat, J_hat, gains: Gains, g: float) -> TrackingResult:
    """One evaluation of eqs 17-18 for state (x, v, R, Ω) and reference sample ``ref`` (a RefSample).

    R is body FRD -> world NED as a tuple of rows; Ĵ a symmetric 3x3 tuple of rows (kg·m²).
    """
    kx, kv, kR, kW = gains.kx, gains.kv, gains.kR, gains.kW
    xd, vd, ad, jd, sd = ref.x, ref.v, ref.a, ref.j, ref.s
    ex = (x[0] - xd[0], x[1] - xd[1], x[2] - xd[2])
    ev = (v[0] - vd[0], v[1] - vd[1], v[2] - vd[2])
    A = (-kx * ex[0] - kv * ev[0] + m_hat * ad[0],
         -kx * ex[1] - kv * ev[1] + m_hat * ad[1],
         -kx * ex[2] - kv * ev[2] - m_hat * g + m_hat * ad[2])
    b3 = (R[0][2], R[1][2], R[2][2])  # R e3
    f = -(A[0] * b3[0] + A[1] * b3[1] + A[2] * b3[2])
    # Model-predicted acceleration error e_a = g e3 - (f/m̂) R e3 - ẍd (E12) gives Ȧ and Ä without
    # differentiating measurements.
    fm = f / m_hat
    ea = (-fm * b3[0] - ad[0], -fm * b3[1] - ad[1], g - fm * b3[2] - ad[2])
    A_dot = tuple(-kx * ev[i] - kv * ea[i] + m_hat * jd[i] for i in range(3))
    A_ddot = tuple(-kx * ea[i] + m_hat * sd[i] for i in range(3))
    b1d, b1d_dot, b1d_ddot = ref.b1d()
    Rd, Wd, Wd_dot, degenerate = desired_attitude(A, A_dot, A_ddot, b1d, b1d_dot, b1d_ddot, fallback_b3=b3)

    # RtRd = Rᵀ Rd
    RtRd = tuple(
        tuple(R[0][i] * Rd[0][j] + R[1][i] * Rd[1][j] + R[2][i] * Rd[2][j] for j in range(3)) for i in range(3))
    # e_R = ½ (Rdᵀ R - Rᵀ Rd)^∨ = ½ vee(S - Sᵀ)... with S = Rdᵀ R = (Rᵀ Rd)ᵀ, so Rdᵀ R - Rᵀ Rd = RtRdᵀ - RtRd.
    eR = (0.5 * (RtRd[1][2] - RtRd[2][1]),
          0.5 * (RtRd[2][0] - RtRd[0][2]),
          0.5 * (RtRd[0][1] - RtRd[1][0]))
    RtRdWd = (RtRd[0][0] * Wd[0] + RtRd[0][1] * Wd[1] + RtRd[0][2] * Wd[2],
              RtRd[1][0] * Wd[0] + RtRd[1][1] * Wd[1] + RtRd[1][2] * Wd[2],
              RtRd[2][0] * Wd[0] + RtRd[2][1] * Wd[1] + RtRd[2][2] * Wd[2])
    RtRdWdd = (RtRd[0][0] * Wd_dot[0] + RtRd[0][1] * Wd_dot[1] + RtRd[0][2] * Wd_dot[2],
               RtRd[1][0] * Wd_dot[0] + RtRd[1][1] * Wd_dot[1] + RtRd[1][2] * Wd_dot[2],
               RtRd[2][0] * Wd_dot[0] + RtRd[2][1] * Wd_dot[1] + RtRd[2][2] * Wd_dot[2])
    eW = (Omega[0] - RtRdWd[0], Omega[1] - RtRdWd[1], Omega[2] - RtRdWd[2])
    w0, w1, w2 = Omega
    alpha = (w1 * RtRdWd[2] - w2 * RtRdWd[1] - RtRdWdd[0],
             w2 * RtRdWd[0] - w0 * RtRdWd[2] - RtRdWdd[1],
             w0 * RtRdWd[1] - w1 * RtRdWd[0] - RtRdWdd[2])
    J0, J1, J2 = J_hat
    JW = (J0[0] * w0 + J0[1] * w1 + J0[2] * w2, J1[0] * w0 + J1[1] * w1 + J1[2] * w2,
          J2[0] * w0 + J2[1] * w1 + J2[2] * w2)
    Ja = (J0[0] * alpha[0] + J0[1] * alpha[1] + J0[2] * alpha[2],
          J1[0] * alpha[0] + J1[1] * alpha[1] + J1[2] * alpha[2],
          J2[0] * alpha[0] + J2[1] * alpha[1] + J2[2] * alpha[2])
    M = (-kR * eR[0] - kW * eW[0] + (w1 * JW[2] - w2 * JW[1]) - Ja[0],
         -kR * eR[1] - kW * eW[1] + (w2 * JW[0] - w0 * JW[2]) - Ja[1],
         -kR * eR[2] - kW * eW[2] + (w0 * JW[1] - w1 * JW[0]) - Ja[2])
    return TrackingResult(f, M, ex, ev, eR, eW, Rd, Wd, Wd_dot, alpha, A, degenerate)


def attitude_error_function(R, Rd) -> float:
    """Ψ(R, Rd) = ½ tr(I - Rdᵀ R), the attitude error function of V2 (eq 20, eq 27)."""
    tr = sum(Rd[0][i] * R[0][i] + Rd[1][i] * R[1][i] + Rd[2][i] * R[2][i] for i in range(3))
    return 0.5 * (3.0 - tr)
