"""Issue 19, missions flown and goto, on the real daemons with pymavlink: a 5-waypoint mission uploaded, started with
MAV_CMD_MISSION_START and again with DO_SET_MODE AUTO.MISSION, flown to completion; DO_REPOSITION in Hold; the bad
inputs (a mission start with no mission, infinite / half-NaN positions in DO_REPOSITION).

configs/scenarios/default.toml (the vehicle stands on the ground at the origin), lockstep as fast as the daemons
go. Every position is judged from the plant's truth (Zenoh plant/truth, the plant's own state, no noise), never
from the fcu's signals; the fcu's side is read from MAVLink (COMMAND_ACK, MISSION_CURRENT, MISSION_ITEM_REACHED,
STATUSTEXT, HEARTBEAT). One daemon pair for the module: the checks run in order (no mission → mission → goto).
Frames: NED (m), MAVLink global positions in degrees, altitudes in m; vehicle time in s.
"""
import math
import os
import time

import pytest
from pymavlink.dialects.v20 import common as mav

import mission_client as mc
from daemons import ROOT, Daemons
from fcu.commander.map_projection import ned_to_global
from gcs_tools.flying.offboard_client import CommandError, offboard_url
from geoadapt.telemetry.publisher import TelemetrySubscriber
from geoadapt.telemetry.session import open_session, tool_config
from geoadapt.telemetry.types import TOPIC_TYPES
from test_mission_daemons import Client

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
ORIGIN = (47.397742, 8.545594, 488.0)  # fcu.geodetic_origin of default.toml
NAN = math.nan
RADIUS = 0.5  # m: each waypoint's acceptance radius (p2)
ALT_RAD = 0.8  # m: NAV_MC_ALT_RAD's default (the vertical acceptance)
WPS = [(4.0, 0.0, 3.0), (4.0, 4.0, 4.0), (0.0, 4.0, 4.0), (-2.0, 2.0, 3.0), (0.0, 0.0, 3.0)]  # north, east, up (m)


