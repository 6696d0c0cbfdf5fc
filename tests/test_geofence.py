"""The geofence (fcu/commander/geofence.py and its use in the commander), and the shipped scenarios' fences.

Conventions: world NED (+z is down: box_min[2] is the ceiling), SI units, vehicle time in seconds.
"""
import math
import os

import pytest

from daemons import ROOT, Daemons
from fcu.commander import Commander, NavState, build_param_store
from fcu.commander.geofence import Geofence, check_point, check_setpoint, stopping_point
from fcu.commander.setpoint import TrajectorySetpoint
from fcu.core.reference import reference_from_config
from gcs_tools.offboard_client import CommandError, OffboardClient, offboard_url
from geoadapt.config import default_config, load_config
from test_commander_commander import ACCEPTED, ARM, SET_MODE, TAKEOFF_CMD, Vehicle, command, position_sp, texts

NAN = math.nan
FENCE = Geofence.checked(True, (-10.0, -10.0, -8.0), (10.0, 10.0, 0.5), 3.0)
SCENARIOS = os.path.join(ROOT, "configs", "scenarios")
DENIED = 2


def sp(position=(NAN,) * 3, velocity=(NAN,) * 3, acceleration=(NAN,) * 3):
    return TrajectorySetpoint(tuple(position), tuple(velocity), tuple(acceleration), NAN, NAN)


def velocity_sp(vx, vy, vz):
    return dict(position_sp(0.0, 0.0, 0.0), type_mask=0b110111000111, vx=vx, vy=vy, vz=vz)  # velocity + yaw rate


# ---------------------------------------------------------------- pure checks
def test_box_must_not_be_empty_and_speed_positive():
    with pytest.raises(ValueError, match="east"):
        Geofence.checked(True, (-1.0, 2.0, -1.0), (1.0, 2.0, 1.0), 1.0)
    with pytest.raises(ValueError, match="max_speed"):
        Geofence.checked(True, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), 0.0)


def test_points_inside_outside_and_unconstrained_axes():
    assert check_point(FENCE, (0.0, 0.0, -8.0)) is None  # on the ceiling: inside (inclusive)
    assert check_point(FENCE, (0.0, 0.0, -8.01)) == "Geofence: setpoint down outside [-8, 0.5] m, refused"
    assert check_point(FENCE, (10.5, 0.0, 0.0)).startswith("Geofence: setpoint north outside")
    assert check_point(FENCE, (NAN, NAN, -1.0)) is None  # NaN = axis not commanded
    assert check_point(FENCE, (math.inf, 0.0, 0.0)) is not None
    assert check_point(Geofence(), (1e9, 1e9, 1e9)) is None  # disabled
    assert check_point(FENCE._replace(enabled=False), (99.0, 0.0, 0.0)) is None


def test_setpoint_position_and_speed():
    assert check_setpoint(FENCE, sp(position=(1.0, 2.0, -3.0), velocity=(2.0, 2.0, 0.0))) is None
    assert check_setpoint(FENCE, sp(position=(1.0, 2.0, -9.0))) == FENCE.reason_outside(2)
    assert check_setpoint(FENCE, sp(velocity=(2.5, 2.5, NAN))) == "Geofence: setpoint speed above 3 m/s, refused"
    assert check_setpoint(FENCE, sp(velocity=(NAN, NAN, 2.9))) is None


def test_stopping_point_brakes_all_axes_in_one_time():
    end = stopping_point((0.0, 0.0, -2.0), (3.0, -4.0, 1.0), brake_h=2.5, brake_up=4.0, brake_down=3.0)
    # horizontal |v| = 5 at 2.5 m/s² needs T = 2 s (vertical alone: 0.25 s); each axis covers v T / 2
    assert end == pytest.approx((3.0, -4.0, -1.0))
    assert stopping_point((0, 0, 0), (0, 0, -2.0), 1.0, 4.0, 2.0)[2] == pytest.approx(-1.0)  # a climb: brake_down
    assert stopping_point((0, 0, 0), (2.0, 0, 0), 4.0, 1.0, 1.0)[0] == pytest.approx(2.0 ** 2 / (2 * 4.0))  # ideal
    slow = stopping_point((0, 0, 0), (1.0, 0.0, 0.0), 3.0, 4.0, 3.0, factor=3.0, t_min=2.0)
    assert slow[0] == pytest.approx(1.0)  # t_min wins: 1 m/s over 2 s


