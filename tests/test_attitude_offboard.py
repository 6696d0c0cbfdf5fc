"""Attitude offboard in process (fcu/commander/attitude_offboard.py, fcu/core/attitude_control.py): SET_ATTITUDE_TARGET
through the real receiver decode and commander, flown by Lee's attitude mode on the plant's truth model, with the
fcu daemon's step (fcu/daemon/app.py `_step`) reproduced: the commander's tick picks the mode, the attitude or the
position controller flies it. Judged from the plant's truth. The daemon tests are tests/test_attitude_daemons.py.
"""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from fcu.commander import Commander, LandDetector, NavState, VehicleCommand, build_param_store
from fcu.commander.attitude_offboard import check_attitude_setpoint
from fcu.commander.geofence import Geofence
from fcu.commander.setpoint import AttitudeSetpoint
from fcu.core.attitude_control import AttitudeTrackingController, attitude_error_angle, collective_thrust
from fcu.core.linalg import quat_to_R
from fcu.daemon.receiver import deliver_attitude_target, deliver_setpoint
from inprocess import Loop

NAN = math.nan
FREE = ["plant.ground.enabled=false", "plant.initial_state.position=[0.0, 0.0, -5.0]"]
OFFBOARD = (1, 6, 0)  # DO_SET_MODE custom, main OFFBOARD


def quat_rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2),
                              math.sin(y / 2))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def att_msg(q, thrust, mask=7, rates=(0.0, 0.0, 0.0)):
    return mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, mask, q, *rates, thrust)


def pos_msg(x, y, z, yaw=0.0):
    return dict(target_system=1, target_component=1, coordinate_frame=1, type_mask=2552, x=x, y=y, z=z, vx=0, vy=0,
                vz=0, afx=0, afy=0, afz=0, yaw=yaw, yaw_rate=0)


class Flight:
    """Commander + both controllers + the plant's truth model, stepped as the fcu daemon's `_step` does."""

    def __init__(self, overrides=()):
        self.loop = loop = Loop(FREE + list(overrides))
        cfg = loop.cfg
        self.cmd = Commander(build_param_store(cfg), land_detector=LandDetector(free_space=True),
                             geofence=Geofence.from_config(cfg))
        self.cmd.attitude_offboard.gravity = cfg["world.gravity"]
        self.att = AttitudeTrackingController(loop.ctrl)
        self.hover = loop.plant.params.mass * cfg["world.gravity"] / (4 * cfg["vehicle.rotor.max_thrust"])
        self.last = None
        self.log = []  # (t, tick, out, truth state)
        self.stream = None  # callable(t) -> message, sent every 20 ms of vehicle time, from when it is set
        self._next = 0.0
        self._state()

    def _state(self):
        s = self.loop.plant.measured_state()
        self.cmd.on_state(self.loop.t, s.position, s.velocity, s.attitude, s.body_rates)
        return s

    def __setattr__(self, name, value):
        if name == "stream":
            self.__dict__["_next"] = self.__dict__.get("loop").t if "loop" in self.__dict__ else 0.0
        super().__setattr__(name, value)

    def send(self, msg):
        if isinstance(msg, dict):
            return deliver_setpoint(self.cmd, self.loop.t, msg)
        return deliver_attitude_target(self.cmd, self.loop.t, msg)

    def command(self, cid, *p):
        return self.cmd.handle_command(self.loop.t, VehicleCommand.of(cid, p, (255, 190), (1, 1))).result

    def run(self, seconds):
        loop, ctrl = self.loop, self.loop.ctrl
        for _ in range(int(round(seconds / loop.dt))):
            if self.stream is not None and loop.t >= self._next - 1e-9:
                self.send(self.stream(loop.t))
                self._next = loop.t + 0.02
            s = self._state()
            f = self.last.tracking.f if self.last is not None else None
            tick = self.cmd.tick(loop.t, thrust=f, hover_thrust=ctrl.law.m_hat * ctrl.g)
            out = None
            motors = (0.0,) * 4
            if tick.armed:
                if tick.attitude is not None:
                    out = self.att.step(s.attitude, s.body_rates, tick.attitude, loop.dt, tick.adapt_allowed)
                else:
                    out = ctrl.step(s.position, s.velocity, s.attitude, s.body_rates, tick.sample, loop.dt,
                                    tick.adapt_allowed)
                motors = out.mix.commands
                self.last = out
            loop.plant.step(motors, loop.dt)
            loop.t = round(loop.t + loop.dt, 9)
            self.log.append((loop.t, tick, out, loop.truth))
        return self

    def texts(self):
        """Every STATUSTEXT so far (the ticks carry them; commands queue them until the next tick)."""
        return [t for _, tick, _, _ in self.log for _, t in tick.statustexts] + [t for _, t in
                                                                                  self.cmd.drain_statustext()]


