"""Commander: arming, modes, the offboard gate and its failsafe, takeoff/land, auto-disarm, telemetry."""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from fcu.commander import CommandResult, Commander, NavState, VehicleCommand, build_param_store
from fcu.commander.landed import IN_AIR, LANDING, ON_GROUND, TAKEOFF
from fcu.commander.params import INT32, REAL32, encode_param_value
from fcu.core.linalg import quat_to_R
from fcu.daemon.receiver import (LINK_COMMANDS, ROUTE_COMMANDER, ROUTE_FAILED, command_target_ok,
                                 deliver_attitude_target, deliver_setpoint, route_command)
from geoadapt.config import default_config

NAN = math.nan
ACCEPTED, TEMP_REJ, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
ARM, SET_MODE, TAKEOFF_CMD, LAND_CMD, RTL_CMD = 400, 176, 22, 21, 20
GCS = (245, 190)
M, G = 4.0, 9.81
HOVER = M * G
DT = 0.002  # 500 Hz control steps


def quat_yaw(psi):
    return (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))


class Vehicle:
    """A stand-in plant: follows the reference exactly in the air, cannot sink below a ground plane
    (NED z <= ground), and reports the thrust a position loop would command (hover ± PD on z)."""

    def __init__(self, cmd, x=(0.0, 0.0, 0.0), ground=0.0):
        self.cmd, self.x, self.v, self.ground = cmd, tuple(x), (0.0, 0.0, 0.0), ground
        self.yaw, self.thrust, self.t, self.log = 0.0, HOVER, 0.0, []
        self.cmd.on_state(0.0, self.x, self.v, quat_yaw(0.0), (0.0, 0.0, 0.0))

    def step(self):
        out = self.cmd.tick(self.t, self.thrust, HOVER)
        self.log.append(out)
        r = out.sample
        if out.armed:
            x, v = list(r.x), list(r.v)
            if self.ground is not None and x[2] > self.ground:
                x[2], v[2] = self.ground, 0.0  # ground contact: the reference keeps sinking, the vehicle not
            self.thrust = HOVER * (1.0 - r.a[2] / G) - 2.0 * (r.x[2] - x[2]) - 16.0 * (r.v[2] - v[2])
            self.x, self.v, self.yaw = tuple(x), tuple(v), r.yaw
        else:
            self.v, self.thrust = (0.0, 0.0, 0.0), 0.0
        self.t = round(self.t + DT, 9)
        self.cmd.on_state(self.t, self.x, self.v, quat_yaw(self.yaw), (0.0, 0.0, 0.0))
        return out

    def run(self, seconds, until=None):
        out = None
        for _ in range(int(round(seconds / DT))):
            out = self.step()
            if until is not None and until(out):
                break
        return out


def command(cmd, t, command_id, *params, source=GCS, target=(1, 1)):
    """A COMMAND_LONG as the daemon's receiver routes it (fcu/daemon/receiver.py): None when the link answers it
    or nobody does (no ACK), FAILED for a target the command does not accept, else the commander's answer."""
    vc = VehicleCommand.of(command_id, params, source, target)
    route = route_command(vc, cmd.sysid, cmd.compid)
    if route == ROUTE_FAILED:
        return CommandResult(FAILED)
    return cmd.handle_command(t, vc) if route == ROUTE_COMMANDER else None


def send_sp(cmd, t, msg, q=None, yaw=None):
    """A SET_POSITION_TARGET_LOCAL_NED (dict of fields) through the receiver's decode to the commander; the
    attitude BODY_NED setpoints are rotated with: `q` (w-x-y-z) or `yaw`, default the commander's last state."""
    attitude = (yaw, None) if yaw is not None else None
    if q is not None:
        R = quat_to_R(q)
        attitude = (math.atan2(R[1][0], R[0][0]), R)
    return deliver_setpoint(cmd, t, msg, attitude)


def position_sp(x, y, z, yaw=0.0, target=(1, 1)):
    return dict(target_system=target[0], target_component=target[1], coordinate_frame=1, type_mask=2552, x=x, y=y,
                z=z, vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=yaw, yaw_rate=0.0)


def texts(out_or_list):
    items = out_or_list.statustexts if hasattr(out_or_list, "statustexts") else out_or_list
    return [t for _, t in items]


@pytest.fixture
def cmd():
    return Commander(build_param_store(default_config(), sysid=1), sysid=1, compid=1)