def test_the_brake_bound_covers_the_hold_the_commander_plans():
    """FENCE_BRAKE_FACTOR must bound the real stop of plan_hold from any speed (else the fast path of the
    fence check could accept a setpoint whose Hold ends outside)."""
    from fcu.commander.commander import BLEND_T_MIN, FENCE_BRAKE_FACTOR
    from fcu.commander.reference_model import VELOCITY, AxisCommand, BlendedReference, plan, plan_hold

    cmd = Commander(build_param_store(default_config(), sysid=1))
    lim = cmd._limits()
    worst = 0.0
    for vx, vy, vz in [(0.3, 0, 0), (2.5, 0, 0), (5.0, 0, 0), (3.0, 3.0, 0), (0, 0, 1.5), (0, 0, -3.0), (2, -1, 1)]:
        ref = plan(0.0, BlendedReference.rest(0.0, (0, 0, -2), 0.0),
                   [AxisCommand(VELOCITY, 0.0, c, 0.0) for c in (vx, vy, vz)] + [AxisCommand(VELOCITY, 0, 0, 0)],
                   0.0, lim, kind="offboard")
        s = ref.sample(10.0)
        stop = plan_hold(10.0, ref, lim)
        real = stop.sample(stop.t_end_pos).x
        bound = stopping_point(s.x, s.v, lim.a_xy, lim.a_up, lim.a_down, FENCE_BRAKE_FACTOR, BLEND_T_MIN)
        for i in range(3):
            d_real, d_bound = real[i] - s.x[i], bound[i] - s.x[i]
            assert abs(d_real) <= abs(d_bound) + 1e-9 and d_real * d_bound >= 0.0, (vx, vy, vz, i, d_real, d_bound)
            if abs(d_bound) > 1e-9:
                worst = max(worst, abs(d_real) / abs(d_bound))
    assert worst > 0.5  # a bound, not a wild over-estimate


# ---------------------------------------------------------------- in the commander
@pytest.fixture
def cmd():
    return Commander(build_param_store(default_config(), sysid=1), sysid=1, compid=1, geofence=FENCE)


def offboard(cmd, z=-2.0):
    v = Vehicle(cmd, x=(0.0, 0.0, z), ground=None)
    cmd.on_setpoint(0.0, position_sp(0.0, 0.0, z))
    command(cmd, 0.0, SET_MODE, 1.0, 6.0, 0.0)
    assert command(cmd, 0.0, ARM, 1.0).result == ACCEPTED
    return v


def test_outside_setpoints_are_refused_rate_limited_and_do_not_refresh_the_signal(cmd):
    Vehicle(cmd, x=(0.0, 0.0, -2.0), ground=None)
    refusals = []
    for k in range(60):  # 3 s of a 20 Hz stream above the ceiling
        dec = cmd.on_setpoint(0.05 * k, position_sp(0.0, 0.0, -20.0))
        assert not dec.accepted and dec.reason == FENCE.reason_outside(2)
        refusals += [t for t in texts(cmd.drain_statustext()) if t.startswith("Geofence")]
    assert len(refusals) == 3  # one STATUSTEXT per second, as other rejections
    assert cmd.last_setpoint_time is None and not cmd.offboard_signal_fresh(3.0)
    command(cmd, 3.0, SET_MODE, 1.0, 6.0, 0.0)
    res = command(cmd, 3.0, ARM, 1.0)
    assert res.result != ACCEPTED and "no offboard signal" in res.text  # nothing valid was streamed


def test_a_refused_setpoint_leaves_the_flight_untouched(cmd):
    v = offboard(cmd)
    for _ in range(20):
        cmd.on_setpoint(v.t, position_sp(3.0, 0.0, -2.0))
        v.run(0.05)
    ref_before = cmd.reference
    dec = cmd.on_setpoint(v.t, position_sp(30.0, 0.0, -2.0))
    assert not dec.accepted and cmd.reference is ref_before and cmd.nav_state == NavState.OFFBOARD
    v.run(3.0)  # the offboard gate: nothing valid for COM_OF_LOSS_T → Hold
    assert cmd.nav_state == NavState.AUTO_LOITER and abs(v.x[0] - 3.0) < 0.1  # stopped near 3 m, not off to 30


