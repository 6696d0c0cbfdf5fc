"""AUTO.MISSION: fly the uploaded mission, item by item, as PX4's navigator does for a multicopter. Pure.

Input: the mission as `mission_plan.NavItem`s (local NED), `mission_params.NavigatorParams`, the home position
(NED) and rally points; each control step `tick(now, vehicle)` with the vehicle's state (the commander's view:
position, velocity, heading, landed). Output (`NavOutput`): the reference to fly (continuous up to snap across
every item: leg.py), the current item, the items completed this step (→ MISSION_ITEM_REACHED; the daemon reports
them to the PlanStore), whether the mission is finished, and STATUSTEXTs.

Items (PX4 navigator mission.cpp / mission_block.cpp; where this differs, it says so):

- NAV_WAYPOINT, LOITER_TIME, LOITER_UNLIM, LOITER_TO_ALT (flown as a waypoint): fly to the point (leg.py), heading
  p4 if given (else keep). Reached (MissionBlock::is_mission_item_reached, multicopter) when the *vehicle* is
  within the acceptance radius horizontally (the item's p2 if > 0, else NAV_ACC_RAD) and within NAV_MC_ALT_RAD
  vertically; then the heading within MIS_YAW_ERR if the item has one; then the hold time (p1, counted from
  reaching) elapses. LOITER_UNLIM never completes. The next item starts at once, from wherever the reference
  is (the corner is cut inside the acceptance radius, as PX4's multicopter does). Differs: PX4's MIS_YAWMODE can
  turn the nose to the next waypoint; here a waypoint without p4 keeps the heading.
- Landed when a position item starts: a vertical climb comes first to max(the item's altitude, MIS_TAKEOFF_ALT
  above the ground) (Mission::do_need_vertical_takeoff, calculate_takeoff_altitude).
- NAV_TAKEOFF (and VTOL_TAKEOFF): vertical climb to max(item altitude, MIS_TAKEOFF_ALT above the ground when
  landed, above home in the air) at MPC_TKO_SPEED; reached on altitude alone (within NAV_MC_ALT_RAD, halved for
  takeoffs lower than it). Already higher: reached at once. Differs: the item's lat/lon are not flown to (the
  takeoff is vertical, as the commander's NAV_TAKEOFF).
- NAV_LAND (and VTOL_LAND): fly over the item's point at the current altitude, then descend at MPC_LAND_SPEED
  until the land detector says landed (the commander then disarms after COM_DISARM_LAND). Differs: PX4 descends
  faster above MPC_LAND_ALT1; here at MPC_LAND_SPEED all the way.
- NAV_RETURN_TO_LAUNCH: PX4's Return (RTL_TYPE 0) in short: the return point is the closest of home and the rally
  points; climb to RTL_RETURN_ALT above home unless within RTL_MIN_DIST of the return point or already higher
  (never above the fence ceiling `ceiling_z`); fly there; descend to RTL_DESCEND_ALT above it; hover
  RTL_LAND_DELAY s (−1: hover, no landing); land.
- DO_CHANGE_SPEED: p2 > 0 sets the horizontal cruise speed (clamped to MPC_XY_VEL_MAX), else back to
  MPC_XY_CRUISE (navigator_main.cpp VEHICLE_CMD_DO_CHANGE_SPEED; the speed type p1 is not distinguished, as PX4).
- DO_JUMP: to item p1, p2 times (PX4 do_jump_repeat_count); not reported as reached. A loop with no position
  item stops the mission.
- NAV_DELAY: hold where the reference is for p1 s. Every other item PX4 stores (camera, gimbal, ROI,
  DO_SET_HOME, DO_LAND_START, CONDITION_*) completes at once: nothing here acts on it.
- autocontinue = 0: the item completes (reported) and the mission waits there (PX4 pauses the mission).
- After the last item: "Mission finished, loitering" ("..., landed" after a landing) and the reference holds where
  it is.

Frames and units: NED metres, m/s, rad; vehicle time in seconds.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from . import mission_items as mi
from .braking import hold_plan
from .leg import Leg
from .mission_params import NavigatorParams
from .reference_model import plan_land

NAN = math.nan
POSITION_COMMANDS = frozenset({mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME, mi.NAV_LOITER_UNLIM, mi.NAV_LOITER_TO_ALT})
TAKEOFF_COMMANDS = frozenset({mi.NAV_TAKEOFF, mi.NAV_VTOL_TAKEOFF})
LAND_COMMANDS = frozenset({mi.NAV_LAND, mi.NAV_VTOL_LAND})
SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
MAX_JUMPS_WITHOUT_POSITION = 1000


class Vehicle(NamedTuple):
    """The commander's view of the vehicle: x, v NED (m, m/s), yaw (rad), landed (land detector)."""

    x: tuple
    v: tuple
    yaw: float
    landed: bool = False


