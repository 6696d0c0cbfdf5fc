"""AUTO.MISSION and DO_REPOSITION through the commander (fcu/commander/auto_mission.py, goto.py), in process: the
real Commander with the fcu's parameter table, a PlanStore holding an uploaded mission, plant/core and the adaptive
controller closed loop (tests/inprocess.py, configs/scenarios/default.toml: the vehicle stands on the ground).
Judged from the plant's truth. The same claims through the real daemons: tests/test_auto_mission_daemons.py.
"""
import math

import pytest

from fcu.commander import Commander, build_param_store
from fcu.commander import mission_items as mi
from fcu.commander.geofence import Geofence
from fcu.commander.map_projection import ned_to_global
from fcu.commander.mission_protocol import STATE_ACTIVE, STATE_COMPLETE, PlanStore
from fcu.commander.modes import MAIN_AUTO, SUB_LOITER, SUB_MISSION, NavState
from fcu.commander.topics import (CMD_DO_REPOSITION, CMD_DO_SET_MODE, CMD_MISSION_START, RESULT_ACCEPTED,
                                  RESULT_DENIED, RESULT_TEMPORARILY_REJECTED, VehicleCommand)
from inprocess import Loop

ORIGIN = (47.397742, 8.545594, 488.0)
NAN = math.nan
FRAME_REL_INT = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WPS = [(4.0, 0.0, 3.0), (4.0, 4.0, 4.0), (0.0, 4.0, 4.0), (-2.0, 2.0, 3.0), (0.0, 0.0, 3.0)]  # north, east, up (m)


def stored(points, radius=0.5):
    out = []
    for seq, (n, e, up) in enumerate(points):
        lat, lon, _ = ned_to_global(ORIGIN, n, e, 0.0)
        item = mi.MissionItem(seq, FRAME_REL_INT, mi.NAV_WAYPOINT, int(seq == 0), 1, 0.0, radius, 0.0, NAN,
                              int(round(lat * 1e7)), int(round(lon * 1e7)), up, mi.TYPE_MISSION, True, 1, 1)
        result, s = mi.parse_item(item)
        assert result == mi.ACCEPTED
        out.append(s)
    return out


class Rig:
    def __init__(self):
        self.loop = Loop()
        self.params = build_param_store(self.loop.cfg, sysid=1)
        self.params.set_value("COM_DISARM_LAND", -1.0)
        self.cmdr = Commander(self.params, origin_alt_m=ORIGIN[2])
        self.store = PlanStore()
        self.cmdr.attach_missions(self.store, ORIGIN)
        self.texts = []
        self.track = []  # (t, truth position)
        self.state()

    def state(self):
        s = self.loop.plant.measured_state()
        self.cmdr.on_state(self.loop.t, s.position, s.velocity, s.attitude, s.body_rates)

    def command(self, cmd, *p, frame=0):
        res = self.cmdr.handle_command(self.loop.t, VehicleCommand.of(cmd, p, frame=frame))
        self.texts += [t for _s, t in self.cmdr.drain_statustext()]
        return res

    def fly(self, seconds, until=None):
        loop = self.loop
        for _ in range(int(round(seconds / loop.dt))):
            self.state()
            last_f = loop.last.tracking.f if loop.last is not None else None
            tick = self.cmdr.tick(loop.t, last_f, loop.ctrl.law.m_hat * loop.ctrl.g)
            self.texts += [t for _s, t in tick.statustexts]
            if tick.armed:
                loop.step(tick.sample, tick.adapt_allowed)
            else:
                loop.plant.step((0.0,) * 4, loop.dt)
                loop.t = round(loop.t + loop.dt, 9)
            self.track.append((loop.t, tuple(loop.truth.position)))
            if until is not None and until():
                return True
        return False


def test_mission_start_without_a_mission_is_denied_with_px4s_text_and_nothing_arms():
    r = Rig()
    res = r.command(CMD_MISSION_START, 0.0, 0.0)
    assert res.result == RESULT_DENIED and "Mission start denied! No valid mission" in r.texts
    assert not r.cmdr.armed and r.cmdr.nav_state == NavState.AUTO_LOITER
    r.store.replace(mi.TYPE_MISSION, stored(WPS), 1)
    assert r.command(CMD_MISSION_START, 7.0, 0.0).result == RESULT_DENIED  # p1 not an item (PX4: DENIED)
    assert r.command(CMD_MISSION_START, NAN, 0.0).result == RESULT_DENIED
    assert not r.cmdr.armed