def test_a_velocity_stream_cannot_push_the_reference_out(cmd):
    v = offboard(cmd)
    reached = []
    for _ in range(300):  # 15 s of "north at 2.5 m/s" at 20 Hz: the fence is 10 m north
        dec = cmd.on_setpoint(v.t, velocity_sp(2.5, 0.0, 0.0))
        reached.append(dec.accepted)
        v.run(0.05)
    first_refused = reached.index(False)
    assert first_refused > 20  # accepted in the middle, refused near the edge (then, in Hold, valid again:
    # outside OFFBOARD a setpoint only pre-streams and is checked statically)
    assert "Geofence: setpoint path north outside [-10, 10] m, refused" in texts(
        [e for o in v.log for e in o.statustexts])
    xs = [o.sample.x[0] for o in v.log]
    assert max(xs) <= 10.0  # the reference never left the box: coast COM_OF_LOSS_T + brake was checked
    assert max(xs) > 6.0  # ... and it did go most of the way
    # the refused stream stopped refreshing: Hold, then COM_OBL_RC_ACT's Position mode after COM_FAIL_ACT_T
    assert cmd.nav_state in (NavState.AUTO_LOITER, NavState.POSCTL) and cmd.failsafe.offboard_lost


def test_takeoff_target_above_the_ceiling_is_denied(cmd):
    Vehicle(cmd, x=(0.0, 0.0, 0.0))
    cmd.params.set_value("MIS_TAKEOFF_ALT", 12.0)
    res = command(cmd, 0.0, TAKEOFF_CMD)
    assert res.result == DENIED and res.text == "Geofence: takeoff target down outside [-8, 0.5] m, refused"
    assert cmd.nav_state == NavState.AUTO_LOITER
    assert res.text in texts(cmd.drain_statustext())
    cmd.params.set_value("MIS_TAKEOFF_ALT", 5.0)
    assert command(cmd, 0.0, TAKEOFF_CMD).result == ACCEPTED
    assert cmd.nav_state == NavState.AUTO_TAKEOFF


def test_land_and_hold_are_never_refused(cmd):
    v = offboard(cmd, z=-7.9)
    assert command(cmd, v.t, 21).result == ACCEPTED  # NAV_LAND: descends towards (and through) the floor
    v.run(2.0)
    assert cmd.nav_state == NavState.AUTO_LAND and v.x[2] > -7.9


# ---------------------------------------------------------------- the shipped scenarios
@pytest.mark.parametrize("name", ["default", "seed_lissajous", "payload_pickup", "excitation"])
def test_every_shipped_scenario_has_a_fence_its_trajectory_fits(name):
    """On by default; over the whole run the trajectory, coasted for COM_OF_LOSS_T and braked at the MPC_ACC_*
    limits from any point (what the commander checks), stays inside, and it is slower than max_speed."""
    cfg = load_config(os.path.join(SCENARIOS, f"{name}.toml"))
    fence = Geofence.from_config(cfg)
    assert fence.enabled
    ref = reference_from_config(cfg)
    for k in range(int(cfg["scenario.duration_s"] / 0.05) + 1):
        r = ref.sample(0.05 * k)
        assert check_setpoint(fence, sp(r.x, r.v, r.a)) is None, (0.05 * k, r.x, r.v)
        coast = tuple(r.x[i] + r.v[i] + 0.5 * r.a[i] for i in range(3))  # 1 s of the tail p + v τ + ½ a τ²
        vend = tuple(r.v[i] + r.a[i] for i in range(3))
        assert check_point(fence, stopping_point(coast, vend, 0.0, 3.0, 4.0, 3.0)) is None, (0.05 * k, coast)


