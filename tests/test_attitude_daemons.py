"""Attitude offboard through the real daemons (issue 19): SET_ATTITUDE_TARGET in OFFBOARD flies Lee's attitude mode.

One plant + fcu pair (lockstep at 2x real time: the streams follow PX4's rule, so a client that misses its CPU for
COM_OF_LOSS_T / 2 of wall time trips the offboard-loss failsafe; as fast as the daemons go, ~8x here, a stall of
0.13 s did once; the seed's vehicle in free space 5 m up, so the flight needs no takeoff) serves the whole module, in order: pymavlink flies an attitude
hover, a 10° roll step, then a position setpoint; it sends bad input; MAVSDK (default configuration) then takes
over with `offboard.set_attitude` + `offboard.start()` and flies a roll step too; last, the fcu exits cleanly and
says how many attitude setpoints it took and refused. Every number is judged from the plant's truth (Zenoh
plant/truth, each step), never from the fcu's own signals. The setpoint streams follow PX4's rule (no
synchronous offboard): a setpoint applies when it arrives.
"""
import asyncio
import math
import os

import pytest

from daemons import ROOT, Daemons
from fcu.core.linalg import quat_to_R
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from geoadapt.config import load_config

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
OVERRIDES = ["plant.speed_factor=2", "plant.ground.enabled=false", "plant.initial_state.position=[0.0, 0.0, -5.0]"]
NAN = math.nan


def quat_rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2),
                              math.sin(y / 2))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def angle_deg(q_a, q_b) -> float:
    Ra, Rb = quat_to_R(q_a), quat_to_R(q_b)
    tr = sum(Ra[i][j] * Rb[i][j] for i in range(3) for j in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, 0.5 * (tr - 1.0)))))


class Truth:
    """plant/truth samples by vehicle time (s): position, velocity, q (w-x-y-z), body rates; and the motor commands
    the plant got (fcu/actuator_motors), by vehicle time."""

    def __init__(self, session, instance):
        from geoadapt.telemetry.publisher import TelemetrySubscriber
        from geoadapt.telemetry.types import TOPIC_TYPES
        self.sub = TelemetrySubscriber(session, f"geoadapt/{instance}/plant/truth")
        self.sub_m = TelemetrySubscriber(session, f"geoadapt/{instance}/fcu/actuator_motors")
        self.dec, self.dec_m = TOPIC_TYPES["plant/truth"].decode, TOPIC_TYPES["fcu/actuator_motors"].decode
        self.samples, self.motors = {}, {}

    def close(self):
        self.sub.close()
        self.sub_m.close()

    def update(self):
        for _key, payload, _rx in self.sub.drain():
            m = self.dec(payload)
            self.samples[m["timestamp"] * 1e-6] = (tuple(m["position"]), tuple(m["velocity"]), tuple(m["q"]),
                                                   tuple(m["angular_velocity"]))
        for _key, payload, _rx in self.sub_m.drain():
            m = self.dec_m(payload)
            self.motors[m["timestamp"] * 1e-6] = tuple(m["control"][:4])
        return self

    def max_motor_step(self, t0, t1):
        """Largest change of a motor command from one control step to the next within [t0, t1]."""
        u = [v for t, v in sorted(self.motors.items()) if t0 <= t <= t1]
        return max(max(abs(a - b) for a, b in zip(u1, u0)) for u0, u1 in zip(u, u[1:]))

    def between(self, t0, t1):
        return [(t, *v) for t, v in sorted(self.samples.items()) if t0 <= t <= t1]


@pytest.fixture(scope="module")
def rig():
    from geoadapt.telemetry.session import open_session, tool_config
    cfg = load_config(DEFAULT, OVERRIDES)
    hover = hover_thrust()
    with Daemons(config=DEFAULT, overrides=OVERRIDES) as d:
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        truth = Truth(session, d.instance)
        try:
            yield dict(d=d, truth=truth, hover=hover, cfg=cfg)
        finally:
            truth.close()
            session.close()


def attitude_sender(c):
    """Make the client's setpoint stream (pumped while commands wait for their ACKs) send SET_ATTITUDE_TARGET:
    setpoint_at(t) returns dict(q=..., thrust=..., mask=...)."""
    def send(q, thrust, mask=7, rates=(0.0, 0.0, 0.0)):
        c.conn.mav.set_attitude_target_send(c.vehicle_ms & 0xFFFFFFFF, c.target_system or 1, 1, mask, q, *rates,
                                            thrust)
    plain = c.send_setpoint

    def dispatch(**kw):
        (send if "q" in kw else plain)(**kw)
    c.send_setpoint = dispatch
    return send