class NavOutput(NamedTuple):
    reference: object  # BlendedReference
    current_seq: int
    reached: tuple  # items completed during this step, in order
    finished: bool
    statustexts: tuple  # ((MAV_SEVERITY, text), ...)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def feasibility(items, fence=None) -> list:
    """Reasons the mission cannot start (the parts of PX4's MissionFeasibilityChecker that apply): an empty
    mission, and waypoints outside the geofence ("Geofence violation for waypoint N"). [] = it can start."""
    from .geofence import check_point

    if not items:
        return ["Mission rejected: no mission uploaded"]
    out = []
    if fence is not None and fence.enabled:
        for it in items:
            if it.command in POSITION_COMMANDS | LAND_COMMANDS and it.has_position:
                if check_point(fence, it.position) is not None:
                    out.append(f"Geofence violation for waypoint {it.seq}")
    return out


class MissionNavigator:
    """The mission state machine (module docstring). Build it per uploaded mission; `start` on AUTO.MISSION."""

    def __init__(self, items, params: NavigatorParams, home, rally=(), ceiling_z: float = -math.inf):
        self.items = tuple(items)
        self.p = params
        self.home = tuple(float(c) for c in home)
        self.rally = tuple(tuple(float(c) for c in r) for r in rally)
        self.ceiling_z = float(ceiling_z)
        self.seq = 0
        self.ref = None
        self.speed_xy = params.cruise_speed
        self.finished = False
        self.paused = False  # autocontinue = 0: waiting at the current item
        self._jumps: dict = {}  # DO_JUMP seq -> times jumped
        self._texts: list = []
        self._reached: list = []
        self._steps: list = []  # what remains of the current item: [(kind, data...), ...]
        self._leg = None
        self._hold_until = None
        self._reach = None  # the reached test of the current item's final step
        self._t_reached = None
        self._yaw_ok = False
        self._land_started = False

    # ------------------------------------------------------------------ control
    def start(self, now, ref, vehicle: Vehicle, seq: int | None = None) -> NavOutput:
        """Enter (or resume) the mission at item `seq` (default: the current one) from reference `ref`."""
        self.ref = ref
        if seq is not None:
            self.seq = int(seq)
        self.finished = self.paused = False
        if not self.items:
            self.finished = True
            self._say(SEV_CRITICAL, "Mission rejected: no mission uploaded")
        else:
            self.seq = min(max(0, self.seq), len(self.items) - 1)
            self._enter(now, vehicle)
        return self._output(now, vehicle)

    def set_current(self, now, vehicle: Vehicle, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT during the mission: continue at item seq from here."""
        if not 0 <= seq < len(self.items):
            return False
        self.seq = int(seq)
        self.finished = self.paused = False
        self._enter(now, vehicle)
        return True

    def tick(self, now, vehicle: Vehicle) -> NavOutput:
        if not (self.finished or self.paused):
            self._run(now, vehicle)
        if self._leg is not None:
            self.ref = self._leg.update(now)
        return self._output(now, vehicle)

    # ------------------------------------------------------------------ internals
    def _say(self, sev, text):
        self._texts.append((sev, text))

    def _output(self, now, vehicle) -> NavOutput:
        reached, self._reached = tuple(self._reached), []
        texts, self._texts = tuple(self._texts), []
        seq = min(self.seq, len(self.items) - 1) if self.items else 0
        return NavOutput(self.ref, seq, reached, self.finished, texts)

    def _acc_rad(self, it) -> float:
        r = it.acceptance_radius
        return r if math.isfinite(r) and r > 1e-6 else self.p.acceptance_radius

    def _leg_to(self, now, target, yaw=None, takeoff=False, speed=None):
        lim = self.p.takeoff_limits if takeoff else self.p.limits
        self._leg = Leg(now, self.ref, target, yaw, lim, self.p.brake, speed or self.speed_xy,
                        kind="takeoff" if takeoff else "mission")
        self.ref = self._leg.ref

    def _hold_here(self, now):
        self._leg = None
        self.ref = hold_plan(now, self.ref, self.p.limits, self.p.brake)

    def _enter(self, now, vehicle):
        """Plan the current item (after DO items, jumps and the end of the mission)."""
        guard = 0
        while True:
            if self.seq >= len(self.items):
                self.finished = True
                # PX4 mission_base.cpp advance_mission
                self._say(SEV_INFO, "Mission finished, landed" if vehicle.landed else "Mission finished, loitering")
                if self._leg is None or self._leg.done:
                    self._hold_here(now)
                return
            it = self.items[self.seq]
            if it.command == mi.DO_JUMP:
                guard += 1
                if guard > MAX_JUMPS_WITHOUT_POSITION:
                    self.finished = True
                    self._say(SEV_CRITICAL, "Mission: DO_JUMP loop without a waypoint, stopping")
                    self._hold_here(now)
                    return
                n = self._jumps.get(self.seq, 0)
                if n < it.do_jump_repeat and 0 <= it.do_jump_index < len(self.items):
                    self._jumps[self.seq] = n + 1
                    self.seq = it.do_jump_index
                else:
                    self.seq += 1
                continue
            if self._instant(now, it):
                self._reached.append(it.seq)
                self.seq += 1
                continue
            break
        self._plan_item(now, vehicle, it)

    def _instant(self, now, it) -> bool:
        """Items that complete at once (DO_*, CONDITION_*, ...); True if `it` was one."""
        if it.command == mi.DO_CHANGE_SPEED:
            s = it.params[1]
            self.speed_xy = min(s, self.p.max_speed) if math.isfinite(s) and s > 1e-6 else self.p.cruise_speed
            return True
        if it.command in POSITION_COMMANDS | TAKEOFF_COMMANDS | LAND_COMMANDS:
            return False
        return it.command not in (mi.NAV_DELAY, mi.NAV_RETURN_TO_LAUNCH)

    def _plan_item(self, now, vehicle, it):
        self._steps = []
        self._reach, self._t_reached, self._hold_until = None, None, None
        self._land_started = self._yaw_ok = False
        x = vehicle.x
        cmd = it.command
        if cmd in TAKEOFF_COMMANDS:
            z_to = self._takeoff_z(vehicle, it.position[2])
            if z_to >= x[2] - self._alt_rad(vehicle, z_to):  # already higher
                self._steps = [("done", None)]
            else:
                self._steps = [("climb", (x[0], x[1], z_to), it.yaw)]
                self._reach = ("altitude", z_to)
        elif cmd in POSITION_COMMANDS:
            if vehicle.landed:
                self._steps.append(("climb", (x[0], x[1], self._takeoff_z(vehicle, it.position[2])), NAN))
            self._steps.append(("leg", it.position, it.yaw))
            self._reach = ("position", it)
        elif cmd in LAND_COMMANDS:
            tgt = it.position  # over the land point at the current altitude first (PX4 "move to land"), then down
            z_ref = self.ref.sample(now).x[2] if self.ref is not None else x[2]
            self._steps.append(("leg", (tgt[0], tgt[1], z_ref), it.yaw))
            self._steps.append(("land", None))
            self._reach = ("landed", None)
        elif cmd == mi.NAV_RETURN_TO_LAUNCH:
            self._steps = self._rtl_steps(vehicle)
            self._reach = ("landed", None) if self.p.rtl_land_delay >= 0.0 else ("never", None)
        elif cmd == mi.NAV_DELAY:
            self._steps = [("hold", it.hold_s)]
            self._reach = ("time", None)
        self._next_step(now, vehicle)

    def _takeoff_z(self, vehicle, item_z) -> float:
        """NED z of the takeoff: max(item altitude, MIS_TAKEOFF_ALT above the ground / home) (higher = smaller z)."""
        base = vehicle.x[2] if vehicle.landed else self.home[2]
        z = base - self.p.takeoff_alt
        return min(z, item_z) if math.isfinite(item_z) else z

    def _alt_rad(self, vehicle, z_to) -> float:
        r = self.p.altitude_acceptance
        h = (vehicle.x[2] if vehicle.landed else self.home[2]) - z_to
        return h / 2.0 if 0.0 < h < r else r  # PX4: half a low takeoff's height

    def _rtl_steps(self, vehicle) -> list:
        x = vehicle.x
        steps: list = []
        dest = self.home
        best = math.hypot(dest[0] - x[0], dest[1] - x[1])
        for r in self.rally:
            d = math.hypot(r[0] - x[0], r[1] - x[1])
            if d < best:
                dest, best = r, d
        z_ret = x[2] if best <= self.p.rtl_min_dist else min(x[2], self.home[2] - self.p.rtl_return_alt)
        z_ret = max(z_ret, self.ceiling_z)  # never above the fence ceiling
        if z_ret < x[2] - 0.1:
            steps.append(("climb", (x[0], x[1], z_ret), NAN))
        steps.append(("leg", (dest[0], dest[1], z_ret), NAN))
        z_desc = dest[2] - self.p.rtl_descend_alt
        if z_desc > z_ret + 0.1:
            steps.append(("leg", (dest[0], dest[1], z_desc), NAN))
        if self.p.rtl_land_delay < 0.0:
            steps.append(("hold", math.inf))
        else:
            if self.p.rtl_land_delay > 0.0:
                steps.append(("hold", self.p.rtl_land_delay))
            steps.append(("land", None))
        self._say(SEV_INFO, "Mission: returning to launch" if dest == self.home else "Mission: returning to a rally point")
        return steps

    def _next_step(self, now, vehicle):
        if not self._steps:
            return
        kind, *data = self._steps.pop(0)
        if kind == "climb":
            self._leg_to(now, data[0], data[1], takeoff=True)
        elif kind == "leg":
            self._leg_to(now, data[0], data[1])
        elif kind == "land":
            self._leg = None
            self.ref = plan_land(now, self.ref, self.p.land_speed, self.p.limits)
            self._land_started = True
        elif kind == "hold":
            if self._leg is None or self._leg.done:
                self._hold_here(now)
            self._hold_until = now + data[0]
        elif kind == "done":
            self._steps = [("done", None)]

    def _run(self, now, vehicle):
        it = self.items[self.seq]
        # the current step's end (legs that are not the item's last, holds)
        if self._steps and self._steps[0][0] == "done":
            return self._complete(now, vehicle, it)
        if self._leg is not None and self._leg.done and self._steps:
            self._next_step(now, vehicle)
        if self._hold_until is not None and now >= self._hold_until and self._steps:
            self._hold_until = None
            self._next_step(now, vehicle)
        kind = self._reach[0] if self._reach else None
        if kind == "time":
            if self._hold_until is not None and now >= self._hold_until:
                return self._complete(now, vehicle, it)
            return None
        if kind == "landed":
            if self._land_started and vehicle.landed:
                return self._complete(now, vehicle, it)
            return None
        if kind == "altitude":
            if vehicle.x[2] <= self._reach[1] + self._alt_rad(vehicle, self._reach[1]):
                return self._complete(now, vehicle, it)
            return None
        if kind == "position" and not self._steps and self._leg is not None and self._leg.kind == "mission":
            if self._t_reached is None:  # position first (latched, as PX4's _waypoint_position_reached) ...
                tgt = it.position
                dxy = math.hypot(vehicle.x[0] - tgt[0], vehicle.x[1] - tgt[1])
                if dxy <= self._acc_rad(it) and abs(vehicle.x[2] - tgt[2]) <= self.p.altitude_acceptance:
                    self._t_reached = now
            if self._t_reached is not None and not self._yaw_ok:  # ... then the heading ...
                self._yaw_ok = not math.isfinite(it.yaw) or abs(_wrap_pi(it.yaw - vehicle.yaw)) < self.p.yaw_error
            if self._yaw_ok and it.command != mi.NAV_LOITER_UNLIM:  # ... then the hold, counted from arrival
                if now - self._t_reached >= it.hold_s:
                    return self._complete(now, vehicle, it)
        return None

    def _complete(self, now, vehicle, it):
        self._reached.append(it.seq)
        if not it.autocontinue:
            self.paused = True
            self._say(SEV_INFO, f"Mission paused at item {it.seq} (autocontinue off)")
            return None
        self.seq += 1
        self._enter(now, vehicle)
        return None