def airborne_in_attitude(f: Flight, q=(1.0, 0.0, 0.0, 0.0)):
    """Pre-stream an attitude hover, OFFBOARD, arm (the canonical MAVSDK order with set_attitude)."""
    f.stream = lambda t: att_msg(q, f.hover)
    f.send(f.stream(0.0))  # at t = 0: the in-process plant is not clamped (the daemon's plant is, until armed)
    assert f.command(176, *OFFBOARD) == 0
    assert f.command(400, 1) == 0
    return f


def roll_err_deg(truth, q_cmd):
    return math.degrees(attitude_error_angle(quat_to_R(truth.attitude), quat_to_R(q_cmd)))


# ---- pure parts ---------------------------------------------------------------------------------------------

def test_thrust_is_normalised_to_every_rotor_at_full_thrust():
    assert collective_thrust(1.0, 4, 20.0) == 80.0 and collective_thrust(0.0, 4, 20.0) == 0.0
    f = Flight()
    T_max = f.loop.cfg["vehicle.rotor.max_thrust"]
    assert f.att.thrust(f.hover) == pytest.approx(f.loop.plant.params.mass * 9.81)  # t_hover = m g / (4 T_max)
    assert f.att.thrust(0.3) == pytest.approx(0.3 * 4 * T_max)


@pytest.mark.parametrize("sp, why", [
    (AttitudeSetpoint(True, False, (NAN, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, -0.5)), "non-finite quaternion"),
    (AttitudeSetpoint(True, False, (math.inf, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, -0.5)), "non-finite quaternion"),
    (AttitudeSetpoint(True, False, (0.0, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, -0.5)), "quaternion norm 0"),
    (AttitudeSetpoint(True, False, (2.0, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, -0.5)), "quaternion norm 2"),
    (AttitudeSetpoint(True, False, (1.0, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, -1e38)), "thrust 1e+38 outside"),
    (AttitudeSetpoint(True, False, (1.0, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, 1.0)), "thrust -1 outside"),
    (AttitudeSetpoint(True, False, (1.0, 0.0, 0.0, 0.0), (NAN,) * 3, (0.0, 0.0, NAN)), "non-finite thrust"),
    (AttitudeSetpoint(True, True, (1.0, 0.0, 0.0, 0.0), (math.inf, 0.0, 0.0), (0.0, 0.0, -0.5)), "body rate"),
    (AttitudeSetpoint(False, True, (NAN,) * 4, (1e4, 0.0, 0.0), (0.0, 0.0, -0.5)), "body rate"),
])
def test_unflyable_attitude_setpoints_are_refused_with_a_reason(sp, why):
    reason = check_attitude_setpoint(sp)
    assert reason is not None and why in reason, reason


def test_flyable_ones_pass_and_the_quaternion_is_normalised():
    q = quat_rpy(0.2, 0.0, 0.0)
    for sp in (AttitudeSetpoint(True, False, q, (NAN,) * 3, (0.0, 0.0, -0.5)),
               AttitudeSetpoint(True, False, tuple(1.05 * c for c in q), (NAN,) * 3, (0.0, 0.0, 0.0)),
               AttitudeSetpoint(True, False, q, (NAN,) * 3, (NAN,) * 3),  # THROTTLE_IGNORE: PX4's thrust 0
               AttitudeSetpoint(False, True, (NAN,) * 4, (0.1, 0.2, NAN), (0.0, 0.0, -1.0))):
        assert check_attitude_setpoint(sp) is None


def test_bad_input_is_refused_counted_does_not_refresh_and_reaches_no_motor():
    f = Flight()
    bad = [att_msg((NAN, 0, 0, 0), 0.5), att_msg((1, 0, 0, 0), 1e38), att_msg((1, 0, 0, 0), -1.0),
           att_msg((1, 0, 0, 0), 0.5, mask=0xFF), att_msg((1, 0, 0, 0), 0.5, mask=128 | 1 | 2)]
    for m in bad:
        assert not f.send(m).accepted
    assert f.cmd.attitude_offboard.refused == len(bad) and f.cmd.attitude_offboard.accepted == 0
    texts = f.texts()
    assert any("non-finite quaternion" in t for t in texts) and any("outside [0, 1]" in t for t in texts)
    assert any("neither attitude nor body rates" in t for t in texts)
    assert not f.cmd.offboard_signal_fresh(f.loop.t)
    assert f.command(400, 1) == 0 and f.command(176, *OFFBOARD) == 1  # armed in Hold; OFFBOARD refused: no stream
    f.run(0.5)
    assert f.cmd.nav_state == NavState.AUTO_LOITER
    assert all(o is None or (o.finite and all(math.isfinite(c) for c in o.mix.commands)) for _, _, o, _ in f.log)