def hover_thrust() -> float:
    """The normalised thrust t that hovers the test vehicle: m g / (4 T_max) (f = 4 t T_max)."""
    cfg = load_config(DEFAULT, OVERRIDES)
    return cfg["vehicle.mass"] * cfg["world.gravity"] / (4 * cfg["vehicle.rotor.max_thrust"])


def enter_attitude_offboard(c, hover):
    """Stream a level attitude at ``hover`` thrust, then OFFBOARD and arm (the stream is the offboard signal)."""
    c.wait_vehicle(20)
    attitude_sender(c)
    c.start_stream(lambda t: dict(q=(1.0, 0.0, 0.0, 0.0), thrust=hover), rate_hz=50.0)
    # the vehicle's clock runs once the plant feeds the fcu (a HEARTBEAT alone can come first on a loaded
    # machine: arming then is refused, "no vehicle state")
    c.wait_vehicle_time(c.vehicle_time_s + 0.1)
    c.set_mode("OFFBOARD")
    c.arm()


def fly_until(c, t_end):
    while c.vehicle_time_s < t_end:
        c.pump(0.01)


@pytest.fixture(scope="module")
def pymavlink_flight(rig):
    """Attitude hover 2 s, a 10° roll step held 1.5 s, then a position setpoint where the vehicle is (6 s: bad
    attitude input from 2 s to 3 s)."""
    d, hover = rig["d"], rig["hover"]
    c = OffboardClient(offboard_url(d.instance))
    try:
        c.wait_vehicle(20)
        send = attitude_sender(c)
        level = (1.0, 0.0, 0.0, 0.0)
        c.start_stream(lambda t: dict(q=level, thrust=hover), rate_hz=50.0)
        c.pump(0.1)
        c.set_mode("OFFBOARD")  # accepted: the attitude stream is the offboard signal
        c.arm()
        t_arm = c.vehicle_time_s
        fly_until(c, t_arm + 0.3)
        m_arm = c.estimate.get("m_hat")  # NAMED_VALUE_FLOAT, 10 Hz
        fly_until(c, t_arm + 2.0)
        q_roll = quat_rpy(math.radians(10.0), 0.0, 0.0)
        t_step = c.vehicle_time_s
        c.start_stream(lambda t: dict(q=q_roll, thrust=hover), rate_hz=50.0)
        fly_until(c, t_step + 1.5)
        here = c.position
        t_switch = c.vehicle_time_s
        m_switch = c.estimate.get("m_hat")
        c.start_stream(lambda t: dict(position=here, yaw=0.0), rate_hz=50.0)
        fly_until(c, t_switch + 2.0)
        mode, texts = c.mode, list(c.statustext)
        t_end = c.vehicle_time_s
        # bad input, interleaved with the position stream that keeps flying
        bad = [dict(q=(NAN, 0.0, 0.0, 0.0), thrust=hover), dict(q=level, thrust=1e38), dict(q=level, thrust=-1.0),
               dict(q=level, thrust=hover, mask=0xFF)]
        for b in bad:
            send(**b)
            c.pump(0.05)
        fly_until(c, t_end + 1.0)
        bad_texts = list(c.statustext[len(texts):])
        bad_mode = c.mode
        t_bad_end = c.vehicle_time_s
        fly_until(c, t_switch + 6.0)
        return dict(t_arm=t_arm, t_step=t_step, q_roll=q_roll, t_switch=t_switch, here=here, mode=mode, texts=texts,
                    t_end=t_end, bad_texts=bad_texts, bad_mode=bad_mode, t_bad_end=t_bad_end,
                    end_mode=c.mode, t_final=c.vehicle_time_s, m_arm=m_arm, m_switch=m_switch,
                    m_final=c.estimate.get("m_hat"))
    finally:
        c.close()


def test_pymavlink_attitude_hover_holds_altitude(rig, pymavlink_flight):
    f = pymavlink_flight
    assert f["mode"] == "OFFBOARD", f["texts"]
    assert not any("Failsafe" in t for t in f["texts"]), f["texts"]
    tr = rig["truth"].update().between(f["t_arm"] + 0.2, f["t_step"])
    z = [p[2] for _, p, _, _, _ in tr]
    assert len(z) > 500
    assert max(z) - min(z) < 0.05, (min(z), max(z))  # the hover thrust the user sent, level
    assert max(angle_deg(q, (1.0, 0.0, 0.0, 0.0)) for _, _, _, q, _ in tr) < 0.5


def test_pymavlink_10_degree_roll_step_tracked_within_2_degrees_after_1_s(rig, pymavlink_flight):
    f = pymavlink_flight
    t0 = f["t_step"]  # when the client sent it (it applies when it arrives, a little later)
    tr = rig["truth"].update().between(t0, t0 + 1.5)
    err = [(t - t0, angle_deg(q, f["q_roll"])) for t, _, _, q, _ in tr]
    assert max(e for dt, e in err if dt < 0.05) > 9.0  # it was level: a real step
    late = [e for dt, e in err if dt >= 1.0]
    assert len(late) > 100 and max(late) < 2.0, max(late)


