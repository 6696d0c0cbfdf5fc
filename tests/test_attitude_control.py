"""Lee's attitude-tracking mode (fcu/core/attitude_control.py): the moment law is the position mode's eq 18 for a
given R_d, the SET_ATTITUDE_TARGET reference is consistent (Ṙ_d = R_d Ω̂_d), a 10° roll step is tracked in process
(plant truth), and the adaptive law runs its inertia block with the mass block frozen.
"""
import math

import numpy as np
import pytest

from fcu.core.attitude_control import (AttitudeSetpointRef, AttitudeTarget, AttitudeTrackingController,
                                       attitude_error_angle, attitude_moment, attitude_setpoint_from_decode)
from fcu.core.geometric_control import geometric_control
from fcu.core.inertia import J_from_sigma
from fcu.core.linalg import matTmat, quat_to_R, vee
from fcu.core.reference import Lissajous
from fcu.daemon.setpoint_decode import decode_attitude_target
from inprocess import Loop

FREE = ["plant.ground.enabled=false", "plant.initial_state.position=[0.0, 0.0, -30.0]"]


def quat_rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2),
                              math.sin(y / 2))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def test_the_moment_is_eq_18_of_the_position_mode_for_the_same_desired_attitude():
    rng = np.random.default_rng(4)
    ref = Lissajous(amplitude=(2.0, 1.5, 1.0), frequency=(0.7, 0.5, 0.3), yaw_rate=0.4, yaw_amplitude=0.5,
                    yaw_frequency=0.9)
    J = ((0.08, 0.001, 0.0), (0.001, 0.08, 0.002), (0.0, 0.002, 0.14))
    from fcu.core.geometric_control import Gains
    g = Gains(2.0, 16.0, 10.0, 1.0, 0.5, 0.5)
    for _ in range(20):
        t = rng.uniform(0, 20)
        x, v = tuple(rng.normal(0, 0.3, 3)), tuple(rng.normal(0, 0.3, 3))
        q = tuple(quat_rpy(*rng.normal(0, 0.2, 3)))
        W = tuple(rng.normal(0, 0.5, 3))
        tr = geometric_control(x, v, quat_to_R(q), W, ref.sample(t), 4.0, J, g, 9.81)
        out = attitude_moment(quat_to_R(q), W, tr.Rd, tr.Omega_d, tr.Omega_d_dot, J, g.kR, g.kW)
        assert out.M == pytest.approx(tr.M, abs=1e-12) and out.e_R == pytest.approx(tr.e_R, abs=1e-12)
        assert out.alpha == pytest.approx(tr.alpha, abs=1e-12)


def test_the_held_setpoint_turns_with_its_yaw_rate_consistently():
    sp = AttitudeSetpointRef(1.0, quat_rpy(0.2, -0.1, 0.7), yaw_rate=0.6, thrust_norm=0.5)
    for t in (1.0, 1.7, 3.0):
        s = sp.sample(t)
        h = 1e-6
        Rp, Rm = sp.sample(t + h).Rd, sp.sample(t - h).Rd
        Rdot = tuple(tuple((a - b) / (2 * h) for a, b in zip(r1, r2)) for r1, r2 in zip(Rp, Rm))
        assert vee(matTmat(s.Rd, Rdot)) == pytest.approx(s.Omega_d, abs=1e-7)  # Ṙ_d = R_d Ω̂_d
    # yaw of R_d grows at ψ̇; roll and pitch stay
    y0 = math.atan2(sp.sample(1.0).Rd[1][0], sp.sample(1.0).Rd[0][0])
    y1 = math.atan2(sp.sample(2.0).Rd[1][0], sp.sample(2.0).Rd[0][0])
    assert y1 - y0 == pytest.approx(0.6, abs=1e-9)
    assert sp.sample(2.0).Rd[2] == pytest.approx(sp.sample(1.0).Rd[2], abs=1e-12)