def test_armed_in_hold_mission_mode_without_a_mission_is_refused():
    r = Rig()
    assert r.command(400, 1.0).result == RESULT_ACCEPTED
    res = r.command(CMD_DO_SET_MODE, 1.0, MAIN_AUTO, SUB_MISSION)
    assert res.result == RESULT_TEMPORARILY_REJECTED and "Mission" in res.text
    assert r.cmdr.nav_state == NavState.AUTO_LOITER


def test_five_waypoints_from_the_ground_with_a_pause_each_reached_and_reported_then_loiter():
    """One flight for the mission's life: MISSION_START from the ground; after item 1, Hold pauses it and Mission
    resumes at item 2; a DO_REPOSITION without the mode flag during the mission is ignored (PX4's Loiter is not
    running); at the end it loiters at the last item, in Mission; a DO_REPOSITION with the flag then goes to Hold
    and flies there. Judged from the plant's truth."""
    r = Rig()
    r.store.replace(mi.TYPE_MISSION, stored(WPS), 1)
    assert r.command(CMD_MISSION_START, 0.0, 0.0).result == RESULT_ACCEPTED
    assert r.cmdr.armed and r.cmdr.nav_state == NavState.AUTO_MISSION
    assert r.store.mission_current().mission_state != STATE_COMPLETE
    assert r.fly(30.0, until=lambda: 1 in r.store.reached_log)
    assert r.command(CMD_DO_SET_MODE, 1.0, MAIN_AUTO, SUB_LOITER).result == RESULT_ACCEPTED
    assert not r.store.progress.active and r.store.progress.paused
    r.fly(0.5)
    assert r.command(CMD_DO_SET_MODE, 1.0, MAIN_AUTO, SUB_MISSION).result == RESULT_ACCEPTED
    assert r.store.mission_current().mission_state == STATE_ACTIVE and r.store.current_seq == 2
    target = (-3.0, -3.0, -4.0)
    lat, lon, alt = ned_to_global(ORIGIN, *target)
    res = r.command(CMD_DO_REPOSITION, -1.0, 0.0, 0.0, NAN, lat, lon, alt)  # no CHANGE_MODE
    assert res.result == RESULT_ACCEPTED and r.cmdr.nav_state == NavState.AUTO_MISSION
    done = r.fly(60.0, until=lambda: r.store.progress.finished)
    assert done, (r.store.reached_log, r.texts)
    assert r.store.reached_log == [0, 1, 2, 3, 4]
    assert r.store.mission_current().mission_state == STATE_COMPLETE
    assert "Mission finished, loitering" in r.texts
    for seq, (n, e, up) in enumerate(WPS):  # plant truth: within the 0.5 m radius, and NAV_MC_ALT_RAD vertically
        d = min(math.hypot(p[0] - n, p[1] - e) + 100.0 * (abs(-p[2] - up) > 0.8) for _t, p in r.track)
        assert d <= 0.5, (seq, d)
    r.fly(1.5)  # holds at the last item, still in AUTO.MISSION
    last = r.track[-1][1]
    assert r.cmdr.nav_state == NavState.AUTO_MISSION and math.dist(last, (0.0, 0.0, -3.0)) < 0.2
    assert not r.cmdr.failsafe.active
    res = r.command(CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, lat, lon, alt)  # with it: Hold, and there
    assert res.result == RESULT_ACCEPTED and r.cmdr.nav_state == NavState.AUTO_LOITER
    r.fly(6.0)
    assert math.dist(r.track[-1][1], target) < 0.05