# ---- closed loop ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def flown():
    """Hover 2 s in attitude offboard, a 10° roll step held 1.5 s, then a position setpoint where the vehicle is."""
    f = airborne_in_attitude(Flight())
    m0, S0 = f.loop.ctrl.law.m_hat, f.loop.ctrl.law.Sigma_hat
    f.run(2.0)
    t_step = f.loop.t
    q_roll = quat_rpy(math.radians(10.0), 0.0, 0.0)
    f.stream = lambda t: att_msg(q_roll, f.hover)
    f.run(1.5)
    t_switch = f.loop.t
    here = f.loop.truth.position
    f.stream = lambda t: pos_msg(*here)
    f.run(6.0)
    return dict(f=f, m0=m0, S0=S0, t_step=t_step, q_roll=q_roll, t_switch=t_switch, here=here)


def test_attitude_hover_holds_altitude(flown):
    f = flown["f"]
    z = [s.position[2] for t, _, _, s in f.log if t <= flown["t_step"]]
    assert f.cmd.nav_state == NavState.OFFBOARD
    assert max(z) - min(z) < 0.02, (min(z), max(z))  # the user's hover thrust, level: the altitude stays
    att = [tick.attitude for t, tick, _, _ in f.log if 0.2 < t <= flown["t_switch"]]
    assert all(a is not None for a in att)  # flown through the attitude mode all along


def test_a_10_degree_roll_step_is_tracked_within_2_degrees_after_1_s(flown):
    f, t0, q = flown["f"], flown["t_step"], flown["q_roll"]
    err = [(t - t0, roll_err_deg(s, q)) for t, _, _, s in f.log if t0 < t <= flown["t_switch"]]
    assert max(e for dt, e in err if dt < 0.05) > 9.0  # a real step
    after = max(e for dt, e in err if dt >= 1.0)
    assert after < 2.0, after


def test_mass_frozen_during_attitude_flight(flown):
    f = flown["f"]
    outs = [o for t, tick, o, _ in f.log if tick.attitude is not None and o is not None]
    assert len(outs) > 1500 and all(o.m_hat == flown["m0"] for o in outs)  # bit for bit
    assert np.all(np.linalg.eigvalsh(np.array(f.loop.ctrl.law.Sigma_hat)) > 0)


def test_the_inertia_block_adapts_on_a_turning_attitude_while_the_mass_stays():
    """A held roll step carries no information for Ĵ (Ω_d = 0, so α = 0, and Z = Yᵀe2 vanishes for a rotation about
    one axis); a tilted attitude turning with the yaw-rate feed-forward does. Measured: max |ΔĴ_ij| 1.5e-5 kg·m² in 2 s at
    γ_J = 1 (the seed's), m̂ bit-identical."""
    f = airborne_in_attitude(Flight())
    f.run(0.5)
    J0, m0 = np.array(f.loop.ctrl.law.J_hat), f.loop.ctrl.law.m_hat
    tilt, t0 = math.radians(10.0), f.loop.t
    # the client turns its attitude at 1 rad/s and says so with the yaw rate (PX4 reads q_d as given each time)
    f.stream = lambda t: att_msg(quat_rpy(tilt, 0.0, t - t0), f.hover / math.cos(tilt), mask=3, rates=(0.0, 0.0, 1.0))
    f.run(2.0)
    assert f.cmd.nav_state == NavState.OFFBOARD
    dJ = np.abs(np.array(f.loop.ctrl.law.J_hat) - J0).max()
    assert dJ > 1e-6, dJ  # measured 1.5e-5; a block that does not run leaves Ĵ exactly (to 1e-17) where it was
    assert f.loop.ctrl.law.m_hat == m0
    psi = [math.atan2(2 * (s.attitude[0] * s.attitude[3] + s.attitude[1] * s.attitude[2]),
                      1 - 2 * (s.attitude[2] ** 2 + s.attitude[3] ** 2)) for *_, s in f.log[-500:]]
    turned = sum(abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(psi, psi[1:]))
    assert turned == pytest.approx(1.0, rel=0.1)  # 1 rad/s over the last second: the feed-forward was flown