def set_param(cmd, name, value):
    spec = cmd.params.spec(name)
    res = cmd.params.set(name, encode_param_value(value, spec.type), spec.type)
    assert res.error is None


# ---- identity and telemetry -----------------------------------------------------------------------

def test_boot_state_and_heartbeat(cmd):
    assert not cmd.armed and cmd.nav_state == NavState.AUTO_LOITER
    assert cmd.heartbeat() == (29, 50593792, 0)  # Hold, disarmed, UNINIT before any state
    cmd.on_state(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert cmd.heartbeat() == (29, 50593792, 3)  # STANDBY
    assert cmd.extended_sys_state() == (0, ON_GROUND)
    assert cmd.home == (0.0, 0.0, 0.0) and cmd.home_yaw == 0.0


def test_bad_state_is_refused(cmd):
    assert not cmd.on_state(0.0, (NAN, 0.0, 0.0), (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    assert not cmd.on_state(0.0, (0.0,) * 3, (0.0,) * 3, (0.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    assert not cmd.on_state(0.0, (0.0,) * 2, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3)
    assert cmd.heartbeat()[2] == 0  # still no state


# ---- command routing ---------------------------------------------------------------------------------

def test_command_routing(cmd):
    # One routing table (receiver.LINK_COMMANDS): the link answers these, the commander every other one.
    assert LINK_COMMANDS == {511, 510, 512, 520, 410}
    for link_cmd in LINK_COMMANDS:
        assert command(cmd, 0.0, link_cmd, 148.0) is None  # not the commander's: the link answers
    assert command(cmd, 0.0, 519, 0.0).result == UNSUPPORTED  # REQUEST_PROTOCOL_VERSION: nobody serves it
    assert command(cmd, 0.0, ARM, 1.0, source=(1, 1)) is None  # from ourselves: ignored, no ACK
    assert command(cmd, 0.0, ARM, 1.0, target=(2, 1)) is None  # for another system: not ours to answer
    assert command(cmd, 0.0, ARM, 1.0, target=(1, 5)).result == FAILED
    assert command(cmd, 0.0, ARM, 1.0, target=(0, 0)).result == FAILED  # broadcast: PX4's evaluate_target_ok
    assert command(cmd, 0.0, 183, 1.0).result == UNSUPPORTED  # DO_SET_SERVO: not handled
    assert cmd.handle_command(0.0, VehicleCommand.of(ARM, [None, "x"])).result == UNSUPPORTED  # no crash
    assert not cmd.armed
    assert command_target_ok(520, 0, 99, 1, 1) and not command_target_ok(400, 0, 0, 1, 1)
    assert command_target_ok(400, 1, 0, 1, 1)


def test_arming_denied_without_state(cmd):
    assert not cmd.armable() and cmd.home is None
    res = command(cmd, 0.0, ARM, 1.0)
    assert res.result == TEMP_REJ and res.text.startswith("Arming denied: ")
    assert res.text in texts(cmd.drain_statustext())
    assert not cmd.armed


def test_arm_disarm_on_ground(cmd):
    v = Vehicle(cmd, x=(1.0, 2.0, 0.0))
    assert cmd.armable()
    res = command(cmd, 0.0, ARM, 1.0)
    assert res.result == ACCEPTED and cmd.armed
    assert command(cmd, 0.0, ARM, 1.0).result == ACCEPTED  # already armed
    assert cmd.heartbeat() == (29 | 128, 50593792, 4)
    assert cmd.home == (1.0, 2.0, 0.0)
    out = v.run(1.0)
    assert out.landed_state == ON_GROUND and not out.adapt_allowed  # armed, still on the ground
    assert out.sample.x == pytest.approx((1.0, 2.0, 0.0))
    assert command(cmd, v.t, ARM, 0.0).result == ACCEPTED and not cmd.armed


@pytest.mark.parametrize("p1", [2.0, -1.0, NAN, 0.6 + 1.0])
def test_unsupported_arm_param(cmd, p1):
    Vehicle(cmd)
    res = command(cmd, 0.0, ARM, p1)
    assert res.result == UNSUPPORTED and res.text.startswith("Unsupported ARM_DISARM param")
    assert not cmd.armed


@pytest.mark.parametrize("p1", [0.5, 0.9999, 1.0001, -0.4, 0.1])
def test_arm_param_must_be_exactly_0_or_1(cmd, p1):
    """MAVLink (MAV_CMD_COMPONENT_ARM_DISARM param1, MAV_BOOL): "Values not equal to 0 or 1 are invalid".
    PX4 rounds with lroundf, so 0.5 arms a PX4; here it is refused (issue 15, docs/protocol.md)."""
    Vehicle(cmd)
    res = command(cmd, 0.0, ARM, p1)
    assert res.result == UNSUPPORTED and res.text == f"Unsupported ARM_DISARM param: {p1:.3f}" and not cmd.armed
    assert command(cmd, 0.0, ARM, 1.0).result == ACCEPTED and cmd.armed
    res = command(cmd, 0.0, ARM, p1 - 1.0 if p1 > 0.5 else p1)  # nearly 0 is not 0 either
    assert res.result == UNSUPPORTED and cmd.armed


# ---- modes ------------------------------------------------------------------------------------------

def test_offboard_mode_and_arming_need_a_stream(cmd):
    v = Vehicle(cmd)
    res = command(cmd, 0.0, SET_MODE, 1.0, 6.0, 0.0)  # MAVSDK: p4..p7 NaN
    assert res.result == ACCEPTED and cmd.nav_state == NavState.OFFBOARD  # always allowed while disarmed
    assert cmd.heartbeat()[1] == 393216
    assert not cmd.armable(0.0)
    res = command(cmd, 0.0, ARM, 1.0)
    assert res.result == TEMP_REJ and "offboard" in res.text.lower() and res.text.startswith("Arming denied: ")
    assert send_sp(cmd, 0.1, position_sp(0.0, 0.0, -2.0)).accepted
    v.run(0.2)
    res = command(cmd, v.t, ARM, 1.0)
    assert res.result == ACCEPTED and cmd.armed and cmd.offboard_since == v.t
    assert cmd.heartbeat() == (1 | 16 | 128, 393216, 4)


def test_offboard_switch_while_armed_needs_a_fresh_stream(cmd):
    v = Vehicle(cmd)
    command(cmd, 0.0, ARM, 1.0)
    v.run(0.5)
    res = command(cmd, v.t, SET_MODE, 129.0, 6.0, 0.0)
    assert res.result == TEMP_REJ and res.text == "Switching to Offboard is currently not available"
    assert cmd.nav_state == NavState.AUTO_LOITER
    send_sp(cmd, v.t, position_sp(0.0, 0.0, -1.0))
    v.run(0.3)  # 0.3 s old: still fresh (COM_OF_LOSS_T = 1 s)
    assert command(cmd, v.t, SET_MODE, 129.0, 6.0, 0.0).result == ACCEPTED
    assert cmd.nav_state == NavState.OFFBOARD and cmd.offboard_since == v.t
    t_engaged = v.t
    send_sp(cmd, v.t, position_sp(0.0, 0.0, -1.0))
    v.run(0.2)
    assert command(cmd, v.t, SET_MODE, 129.0, 6.0, 0.0).result == ACCEPTED  # again (MAVSDK start() twice)
    assert cmd.offboard_since == t_engaged  # a no-op: trajectory time 0 stays


def test_prestreaming_refreshes_but_does_not_move(cmd):
    v = Vehicle(cmd, x=(0.0, 0.0, -3.0), ground=None)
    command(cmd, 0.0, ARM, 1.0)
    for _ in range(50):
        send_sp(cmd, v.t, position_sp(10.0, 0.0, -3.0))
        out = v.run(0.05)
    assert cmd.offboard_signal_fresh(v.t) and out.nav_state == NavState.AUTO_LOITER
    assert out.sample.x == pytest.approx((0.0, 0.0, -3.0))
    command(cmd, v.t, SET_MODE, 1.0, 6.0, 0.0)
    for _ in range(100):
        send_sp(cmd, v.t, position_sp(10.0, 0.0, -3.0))
        out = v.run(0.05)
    assert out.sample.x[0] > 9.0  # in OFFBOARD the same stream flies


@pytest.mark.parametrize("params, why", [((1.0, 1.0, 0.0), "MANUAL"), ((1.0, 4.0, 7.0), "Unsupported auto mode"),
                                         ((1.0, 2.0, 0.0), "ALTCTL")])
def test_unsupported_modes_rejected(cmd, params, why):
    Vehicle(cmd)
    res = command(cmd, 0.0, SET_MODE, *params)
    assert res.result == TEMP_REJ and why in res.text and cmd.nav_state == NavState.AUTO_LOITER


def test_set_mode_message(cmd):
    Vehicle(cmd)
    assert cmd.handle_set_mode(0.0, 1, 196608).result == ACCEPTED and cmd.nav_state == NavState.POSCTL
    assert cmd.nav_state == NavState.POSCTL


def test_arming_refused_in_land_mode(cmd):
    Vehicle(cmd)
    assert command(cmd, 0.0, LAND_CMD).result == ACCEPTED and cmd.nav_state == NavState.AUTO_LAND
    res = command(cmd, 0.0, ARM, 1.0)
    assert res.result == TEMP_REJ and res.text == "Arming denied: Land mode not suitable for arming"


def test_rtl_lands_with_a_warning(cmd):
    v = Vehicle(cmd, x=(0.0, 0.0, -5.0), ground=None)
    command(cmd, 0.0, ARM, 1.0)
    v.run(0.1)
    res = command(cmd, v.t, RTL_CMD)
    assert res.result == ACCEPTED and cmd.nav_state == NavState.AUTO_LAND
    assert "RTL not supported" in res.text and res.text in texts(cmd.drain_statustext())
    command(cmd, v.t, SET_MODE, 1.0, 4.0, 3.0)  # Hold again
    assert command(cmd, v.t, SET_MODE, 1.0, 4.0, 5.0).result == ACCEPTED  # DO_SET_MODE AUTO.RTL
    assert cmd.nav_state == NavState.AUTO_LAND


# ---- takeoff, land, auto-disarm ------------------------------------------------------------------

def test_takeoff_holds_at_the_top_then_land_and_auto_disarm(cmd):
    v = Vehicle(cmd)
    assert command(cmd, 0.0, ARM, 1.0).result == ACCEPTED
    v.run(0.5)
    res = command(cmd, v.t, TAKEOFF_CMD)  # MAVSDK: all NaN → MIS_TAKEOFF_ALT
    assert res.result == ACCEPTED and cmd.nav_state == NavState.AUTO_TAKEOFF
    assert "Using default takeoff altitude: 2.5 m" in texts(cmd.drain_statustext())
    states, up = set(), 0.0
    t_cmd = v.t
    out = v.run(20.0, until=lambda o: o.nav_state == NavState.AUTO_LOITER)
    for o in v.log:
        states.add(o.landed_state)
        up = max(up, -o.sample.v[2])
    assert out.nav_state == NavState.AUTO_LOITER and v.t - t_cmd < 6.0
    assert TAKEOFF in states and up <= 1.5 * 1.01  # MPC_TKO_SPEED
    assert v.x[2] == pytest.approx(-2.5, abs=1e-6)
    out = v.run(1.0)
    assert out.landed_state == IN_AIR and out.adapt_allowed and out.sample.x[2] == pytest.approx(-2.5)
    # land
    res = command(cmd, v.t, LAND_CMD)
    assert res.result == ACCEPTED and res.text == "Landing at current position"
    out = v.run(0.5)
    assert out.landed_state == LANDING and out.nav_state == NavState.AUTO_LAND
    out = v.run(10.0, until=lambda o: o.landed_state == ON_GROUND)
    t_touch = v.t
    assert out.landed_state == ON_GROUND and out.armed and not out.adapt_allowed
    assert -v.x[2] < 1e-9  # on the ground
    out = v.run(5.0, until=lambda o: not o.armed)
    assert not out.armed and "Disarmed by landing" in texts(out)
    assert 2.0 - DT <= v.t - t_touch <= 2.0 + 2 * DT  # COM_DISARM_LAND
    assert cmd.nav_state == NavState.AUTO_LOITER  # back to the last armable mode after disarming


def test_takeoff_while_disarmed_starts_at_arming(cmd):
    v = Vehicle(cmd)
    assert command(cmd, 0.0, TAKEOFF_CMD).result == ACCEPTED and cmd.nav_state == NavState.AUTO_TAKEOFF
    v.run(1.0)
    assert v.x == (0.0, 0.0, 0.0)
    command(cmd, v.t, ARM, 1.0)
    v.run(10.0, until=lambda o: o.nav_state == NavState.AUTO_LOITER)
    assert v.x[2] == pytest.approx(-2.5)


def test_takeoff_altitude_from_param7(cmd):
    cmd.origin_alt_m = 100.0  # AMSL of NED z = 0
    v = Vehicle(cmd)
    command(cmd, 0.0, ARM, 1.0)
    command(cmd, 0.0, TAKEOFF_CMD, NAN, NAN, NAN, NAN, NAN, NAN, 104.0)
    v.run(15.0, until=lambda o: o.nav_state == NavState.AUTO_LOITER)
    assert v.x[2] == pytest.approx(-4.0)
    command(cmd, v.t, TAKEOFF_CMD, NAN, NAN, NAN, NAN, NAN, NAN, 101.0)  # below us: do not descend
    assert "Already higher than takeoff altitude" in texts(cmd.drain_statustext())
    v.run(3.0)
    assert v.x[2] == pytest.approx(-4.0)


def test_disarm_in_air_denied_unless_forced(cmd):
    v = Vehicle(cmd)
    command(cmd, 0.0, ARM, 1.0)
    command(cmd, 0.0, TAKEOFF_CMD)
    v.run(8.0)
    res = command(cmd, v.t, ARM, 0.0)
    assert res.result == TEMP_REJ and res.text == "Disarming denied: not landed" and cmd.armed
    assert command(cmd, v.t, ARM, 0.0, 21196.0).result == ACCEPTED and not cmd.armed


def test_no_auto_disarm_before_takeoff_or_when_disabled(cmd):
    v = Vehicle(cmd)
    command(cmd, 0.0, ARM, 1.0)
    assert v.run(5.0).armed  # sitting on the ground after arming: no COM_DISARM_LAND disarm
    set_param(cmd, "COM_DISARM_LAND", -1.0)
    command(cmd, v.t, TAKEOFF_CMD)
    v.run(8.0)
    command(cmd, v.t, LAND_CMD)
    out = v.run(15.0)
    assert out.landed_state == ON_GROUND and out.armed


# ---- the offboard gate ------------------------------------------------------------------------------

def offboard_flight(cmd, action=None, fail_act_t=None):
    if action is not None:
        set_param(cmd, "COM_OBL_RC_ACT", action)
    if fail_act_t is not None:
        set_param(cmd, "COM_FAIL_ACT_T", fail_act_t)
    v = Vehicle(cmd, x=(0.0, 0.0, -5.0), ground=None)
    send_sp(cmd, 0.0, position_sp(0.0, 0.0, -5.0))
    command(cmd, 0.0, SET_MODE, 1.0, 6.0, 0.0)
    assert command(cmd, 0.0, ARM, 1.0).result == ACCEPTED
    for _ in range(40):  # 20 Hz stream for 2 s
        send_sp(cmd, v.t, position_sp(2.0, 0.0, -5.0))
        v.run(0.05)
    return v, v.t - 0.05  # time of the last setpoint


def test_offboard_loss_holds_then_runs_the_action(cmd):
    v, t_last = offboard_flight(cmd, action=4)  # Land
    before = None
    while cmd.nav_state == NavState.OFFBOARD:
        before, t_hold = cmd.reference, v.t  # the tick of the next step runs at v.t
        out = v.step()
    assert 1.0 <= t_hold - t_last <= 1.0 + DT  # COM_OF_LOSS_T (+ one tick at most)
    assert out.nav_state == NavState.AUTO_LOITER and out.failsafe.offboard_lost and out.failsafe.action_pending
    assert "Failsafe: offboard signal lost, holding" in texts(out)
    assert out.offboard_since is None and cmd.heartbeat()[2] == 5  # CRITICAL
    a, b = before.state(t_hold), cmd.reference.state(t_hold)  # the switch is continuous
    assert max(abs(p - q) for s1, s2 in zip(a, b) for p, q in zip(s1, s2)) < 1e-9
    # setpoints come back: no automatic return to OFFBOARD
    for _ in range(20):
        send_sp(cmd, v.t, position_sp(2.0, 0.0, -5.0))
        out = v.run(0.05)
    assert out.nav_state == NavState.AUTO_LOITER
    # ... but COM_FAIL_ACT_T = 5 s after the loss the configured action (Land) runs anyway
    out = v.run(5.0, until=lambda o: o.nav_state != NavState.AUTO_LOITER)
    assert out.nav_state == NavState.AUTO_LAND
    assert 5.0 <= v.t - DT - t_hold <= 5.0 + DT  # COM_FAIL_ACT_T after the hold began
    assert any("landing" in t for t in texts(out))


@pytest.mark.parametrize("action, nav, armed, word", [
    (0, NavState.POSCTL, True, "Position"), (1, NavState.POSCTL, True, "Altitude not available"),
    (3, NavState.AUTO_LAND, True, "Return not supported"), (5, NavState.AUTO_LOITER, True, "Hold"),
    (6, NavState.OFFBOARD, False, "Terminate not supported"), (7, NavState.OFFBOARD, False, "disarming")])
def test_offboard_loss_actions(cmd, action, nav, armed, word):
    v, t_last = offboard_flight(cmd, action=action, fail_act_t=0.5)
    out = v.run(3.0, until=lambda o: not o.failsafe.action_pending and o.failsafe.offboard_lost or not o.armed)
    assert out.armed == armed and any(word in t for t in texts(out))
    # after a disarm the mode returns to the last requested armable one (OFFBOARD)
    assert cmd.nav_state == nav
    assert 1.5 - DT <= v.t - DT - t_last <= 1.5 + 2 * DT


def test_new_offboard_request_after_loss_restores_offboard(cmd):
    v, _ = offboard_flight(cmd, action=4)
    v.run(1.5)
    assert cmd.nav_state == NavState.AUTO_LOITER
    assert command(cmd, v.t, SET_MODE, 1.0, 6.0, 0.0).result == TEMP_REJ  # stream still gone
    send_sp(cmd, v.t, position_sp(0.0, 0.0, -5.0))
    res = command(cmd, v.t, SET_MODE, 1.0, 6.0, 0.0)
    assert res.result == ACCEPTED and cmd.nav_state == NavState.OFFBOARD
    out = v.step()
    assert not out.failsafe.active and cmd.heartbeat()[2] == 4 and out.offboard_since == v.t - DT


def test_mode_change_during_the_hold_cancels_the_action(cmd):
    v, _ = offboard_flight(cmd, action=7)  # Disarm would drop the vehicle
    v.run(1.2)
    assert cmd.failsafe.action_pending
    assert command(cmd, v.t, SET_MODE, 1.0, 4.0, 3.0).result == ACCEPTED  # user: Hold
    out = v.run(6.0)
    assert out.armed and out.nav_state == NavState.AUTO_LOITER and not out.failsafe.active


def test_offboard_setpoints_move_the_reference_continuously(cmd):
    v = Vehicle(cmd, x=(0.0, 0.0, -5.0), ground=None)
    send_sp(cmd, 0.0, position_sp(0.0, 0.0, -5.0))
    command(cmd, 0.0, SET_MODE, 1.0, 6.0, 0.0)
    command(cmd, 0.0, ARM, 1.0)
    worst = 0.0
    for k in range(400):  # 50 Hz velocity commands along a circle
        ang = 0.02 * k
        before = cmd.reference
        msg = dict(position_sp(0, 0, 0), type_mask=2503 | 1024, vx=math.cos(ang), vy=math.sin(ang), vz=0.0)
        assert send_sp(cmd, v.t, msg).accepted
        a, b = before.state(v.t), cmd.reference.state(v.t)
        worst = max(worst, max(abs(p - q) for s1, s2 in zip(a, b) for p, q in zip(s1, s2)))
        v.run(0.02)
    assert worst < 1e-9
    assert math.hypot(*v.v[:2]) == pytest.approx(1.0, abs=0.02) and v.x[2] == pytest.approx(-5.0)


# ---- setpoint messages -------------------------------------------------------------------------------

def test_rejected_setpoints_report_and_do_not_refresh(cmd):
    Vehicle(cmd)
    bad = dict(position_sp(0, 0, -1), coordinate_frame=7)
    for k in range(10):
        dec = send_sp(cmd, 0.01 * k, bad)
        assert not dec.accepted
    got = texts(cmd.drain_statustext())
    assert got == ["SET_POSITION_TARGET_LOCAL_NED coordinate frame 7 unsupported"]  # once per second
    assert not cmd.offboard_signal_fresh(0.1)
    assert send_sp(cmd, 0.2, position_sp(0, 0, -1, target=(9, 1))).ignored
    assert cmd.drain_statustext() == [] and not cmd.offboard_signal_fresh(0.2)
    nan_q = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, (math.nan, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.5)
    dec = deliver_attitude_target(cmd, 0.3, nan_q)
    assert not dec.accepted and "non-finite quaternion" in dec.reason and not cmd.offboard_signal_fresh(0.3)
    att = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.5)
    assert deliver_attitude_target(cmd, 0.4, att).accepted and cmd.offboard_signal_fresh(0.4)  # attitude offboard


def test_body_ned_setpoint_uses_given_or_last_attitude(cmd):
    v = Vehicle(cmd)
    cmd.on_state(0.0, (0.0,) * 3, (0.0,) * 3, quat_yaw(math.pi / 2), (0.0,) * 3)  # facing east
    msg = dict(position_sp(0, 0, 0), coordinate_frame=8, type_mask=1479, vx=1.0, vy=0.0, vz=0.0)
    sp = send_sp(cmd, 0.0, msg).setpoint  # the last state's yaw
    assert sp.velocity == pytest.approx((0.0, 1.0, 0.0))
    sp = send_sp(cmd, 0.0, msg, q=quat_yaw(math.pi)).setpoint  # an attitude given
    assert sp.velocity == pytest.approx((-1.0, 0.0, 0.0))
    sp = send_sp(cmd, 0.0, msg, yaw=0.0).setpoint
    assert sp.velocity == pytest.approx((1.0, 0.0, 0.0))
    assert v is not None


def test_state_loss_failsafe(cmd):
    v, _ = offboard_flight(cmd)
    cmd.state_lost(v.t)
    assert cmd.nav_state == NavState.AUTO_LOITER and cmd.failsafe.state_lost and cmd.heartbeat()[2] == 5
    assert "Failsafe: vehicle state lost" in texts(cmd.drain_statustext())
    assert not cmd.armable(v.t)
    cmd.on_state(v.t + 0.1, v.x, v.v, quat_yaw(0.0), (0.0,) * 3)
    assert not cmd.failsafe.state_lost and "Vehicle state regained" in texts(cmd.drain_statustext())
    cmd.state_lost(v.t + 0.2)
    cmd.state_restored(v.t + 0.3)
    assert not cmd.failsafe.state_lost


def test_param_change_takes_effect(cmd):
    v = Vehicle(cmd)
    res = cmd.params.set("MIS_TAKEOFF_ALT", 4.0, REAL32)
    assert res.error is None
    command(cmd, 0.0, ARM, 1.0)
    command(cmd, 0.0, TAKEOFF_CMD)
    v.run(15.0, until=lambda o: o.nav_state == NavState.AUTO_LOITER)
    assert v.x[2] == pytest.approx(-4.0)
    assert cmd.params.set("COM_OBL_RC_ACT", encode_param_value(3, INT32), INT32).error is None


def test_state_regained_replans_from_the_new_state_and_holds_off_adaptation():
    from fcu.commander import LandDetector
    from fcu.commander.commander import ADAPT_HOLDOFF_S

    cmd = Commander(build_param_store(default_config(), sysid=1), land_detector=LandDetector(free_space=True))
    v, _ = offboard_flight(cmd)
    assert cmd.airborne and v.step().adapt_allowed
    cmd.state_lost(v.t)
    assert "Failsafe: motors level, descending slowly (open loop)" in texts(cmd.drain_statustext())  # airborne
    assert cmd.nav_state == NavState.AUTO_LOITER
    t_back = v.t + 1.0
    new_x = (1.0, -0.5, -4.2)  # where the open-loop descent (or a restarted plant) left the vehicle
    cmd.state_restored(t_back)  # the daemon's call comes first, then the state itself
    cmd.on_state(t_back, new_x, (0.0, 0.0, 0.5), quat_yaw(0.0), (0.0,) * 3)
    assert cmd.reference.sample(t_back + 5.0).x == pytest.approx(new_x)  # Hold where it is now
    v.t, v.x = t_back, new_x
    out = v.run(ADAPT_HOLDOFF_S - 0.01)
    assert out.armed and not out.adapt_allowed  # the error it came back with is not a mass error
    out = v.run(0.02)
    assert out.adapt_allowed


def test_state_lost_on_the_ground_says_nothing_about_a_descent(cmd):
    Vehicle(cmd)
    command(cmd, 0.0, ARM, 1.0)
    cmd.tick(0.0)
    assert not cmd.airborne  # armed, not lifted off: the safe command is motors off
    cmd.state_lost(0.1)
    assert texts(cmd.drain_statustext()) == ["Failsafe: vehicle state lost"]
    fs = cmd.failsafe
    assert fs.state_lost and not fs.gcs_lost and not fs.datalink and fs.active
