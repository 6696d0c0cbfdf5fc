"""Issue 19 phase 2 on the real daemons: the MAVLink mission protocol over both GCS-facing links (pymavlink), and an
uploaded fence that the commander then enforces.

configs/scenarios/default.toml (box ±50 m, 30 m ceiling), lockstep as fast as the daemons go. Two clients: one on
the offboard-API link (udpin 14540+N), one on the GCS link (the free port the harness gives the fcu instead of
14550). The client side of the protocol is tests/mission_client.py, written from the MAVLink description. The
fcu's answers are read from MAVLink only (MISSION_*, STATUSTEXT, COMMAND_ACK). The daemons are started once for
the module; each test removes what it uploaded.
"""
import collections
import json
import os
import time

import pytest
from pymavlink.dialects.v20 import common as mav

import mission_client as mc
from daemons import ROOT, Daemons
from fcu.daemon import mission_link
from gcs_tools.flying.offboard_client import CommandError, OffboardClient, offboard_url
from gcs_tools.flying.plan_files import parse_plan
from test_plan_files import PLAN

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
ORIGIN = (47.397742, 8.545594, 488.0)  # fcu.geodetic_origin of default.toml
MISSION, FENCE, RALLY = mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY


class Client(OffboardClient):
    """An OffboardClient that also keeps the vehicle's mission messages for mission_client's recv."""

    def __init__(self, url):
        super().__init__(url)
        self.inbox = collections.deque()
        self.observers.append(self._keep)

    def _keep(self, m):
        if m.get_type().startswith("MISSION_"):
            self.inbox.append(m)

    def send(self, m):
        # A GCS reads its link all the time; this client reads only while it waits. What queued up meanwhile is
        # read first: the fcu streams at vehicle time (several times real time in lockstep), and a reply arriving
        # at a socket buffer still full of stream messages is dropped by the kernel.
        self.drain()
        self.conn.mav.send(m)

    def drain(self):
        while (m := self.conn.recv_match(blocking=False)) is not None:
            self._handle(m)

    def recv(self, timeout_s):
        end = time.monotonic() + timeout_s
        while not self.inbox and time.monotonic() < end:
            self.pump(0.01)
        return self.inbox.popleft() if self.inbox else None

    def seen(self, kind):
        return [m for m in self.inbox if m.get_type() == kind]


@pytest.fixture(scope="module")
def rig():
    d = Daemons(config=DEFAULT, overrides=["plant.speed_factor=0"])
    off = gcs = None
    try:
        off = Client(offboard_url(d.instance))
        gcs = Client(f"udpin:127.0.0.1:{d.gcs_port}")
        off.wait_vehicle(30)
        gcs.wait_vehicle(30)
        off.wait_vehicle_time(0.3)
        yield d, off, gcs
    finally:
        for c in (off, gcs):
            if c is not None:
                c.close()
        d.stop()


def _target(d):
    return (1 + d.instance, 1)


def _waypoints(target, n=5):
    """n waypoints 10 m apart going north, 10 m above home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)."""
    return [mc.item(i, mav.MAV_CMD_NAV_WAYPOINT, ORIGIN[0] + 9e-5 * i, ORIGIN[1], 10.0, p2=1.0, target=target,
                    current=int(i == 0)) for i in range(n)]


def test_a_mission_uploaded_on_the_gcs_link_downloads_on_the_offboard_link_and_clears(rig):
    d, off, gcs = rig
    tgt = _target(d)
    wps = _waypoints(tgt)
    ack, requested = mc.upload(gcs.send, gcs.recv, wps, MISSION, tgt)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED, d.log("fcu")[-2000:]
    assert requested == [0, 1, 2, 3, 4]
    off.inbox.clear()
    got = mc.download(off.send, off.recv, MISSION, tgt)
    assert got is not None and len(got) == 5
    assert [m.command for m in got] == [mav.MAV_CMD_NAV_WAYPOINT] * 5
    assert all(mc.same_position(a, b) for a, b in zip(got, wps))
    assert [m.param2 for m in got] == [1.0] * 5  # the acceptance radius is kept
    # MISSION_CURRENT (1 Hz) now says there are 5 items, on both links
    for c in (off, gcs):
        c.inbox.clear()
        end = time.monotonic() + 5.0
        while not any(m.total == 5 for m in c.seen("MISSION_CURRENT")) and time.monotonic() < end:
            c.pump(0.05)
        assert any(m.total == 5 for m in c.seen("MISSION_CURRENT"))
    ack = mc.clear(off.send, off.recv, MISSION, tgt)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED
    assert mc.download(gcs.send, gcs.recv, MISSION, tgt) == []


def test_a_rally_point_uploads_downloads_and_clears(rig):
    d, off, _gcs = rig
    tgt = _target(d)
    rally = [mc.item(0, mav.MAV_CMD_NAV_RALLY_POINT, ORIGIN[0] + 2e-4, ORIGIN[1] - 1e-4, 15.0, mission_type=RALLY,
                     target=tgt)]
    ack, requested = mc.upload(off.send, off.recv, rally, RALLY, tgt)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and requested == [0]
    got = mc.download(off.send, off.recv, RALLY, tgt)
    assert got is not None and len(got) == 1 and got[0].command == mav.MAV_CMD_NAV_RALLY_POINT
    assert mc.same_position(got[0], rally[0])
    assert mc.download(off.send, off.recv, MISSION, tgt) == []  # the other plans are untouched
    assert mc.clear(off.send, off.recv, RALLY, tgt).type == mav.MAV_MISSION_ACCEPTED
    assert mc.download(off.send, off.recv, RALLY, tgt) == []


def _geofence_texts(c):
    return [t for t in c.statustext if t.startswith("Geofence")]