def test_set_attitude_target_as_px4_reads_it():
    msg = dict(target_system=1, target_component=1, type_mask=7, q=quat_rpy(0.1, 0, 0), body_roll_rate=9.0,
               body_pitch_rate=9.0, body_yaw_rate=9.0, thrust=0.45)  # MAVSDK set_attitude: all rates ignored
    dec = decode_attitude_target(msg)
    sp = attitude_setpoint_from_decode(2.0, dec.setpoint)
    assert sp.thrust_norm == pytest.approx(0.45) and sp.yaw_rate == 0.0
    msg.update(type_mask=3, body_yaw_rate=0.3, thrust=1.7)  # yaw rate kept as a feed-forward; thrust clamped
    sp = attitude_setpoint_from_decode(2.0, decode_attitude_target(msg).setpoint)
    assert sp.yaw_rate == pytest.approx(0.3) and sp.thrust_norm == 1.0
    msg.update(type_mask=7 | 32, thrust_body=(0.0, 0.0, -0.3))  # THRUST_BODY_SET
    assert attitude_setpoint_from_decode(0, decode_attitude_target(msg).setpoint).thrust_norm == pytest.approx(0.3)
    with pytest.raises(ValueError):
        AttitudeSetpointRef(0.0, (0.0, 0.0, 0.0, 0.0))
    assert AttitudeSetpointRef(0.0, (1, 0, 0, 0), thrust_norm=math.nan).thrust_norm == 0.0


def _fly(loop, att, sp_at, seconds, adapt=True, log=None):
    for _ in range(int(seconds / loop.dt)):
        s = loop.truth
        tgt = sp_at(loop.t).sample(loop.t)
        out = att.step(s.attitude, s.body_rates, tgt, loop.dt, adapt)
        loop.plant.step(out.mix.commands, loop.dt)
        loop.t = round(loop.t + loop.dt, 9)
        if log is not None:
            log.append((loop.t, out, tgt, loop.truth.attitude))
    return out


def test_hover_then_a_10_degree_roll_step_is_tracked_within_2_degrees_after_1_s():
    loop = Loop(FREE)
    att = AttitudeTrackingController(loop.ctrl)
    hover = loop.plant.params.mass * 9.81 / (4 * loop.cfg["vehicle.rotor.max_thrust"])  # the user's hover thrust
    level = AttitudeSetpointRef(0.0, (1.0, 0.0, 0.0, 0.0), 0.0, hover)
    step = AttitudeSetpointRef(2.0, quat_rpy(math.radians(10.0), 0.0, 0.0), 0.0, hover)
    m0, S0 = loop.ctrl.law.m_hat, loop.ctrl.law.Sigma_hat
    log = []
    _fly(loop, att, lambda t: level if t < 2.0 else step, 4.0, log=log)
    err = {round(t, 3): math.degrees(attitude_error_angle(quat_to_R(q), tg.Rd)) for t, _, tg, q in log}
    hover_err = max(e for t, e in err.items() if t <= 2.0)
    assert hover_err < 0.01  # an attitude hover holds level
    assert 9.0 < max(e for t, e in err.items() if 2.0 < t <= 2.1)  # the step was 10°
    after = max(e for t, e in err.items() if t >= 3.0)
    assert after < 2.0, after
    # the thrust was the user's: f = t · 4 · T_max
    assert log[-1][1].tracking.f == pytest.approx(hover * 4 * loop.cfg["vehicle.rotor.max_thrust"])
    # mass block frozen (bit for bit), inertia block ran (the step excited it), still a valid estimate
    assert loop.ctrl.law.m_hat == m0 and all(o.m_hat == m0 for _, o, _, _ in log)
    assert loop.ctrl.law.Sigma_hat != S0 and np.all(np.linalg.eigvalsh(np.array(loop.ctrl.law.Sigma_hat)) > 0)


def test_the_mass_stays_frozen_even_with_leakage():
    loop = Loop(FREE + ["fcu.adaptation.leakage=0.5", "fcu.initial_estimate.mass=3.0"])
    att = AttitudeTrackingController(loop.ctrl)
    sp = AttitudeSetpointRef(0.0, quat_rpy(0.1, -0.1, 0.0), 0.0, 0.5)
    _fly(loop, att, lambda t: sp, 1.0)
    assert loop.ctrl.law.m_hat == 3.0  # the leakage would pull m̂ to its prior: not in attitude mode


