"""Lee's attitude-tracking mode with the natural adaptive law's inertia block (SET_ATTITUDE_TARGET). Pure.

Lee, Leok & McClamroch 2010 ("Geometric tracking control of a quadrotor UAV on SE(3)", arXiv:1003.2005) fly
the quadrotor in two modes: position tracking (the seed's eqs 17-18, fcu/core/geometric_control.py) and
*attitude tracking*, where a desired attitude R_d(t) is followed with the moment alone and the thrust f is given
from outside (their "attitude controlled flight mode", Proposition 1: the zero equilibrium of (e_R, e_Ω) is
exponentially stable for Ψ(R(0), R_d(0)) < 2 and a bounded initial e_Ω). Here, with the seed's symbols:

    e_R = ½ (R_dᵀ R − Rᵀ R_d)^∨,  e_Ω = Ω − Rᵀ R_d Ω_d                               (eqs 3, 4)
    α   = Ω̂ Rᵀ R_d Ω_d − Rᵀ R_d Ω̇_d                                                 (below eq 29)
    M   = −k_R e_R − k_Ω e_Ω + Ω × ĴΩ − Ĵ α                                          (eq 18)
    f   = t · n · T_max      (t = SET_ATTITUDE_TARGET's normalised thrust, n = 4 rotors; `collective_thrust`)

Adaptation: eq 33 splits into the translational term e1·m̃(ẍ_d − g e3) and the rotational term e2·YJ̃. Without a
position reference there is no e1 (eq 35: e_x, e_v do not exist), so the mass block is frozen, and the inertia
block runs exactly as in the position mode: e2 = e_Ω + c2 e_R (eq 36), Z = Yᵀe2 (eq 38), B3 from Z (eq 38),
dΣ̂/dt = −γ_J Σ̂ B3 Σ̂ (eq 40, E11), with the step-size rule and the anti-windup skip of fcu/core/controller.py. With V̂_R = V2 + D_Σ/γ_J (eqs 20, 21 restricted to rotation) this cancels the
e2·YJ̃ term and V̂̇_R = V̇2 (eq 32, with C(R_dᵀR), E9), ≤ 0 for small c2 as in Lee's proof: the same argument the
seed makes for eq 39, rotation only. `freeze_mass_update` is how the law is called with its mass block frozen
(fcu/core/adaptive_law.py is left as it is; see the function).

The setpoint (PX4 mavlink_receiver handle_message_set_attitude_target, mc_att_control):
- q_d (w-x-y-z, body FRD → NED, i.e. R_d = quat_to_R(q_d));
- with an attitude and the yaw rate only, the yaw rate is a feed-forward about the world z axis (PX4's
  yaw_sp_move_rate, added as q⁻¹·ψ̇ e3 to the rate setpoint). Here it is Lee's Ω_d = ψ̇ R_dᵀ e3, and R_d turns
  with it between two setpoints, R_d(t) = Rz(ψ̇ (t − t_k)) R_d(t_k), so that Ṙ_d = R_d Ω̂_d holds (our addition:
  PX4 keeps q_d until the next message); Ω̇_d = 0;
- with an attitude and the roll and pitch rates too (PX4 drops those), the rates (p, q, r) are a body
  feed-forward Ω_d, R_d(t) = R_d(t_k) exp(Ω̂_d (t − t_k)); body rates without an attitude continue from the
  attitude being tracked the same way (our version of PX4's rate mode);
- thrust: `thrust_body` z (THRUST_BODY_SET) or −thrust, normalised: PX4 mixes it per motor before its thrust
  curve (THR_MDL_FAC), i.e. as a fraction of the rotors' full thrust; clamped to [0, 1] (non-reversible motors).

Conventions: NED/FRD, e3 down, quaternions w-x-y-z, SI units.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .adaptive_law import B_inertia_block, Z_vector
from .controller import StepOutput
from .geometric_control import TrackingResult, attitude_errors
from .linalg import quat_to_R
from .step_size import loop_sizes

E3 = (0.0, 0.0, 1.0)


class AttitudeTarget(NamedTuple):
    """The attitude to track at one instant: R_d (rows, body → NED), Ω_d, Ω̇_d (desired body frame, rad/s,
    rad/s²), thrust_norm t ∈ [0, 1]."""

    Rd: tuple
    Omega_d: tuple
    Omega_d_dot: tuple
    thrust_norm: float


def _rotation_exp(W, tau):
    """exp(Ω̂ τ) (Rodrigues) as rows: the body-frame rotation of a constant body rate Ω over τ seconds."""
    kx, ky, kz = W[0] * tau, W[1] * tau, W[2] * tau
    th2 = kx * kx + ky * ky + kz * kz
    if th2 < 1e-24:
        return ((1.0, -kz, ky), (kz, 1.0, -kx), (-ky, kx, 1.0))
    th = math.sqrt(th2)
    a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # I + a K + b K², K = [k]×
    return ((1.0 - b * (ky * ky + kz * kz), -a * kz + b * kx * ky, a * ky + b * kx * kz),
            (a * kz + b * kx * ky, 1.0 - b * (kx * kx + kz * kz), -a * kx + b * ky * kz),
            (-a * ky + b * kx * kz, a * kx + b * ky * kz, 1.0 - b * (kx * kx + ky * ky)))


def _matmul(A, B):
    return tuple(tuple(A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j] for j in range(3)) for i in range(3))


class AttitudeSetpointRef:
    """A SET_ATTITUDE_TARGET held from its arrival time t_k, as a consistent R_d(t) (Ṙ_d = R_d Ω̂_d, Ω̇_d = 0):

    - yaw-rate feed-forward ψ̇ (PX4's yaw_sp_move_rate, about world z): R_d(t) = Rz(ψ̇ (t − t_k)) R_d(t_k),
      Ω_d = ψ̇ R_dᵀ e3;
    - body-rate feed-forward Ω_d (body FRD, rad/s; ``body_rates``): R_d(t) = R_d(t_k) exp(Ω̂_d (t − t_k)).

    R_d(t_k) is q_d (w-x-y-z, body FRD → NED, normalised), or ``Rd0`` (rows) when given (body-rate setpoints
    without an attitude continue from the attitude being tracked)."""

    __slots__ = ("t0", "Rd0", "yaw_rate", "body_rates", "thrust_norm")

    def __init__(self, t0: float, q_d=None, yaw_rate: float = 0.0, thrust_norm: float = 0.0, body_rates=None,
                 Rd0=None):
        if Rd0 is not None:
            self.Rd0 = tuple(tuple(float(c) for c in row) for row in Rd0)
        else:
            n = math.sqrt(sum(float(c) * float(c) for c in q_d))
            if not (n > 0.5 and math.isfinite(n)):
                raise ValueError(f"attitude setpoint: quaternion {tuple(q_d)!r} is not a rotation")
            self.Rd0 = quat_to_R(tuple(float(c) / n for c in q_d))
        self.t0 = float(t0)
        self.yaw_rate = float(yaw_rate) if math.isfinite(yaw_rate) else 0.0
        if body_rates is not None:
            body_rates = tuple(float(c) if math.isfinite(c) else 0.0 for c in body_rates)
            self.yaw_rate = 0.0
        self.body_rates = body_rates
        t = float(thrust_norm)
        self.thrust_norm = min(max(t, 0.0), 1.0) if math.isfinite(t) else 0.0

    def sample(self, t: float) -> AttitudeTarget:
        W = self.body_rates
        if W is not None:
            Rd = _matmul(self.Rd0, _rotation_exp(W, t - self.t0)) if W != (0.0, 0.0, 0.0) else self.Rd0
            return AttitudeTarget(Rd, W, (0.0, 0.0, 0.0), self.thrust_norm)
        r = self.yaw_rate
        Rd = self.Rd0
        if r != 0.0:
            c, s = math.cos(r * (t - self.t0)), math.sin(r * (t - self.t0))
            (a0, a1, a2), (b0, b1, b2), row2 = Rd
            Rd = ((c * a0 - s * b0, c * a1 - s * b1, c * a2 - s * b2),
                  (s * a0 + c * b0, s * a1 + c * b1, s * a2 + c * b2), row2)
        # Ω_d = ψ̇ R_dᵀ e3 (the third row of R_d)
        W = (r * Rd[2][0], r * Rd[2][1], r * Rd[2][2])
        return AttitudeTarget(Rd, W, (0.0, 0.0, 0.0), self.thrust_norm)


def attitude_setpoint_from_decode(t: float, sp, Rd_now=None) -> AttitudeSetpointRef:
    """From fcu.commander.setpoint.AttitudeSetpoint (PX4's reading of SET_ATTITUDE_TARGET) arrived at time t.

    - With an attitude: q_d; if the roll and pitch rates are given too (``sp.body_rates``), (p, q, r) is the body
      feed-forward Ω_d (ours: PX4 drops the roll and pitch rates when an attitude is given); otherwise the yaw
      rate rates[2] (NaN = none) is PX4's yaw_sp_move_rate about world z.
    - Without one (body rates only): R_d continues from ``Rd_now`` (the attitude being tracked, or the vehicle's)
      turned by Ω_d = the rates (NaN entries = 0).
    - thrust: −thrust_body z; none (THROTTLE_IGNORE) → 0, as PX4's zero-initialised setpoint.
    """
    tz = sp.thrust_body[2] if len(sp.thrust_body) > 2 else math.nan
    thrust = -tz if math.isfinite(tz) else 0.0
    if not sp.attitude:
        return AttitudeSetpointRef(t, thrust_norm=thrust, body_rates=sp.rates, Rd0=Rd_now)
    if sp.body_rates:
        return AttitudeSetpointRef(t, sp.q, thrust_norm=thrust, body_rates=sp.rates)
    yaw_rate = sp.rates[2] if len(sp.rates) > 2 else math.nan
    return AttitudeSetpointRef(t, sp.q, yaw_rate if math.isfinite(yaw_rate) else 0.0, thrust)


def collective_thrust(thrust_norm: float, n_rotors: int, T_max: float) -> float:
    """f (N) of a normalised thrust t ∈ [0, 1]: t · n · T_max. PX4 hands t to its control allocator as the
    collective thrust in units of the rotors' full thrust (mixed per motor, then THR_MDL_FAC's curve turns thrust
    into a command), so t = 1 is every rotor at T_max (vehicle.rotor.max_thrust) and t = m g / (n T_max) hovers."""
    return thrust_norm * n_rotors * T_max


class AttitudeLaw(NamedTuple):
    M: tuple
    e_R: tuple
    e_W: tuple
    alpha: tuple


def attitude_moment(R, Omega, Rd, Omega_d, Omega_d_dot, J_hat, kR: float, kW: float) -> AttitudeLaw:
    """Eqs 3, 4, 18 for the state (R rows body → NED, Ω body) and the target (R_d, Ω_d, Ω̇_d)."""
    eR, eW, alpha, M = attitude_errors(R, Rd, Omega_d, Omega_d_dot, Omega, J_hat, kR, kW)
    return AttitudeLaw(M, eR, eW, alpha)


def freeze_mass_update(law, B3, dt: float, w_J: float = 0.0) -> None:
    """One step of eq 40 with the inertia block only: the law's update with B44 = 0, then m̂ restored.

    P̂ is block diagonal (h = 0), so the Σ̂ step does not depend on m̂ or B44, and restoring m̂ also undoes the
    mass part of an optional leakage term. w_J sizes the inertia block's loop for the step-size rule
    (fcu/core/step_size.py), as in the position mode. The hook this stands in for: `NaturalAdaptiveLaw.update(B3,
    B44, dt, mass=False)` (skip the mass branch) in fcu/core/adaptive_law.py.
    """
    m = law.m_hat
    law.update(B3, 0.0, dt, w_J, 0.0)
    law.m_hat = m


_ZERO3 = (0.0, 0.0, 0.0)


class AttitudeTrackingController:
    """The attitude mode beside `AdaptiveGeometricController` (the same gains, adaptive law and mixer objects, so a
    switch between the modes carries the estimate over as it is). `step` returns the position mode's StepOutput:
    `tracking` with f, M, e_R, e_Ω, R_d, Ω_d, Ω̇_d, α of this mode and e_x = e_v = 0, A = −f R e3 (no position
    reference: nothing to compare a position with); e1 = 0 and B44 = 0 (the mass block is frozen)."""

    def __init__(self, controller, n_rotors: int = 4):
        self.ctrl = controller
        self.n_rotors = int(n_rotors)
        self.nonfinite_steps = 0

    def thrust(self, thrust_norm: float) -> float:
        """Collective thrust (N) of a normalised thrust t: t · n · T_max (`collective_thrust`)."""
        return collective_thrust(thrust_norm, self.n_rotors, self.ctrl.mixer.T_max)

    def step(self, q, Omega, target: AttitudeTarget, dt: float, adapt: bool = True):
        """One control step for attitude q (w-x-y-z, body FRD → NED) and body rates Ω (FRD, rad/s)."""
        ctrl = self.ctrl
        law, g = ctrl.law, ctrl.gains
        m_hat, J_hat = law.m_hat, law.J_hat
        R = quat_to_R(q)
        out = attitude_moment(R, Omega, target.Rd, target.Omega_d, target.Omega_d_dot, J_hat, g.kR, g.kW)
        f = self.thrust(target.thrust_norm)
        e2 = tuple(out.e_W[i] + g.c2 * out.e_R[i] for i in range(3))
        Z = Z_vector(Omega, out.alpha, e2)
        B3 = B_inertia_block(Z)
        finite = math.isfinite(f + out.M[0] + out.M[1] + out.M[2] + sum(Z))
        if law.composite:
            # the prediction term's filters model the position mode's wrench history: restart them (the composite
            # law's tracking term, the natural law's, runs below)
            law.reset_prediction()
        if finite:
            mix = ctrl.mixer.mix(f, out.M)
            if adapt and (mix.saturated or mix.yaw_limited):
                ctrl.saturated_skips += 1  # anti-windup, as the position mode (docs/math.md)
            elif adapt:
                freeze_mass_update(law, B3, dt, loop_sizes(Omega, out.alpha, _ZERO3, 0.0, g.kW, 1.0)[0])
        else:
            self.nonfinite_steps += 1
            ctrl.nonfinite_steps += 1
            mix = ctrl.mixer.mix(math.nan, (0.0, 0.0, 0.0))
        A = (f * R[0][2], f * R[1][2], f * R[2][2])
        tr = TrackingResult(f, out.M, _ZERO3, _ZERO3, out.e_R, out.e_W, target.Rd, target.Omega_d, target.Omega_d_dot,
                            out.alpha, tuple(-c for c in A), 0)
        return StepOutput(tr, _ZERO3, e2, B3, 0.0, mix, m_hat, J_hat, finite)


def attitude_error_angle(R, Rd) -> float:
    """The angle (rad) of the rotation R_dᵀ R: acos((tr(R_dᵀR) − 1)/2)."""
    tr = sum(Rd[0][i] * R[0][i] + Rd[1][i] * R[1][i] + Rd[2][i] * R[2][i] for i in range(3))
    return math.acos(max(-1.0, min(1.0, 0.5 * (tr - 1.0))))