@pytest.mark.parametrize("name", ["default", "seed_lissajous", "payload_pickup", "excitation"])
def test_every_shipped_scenario_stream_is_never_refused(name):
    """The scenario's own setpoint stream (what `gcs run` / `gcs lissajous` send: position, velocity,
    acceleration, yaw, yaw rate at 50 Hz from t = 0) through the commander, prediction included, for the
    first 8 s of the run (the engage jump from the initial state and the first swing)."""
    cfg = load_config(os.path.join(SCENARIOS, f"{name}.toml"))
    fence = Geofence.from_config(cfg)
    ref = reference_from_config(cfg)
    cmd = Commander(build_param_store(cfg, sysid=1), geofence=fence)
    x0 = cfg["plant.initial_state.position"] if name != "default" else (0.0, 0.0, -2.5)
    cmd.on_state(0.0, x0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    dt, t0 = 0.02, 1.0
    for k in range(int(t0 / dt)):  # pre-stream, then OFFBOARD + arm, as fly_trajectory does
        cmd.on_setpoint(k * dt, _stream(ref, 0.0))
    command(cmd, t0, SET_MODE, 1.0, 6.0, 0.0)
    assert command(cmd, t0, ARM, 1.0).result == ACCEPTED
    for k in range(int(8.0 / dt) + 1):
        t = t0 + k * dt
        dec = cmd.on_setpoint(t, _stream(ref, t - t0))
        assert dec.accepted, (t, dec.reason)
        s = cmd.reference.sample(t)
        cmd.on_state(t, s.x, s.v, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # follows the reference exactly
        cmd.tick(t)
    assert cmd.nav_state == NavState.OFFBOARD


def _stream(ref, t):
    r = ref.sample(t)
    return dict(position_sp(*r.x), type_mask=0, vx=r.v[0], vy=r.v[1], vz=r.v[2], afx=r.a[0], afy=r.a[1],
                afz=r.a[2], yaw=r.yaw, yaw_rate=r.yaw_rate)


# ---------------------------------------------------------------- on the real daemons
class Client(OffboardClient):
    """Keeps whole STATUSTEXTs (MAVLink 2 chunks reassembled) with their arrival order."""

    def __init__(self, url):
        super().__init__(url)
        self.texts, self._chunks = [], {}

    def _handle(self, m):
        if m.get_type() == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else m.text
            text = text.split("\x00", 1)[0]
            if m.id == 0:
                self.texts.append(text)
            else:
                self._chunks.setdefault(m.id, {})[m.chunk_seq] = text
                if len(text) < 50:
                    parts = self._chunks.pop(m.id)
                    self.texts.append("".join(parts[i] for i in sorted(parts)))
        super()._handle(m)


@pytest.mark.integration
def test_default_scenario_fence_on_the_daemons():
    """configs/scenarios/default.toml: 30 m ceiling. A stream above it is refused with a STATUSTEXT once a
    second and cannot arm OFFBOARD; a takeoff past it is DENIED; one inside flies."""
    with Daemons(config=os.path.join(SCENARIOS, "default.toml"), overrides=["plant.speed_factor=1"],
                 fcu_args=["--no-telemetry"], plant_args=["--set", "plant.telemetry.enabled=false"]) as d:
        c = Client(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)
            c.wait_vehicle_time(0.3)
            c.start_stream(lambda t: {"position": (0.0, 0.0, -40.0), "yaw": 0.0}, rate_hz=20.0)
            t_start = c.vehicle_time_s
            c.pump(2.5)
            c.set_mode("OFFBOARD")
            with pytest.raises(CommandError):
                c.arm()
            c.stop_stream()
            refusals = [t for t in c.texts if t == "Geofence: setpoint down outside [-30, 0.5] m, refused"]
            span = c.vehicle_time_s - t_start  # the rate limit runs on the vehicle clock (real time here)
            assert 2 <= len(refusals) <= span + 1  # at most one a second
            c.set_mode("AUTO.LOITER")
            c.set_param("MIS_TAKEOFF_ALT", 35.0)
            with pytest.raises(CommandError) as err:
                c.command(22)  # NAV_TAKEOFF
            assert err.value.result == DENIED
            c.pump(0.2)
            assert "Geofence: takeoff target down outside [-30, 0.5] m, refused" in c.texts
            assert not c.armed
        finally:
            c.close()
        codes = d.stop()
    assert codes == {"fcu": 0, "plant": 0}