def test_the_inertia_estimate_converges_on_a_consistent_attitude_reference():
    """With a smooth R_d(t) and its true Ω_d, Ω̇_d (here by central differences of the reference, outside the
    controller), the inertia block drives Ĵ from the seed's wrong initial estimate towards the true J: the
    rotational half of the seed's Lyapunov argument (V̂_R = V2 + D_Σ/γ_J). γ_J = 1 as the seed."""
    loop = Loop(FREE)
    att = AttitudeTrackingController(loop.ctrl)
    hover = 4.0 * 9.81 / 80.0

    def Rd(t):
        return quat_to_R(quat_rpy(math.radians(15) * math.sin(4.4 * t), math.radians(15) * math.sin(3.1 * t + 1),
                                  0.8 * math.sin(1.9 * t)))

    def W(t, h=1e-4):
        A, P, M = Rd(t), Rd(t + h), Rd(t - h)
        return vee(matTmat(A, tuple(tuple((a - b) / (2 * h) for a, b in zip(r1, r2)) for r1, r2 in zip(P, M))))

    class Smooth:
        def sample(self, t):
            h = 1e-3
            Wt, Wp, Wm = W(t), W(t + h), W(t - h)
            return AttitudeTarget(Rd(t), Wt, tuple((a - b) / (2 * h) for a, b in zip(Wp, Wm)), hover)

    J_true = np.array(loop.cfg["vehicle.inertia"])
    e0 = np.linalg.norm(np.array(loop.ctrl.law.J_hat) - J_true)
    _fly(loop, att, lambda t: Smooth(), 25.0)
    e1 = np.linalg.norm(np.array(J_from_sigma(loop.ctrl.law.Sigma_hat)) - J_true)
    # measured: 0.0173 -> 0.0133 kg·m² in 25 s; the mixer gave way (mostly the yaw headroom) on ~9 % of the steps,
    # which the anti-windup skips as in the position mode (0.0078 without it)
    assert e1 < 0.8 * e0, (e0, e1)
    assert loop.ctrl.saturated_skips > 0
    assert loop.ctrl.law.m_hat == loop.cfg["fcu.initial_estimate.mass"]


def test_non_finite_input_cuts_the_motors_and_freezes_the_estimate():
    loop = Loop(FREE)
    att = AttitudeTrackingController(loop.ctrl)
    S0 = loop.ctrl.law.Sigma_hat
    bad = AttitudeTarget(quat_to_R((1.0, 0.0, 0.0, 0.0)), (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
    out = att.step(loop.truth.attitude, loop.truth.body_rates, bad, loop.dt)
    assert not out.finite and out.mix.commands == (0.0, 0.0, 0.0, 0.0) and loop.ctrl.law.Sigma_hat == S0
    assert att.nonfinite_steps == 1


def test_a_held_setpoint_stream_does_not_excite_the_inertia_consistently():
    """The limitation docs/math.md states, measured: a ±15° roll/pitch stream of held attitudes at 20 Hz (Ω_d = 0
    between messages) leaves Ĵ where it was, to within 1 % over 35 s at γ_J = 1 (it neither converges to the true
    0.08 nor runs away)."""
    loop = Loop(FREE)
    att = AttitudeTrackingController(loop.ctrl)
    hover = 4.0 * 9.81 / 80.0
    held = {}

    def sp_at(t):
        k = int(t * 20.0)
        if k not in held:
            r, p = math.radians(15) * math.sin(4.4 * k / 20), math.radians(15) * math.sin(3.1 * k / 20 + 1)
            held.clear()
            held[k] = AttitudeSetpointRef(t, quat_rpy(r, p, 0.8 * math.sin(1.9 * k / 20)), 0.0,
                                          hover / (math.cos(r) * math.cos(p)))
        return held[k]

    J0 = np.array(loop.ctrl.law.J_hat)
    _fly(loop, att, sp_at, 35.0)
    J1 = np.array(loop.ctrl.law.J_hat)
    assert np.max(np.abs(J1 - J0) / np.max(np.abs(J0))) < 0.01, J1
    assert abs(J1[0][0] - 0.08) > 0.009  # far from the truth still