def test_the_mass_estimate_is_frozen_in_attitude_flight_and_adapts_again_after(rig, pymavlink_flight):
    """m̂ as the fcu reports it (NAMED_VALUE_FLOAT m_hat): the seed's initial 3.6 kg all through the attitude flight
    (the vehicle is 4 kg: a position error would have moved it), then, with the same law in the position mode, on
    its way to 4 kg."""
    f = pymavlink_flight
    m0 = rig["cfg"]["fcu.initial_estimate.mass"]
    assert f["m_arm"] == pytest.approx(m0, abs=1e-6) and f["m_switch"] == pytest.approx(m0, abs=1e-6), f
    assert f["m_final"] > m0 + 0.01, f


def test_pymavlink_switch_back_to_a_position_setpoint_is_smooth(rig, pymavlink_flight):
    """The motor commands do not jump where the position controller takes over (a 10° roll step, which does jump the
    attitude reference, is the yardstick), and the vehicle, 2.4 m/s sideways then, brakes back to the setpoint."""
    f = pymavlink_flight
    truth = rig["truth"].update()
    ts, t_step = f["t_switch"], f["t_step"]
    jump = truth.max_motor_step(t_step - 0.02, t_step + 0.1)
    switch = truth.max_motor_step(ts - 0.02, ts + 0.1)
    # measured: 0.018 against 0.094 (the commands are continuous; their slope is not: the planner's blend removes
    # the vehicle's 1.9 m/s² in a short C⁴ piece, docs/missions.md)
    assert switch < 0.25 * jump, (switch, jump)
    assert f["end_mode"] == "OFFBOARD"
    tr = truth.between(ts, f["t_final"])
    end_p, end_v = tr[-1][1], tr[-1][2]
    assert tr[-1][0] > ts + 5.9
    assert math.dist(end_p, f["here"]) < 0.3 and max(abs(c) for c in end_v) < 0.3, (end_p, end_v)


def test_bad_attitude_input_is_refused_and_the_flight_goes_on(rig, pymavlink_flight):
    f = pymavlink_flight
    texts = f["bad_texts"]
    assert any("non-finite quaternion" in t for t in texts), texts
    assert any("thrust 1e+38 outside [0, 1]" in t for t in texts), texts
    assert any("thrust -1 outside [0, 1]" in t for t in texts), texts
    assert any("neither attitude nor body rat" in t for t in texts), texts  # STATUSTEXT chunks of 50 characters
    assert f["bad_mode"] == "OFFBOARD"
    truth = rig["truth"].update()
    tr = truth.between(f["t_end"], f["t_bad_end"])
    assert len(tr) > 100
    assert all(all(math.isfinite(c) for c in p + v + q + w) for _, p, v, q, w in tr)
    u = [v for t, v in truth.motors.items() if f["t_end"] <= t <= f["t_bad_end"]]
    assert len(u) > 100 and all(0.0 <= c <= 1.0 for v in u for c in v)
    # nothing of it reached the motors: no jump while the position flight went on (the roll step is the yardstick)
    jump = truth.max_motor_step(f["t_step"] - 0.02, f["t_step"] + 0.1)
    assert truth.max_motor_step(f["t_end"], f["t_bad_end"]) < 0.2 * jump
    assert rig["d"].procs["fcu"].poll() is None


def test_mavsdk_set_attitude_then_start_flies_a_roll_step(rig, pymavlink_flight):
    from mavsdk.asyncio.plugins.offboard import Attitude
    from mavsdk.asyncio.plugins.telemetry import FlightMode
    from test_mavsdk import run_with
    hover, truth = rig["hover"], rig["truth"]

    async def scenario(v):
        await v.wait_healthy()
        await v.off.set_attitude(Attitude(0.0, 0.0, 0.0, hover))  # MAVSDK: type_mask 7, q from degrees
        if not await v.tel.armed():
            await v.act.arm()
        await v.off.start()  # DO_SET_MODE OFFBOARD: accepted on the attitude stream
        await v.wait_mode(FlightMode.OFFBOARD)
        await asyncio.sleep(1.0)
        t0 = (await v.tel.attitude_quaternion()).timestamp_us * 1e-6
        await v.off.set_attitude(Attitude(10.0, 0.0, 0.0, hover))
        await asyncio.sleep(0.8)  # wall: ≥ 1.5 s of vehicle time at ≥ 2x real time
        t1 = (await v.tel.attitude_quaternion()).timestamp_us * 1e-6
        while t1 < t0 + 1.6:
            await asyncio.sleep(0.1)
            t1 = (await v.tel.attitude_quaternion()).timestamp_us * 1e-6
        await v.off.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
        return t0, t1, list(v.texts)

    t0, t1, texts = run_with(rig["d"], scenario)
    tr = truth.update().between(t0, t1)
    q_roll = quat_rpy(math.radians(10.0), 0.0, 0.0)
    # the roll step's start, from the truth: the first sample 1° away from level after t0
    t_step = next(t for t, _, _, q, _ in tr if angle_deg(q, (1.0, 0.0, 0.0, 0.0)) > 1.0)
    late = [angle_deg(q, q_roll) for t, _, _, q, _ in tr if t >= t_step + 1.0]
    assert len(late) > 50 and max(late) < 2.0, (max(late) if late else None, texts)


