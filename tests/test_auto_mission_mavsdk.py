"""Issue 19 with MAVSDK's own calls (its default configuration, as tests/test_mavsdk.py starts it): a mission flown
with `mission.upload_mission` + `start_mission` until `mission_progress` reaches the end and
`is_mission_finished()` is true, then `action.goto_location` to a global point computed from the home the fcu
reports (`telemetry.home()`), reached within 0.5 m and held, judged from the plant's truth (Zenoh plant/truth).

configs/scenarios/default.toml, lockstep as fast as the daemons go. MAVSDK's start_mission is DO_SET_MODE
AUTO.MISSION (MissionImpl::start_mission_async); its goto_location switches to Hold first, then sends
MAV_CMD_DO_REPOSITION as COMMAND_INT, MAV_FRAME_GLOBAL_INT, AMSL altitude, yaw in rad, param2 = CHANGE_MODE
(ActionImpl::goto_location_async). It reports the mission finished from MISSION_CURRENT's mission_state COMPLETE
(or, without it, from the last MISSION_ITEM_REACHED; MissionImpl::is_mission_finished_locked).
Positions: degrees; altitudes m; NED m.
"""
import asyncio
import math
import os

import pytest

from daemons import ROOT, Daemons
from fcu.commander.map_projection import global_to_ned, ned_to_global
from geoadapt.telemetry.publisher import TelemetrySubscriber
from geoadapt.telemetry.session import open_session, tool_config
from geoadapt.telemetry.types import TOPIC_TYPES
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import FlightMode
from test_mavsdk import Vehicle, run_with

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
ORIGIN = (47.397742, 8.545594, 488.0)  # fcu.geodetic_origin of default.toml
WPS = [(4.0, 0.0, 3.0), (4.0, 4.0, 4.0), (0.0, 4.0, 3.0), (0.0, 0.0, 3.0)]  # north, east, up (m)
RADIUS = 0.5


def _item(n, e, up):
    lat, lon, _ = ned_to_global(ORIGIN, n, e, 0.0)
    nan = math.nan
    return MissionItem(lat, lon, up, 5.0, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan, RADIUS, nan,
                       nan, MissionItem.VehicleAction.NONE)


def test_mavsdk_flies_a_mission_to_the_end_then_goto_location_reaches_a_global_point():
    with Daemons(config=DEFAULT, overrides=["plant.speed_factor=0"]) as d:
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        try:
            truth_sub = TelemetrySubscriber(session, f"geoadapt/{d.instance}/plant/truth")
            dec = TOPIC_TYPES["plant/truth"].decode
            track = []

            def truth():
                new = [(m["timestamp"] * 1e-6, tuple(m["position"])) for m in
                       (dec(p) for _k, p, _rx in truth_sub.drain())]
                track.extend(new)
                return new

            async def scenario(v: Vehicle):
                mission = MissionAsync(v.system)
                v.plugins.append(mission)
                progress = []

                async def watch():
                    async for p in mission.subscribe_mission_progress():
                        progress.append((p.current, p.total))

                watcher = asyncio.create_task(watch())
                try:
                    await v.wait_healthy()
                    await v.par.set_param_float("COM_DISARM_LAND", -1.0)
                    await mission.upload_mission(MissionPlan([_item(*w) for w in WPS]))
                    await v.act.arm()
                    await mission.start_mission()
                    await v.wait_mode(FlightMode.MISSION)
                    truth()
                    end = asyncio.get_running_loop().time() + 60.0
                    while not await mission.is_mission_finished():
                        assert asyncio.get_running_loop().time() < end, (progress, v.texts[-5:])
                        truth()
                        await asyncio.sleep(0.05)
                    truth()
                    assert progress and progress[-1] == (len(WPS), len(WPS)), progress
                    currents = [c for c, _t in progress]
                    assert currents == sorted(currents), progress
                    for seq, (n, e, up) in enumerate(WPS):  # the plant's truth went through each radius
                        best = min(math.hypot(p[0] - n, p[1] - e) for _t, p in track if abs(-p[2] - up) <= 0.8)
                        assert best <= RADIUS, (seq, best)
                        print(f"waypoint {seq}: closest horizontal approach {best:.3f} m (plant truth)")

                    # goto: a point 5 m from home horizontally (4 N, 3 W), 5 m above it, AMSL from the home MAVSDK got from the fcu
                    home = await v.tel.home()
                    lat, lon, _ = ned_to_global((home.latitude_deg, home.longitude_deg, home.absolute_altitude_m),
                                                4.0, -3.0, 0.0)
                    alt = home.absolute_altitude_m + 5.0
                    target = global_to_ned(ORIGIN, lat, lon, alt)
                    await v.act.goto_location(lat, lon, alt, 0.0)
                    await v.wait_mode(FlightMode.HOLD)
                    end = asyncio.get_running_loop().time() + 60.0
                    while not (track and math.dist(track[-1][1], target) < 0.5):
                        assert asyncio.get_running_loop().time() < end, (track[-1:], target, v.texts[-5:])
                        truth()
                        await asyncio.sleep(0.05)
                    t_in = track[-1][0]
                    while track[-1][0] < t_in + 4.0:
                        truth()
                        await asyncio.sleep(0.05)
                    err = max(math.dist(p, target) for t, p in track if t >= t_in)  # from the first entry on
                    settled = max(math.dist(p, target) for t, p in track if t >= t_in + 2.0)
                    assert err < 0.5 and await v.tel.flight_mode() == FlightMode.HOLD, err
                    print(f"mission progress {progress}; goto: within {err:.3f} m of {target} for 4 s after "
                          f"entering 0.5 m, {settled:.4f} m over the last 2 s")
                    assert not any("Failsafe" in t for _k, t in v.texts), v.texts
                finally:
                    watcher.cancel()
                    try:
                        await watcher
                    except (asyncio.CancelledError, Exception):
                        pass

            run_with(d, scenario, timeout_s=150.0)
        finally:
            session.close()