def test_an_uploaded_fence_polygon_refuses_a_setpoint_outside_it(rig):
    d, off, _gcs = rig
    tgt = _target(d)
    outside = (30.0, 0.0, -10.0)  # inside the configured box (±50 m), outside the 40 m square uploaded below
    off.start_stream(lambda t: {"position": outside, "yaw": 0.0}, rate_hz=20.0)
    try:
        t0 = off.vehicle_time_s
        off.wait_vehicle_time(t0 + 1.0)
        assert _geofence_texts(off) == []  # before the upload the setpoint is accepted
        square = [(20.0, 20.0), (20.0, -20.0), (-20.0, -20.0), (-20.0, 20.0)]
        ack, requested = mc.upload(off.send, off.recv, mc.polygon_items(ORIGIN, square, target=tgt), FENCE, tgt)
        assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and requested == [0, 1, 2, 3]
        end = time.monotonic() + 10.0
        while not _geofence_texts(off) and time.monotonic() < end:
            off.pump(0.05)
        # STATUSTEXT chunks of 50 bytes: the text starts with the reason and names the shape
        assert any("outside the inclusion polygon 1" in t or t.startswith("Geofence: setpoint outside the inclu")
                   for t in _geofence_texts(off)), off.statustext[-10:]
        # a refused setpoint is no offboard signal: once the last accepted one is older than COM_OF_LOSS_T (1 s),
        # arming in Offboard is denied
        off.wait_vehicle_time(off.vehicle_time_s + 1.5)
        off.set_mode("OFFBOARD")
        with pytest.raises(CommandError) as denied:
            off.arm()
        assert denied.value.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
        # the fence downloads as uploaded
        got = mc.download(off.send, off.recv, FENCE, tgt)
        assert got is not None and [m.command for m in got] == [mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
        assert [m.param1 for m in got] == [4.0] * 4
        # inside the square, the same stream is accepted again: arming in Offboard passes
        off.start_stream(lambda t: {"position": (5.0, 5.0, -10.0), "yaw": 0.0}, rate_hz=20.0)
        off.wait_vehicle_time(off.vehicle_time_s + 0.5)
        off.arm()
        off.disarm(force=True)
    finally:
        off.stop_stream()
        mc.clear(off.send, off.recv, FENCE, tgt)


def test_a_qgroundcontrol_plan_file_uploads_its_mission_fence_and_rally_and_the_fence_holds(rig):
    """A QGroundControl .plan (gcs_tools/flying/plan_files.py; tests/test_plan_files.py's PLAN: takeoff,
    waypoints, DO_JUMP, RTL; an inclusion polygon around home and an exclusion circle 10 m across, 51 m north
    and 46 m east; a rally point) through the real fcu: each plan uploads and downloads whole, a setpoint in
    the circle is then refused, and MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL empties all three."""
    d, off, _gcs = rig
    tgt = _target(d)
    pf = parse_plan(json.dumps(PLAN))
    for items, mtype in ((pf.mission, MISSION), (pf.fence, FENCE), (pf.rally, RALLY)):
        msgs = [mission_link.encode(off.conn.mav, it._replace(target_system=tgt[0], target_component=tgt[1]))
                for it in items]
        ack, requested = mc.upload(off.send, off.recv, msgs, mtype, tgt)
        assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and requested == list(range(len(items)))
        got = mc.download(off.send, off.recv, mtype, tgt)
        assert got is not None and [m.command for m in got] == [it.command for it in items]
    n_texts = len(off.statustext)
    off.start_stream(lambda t: {"position": (45.0, 46.0, -10.0), "yaw": 0.0}, rate_hz=20.0)
    try:
        end = time.monotonic() + 10.0
        while not any("inside the exclusion circle 2" in t for t in off.statustext[n_texts:]) \
                and time.monotonic() < end:
            off.pump(0.05)
        assert any("inside the exclusion circle 2" in t for t in off.statustext[n_texts:]), off.statustext[-5:]
    finally:
        off.stop_stream()
    ack = mc.clear(off.send, off.recv, mav.MAV_MISSION_TYPE_ALL, tgt)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED
    for mtype in (MISSION, FENCE, RALLY):
        assert mc.download(off.send, off.recv, mtype, tgt) == []


def test_without_a_plant_an_upload_still_completes_and_a_lost_request_is_sent_again():
    """The protocol's timers run on the fcu's wall clock: with no plant (vehicle time stands at 0) an upload
    completes, and a MISSION_REQUEST_INT the client ignores is sent again (PX4: every 250 ms)."""
    with Daemons(config=DEFAULT, start_plant=False) as d:
        c = Client(offboard_url(d.instance))
        try:
            c.wait_vehicle(30)
            tgt = _target(d)
            wps = _waypoints(tgt, n=2)
            c.send(mav.MAVLink_mission_count_message(tgt[0], tgt[1], 2, MISSION))
            first = mc.wait_for(c.recv, ("MISSION_REQUEST_INT",), 5.0)
            assert first is not None and first.seq == 0
            again = mc.wait_for(c.recv, ("MISSION_REQUEST_INT",), 5.0)  # we did not answer: asked again
            assert again is not None and again.seq == 0
            c.inbox.clear()
            ack, requested = mc.upload(c.send, c.recv, wps, MISSION, tgt)  # a new MISSION_COUNT while the first
            # upload waits for item 0: the vehicle takes it as a lost request and asks for item 0 again (PX4)
            assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED and requested[-1] == 1
            got = mc.download(c.send, c.recv, MISSION, tgt)
            assert got is not None and all(mc.same_position(a, b) for a, b in zip(got, wps)) and len(got) == 2
        finally:
            c.close()