def test_reposition_in_hold_flies_there_and_holds_and_bad_points_are_denied():
    r = Rig()
    r.command(400, 1.0)
    r.command(22, NAN, NAN, NAN, NAN, NAN, NAN, ORIGIN[2] + 3.0)  # takeoff to 3 m
    r.fly(8.0)
    here = r.track[-1][1]
    for p5, p6 in ((math.inf, ORIGIN[1]), (ORIGIN[0], -math.inf), (NAN, ORIGIN[1]), (95.0, ORIGIN[1])):
        res = r.command(CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, p5, p6, ORIGIN[2] + 5.0)
        assert res.result == RESULT_DENIED and res.text, (p5, p6)
    r.fly(2.0)
    assert math.dist(r.track[-1][1], here) < 0.1  # nothing moved
    target = (6.0, -3.0, -5.0)
    lat, lon, alt = ned_to_global(ORIGIN, *target)
    res = r.command(CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, lat, lon, alt)
    assert res.result == RESULT_ACCEPTED and r.cmdr.nav_state == NavState.AUTO_LOITER
    r.fly(10.0)
    tail = [p for t, p in r.track if t > r.loop.t - 2.0]
    assert max(math.dist(p, target) for p in tail) < 0.5
    # all NaN: stop where braking stops, at the current altitude (PX4's pause)
    assert r.command(CMD_DO_REPOSITION, -1.0, 1.0, 0.0, NAN, NAN, NAN, NAN).result == RESULT_ACCEPTED
    r.fly(2.0)
    assert math.dist(r.track[-1][1], target) < 0.2


def test_a_mission_with_a_waypoint_outside_the_fence_is_refused_with_the_reason():
    r = Rig()
    r.cmdr.geofence = r.cmdr._fence_box = Geofence.checked(True, (-10.0, -10.0, -20.0), (10.0, 10.0, 0.5), 20.0)
    r.store.replace(mi.TYPE_MISSION, stored(WPS[:2] + [(30.0, 0.0, 3.0)]), 1)
    res = r.command(CMD_MISSION_START, 0.0, 0.0)
    assert res.result == RESULT_DENIED and not r.cmdr.armed
    assert "Geofence violation for waypoint 2" in r.texts and "Mission start denied! No valid mission" in r.texts
    r.command(400, 1.0)
    res = r.command(CMD_DO_SET_MODE, 1.0, MAIN_AUTO, SUB_MISSION)
    assert res.result == RESULT_TEMPORARILY_REJECTED and r.cmdr.nav_state == NavState.AUTO_LOITER


def _item(seq, cmd, n=NAN, e=NAN, frame=FRAME_REL_INT):
    lat, lon = (0, 0) if n != n else (int(round(c * 1e7)) for c in ned_to_global(ORIGIN, n, e, 0.0)[:2])
    result, s = mi.parse_item(mi.MissionItem(seq, frame, cmd, 0, 1, 0.0, 0.0, 0.0, NAN, lat, lon, 0.0,
                                             mi.TYPE_MISSION, True, 1, 1))
    assert result == mi.ACCEPTED
    return s


@pytest.mark.parametrize("end", ["land", "return"])
def test_a_mission_ending_with_land_or_return_lands_there_disarms_and_keeps_the_mass_estimate(end):
    """The mission's land phase is detected as AUTO.LAND's (landed.py): without that the descent into the ground
    was read by the adaptive law as a light vehicle (m̂ fell from 4.0 to 3.14 kg before touch-down was seen)."""
    r = Rig()
    r.params.set_value("COM_DISARM_LAND", 1.0)
    r.params.set_value("RTL_RETURN_ALT", 6.0)
    r.params.set_value("RTL_DESCEND_ALT", 3.0)
    last = _item(1, mi.NAV_LAND, 0.0, 4.0) if end == "land" else _item(1, mi.NAV_RETURN_TO_LAUNCH, frame=2)
    r.store.replace(mi.TYPE_MISSION, stored([(3.0, 3.0, 3.0)]) + [last], 1)
    assert r.command(CMD_MISSION_START, 0.0, 0.0).result == RESULT_ACCEPTED
    assert r.fly(60.0, until=lambda: not r.cmdr.armed), r.texts
    x = r.track[-1][1]
    where = (0.0, 4.0) if end == "land" else (0.0, 0.0)  # the land point, or home
    assert math.hypot(x[0] - where[0], x[1] - where[1]) < 0.2 and abs(x[2]) < 0.05, x
    assert r.store.reached_log == [0, 1] and r.store.progress.finished
    assert "Mission finished, landed" in r.texts and "Disarmed by landing" in r.texts
    assert abs(r.loop.ctrl.law.m_hat - r.loop.plant.params.mass) / r.loop.plant.params.mass < 0.01