def test_fcu_exits_cleanly_and_counts_attitude_setpoints(rig, pymavlink_flight):
    d = rig["d"]
    codes = d.stop()
    log = d.log("fcu")
    assert codes["fcu"] == 0, log[-2000:]
    line = [ln for ln in log.splitlines() if "exiting:" in ln][-1]
    took = int(line.split("attitude_setpoints=")[1].split()[0])
    refused = int(line.split("attitude_refused=")[1].split()[0])
    assert took > 100 and refused >= 4, line


def test_the_estimator_health_monitor_holds_in_attitude_flight():
    """Σ̂'s eigenvalue bounds set tight around the initial estimate (fcu.adaptation.inertia_eig_bounds: the true
    vehicle's Σ lies outside them) and γ_J = 100, on an attitude that excites the inertia block (10° of roll turning
    at 1 rad/s, the yaw-rate feed-forward with it): Σ̂ reaches a bound (in process: 0.4 s after the turn starts) and
    the health monitor trips as in the position mode (the failsafe STATUSTEXT, adaptation stopped, the estimate put
    back); the flight goes on in OFFBOARD."""
    hover = hover_thrust()
    tilt = math.radians(10.0)
    est = ["fcu.adaptation.gamma_inertia=100", "fcu.adaptation.inertia_eig_bounds=[0.0049, 0.0651]"]
    with Daemons(config=DEFAULT, overrides=OVERRIDES + est) as d:
        c = OffboardClient(offboard_url(d.instance))
        try:
            enter_attitude_offboard(c, hover)
            fly_until(c, c.vehicle_time_s + 0.3)
            c.start_stream(lambda t: dict(q=quat_rpy(tilt, 0.0, t), thrust=hover / math.cos(tilt), mask=3,
                                          rates=(0.0, 0.0, 1.0)), rate_hz=50.0, t0_s=c.vehicle_time_s)
            fly_until(c, c.vehicle_time_s + 2.0)
            texts, mode = list(c.statustext), c.mode
        finally:
            c.close()
        log = d.log("fcu")
    assert mode == "OFFBOARD", texts
    assert "Failsafe: estimator unhealthy, adaptation stopped" in "".join(texts), texts  # 50-character chunks
    assert "estimator health monitor tripped" in log and "inertia estimate clipped" in log, log[-2000:]


def test_a_fence_breach_in_attitude_flight_takes_the_fence_action():
    """A 15° roll towards a fence 3 m east (fcu.geofence.box_max): the breach monitor predicts the stop from the
    vehicle's own motion, takes GF_ACTION (Hold) and the vehicle, from the plant's truth, stays inside."""
    hover = hover_thrust()
    tilt = math.radians(15.0)
    fence = ["fcu.geofence.box_min=[-50.0, -50.0, -30.0]", "fcu.geofence.box_max=[50.0, 3.0, 0.5]"]
    with Daemons(config=DEFAULT, overrides=OVERRIDES + fence) as d:
        from geoadapt.telemetry.session import open_session, tool_config
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        truth = Truth(session, d.instance)
        c = OffboardClient(offboard_url(d.instance))
        try:
            enter_attitude_offboard(c, hover)
            t0 = c.vehicle_time_s
            c.start_stream(lambda t: dict(q=quat_rpy(tilt, 0.0, 0.0), thrust=hover / math.cos(tilt)), rate_hz=50.0)
            fly_until(c, t0 + 4.0)
            texts, mode = list(c.statustext), c.mode
            truth.update()
        finally:
            c.close()
            truth.close()
            session.close()
    assert mode == "AUTO.LOITER", texts
    assert "Geofence: east fence (3 m east) breach predicted, holding" in "".join(texts), texts  # 50-char chunks
    tr = truth.between(t0, t0 + 4.0)
    east = max(p[1] for _, p, _, _, _ in tr)
    assert len(tr) > 1000 and 1.0 < east < 3.0, east  # it did fly towards the fence, and stopped inside
    assert max(abs(c) for c in tr[-1][2]) < 0.3  # held