class Rig:
    def __init__(self, overrides=()):
        self.d = Daemons(config=DEFAULT, overrides=["plant.speed_factor=0", *overrides])
        self.session = self.c = self.gcs = None
        try:
            self.session = open_session(tool_config(self.d.instance), timeout=20)
            assert self.session is not None
            self.truth_sub = TelemetrySubscriber(self.session, f"geoadapt/{self.d.instance}/plant/truth")
            self.inertia_sub = TelemetrySubscriber(self.session, f"geoadapt/{self.d.instance}/plant/inertia")
            self.c = Client(offboard_url(self.d.instance))
            self.c.events = []  # (vehicle t, message type, seq) of MISSION_CURRENT / MISSION_ITEM_REACHED
            self.m_hat = []  # (vehicle t, m̂ kg) from NAMED_VALUE_FLOAT m_hat
            self.c.observers.append(self._keep)
            self.gcs = Client(f"udpin:127.0.0.1:{self.d.gcs_port}")  # the GCS link (QGC's 14550)
            self.gcs.reached = []  # MISSION_ITEM_REACHED seqs on the GCS link, in arrival order
            self.gcs.observers.append(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and self.gcs.reached.append(m.seq))
            self.c.wait_vehicle(30)
            self.gcs.wait_vehicle(30)
            self.c.wait_vehicle_time(0.3)
            self.track = []
        except BaseException:
            self.close()
            raise

    def _keep(self, m):
        if m.get_type() == "NAMED_VALUE_FLOAT" and self.c.estimate.get("m_hat") is not None:
            self.m_hat.append((self.c.vehicle_time_s, self.c.estimate["m_hat"]))
        if m.get_type() in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
            self.c.events.append((self.c.vehicle_time_s, m.get_type(), m.seq, getattr(m, "mission_state", None)))

    def truth(self):
        """The plant's truth since the last call: [(t s, (x, y, z) NED)], appended to self.track."""
        dec = TOPIC_TYPES["plant/truth"].decode
        new = [(m["timestamp"] * 1e-6, tuple(m["position"])) for m in (dec(p) for _k, p, _rx in self.truth_sub.drain())]
        self.track += new
        return new

    def true_mass(self):
        """The plant's true mass samples since the last call: [(t s, kg)] (plant/inertia)."""
        dec = TOPIC_TYPES["plant/inertia"].decode
        return [(m["timestamp"] * 1e-6, m["mass"]) for m in (dec(p) for _k, p, _rx in self.inertia_sub.drain())]

    def target(self):
        return (1 + self.d.instance, 1)

    def command_int(self, command, frame, p1, p2, p3, p4, x, y, z):
        """COMMAND_INT and its COMMAND_ACK result (as QGroundControl sends DO_REPOSITION)."""
        c = self.c
        c._acks.pop(command, None)
        for _ in range(4):
            c.conn.mav.command_int_send(c.target_system, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                c.pump(0.005)
                if command in c._acks:
                    return c._acks[command][0]
        raise AssertionError("no COMMAND_ACK")

    def fly_until(self, pred, vehicle_s, what):
        """Pump the link until pred() holds, for at most vehicle_s of vehicle time (wall bound: 10x that)."""
        c = self.c
        t_end = c.vehicle_time_s + vehicle_s
        wall_end = time.monotonic() + 10.0 * vehicle_s + 10.0
        while not pred():
            if c.vehicle_time_s > t_end or time.monotonic() > wall_end:
                raise AssertionError(f"{what}: not within {vehicle_s} s of vehicle time; last texts "
                                     f"{c.statustext[-6:]}; fcu log:\n{self.d.log('fcu')[-2500:]}")
            c.pump(0.02)
            self.gcs.pump(0.0)
            self.gcs.inbox.clear()  # its mission messages are kept by the observer, not read
            self.truth()

    def close(self):
        for cl in (self.c, self.gcs):
            if cl is not None:
                cl.close()
        if self.session is not None:
            self.session.close()
        return self.d.stop()


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def _mission(target):
    out = []
    for seq, (n, e, up) in enumerate(WPS):
        lat, lon, _ = ned_to_global(ORIGIN, n, e, 0.0)
        out.append(mc.item(seq, mav.MAV_CMD_NAV_WAYPOINT, lat, lon, up, p2=RADIUS, target=target,
                           current=int(seq == 0)))
    return out


def _reached_in_order(events, since, carried=None):
    """MISSION_ITEM_REACHED seqs after vehicle time `since`, repeats of the same seq folded (PX4 repeats the last
    one 10 times at 1 Hz: `carried`, the previous flight's last item, may still come at the start)."""
    out = [carried] if carried is not None else []
    for t, kind, seq, _state in events:
        if kind == "MISSION_ITEM_REACHED" and t >= since and (not out or out[-1] != seq):
            out.append(seq)
    return out[1:] if carried is not None else out


def _judge_flight(r, t0, t_done):
    """From the plant's truth between t0 and t_done: each waypoint entered within its acceptance radius (and the
    vertical one), in the mission's order, and each MISSION_ITEM_REACHED after the truth got there."""
    track = [(t, p) for t, p in r.track if t0 <= t <= t_done]
    assert track, "no plant truth recorded"
    t_prev = t0
    reached_at, t_ev = {}, t0
    for seq in range(len(WPS)):  # the first report of each item after the previous item's (repeats come later)
        t_ev = reached_at[seq] = next(t for t, kind, q, _s in r.c.events
                                      if kind == "MISSION_ITEM_REACHED" and q == seq and t >= t_ev)
    for seq, (n, e, up) in enumerate(WPS):
        inside = [t for t, p in track if t >= t_prev and math.hypot(p[0] - n, p[1] - e) <= RADIUS
                  and abs(-p[2] - up) <= ALT_RAD]
        assert inside, f"waypoint {seq} never reached within {RADIUS} m by the plant's truth"
        assert inside[0] <= reached_at[seq] + 0.05, (seq, inside[0], reached_at[seq])
        at = min(track, key=lambda s: abs(s[0] - reached_at[seq]))[1]
        print(f"waypoint {seq}: truth entered its radius at t={inside[0]:.3f} s, MISSION_ITEM_REACHED seen at "
              f"t={reached_at[seq]:.3f} s, {math.hypot(at[0] - n, at[1] - e):.3f} m horizontally then")
        t_prev = inside[0]
    return track


def test_a_mission_start_without_a_mission_is_denied_and_nothing_moves(rig):
    r = rig
    r.truth()
    with pytest.raises(CommandError) as e:
        r.c.command(mav.MAV_CMD_MISSION_START, 0.0, 0.0)
    assert e.value.result == mav.MAV_RESULT_DENIED
    r.c.pump(0.3)
    assert "Mission start denied! No valid mission" in r.c.statustext, r.c.statustext[-5:]
    assert not r.c.armed
    r.c.wait_vehicle_time(r.c.vehicle_time_s + 0.5)
    assert max(abs(p[2]) for _t, p in r.truth()) < 0.05  # still on the ground


def test_a_5_waypoint_mission_flown_by_mission_start_and_by_set_mode(rig):
    r, c = rig, rig.c
    tgt = r.target()
    ack, requested = mc.upload(c.send, c.recv, _mission(tgt), mav.MAV_MISSION_TYPE_MISSION, tgt)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and requested == [0, 1, 2, 3, 4]
    c.set_param("COM_DISARM_LAND", -1.0)
    # 1. MAV_CMD_MISSION_START from the ground, disarmed: PX4 switches to Mission and arms
    t0 = c.vehicle_time_s
    n_texts = len(c.statustext)
    c.command(mav.MAV_CMD_MISSION_START, 0.0, 0.0)
    c.wait_mode("AUTO.MISSION")
    assert c.armed
    r.fly_until(lambda: _reached_in_order(c.events, t0)[-1:] == [4] and "Mission finished, loitering"
                in c.statustext[n_texts:], 60.0, "mission 1 finished")
    t1 = c.vehicle_time_s
    assert _reached_in_order(c.events, t0) == [0, 1, 2, 3, 4]
    _judge_flight(r, t0, t1)
    folded = [q for i, q in enumerate(r.gcs.reached) if i == 0 or r.gcs.reached[i - 1] != q]
    assert folded[:5] == [0, 1, 2, 3, 4], r.gcs.reached  # the GCS link got them too
    currents = [seq for t, kind, seq, _s in c.events if kind == "MISSION_CURRENT" and t >= t0]
    assert currents == sorted(currents) and set(range(5)) <= set(currents), currents  # advancing, every item
    end = time.monotonic() + 3.0  # MISSION_CURRENT is paced at 1 Hz of the fcu's wall clock (PX4: its own clock)
    while not any(k == "MISSION_CURRENT" and s == 5 for t, k, _q, s in c.events if t > t1):
        assert time.monotonic() < end, c.events[-8:]
        c.pump(0.02)
    # it loiters at the last item, still in Mission
    c.wait_vehicle_time(c.vehicle_time_s + 1.0)
    r.truth()
    assert c.mode == "AUTO.MISSION" and math.dist(r.track[-1][1], (0.0, 0.0, -3.0)) < 0.2
    # 2. Hold, the first item current again (MISSION_SET_CURRENT), DO_SET_MODE AUTO.MISSION: flown again
    c.set_mode("AUTO.LOITER")
    c.send(mav.MAVLink_mission_set_current_message(tgt[0], tgt[1], 0))
    c.pump(0.3)
    t2 = c.vehicle_time_s
    n_texts = len(c.statustext)
    c.set_mode("AUTO.MISSION")
    r.fly_until(lambda: _reached_in_order(c.events, t2, 4)[-1:] == [4] and "Mission finished, loitering"
                in c.statustext[n_texts:], 60.0, "mission 2 finished")
    assert _reached_in_order(c.events, t2, 4) == [0, 1, 2, 3, 4]
    _judge_flight(r, t2, c.vehicle_time_s)
    texts = " | ".join(c.statustext)
    assert "Failsafe" not in texts and "Geofence" not in texts, texts
    log = r.d.log("fcu")
    assert "mode AUTO_MISSION" in log and "Failsafe" not in log, log[-2000:]


def test_do_reposition_in_hold_bad_points_denied_then_reached_and_held(rig):
    r, c = rig, rig.c
    if not c.armed:
        pytest.fail("the mission test left the vehicle disarmed (it runs first and ends airborne)")
    c.set_mode("AUTO.LOITER")
    c.wait_vehicle_time(c.vehicle_time_s + 1.0)
    r.truth()
    here = r.track[-1][1]
    n_texts = len(c.statustext)
    alt = ORIGIN[2] + 5.0
    # COMMAND_LONG carries float degrees, so NaN and ±Inf can be sent. NaN is "unused" in COMMAND_LONG: half a
    # position (one of lat/lon NaN) is DENIED with a reason. ±Inf is malformed input on the link (geoadapt's
    # codec: non_finite), dropped and counted before any decoding, so no ACK comes (the client times out).
    for lat, lon in ((NAN, ORIGIN[1]), (ORIGIN[0], NAN)):
        with pytest.raises(CommandError) as e:
            c.command(mav.MAV_CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, lat, lon, alt)
        assert e.value.result == mav.MAV_RESULT_DENIED, (lat, lon)
    c.retries = 0  # one try each (the answer never comes)
    try:
        for lat, lon in ((math.inf, ORIGIN[1]), (ORIGIN[0], -math.inf)):
            with pytest.raises(CommandError) as e:
                c.command(mav.MAV_CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, lat, lon, alt)
            assert e.value.result is None, (lat, lon)  # no answer: dropped
    finally:
        c.retries = 3
    c.wait_vehicle_time(c.vehicle_time_s + 1.5)
    moved = max(math.dist(p, here) for _t, p in r.truth())
    assert moved < 0.1, moved  # nothing moved
    assert any(t.startswith("DO_REPOSITION") for t in c.statustext[n_texts:]), c.statustext[-5:]
    assert "offboard.non_finite=" in r.d.log("fcu")  # the Inf ones, counted as malformed input
    # a global point 7 m away (6.7 m horizontally, 2 m up), as QGroundControl sends it (COMMAND_INT, degE7, AMSL altitude)
    target = (6.0, -3.0, -5.0)
    lat, lon, amsl = ned_to_global(ORIGIN, *target)
    res = r.command_int(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_INT, -1.0, 1.0, 0.0, NAN,
                        int(round(lat * 1e7)), int(round(lon * 1e7)), amsl)
    assert res == mav.MAV_RESULT_ACCEPTED
    t0 = c.vehicle_time_s
    r.fly_until(lambda: bool(r.track) and math.dist(r.track[-1][1], target) < 0.5, 20.0, "reposition reached")
    t_in = r.track[-1][0]
    c.wait_vehicle_time(t_in + 4.0)
    r.truth()
    err = max(math.dist(p, target) for t, p in r.track if t >= t_in)  # from entering 0.5 m on
    settled = max(math.dist(p, target) for t, p in r.track if t >= t_in + 2.0)
    assert err < 0.5, err
    print(f"reposition: {t_in - t0:.2f} s to within 0.5 m, then within {err:.3f} m for 4 s, {settled:.4f} m over "
          f"the last 2 s (plant truth)")
    assert c.mode == "AUTO.LOITER" and c.vehicle_time_s - t0 < 20.0


def test_a_payload_picked_up_mid_mission_the_mass_estimate_follows():
    """The adaptive law keeps its figures during a mission, through the daemons: a looping 4-waypoint mission
    (DO_JUMP) from the ground, the plant's true mass grows by 25 % at t = 15 s (plant.payload_events); 15 s later
    m̂ (NAMED_VALUE_FLOAT m_hat, the fcu's estimate) is within 1 % of the plant's mass (plant/inertia), and the
    mission was flying all along (MISSION_ITEM_REACHED before and after the change, Mission mode, no failsafe).
    The payload comes at a fixed vehicle time, and the mission upload takes wall time: at most 3x real time
    (plant.speed_factor) the vehicle clock cannot run past the payload's time before the mission flies, however
    fast the daemons step a vehicle standing on the ground."""
    t_pay = 20.0
    r = Rig([f"plant.payload_events=[{{t_s = {t_pay}, mass_scale = 1.25, inertia_scale = 1.2}}]",
             "plant.speed_factor=3"])
    try:
        c, tgt = r.c, r.target()
        loop = [(5.0, 0.0, 3.0), (5.0, 5.0, 4.0), (0.0, 5.0, 3.0), (0.0, 0.0, 4.0)]
        items = []
        for seq, (n, e, up) in enumerate(loop):
            lat, lon, _ = ned_to_global(ORIGIN, n, e, 0.0)
            items.append(mc.item(seq, mav.MAV_CMD_NAV_WAYPOINT, lat, lon, up, p2=1.0, target=tgt))
        items.append(mav.MAVLink_mission_item_int_message(tgt[0], tgt[1], 4, mav.MAV_FRAME_MISSION,
                                                          mav.MAV_CMD_DO_JUMP, 0, 1, 0.0, 50.0, 0.0, 0.0, 0, 0, 0.0,
                                                          mav.MAV_MISSION_TYPE_MISSION))
        ack, _req = mc.upload(c.send, c.recv, items, mav.MAV_MISSION_TYPE_MISSION, tgt)
        assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED
        assert c.vehicle_time_s < t_pay / 2  # the mission flies well before the payload comes
        c.command(mav.MAV_CMD_MISSION_START, 0.0, 0.0)
        c.wait_mode("AUTO.MISSION")
        r.fly_until(lambda: c.vehicle_time_s >= t_pay + 15.0, t_pay + 20.0, "t_pay + 15 s")
        masses = r.true_mass()
        before = [m for t, m in masses if t < t_pay - 0.5]
        after = [m for t, m in masses if t > t_pay + 0.5]
        assert before and after and after[-1] == pytest.approx(1.25 * before[-1]), (before[-1:], after[-1:])
        m_hat = [m for t, m in r.m_hat if t >= t_pay + 14.5]
        assert m_hat, r.m_hat[-3:]
        err = abs(m_hat[-1] - after[-1]) / after[-1]
        before_hat = [m for t, m in r.m_hat if t_pay - 1.0 <= t < t_pay]
        outside = [t for t, m in r.m_hat if t > t_pay and abs(m - after[-1]) / after[-1] >= 0.01]
        print(f"payload: m_true {before[-1]:.3f} -> {after[-1]:.3f} kg; m_hat {before_hat[-1]:.3f} kg before, "
              f"{m_hat[-1]:.4f} kg at t = {t_pay + 15:.0f} s ({100 * err:.2f} %); within 1 % from "
              f"{(outside[-1] if outside else t_pay) - t_pay:.2f} s after the change on")
        assert err < 0.01, (m_hat[-1], after[-1])
        reached = [t for t, kind, _q, _s in c.events if kind == "MISSION_ITEM_REACHED"]
        assert any(t < t_pay for t in reached) and any(t > t_pay + 10.0 for t in reached)
        assert c.mode == "AUTO.MISSION" and not any("Failsafe" in t for t in c.statustext), c.statustext[-5:]
    finally:
        r.close()
