"""AUTO.MISSION as the commander runs it: the uploaded mission (a PlanStore, mission_protocol.py) flown by the
navigator (navigator.py), its progress reported back to the store for MISSION_CURRENT / MISSION_ITEM_REACHED. Pure.

The commander keeps one `MissionMode` (Commander.attach_missions) and calls it with small hooks: `missing` for
the mode and arming checks, `enter` when AUTO.MISSION becomes active while armed, `tick` every control step in it,
`leave` on any other mode, `start_command` for MAV_CMD_MISSION_START. The store is the one the mission protocol
writes (fcu/daemon/mission_manager.py): an upload, a clear or a MISSION_SET_CURRENT is seen here through its
revisions.

PX4 behaviour reproduced (src/modules/commander/Commander.cpp VEHICLE_CMD_MISSION_START, navigator/mission_base.cpp,
mavlink/mavlink_mission.cpp):
- No valid mission (none uploaded, or its waypoints fail the feasibility check: navigator.feasibility) is PX4's
  failsafe flag `auto_mission_missing`: AUTO.MISSION cannot run while armed ("Switching to Mission is currently
  not available", and modeCheck.cpp's "No valid mission"), arming in it is refused, and MISSION_START is DENIED with "Mission start denied! No valid
  mission" (PX4's text).
- MISSION_START (300): p1 the first item (−1 or NaN-free values in [−1, count) only; else DENIED, as PX4), then
  AUTO.MISSION and arm (PX4 arms on mission start); refused → TEMPORARILY_REJECTED. p1 ≥ 0 makes that item the
  current one (PX4's navigator, VEHICLE_CMD_MISSION_START).
- Entering resumes at the store's current item (PX4 keeps current_seq across mode changes); the navigator is
  rebuilt when the mission plan changed. Leaving reports the mission paused (MISSION_CURRENT mission_state).
- A MISSION_SET_CURRENT during the mission continues at that item from where the reference is.
- The end: "Mission finished, loitering" and the vehicle holds at the last item, still in AUTO.MISSION
  (mission_base.cpp advance_mission); MISSION_CURRENT then says COMPLETE.

Frames: local NED about the fcu's geodetic origin (mission_plan.py), SI units, vehicle time in s.
"""
from __future__ import annotations

import math

from . import mission_items as mi
from .mission_params import NavigatorParams
from .mission_plan import mission_to_local, rally_from_items
from .navigator import MissionNavigator, Vehicle, feasibility

NO_MISSION = "No valid mission"  # PX4 HealthAndArmingChecks/checks/modeCheck.cpp, check_modes_mission
START_DENIED_NO_MISSION = "Mission start denied! No valid mission"  # PX4 Commander.cpp


class MissionMode:
    """The commander's AUTO.MISSION (module docstring). store: the mission protocol's PlanStore; origin: the local
    frame's (lat0, lon0, alt0 AMSL)."""

    def __init__(self, store, origin):
        self.store = store
        self.origin = tuple(float(c) for c in origin)
        self.nav: MissionNavigator | None = None
        self.active = False
        self._plan_key = None  # (mission revision, home z) the navigator was built for
        self._current_rev = store.current_revision

    # ------------------------------------------------------------------ checks
    def items(self, home_z: float) -> tuple:
        return mission_to_local(self.store.items(mi.TYPE_MISSION), self.origin, home_z)

    def missing(self, home_z: float, fence=None) -> str | None:
        """Why the mission cannot be flown (PX4's auto_mission_missing), or None."""
        items = self.items(home_z)
        reasons = feasibility(items, fence)
        if reasons:
            return NO_MISSION if not items else reasons[0]
        return None

    def first_item_ok(self, p1) -> bool:
        """MISSION_START p1: finite and in [−1, count) (PX4)."""
        try:
            p1 = float(p1)
        except (TypeError, ValueError):
            return False
        return math.isfinite(p1) and -1.0 <= p1 < self.store.count(mi.TYPE_MISSION)

    def set_first_item(self, p1) -> None:
        """MISSION_START's p1 ≥ 0: the current item (PX4's navigator)."""
        seq = int(p1)
        if seq >= 0:
            self.store.set_current(seq)

    # ------------------------------------------------------------------ flight
    def enter(self, now, ref, vehicle: Vehicle, params: NavigatorParams, home, ceiling_z=-math.inf):
        """AUTO.MISSION became active while armed: (reference, statustexts)."""
        home = tuple(float(c) for c in home)
        key = (self.store.revision[mi.TYPE_MISSION], home[2])
        if self.nav is None or key != self._plan_key:
            rally = rally_from_items(self.store.items(mi.TYPE_RALLY), self.origin, home[2])
            self.nav = MissionNavigator(self.items(home[2]), params, home, rally, ceiling_z)
            self._plan_key = key
        else:
            self.nav.p = params
        self._current_rev = self.store.current_revision
        self.active = True
        out = self.nav.start(now, ref, vehicle, self.store.current_seq)
        self._report(out)
        return out.reference, out.statustexts

    def tick(self, now, vehicle: Vehicle):
        """One control step in AUTO.MISSION: (reference, statustexts)."""
        nav = self.nav
        if self.store.current_revision != self._current_rev:  # MISSION_SET_CURRENT from a client
            self._current_rev = self.store.current_revision
            nav.set_current(now, vehicle, self.store.current_seq)
        out = nav.tick(now, vehicle)
        self._report(out)
        return out.reference, out.statustexts

    def leave(self) -> None:
        """Another mode took over: the mission is paused (it resumes at its current item)."""
        if self.active:
            self.active = False
            self.store.report(active=False, paused=not (self.nav is not None and self.nav.finished))

    def _report(self, out) -> None:
        seq = out.current_seq
        self.store.report(seq if seq != self.store.current_seq else None, list(out.reached) or None,
                          out.finished, active=True, paused=False)
        self._current_rev = self.store.current_revision