def test_switching_back_to_positions_is_smooth(flown):
    """No jump at the switch: the position reference starts at the vehicle (position, velocity, and the acceleration
    of the thrust it had), so the position controller commands the thrust vector the attitude mode had."""
    f, ts = flown["f"], flown["t_switch"]
    # log times are the ends of the steps: the step computed at ts ends at ts + dt
    before = [(t, o, s) for t, tick, o, s in f.log if ts - 0.1 < t <= ts]
    after = [(t, tick, o, s) for t, tick, o, s in f.log if ts < t <= ts + 0.5]
    assert after[0][1].attitude is None  # the position controller from the first step on
    s0, o0 = before[-1][2], before[-1][1]
    r0, o1 = after[0][1].sample, after[0][2]
    assert math.dist(r0.x, s0.position) < 0.01 and math.dist(r0.v, s0.velocity) < 0.02
    assert abs(o1.tracking.f - o0.tracking.f) < 0.02 * o0.tracking.f, (o0.tracking.f, o1.tracking.f)
    b3_before, b3_after = (tuple(r[2] for r in o.tracking.Rd) for o in (o0, o1))
    assert math.degrees(math.acos(min(1.0, sum(a * b for a, b in zip(b3_before, b3_after))))) < 1.0
    u = [o.mix.commands for _, o, _ in before] + [o.mix.commands for _, _, o, _ in after]
    du = [max(abs(a - b) for a, b in zip(u1, u0)) for u0, u1 in zip(u, u[1:])]
    assert max(du) < 0.02, max(du)  # per 2 ms step; the 10° roll step moves them by 0.094 in one
    w0 = max(abs(c) for c in before[-1][2].body_rates)
    w1 = max(abs(c) for c in after[0][3].body_rates)
    assert w0 < 0.01 and w1 < 0.01, (w0, w1)  # no kick at the switch: the body rates go on from ~0
    # (then the planner removes the 1.9 m/s² the vehicle had in a short C⁴ piece, and the rates reach ~3.4 rad/s
    # 0.1 s later: docs/missions.md, "Attitude offboard")
    # then the vehicle (2.4 m/s sideways at the switch) brakes and comes back to the setpoint where it was switched
    end = f.log[-1][3]
    assert math.dist(end.position, flown["here"]) < 0.3 and max(abs(c) for c in end.velocity) < 0.3


def test_losing_the_attitude_stream_holds_braking_from_the_vehicle():
    f = airborne_in_attitude(Flight())
    f.run(1.0)
    q = quat_rpy(math.radians(8.0), 0.0, 0.0)
    f.stream = lambda t: att_msg(q, f.hover)
    f.run(1.0)
    f.stream = None  # the stream stops: COM_OF_LOSS_T later, Hold (PX4's offboard-loss failsafe)
    f.run(f.cmd.params.get("COM_OF_LOSS_T") + 0.1)
    assert f.cmd.nav_state == NavState.AUTO_LOITER and "Failsafe: offboard signal lost, holding" in f.texts()
    i = next(k for k, (_, tick, _, _) in enumerate(f.log) if tick.nav_state == NavState.AUTO_LOITER)
    s_prev, r = f.log[i - 1][3], f.log[i][1].sample
    assert math.dist(r.x, s_prev.position) < 0.02 and math.dist(r.v, s_prev.velocity) < 0.05
    f.run(2.5)
    assert max(abs(c) for c in f.loop.truth.velocity) < 0.2  # stopped


def test_a_fence_breach_in_attitude_flight_takes_the_fence_action():
    f = airborne_in_attitude(Flight(["fcu.geofence.box_min=[-10.0, -3.0, -10.0]",
                                      "fcu.geofence.box_max=[10.0, 3.0, 10.0]"]))
    f.run(0.5)
    q = quat_rpy(math.radians(15.0), 0.0, 0.0)  # roll right: accelerates east, towards the fence at 3 m
    tilt_thrust = f.hover / math.cos(math.radians(15.0))
    f.stream = lambda t: att_msg(q, tilt_thrust)
    f.run(3.0)
    assert f.cmd.nav_state == NavState.AUTO_LOITER
    assert any(t.startswith("Geofence") and "holding" in t for t in f.texts())
    east = max(s.position[1] for _, _, _, s in f.log)
    assert east < 3.0, east  # predicted from the vehicle's own motion: it stopped inside
    assert f.cmd.failsafe.geofence


def test_body_rate_setpoints_turn_the_tracked_attitude():
    """MAVSDK's set_attitude_rate (type_mask 128): R_d continues from the attitude being tracked, turned by the rates;
    0.4 rad/s of roll for 0.5 s, then zero rates: the vehicle rolls 0.2 rad and holds it (plant truth)."""
    f = airborne_in_attitude(Flight())
    f.run(0.3)
    f.stream = lambda t: att_msg((1.0, 0.0, 0.0, 0.0), f.hover, mask=128, rates=(0.4, 0.0, 0.0))
    f.run(0.5)
    f.stream = lambda t: att_msg((1.0, 0.0, 0.0, 0.0), f.hover, mask=128, rates=(0.0, 0.0, 0.0))
    f.run(1.0)
    assert f.cmd.nav_state == NavState.OFFBOARD
    s = f.loop.truth
    q = s.attitude
    roll = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    assert roll == pytest.approx(0.2, abs=0.02), roll  # 20 ms steps of held rates: the integral of what was asked
    assert max(abs(c) for c in s.body_rates) < 0.02
