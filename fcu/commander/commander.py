"""The PX4-style commander of the fcu: arming, modes, the offboard gate and its failsafe, takeoff/land,
landed state, home — as pure code. The daemon feeds it vehicle time `now` (s), the vehicle state and the
typed inputs its MAVLink receiver decodes (fcu/daemon/receiver.py: `VehicleCommand`, `TrajectorySetpoint`,
`AttitudeSetpoint`, mode requests, GCS heartbeats; fcu/commander/topics.py), and calls `tick` every control
step; it returns typed values only (`CommandResult`, `TickOutput`: the reference to fly, the STATUSTEXTs to
send). No sockets, no clock, no globals, no pymavlink.

Conventions: world NED, body FRD, SI units; quaternions w-x-y-z rotate body FRD → world NED; yaw ψ about
+z (down), b1d = (cos ψ, sin ψ, 0). Trajectory time of every reference is vehicle time.

PX4 behaviour reproduced (PX4 src/modules/commander/: Commander.cpp, UserModeIntention.cpp, failsafe/failsafe.cpp,
HealthAndArmingChecks/checks/offboardCheck.cpp; https://docs.px4.io/main/en/flight_modes/offboard):

- Boot in Hold (AUTO.LOITER), disarmed. Mode changes are always allowed while disarmed; while armed
  only if the mode can run (vehicle state fresh; OFFBOARD also needs a fresh setpoint stream, i.e. a
  valid SET_POSITION_TARGET_LOCAL_NED within COM_OF_LOSS_T), else TEMPORARILY_REJECTED and
  "Switching to <mode> is currently not available". A request for the mode already active is a no-op.
  Unsupported modes are TEMPORARILY_REJECTED too (PX4's only refusal code for DO_SET_MODE).
- Arming (400, p1 = 1): needs a fresh vehicle state, a mode that allows arming (not Land), and in
  OFFBOARD a fresh stream; refused → TEMPORARILY_REJECTED + "Arming denied: <reason>". Force (p2 =
  21196) does not skip these checks for MAVLink commands, as in PX4. Already armed → ACCEPTED.
  Home (HOME_POSITION) is set to the position at arming (COM_HOME_EN), and at the first state.
  Disarm (p1 = 0) only when landed unless forced: "Disarming denied: not landed". p1 neither exactly 0
  nor exactly 1 → UNSUPPORTED, "Unsupported ARM_DISARM param: %.3f" (PX4's text; PX4 rounds p1 with
  lroundf, so 0.5 arms a PX4: MAVLink says values other than 0 and 1 are invalid, and here they are).
- On disarm the mode reverts to the last requested mode that allows arming and is not Takeoff
  (PX4 `_nav_state_after_disarming`), e.g. Land → Hold.
- NAV_TAKEOFF (22): AUTO.TAKEOFF; the target altitude is p7 (AMSL; NED z = origin_alt_m − alt) or,
  if NaN, MIS_TAKEOFF_ALT above the current position ("Using default takeoff altitude: %.1f m"); never
  below the current altitude ("Already higher than takeoff altitude"). p4 = yaw (deg, NaN keeps).
  Horizontal lat/lon (p5, p6) are ignored: the takeoff is vertical. Climb at min(MPC_Z_V_AUTO_UP,
  MPC_TKO_SPEED); when the takeoff reference reaches the top the mode switches to Hold.
  Accepted while disarmed (the climb then starts at arming).
- NAV_LAND (21): AUTO.LAND at the current position ("Landing at current position"); touchdown →
  auto-disarm after COM_DISARM_LAND s (any mode, once the vehicle has been airborne since arming).
- NAV_RETURN_TO_LAUNCH (20) and DO_SET_MODE AUTO.RTL: there is no Return mode here; they land at the
  current position instead, with the warning "RTL not supported: landing at current position".
- AUTO.MISSION (auto_mission.py; `attach_missions` gives it the mission protocol's PlanStore): MISSION_START
  (300) and DO_SET_MODE 4/4 fly the uploaded mission with the navigator (navigator.py), its progress reported to
  the store (MISSION_CURRENT, MISSION_ITEM_REACHED); no valid mission: MISSION_START DENIED "Mission start
  denied! No valid mission", the mode refused while armed, arming in it refused (PX4's auto_mission_missing).
- DO_REPOSITION (192, goto.py, reposition.py): the point read as PX4's navigator (NaN keeps), refused → DENIED;
  p2 bit 0 → Hold; in Hold a leg to the point, then the hold there.
- Routing and addressing are the receiver's (fcu/daemon/receiver.py: our own echo ignored, PX4's
  evaluate_target_ok, the one table of commands the link answers); a command that reaches the commander
  and is none of the above → UNSUPPORTED.
- Setpoints (`on_trajectory_setpoint`): decoded as PX4 does by the receiver (fcu/daemon/setpoint_decode.py).
  Every valid one refreshes the offboard signal, even outside OFFBOARD (pre-streaming); it moves the
  reference only in OFFBOARD.
- Offboard gate (in `tick`): in OFFBOARD, no valid setpoint for COM_OF_LOSS_T → Hold at once
  ("Failsafe: offboard signal lost, holding"), then after COM_FAIL_ACT_T the COM_OBL_RC_ACT action:
  0 Position / 1 Altitude / 2 Stabilized → our Position hold; 3 Return → Land; 4 Land; 5 Hold; 6
  Terminate → disarm; 7 Disarm (a STATUSTEXT says which). Setpoints coming back do not restore
  OFFBOARD: a new DO_SET_MODE is needed; a user mode change or disarm clears the failsafe.
- `offboard_since`: vehicle time at which OFFBOARD engaged while armed (mode entry when armed, or
  arming in OFFBOARD); None otherwise. Flight scripts take it as trajectory time 0.
- Vehicle-state loss (`state_lost`): failsafe flag (system_status CRITICAL), OFFBOARD falls back
  to Hold; the daemon flies the open-loop safe command meanwhile (fcu/core/safe_command.py: motors off
  unless `airborne`). Cleared when a state arrives again ("Vehicle state regained"); then, if armed, the
  current mode re-plans from the state that came back (Hold holds where the vehicle is *now*, not where
  it was lost), and the adaptive law waits ADAPT_HOLDOFF_S before it runs again.
- GCS connection (PX4 Commander::dataLinkCheck + failsafe NAV_DLL_ACT): `on_gcs_heartbeat` for every
  HEARTBEAT of type MAV_TYPE_GCS, `check_datalink` often (the daemon: on its wall-clock duties). Once a
  GCS heartbeat has been seen, none for more than COM_DL_LOSS_T → "Connection to ground station lost"
  (`failsafe.gcs_lost`, whatever NAV_DLL_ACT). If armed, NAV_DLL_ACT ≠ 0 and not in Land (PX4 ignores
  the loss while landing): Hold at once ("Failsafe: no GCS connection, holding", `failsafe.datalink`),
  then for 2 Return / 3 Land → Land, 5 Terminate / 6 Lockdown → disarm after COM_FAIL_ACT_T. A GCS
  heartbeat → "GCS connection regained"; PX4's clear conditions: the Hold action (and an action still
  pending) clear with it and the mode goes back to what it was if that mode can run; Land clears on a
  user mode change or disarm. With NAV_DLL_ACT ≠ 0, arming needs a GCS connection ("No connection to
  the ground control station", PX4's arming check). The link timeout runs on the clock the daemon
  passes as `link_now` (wall clock: heartbeats are paced by the GCS's wall clock, so a lockstep run at
  10x real time must not see 10 s of vehicle time between two 1 Hz heartbeats); mode changes happen at
  vehicle time `now`.
- Geofence (`geofence.py`, `fcu.geofence.*`): a setpoint outside the box or faster than the limit, one
  whose reference would leave the box before the offboard failsafe can stop it (coast COM_OF_LOSS_T, then
  brake from its speed and acceleration), and a takeoff target outside the box are refused with a reason
  (STATUSTEXT, rate limited like other rejections; a refused NAV_TAKEOFF is DENIED). Refused setpoints do
  not refresh the offboard signal. In OFFBOARD and Takeoff, every FENCE_CHECK_S: the vehicle outside the
  box, or a moving reference that braked now would stop less than the margin inside, takes GF_ACTION
  (2 Hold, 3/5 Land; PX4's failsafe `fromGfActParam`), failsafe flag `geofence` until a user mode change or
  disarm.
- Hold, Position mode and every failsafe Hold brake like PX4 (`braking.py`: MPC_ACC_HOR / MPC_ACC_UP_MAX /
  MPC_ACC_DOWN_MAX through MPC_JERK_AUTO) and hold where they stop; Land entered faster than
  LAND_BRAKE_SPEED brakes so first, then descends.
- Estimator health (`health.py`, run by the daemon): `set_estimator_fault` raises the failsafe flag
  `estimator` (HEARTBEAT CRITICAL while armed).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fcu.core.linalg import quat_to_R

from . import modes
from .attitude_offboard import AttitudeOffboard
from .auto_mission import NO_MISSION, START_DENIED_NO_MISSION, MissionMode
from .braking import BrakeLimits, hold_plan, plan_brake, stopping_point
from .arming import arm_check
from .failsafe import FailsafeFlags, Failsafes
from .geofence import Geofence, check_point, check_setpoint, combine, outside_side
from .landed import ON_GROUND, LandDetector
from .goto import Goto
from .mission_params import navigator_params
from .mission_plan import fence_from_items
from .modes import PREVENTS_ARMING, NavState
from .navigator import Vehicle
from .reposition import decode_reposition
from .params import DLL_ACTIONS, OBL_ACTIONS, ParamStore
from .reference_model import BlendedReference, Limits, plan_land, plan_takeoff
from .setpoint import AttitudeSetpoint, SetpointDecode, TrajectorySetpoint, yaw_from_R
from .setpoint_reference import SetpointReference
from .topics import (CMD_COMPONENT_ARM_DISARM, CMD_DO_REPOSITION, CMD_DO_SET_MODE, CMD_MISSION_START, CMD_NAV_LAND,
                     CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_TAKEOFF,
                     RESULT_ACCEPTED, RESULT_DENIED, RESULT_TEMPORARILY_REJECTED, RESULT_UNSUPPORTED, SEV_CRITICAL,
                     SEV_INFO, SEV_WARNING, CommandResult, VehicleCommand)

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED = (RESULT_ACCEPTED, RESULT_TEMPORARILY_REJECTED, RESULT_DENIED,
                                                       RESULT_UNSUPPORTED)
FORCE_MAGIC = 21196  # ARM_DISARM param2 that forces (PX4 Commander::handle_command, MAV_CMD_COMPONENT_ARM_DISARM)
BLEND_T_MIN = 0.5  # s: shortest reference blend (re-plans of a setpoint stream use this)
REJECT_TEXT_INTERVAL = 1.0  # s: the same setpoint rejection is reported at most this often
MAX_TAKEOFF_CLIMB = 1000.0  # m: a NAV_TAKEOFF altitude further up is clamped (ours; PX4 has no such bound)
ADAPT_HOLDOFF_S = 2.0  # s: no adaptation this long after the state feed returns (see `on_state`)
FENCE_CHECK_S = 0.02  # s of vehicle time between two geofence breach checks (PX4's navigator: 0.2 s)
LAND_BRAKE_SPEED = 1.0  # m/s: Land entered faster than this brakes like Hold first, then descends


class TickOutput(NamedTuple):
    """What one control step needs. `reference.sample(t)` with t = vehicle time; `sample` is it at `now`."""

    armed: bool
    nav_state: NavState
    reference: BlendedReference
    sample: object  # fcu.core.reference.RefSample at now
    adapt_allowed: bool  # False when disarmed, on or touching the ground (landed.py), or without state
    landed_state: int  # MAV_LANDED_STATE
    failsafe: FailsafeFlags
    statustexts: tuple  # ((MAV_SEVERITY, text), ...) to send now
    offboard_since: float | None
    attitude: object = None  # fcu.core.attitude_control.AttitudeTarget: fly Lee's attitude mode (attitude_offboard.py)


def _finite_floats(values, n):
    """`values` as a tuple of n floats if it has n entries and every one reads as a finite number, else None: the
    check `len(values) == n and all(isfinite(float(c)) for c in values)` (TypeError / ValueError: None) and the
    float() conversion `on_state` does after it, in one pass (issue 14; tests/test_hot_path_identities.py)."""
    isfinite = math.isfinite
    try:
        if len(values) != n:
            return None
        out = []
        for c in values:
            f = float(c)
            if not isfinite(f):
                return None
            out.append(f)
    except (TypeError, ValueError):
        return None
    return tuple(out)


class Commander:
    """PX4-style commander (see the module docstring). `params` is a `ParamStore` with the fcu table."""

    def __init__(self, params: ParamStore, sysid: int = 1, compid: int = 1, origin_alt_m: float = 0.0,
                 land_detector: LandDetector | None = None, geofence: Geofence | None = None):
        self.params = params
        self.geofence = geofence if geofence is not None else Geofence()
        self._fence_box = self.geofence  # the configured box; an uploaded fence plan is combined with it
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.origin_alt_m = float(origin_alt_m)  # AMSL altitude of NED z = 0 (for NAV_TAKEOFF p7)
        self._land = land_detector if land_detector is not None else LandDetector()
        self._spref = SetpointReference()
        self._derived = {}  # parameter-derived values: name → (the ParamStore, its generation when built, value)
        self._armed = False
        self._nav = NavState.AUTO_LOITER
        self._nav_after_disarm = NavState.AUTO_LOITER
        # vehicle state
        self._x = self._v = self._q = self._R = None
        self._yaw = 0.0
        self._state_time = None
        self._replan_on_state = False  # the feed came back: re-plan from the next state
        self._adapt_after = -math.inf  # vehicle time from which the adaptive law may run again
        # GCS connection (times on the link clock, see the module docstring)
        self._gcs_seen_at = None
        self._gcs_lost = False
        # offboard signal
        self._sp = None
        self._sp_time = None
        self._sp_seen = False
        self._last_reject = (None, -math.inf)
        self.attitude_offboard = AttitudeOffboard()  # SET_ATTITUDE_TARGET (attitude_offboard.py)
        # failsafes (failsafe.py): offboard, datalink, state, geofence (GF_ACTION taken), estimator (set by the
        # daemon from the health monitor, health.py)
        self._fs = Failsafes()
        self._fence_next = -math.inf  # vehicle time of the next breach check
        # flight
        self._ref = BlendedReference.rest(0.0, (0.0, 0.0, 0.0), 0.0)
        self._offboard_since = None
        self._takeoff_request = (None, None)  # (AMSL altitude or None, yaw rad or None)
        self._taken_off = False
        self._landed_since = None
        self._landed_state = ON_GROUND
        self._home = None
        self._events = []
        self._mission: MissionMode | None = None  # AUTO.MISSION (auto_mission.py), once attach_missions is called
        self._origin = (0.0, 0.0, self.origin_alt_m)  # geodetic origin of the local frame (attach_missions)
        self._goto: Goto | None = None  # a DO_REPOSITION flown in Hold (goto.py)

    # ---------------------------------------------------------------- public state
    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def nav_state(self) -> NavState:
        return self._nav

    @property
    def reference(self) -> BlendedReference:
        return self._ref

    @property
    def offboard_since(self) -> float | None:
        return self._offboard_since

    @property
    def home(self) -> tuple | None:
        """Home NED position (m) for HOME_POSITION: the position at arming (PX4 COM_HOME_EN); before the
        first arming, the first vehicle state; None before any state."""
        return self._home[0] if self._home is not None else None

    @property
    def home_yaw(self) -> float | None:
        """Heading (rad) at the moment home was set."""
        return self._home[1] if self._home is not None else None

    def armable(self, now=None) -> bool:
        """Would an arm command pass the checks now? (SYS_STATUS PREARM_CHECK health; MAVSDK is_armable.)
        `now` defaults to the time of the last state."""
        if now is None:
            now = self._state_time if self._state_time is not None else 0.0
        return self._arm_check(now) is None

    @property
    def landed_state(self) -> int:
        return self._landed_state

    @property
    def failsafe(self) -> FailsafeFlags:
        return self._fs.flags(self._gcs_lost)

    @property
    def airborne(self) -> bool:
        """Armed and not on the ground (last landed state): what the state-loss safe command holds up."""
        return self._armed and self._landed_state != ON_GROUND

    @property
    def gcs_connected(self) -> bool:
        """A GCS heartbeat has been seen and the connection is not lost."""
        return self._gcs_seen_at is not None and not self._gcs_lost

    @property
    def last_setpoint_time(self) -> float | None:
        """Vehicle time (s) at which the last valid setpoint arrived (the offboard signal), None before any."""
        return self._sp_time

    def offboard_signal_fresh(self, now) -> bool:
        """A valid setpoint arrived less than COM_OF_LOSS_T ago (PX4's offboard_control_signal_lost == False)."""
        return self._sp_time is not None and now < self._sp_time + self._param("COM_OF_LOSS_T")

    def heartbeat(self) -> tuple:
        """(base_mode, custom_mode, system_status) for HEARTBEAT (type QUADROTOR, autopilot PX4)."""
        return (modes.base_mode(self._nav, self._armed, self._sp_seen), modes.custom_mode(self._nav),
                modes.system_status(self._armed, self.failsafe.active, self._state_time is not None))

    def extended_sys_state(self) -> tuple:
        """(vtol_state = 0 UNDEFINED, landed_state) for EXTENDED_SYS_STATE."""
        return (0, self._landed_state)

    def drain_statustext(self) -> list:
        """STATUSTEXTs queued since the last drain/tick as [(severity, text)] (call after commands when
        no ticks run, e.g. before the plant is up)."""
        ev, self._events = self._events, []
        return ev

    # ---------------------------------------------------------------- inputs
    def on_state(self, now, x, v, q, Omega) -> bool:
        """Vehicle state at vehicle time `now`: x, v NED (m, m/s), q w-x-y-z body FRD → NED, Ω body FRD
        (rad/s). A non-finite or malformed state is refused (returns False) and changes nothing."""
        x = _finite_floats(x, 3)
        if x is None:
            return False
        v = _finite_floats(v, 3)
        if v is None:
            return False
        q = _finite_floats(q, 4)
        if q is None or _finite_floats(Omega, 3) is None:
            return False
        q0, q1, q2, q3 = q
        n = math.sqrt(sum((q0 * q0, q1 * q1, q2 * q2, q3 * q3)))
        if not 0.5 < n < 1.5:
            return False
        q = (q0 / n, q1 / n, q2 / n, q3 / n)
        self._x = x
        self._v = v
        self._q = q
        self._R = quat_to_R(q)
        self._yaw = yaw_from_R(self._R)
        self._state_time = now
        if self._home is None:
            self._home = (self._x, self._yaw)
        if self._fs.state.active:
            self._fs.state.clear()
            self._replan_on_state = True
            self._say(SEV_INFO, "Vehicle state regained")
        if self._replan_on_state:
            self._replan_on_state = False
            # The tracking error the feed comes back with is what the open-loop safe command (or a plant
            # that cut its motors) did, not a wrong mass: eq 40 would read it as one (m̂ ran to 3x the truth
            # in tests). Let the controller settle first.
            self._adapt_after = now + ADAPT_HOLDOFF_S
            if self._armed:  # the reference is where the vehicle was lost: start again from where it is
                self._ref = BlendedReference.rest(now, self._x, self._yaw)
                self._activate(now)
        return True

    def state_restored(self, now) -> None:
        """Optional: the state feed is back (also implied by the next valid `on_state`, which re-plans)."""
        if self._fs.state.active and self._x is not None:
            self._fs.state.clear()
            self._replan_on_state = True
            self._say(SEV_INFO, "Vehicle state regained")

    def state_lost(self, now) -> None:
        """The daemon saw no state for fcu.state_timeout_s: failsafe (OFFBOARD falls back to Hold); the
        daemon flies the open-loop safe command until a state arrives again."""
        if self._fs.state.active:
            return
        self._fs.state.trigger()
        self._say(SEV_CRITICAL, "Failsafe: vehicle state lost")
        if self.airborne:
            self._say(SEV_CRITICAL, "Failsafe: motors level, descending slowly (open loop)")
        if self._armed and self._nav == NavState.OFFBOARD:
            self._set_nav(now, NavState.AUTO_LOITER, user=False)

    # ---------------------------------------------------------------- GCS connection (NAV_DLL_ACT)
    def on_gcs_heartbeat(self, now, link_now=None) -> bool:
        """A HEARTBEAT of type MAV_TYPE_GCS arrived (either link). now: vehicle time; link_now: the link
        clock the timeout runs on (default: now). True if this regained a lost connection."""
        self._gcs_seen_at = now if link_now is None else link_now
        if not self._gcs_lost:
            return False
        self._gcs_lost = False
        self._say(SEV_INFO, "GCS connection regained")
        dl = self._fs.datalink
        resume = dl.resume
        if dl.active and resume is not None:  # Hold action, or an action not taken yet
            dl.clear()
            if self._armed and resume != self._nav:
                why = self._request_mode(now, resume)
                if why is not None:
                    self._say(SEV_WARNING, f"{why}: staying in {self._nav.display_name}")
        return True

    def check_datalink(self, now, link_now=None) -> bool:
        """Declare the GCS connection lost after COM_DL_LOSS_T without a GCS heartbeat (only once one has
        been seen) and take NAV_DLL_ACT. Cheap when nothing changes: call it as often as convenient.
        True if the connection was declared lost just now (STATUSTEXTs are queued)."""
        seen = self._gcs_seen_at
        if seen is None or self._gcs_lost:
            return False
        t = now if link_now is None else link_now
        if t - seen <= self._param("COM_DL_LOSS_T"):  # PX4: strictly more than the timeout
            return False
        self._gcs_lost = True
        self._say(SEV_WARNING, "Connection to ground station lost")
        act = int(self._param("NAV_DLL_ACT"))
        if act == 0 or not self._armed:
            return True
        if self._nav == NavState.AUTO_LAND:  # PX4 ignores the loss while landing
            return True
        dl = self._fs.datalink
        dl.trigger(now, None if act == 1 else self._param("COM_FAIL_ACT_T"), resume=self._nav)
        self._set_nav(now, NavState.AUTO_LOITER, user=False)
        self._say(SEV_WARNING, "Failsafe: no GCS connection, holding")
        if dl.due(now):
            self._datalink_action(now)
        return True

    def _datalink_action(self, now):
        self._fs.datalink.resume = None  # from here on the failsafe clears only on a user mode change or disarm
        act = int(self._param("NAV_DLL_ACT"))
        name = DLL_ACTIONS.get(act, str(act))
        if act in (2, 3):
            note = " (Return not supported)" if act == 2 else ""
            self._say(SEV_WARNING, f"Failsafe: no GCS connection, landing{note}")
            self._set_nav(now, NavState.AUTO_LAND, user=False)
        elif act in (5, 6):
            self._say(SEV_CRITICAL, f"Failsafe: no GCS connection, disarming ({name})")
            self._disarm(now, "failsafe")

    def on_trajectory_setpoint(self, now, sp: TrajectorySetpoint) -> SetpointDecode:
        """A setpoint the receiver decoded (NED, fcu/daemon/setpoint_decode.py) at vehicle time `now`: checked
        against the geofence, it refreshes the offboard signal, and in OFFBOARD moves the reference. Returns
        the outcome; a refusal is also queued as STATUSTEXT (each reason at most once a second)."""
        fence = self.geofence
        why = check_setpoint(fence, sp) if fence.enabled else None
        fly = self._armed and self._nav == NavState.OFFBOARD and not self._fs.state.active
        if why is None and fly:
            spref = self._spref
            if fence.enabled:  # plan on a copy: a refused setpoint must leave the stream state untouched
                spref = spref.copy()
            spref.stream_speed = 2.0 * self._param("MPC_XY_CRUISE")
            if self.attitude_offboard.active:  # from attitude flight: start from the vehicle (attitude_offboard.py)
                ref = spref.engage(now, self._ref, sp, now, self._limits())
            else:
                ref = spref.update(now, self._ref, sp, self._limits())
            if fence.enabled:  # a resend too: it keeps an extrapolating tail alive for COM_OF_LOSS_T more
                why = self._fence_reach(now, ref)
        if why is not None:
            self._report_reject(now, why)
            return SetpointDecode(False, sp, why)
        self._sp = sp
        self._sp_time = now
        self._sp_seen = True
        self.attitude_offboard.position_setpoint()
        if fly:
            self._spref, self._ref = spref, ref
        return SetpointDecode(True, sp)

    def reject_input(self, now, reason: str) -> None:
        """The receiver refused a message (a setpoint it could not read): report the reason as STATUSTEXT, each
        reason at most once a second, like the commander's own refusals (they share one rate limit)."""
        self._report_reject(now, reason)

    @property
    def attitude(self) -> tuple | None:
        """(yaw rad, R body FRD → NED) of the last accepted vehicle state, None before one: what the receiver
        rotates BODY_NED setpoints with (PX4's receiver reads vehicle_attitude for it)."""
        return (self._yaw, self._R) if self._R is not None else None

    def _fence_reach(self, now, ref) -> str | None:
        """Fence check of where `ref` comes to rest if nothing else arrives: a plan that ends at rest at its
        target (a goto) is its target (already checked); an extrapolating one coasts until the offboard
        gate fires (COM_OF_LOSS_T), then the Hold brakes it (braking.py, from its speed and acceleration
        then): the coast's end and the stop must be fcu.geofence.margin inside the box."""
        if ref.target is not None:
            return None
        t_gate = now + self._param("COM_OF_LOSS_T")
        fence = self.geofence
        st = ref.state(t_gate)
        here = ref.sample(now).x  # a path that does not go further out than this is not refused for the margin
        why = check_point(fence, (st[0][0], st[1][0], st[2][0]), "setpoint path", fence.margin, here)
        if why is None:
            why = check_point(fence, stopping_point(st, self._brake_limits(), BLEND_T_MIN), "setpoint path",
                              fence.margin, here)
        return why

    def _fence_monitor(self, now) -> None:
        """PX4's geofence breach check (geofence.py), every FENCE_CHECK_S while armed in OFFBOARD, Takeoff, Mission
        or a Hold flying a reposition:
        the vehicle outside the box, or a moving reference that braked at the next check would stop less
        than fcu.geofence.margin inside, takes GF_ACTION (the Hold then brakes now)."""
        flying = (self._nav in (NavState.OFFBOARD, NavState.AUTO_TAKEOFF, NavState.AUTO_MISSION)
                  or (self._nav == NavState.AUTO_LOITER and self._goto is not None))
        if not flying or not self._state_ok():
            return
        fence = self.geofence
        side = outside_side(fence, self._x)
        what = "breached"
        if side is None and self._ref.target is None:
            # braked at the NEXT check, would it stop inside? (the reference is known ahead: checking the
            # stop from now + FENCE_CHECK_S brakes in time even when that stop runs outward fast, e.g. while
            # an acceleration ramps up)
            st = self._ref.state(now + FENCE_CHECK_S)
            side = outside_side(fence, stopping_point(st, self._brake_limits(), BLEND_T_MIN), fence.margin,
                                outward_from=self._ref.sample(now).x)
            what = "breach predicted"
        if side is None:
            return
        act = int(self._param("GF_ACTION"))
        self._fs.geofence.trigger()
        fence_name = fence.side_text(*side)
        if act in (3, 5):
            note = " (Return not supported)" if act == 3 else ""
            self._say(SEV_CRITICAL, f"Geofence: {fence_name} {what}, landing{note}")
            self._set_nav(now, NavState.AUTO_LAND, user=False)
        else:  # 2 Hold (GF_ACTIONS has no other value)
            self._say(SEV_CRITICAL, f"Geofence: {fence_name} {what}, holding")
            self._set_nav(now, NavState.AUTO_LOITER, user=False)

    def load_fence_plan(self, items, origin) -> int:
        """A new fence plan (the mission protocol's MAV_MISSION_TYPE_FENCE items, mission_items.StoredItem;
        empty: cleared): the geofence becomes the configured box combined with its shapes (geofence.combine),
        projected about `origin` (lat0, lon0, alt0 AMSL; mission_plan.fence_from_items). As PX4's
        Geofence::_updateFence, a shape that would leave home out, or while flying the vehicle, is dropped with
        a STATUSTEXT. Every fence check (setpoints, their stops, takeoff, the breach monitor) then covers the
        shapes. Returns how many shapes are in force."""
        plan = fence_from_items(items, origin, home=self.home, vehicle=self._x, airborne=self.airborne)
        for severity, text in plan.texts:
            self._say(severity, text)
        self.geofence = combine(self._fence_box, plan.shapes)
        return len(plan.shapes)

    def attach_missions(self, store, origin) -> None:
        """The mission protocol's PlanStore (mission_protocol.py) and the local frame's geodetic origin (lat0, lon0,
        alt0 AMSL): AUTO.MISSION flies the store's mission (auto_mission.py) and reports its progress there."""
        self._mission = MissionMode(store, origin)
        self._origin = tuple(float(c) for c in origin)

    def _home_z(self) -> float:
        return self._home[0][2] if self._home is not None else 0.0

    def _mission_missing(self) -> str | None:
        if self._mission is None:
            return NO_MISSION
        return self._mission.missing(self._home_z(), self.geofence)

    def _ceiling_z(self) -> float:
        """The fence ceiling (NED z; the Return never climbs above it), −inf without a fence."""
        f = self.geofence
        return float(f.box_min[2]) if f.enabled else -math.inf

    def _vehicle(self) -> Vehicle:
        return Vehicle(self._x, self._v, self._yaw, self._land.landed)

    def _navigator_params(self):
        return navigator_params(self.params, self._limits(), self._limits(takeoff=True), self._brake_limits())

    def set_estimator_fault(self, active: bool) -> None:
        """The daemon's estimator health monitor (health.py) tripped or was reset: a failsafe flag
        (HEARTBEAT CRITICAL while armed, fcu/status, SYS_STATUS); the monitor says why itself."""
        if active:
            self._fs.estimator.trigger()
        else:
            self._fs.estimator.clear()

    def on_attitude_setpoint(self, now, sp: AttitudeSetpoint) -> SetpointDecode:
        """SET_ATTITUDE_TARGET, decoded by the receiver as PX4 does: checked and taken by attitude_offboard.py
        (then it refreshes the offboard signal like any setpoint, and in OFFBOARD `tick` flies it through Lee's
        attitude mode), or refused with a reason, which does not refresh the signal."""
        why = self.attitude_offboard.accept(now, sp, self._R)
        if why is not None:
            self._report_reject(now, why)
            return SetpointDecode(False, sp, why)
        self._sp_time = now
        self._sp_seen = True
        return SetpointDecode(True, sp)

    # ---------------------------------------------------------------- commands
    def handle_command(self, now, cmd: VehicleCommand) -> CommandResult:
        """A vehicle command at vehicle time `now` (PX4 Commander::handle_command). The receiver routed it here
        after its target check (fcu/daemon/receiver.py); a command the commander does not know → UNSUPPORTED."""
        p = cmd.params
        command = cmd.command
        if command == CMD_COMPONENT_ARM_DISARM:
            return self._cmd_arm_disarm(now, p)
        if command == CMD_DO_SET_MODE:
            return self._cmd_set_mode(now, modes.decode_do_set_mode(p[0], p[1], p[2]))
        if command == CMD_NAV_TAKEOFF:
            return self._cmd_takeoff(now, p)
        if command == CMD_NAV_LAND:
            return self._cmd_land(now)
        if command == CMD_NAV_RETURN_TO_LAUNCH:
            return self._cmd_rtl(now)
        if command == CMD_MISSION_START:
            return self._cmd_mission_start(now, p)
        if command == CMD_DO_REPOSITION:
            return self._cmd_reposition(now, p, cmd.frame)
        return CommandResult(UNSUPPORTED)

    def handle_set_mode(self, now, base_mode: int, custom_mode: int) -> CommandResult:
        """SET_MODE (11), for our system (the receiver checked target_system): as PX4, the same as
        DO_SET_MODE(base_mode, main byte, sub byte). Whether to ACK it is the receiver's choice (it does not:
        PX4's behaviour is unverified); clients confirm via HEARTBEAT."""
        return self._cmd_set_mode(now, modes.decode_set_mode(base_mode, custom_mode))

    def _cmd_arm_disarm(self, now, p) -> CommandResult:
        p1 = p[0]
        # MAVLink: param1 is a MAV_BOOL, "values not equal to 0 or 1 are invalid". PX4 rounds (lroundf: 0.5
        # arms); here only exactly 0 and 1 count, as docs/protocol.md says.
        action = int(p1) if p1 in (0.0, 1.0) else None
        if action is None:
            text = f"Unsupported ARM_DISARM param: {p1:.3f}"
            self._say(SEV_CRITICAL, text)
            return CommandResult(UNSUPPORTED, text)
        forced = math.isfinite(p[1]) and modes.lround(p[1]) == FORCE_MAGIC
        if action == 1:
            why = self._arm(now)
            if why is not None:
                text = "Arming denied: " + why
                self._say(SEV_CRITICAL, text)
                return CommandResult(TEMPORARILY_REJECTED, text)
            return CommandResult(ACCEPTED)
        if not self._armed:
            return CommandResult(ACCEPTED)
        if not forced and self._landed_state != ON_GROUND:
            text = "Disarming denied: not landed"
            self._say(SEV_CRITICAL, text)
            return CommandResult(TEMPORARILY_REJECTED, text)
        self._disarm(now, "external command")
        return CommandResult(ACCEPTED)

    def _cmd_set_mode(self, now, req: modes.ModeRequest) -> CommandResult:
        if req.rtl:
            return self._cmd_rtl(now)
        if req.nav_state is None:
            self._say(SEV_CRITICAL, req.error)
            return CommandResult(TEMPORARILY_REJECTED, req.error)
        if req.nav_state == NavState.AUTO_TAKEOFF:
            return self._cmd_takeoff(now, [math.nan] * 7)  # AUTO.TAKEOFF by mode: default altitude
        return self._mode_result(now, req.nav_state)

    def _mode_result(self, now, nav, accepted_text=None) -> CommandResult:
        why = self._request_mode(now, nav)
        if why is not None:
            self._say(SEV_CRITICAL, why)
            return CommandResult(TEMPORARILY_REJECTED, why)
        if accepted_text:
            self._say(SEV_INFO, accepted_text)
        return CommandResult(ACCEPTED, accepted_text)

    def _cmd_takeoff(self, now, p) -> CommandResult:
        alt = p[6] if math.isfinite(p[6]) else None
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else None
        previous = self._takeoff_request
        self._takeoff_request = (alt, yaw)
        if self.geofence.enabled:
            here = self._x if self._x is not None else self._ref.sample(now).x
            why = check_point(self.geofence, (here[0], here[1], self._takeoff_z(say=False)), "takeoff target")
            if why is not None:
                self._takeoff_request = previous
                self._say(SEV_CRITICAL, why)
                return CommandResult(DENIED, why)
        if self._nav == NavState.AUTO_TAKEOFF and self._armed:
            self._activate(now)  # a new takeoff command while taking off: new target
            return CommandResult(ACCEPTED)
        res = self._mode_result(now, NavState.AUTO_TAKEOFF)
        if res.result != ACCEPTED:
            self._takeoff_request = previous
        return res

    def _cmd_land(self, now) -> CommandResult:
        return self._mode_result(now, NavState.AUTO_LAND, "Landing at current position")

    def _cmd_mission_start(self, now, p) -> CommandResult:
        """MAV_CMD_MISSION_START as PX4's Commander (auto_mission.py): no valid mission → DENIED; p1 outside
        [−1, count) → DENIED; else AUTO.MISSION and arm, TEMPORARILY_REJECTED if either is refused."""
        why = self._mission_missing()
        if why is not None:
            if why != NO_MISSION:
                self._say(SEV_CRITICAL, why)  # the feasibility check's reason ("Geofence violation for waypoint N")
            self._say(SEV_CRITICAL, START_DENIED_NO_MISSION)
            return CommandResult(DENIED, START_DENIED_NO_MISSION)
        if not self._mission.first_item_ok(p[0]):
            return CommandResult(DENIED)
        self._mission.set_first_item(p[0])
        why = self._request_mode(now, NavState.AUTO_MISSION) or self._arm(now)
        if why is not None:
            text = ("Arming denied: " + why) if self._nav == NavState.AUTO_MISSION and not self._armed else why
            self._say(SEV_CRITICAL, text)
            return CommandResult(TEMPORARILY_REJECTED, text)
        return CommandResult(ACCEPTED)

    def _cmd_reposition(self, now, p, frame) -> CommandResult:
        """MAV_CMD_DO_REPOSITION (goto.py, reposition.py): the point read as PX4's navigator; refused → DENIED and
        nothing changes; the change-mode flag → Hold; in Hold (armed) the point is flown to and held."""
        here = self._x if self._x is not None else self._ref.sample(now).x
        in_hold = self._nav == NavState.AUTO_LOITER
        P = self._param
        rep = decode_reposition(
            p, self._origin, self._home_z(), here,
            hold_target=self._goto.target if self._goto is not None else self._ref.target,
            stop_point=stopping_point(self._ref.state(now), self._brake_limits(), BLEND_T_MIN), frame=frame,
            armed=self._armed, in_hold=in_hold, current_speed=self._goto.speed if self._goto is not None else None,
            default_speed=P("MPC_XY_CRUISE"), max_speed=P("MPC_XY_VEL_MAX"), fence=self.geofence)
        if not rep.accepted:
            self._say(SEV_CRITICAL, rep.reason)
            return CommandResult(DENIED, rep.reason)
        if rep.change_mode:
            why = self._request_mode(now, NavState.AUTO_LOITER)
            if why is not None:
                self._say(SEV_CRITICAL, why)
                return CommandResult(TEMPORARILY_REJECTED, why)
        if rep.target is not None and self._armed and self._nav == NavState.AUTO_LOITER and self._state_ok():
            self._goto = Goto(now, self._ref, rep.target, rep.yaw, self._limits(), self._brake_limits(), rep.speed)
            self._ref = self._goto.ref
        return CommandResult(ACCEPTED)

    def _cmd_rtl(self, now) -> CommandResult:
        why = self._request_mode(now, NavState.AUTO_LAND)
        if why is not None:
            self._say(SEV_CRITICAL, why)
            return CommandResult(TEMPORARILY_REJECTED, why)
        text = "RTL not supported: landing at current position"
        self._say(SEV_WARNING, text)
        return CommandResult(ACCEPTED, text)

    # ---------------------------------------------------------------- the control step
    def tick(self, now, thrust=None, hover_thrust=None) -> TickOutput:
        """One control step at vehicle time `now`. thrust: the collective thrust f (N) last commanded;
        hover_thrust: the hover estimate m̂ g (N); both optional (used by the landed detector)."""
        att = self.attitude_offboard
        if self._armed:
            self._offboard_gate(now)
            if self._nav == NavState.OFFBOARD and att.active and self._state_ok():  # the reference is the vehicle
                self._ref = att.state_reference(now, self._x, self._v, self._R, self._yaw, thrust, hover_thrust)
            if (self._nav == NavState.AUTO_TAKEOFF and self._ref.kind == "takeoff"
                    and now >= self._ref.t_end_pos):
                self._set_nav(now, NavState.AUTO_LOITER, user=True)  # navigator: takeoff done → Hold
            if self._nav == NavState.AUTO_LAND and self._ref.kind == "land_brake" and now >= self._ref.t_end:
                self._ref = plan_land(now, self._ref, self._param("MPC_LAND_SPEED"), self._limits())
            if self._nav == NavState.AUTO_MISSION and self._mission.active and self._state_ok():
                self._ref, texts = self._mission.tick(now, self._vehicle())
                for sev, text in texts:
                    self._say(sev, text)
            elif self._nav == NavState.AUTO_LOITER and self._goto is not None:
                self._ref = self._goto.update(now)
            if self.geofence.enabled and now >= self._fence_next:
                self._fence_next = now + FENCE_CHECK_S
                self._fence_monitor(now)
        elif self._x is not None:
            tgt = self._ref.target
            if self._ref.kind != "rest" or tgt != self._x or self._ref.target_yaw != self._yaw:
                self._ref = BlendedReference.rest(now, self._x, self._yaw)
        sample = self._ref.sample(now)
        if self._x is not None and not self._fs.state.active:
            # a mission's land phase is landed like AUTO.LAND (its reference-below rule, LANDING state)
            land_nav = (NavState.AUTO_LAND if self._nav == NavState.AUTO_MISSION and self._ref.kind == "land"
                        else self._nav)
            self._landed_state = self._land.update(now, self._armed, land_nav, self._x[2], self._v[2], thrust,
                                                   hover_thrust, sample.x[2], sample.v[2])
        elif not self._armed:
            self._landed_state = ON_GROUND
        if self._armed:
            if self._landed_state != ON_GROUND:
                self._taken_off = True
            t_disarm = self._param("COM_DISARM_LAND")
            if self._land.landed and self._taken_off and t_disarm > 0.0:
                if self._landed_since is None:
                    self._landed_since = now
                elif now - self._landed_since >= t_disarm:
                    self._disarm(now, "landing")
                    self._landed_state = ON_GROUND
                    if self._x is not None:
                        self._ref = BlendedReference.rest(now, self._x, self._yaw)
                    sample = self._ref.sample(now)
            else:
                self._landed_since = None
        # Not on the ground, and not touching it: adaptation stops at ground contact (see landed.py).
        adapt = (self._armed and self._landed_state != ON_GROUND and not self._land.ground_contact
                 and not self._fs.state.active and now >= self._adapt_after)
        target = (att.target(now) if self._armed and self._nav == NavState.OFFBOARD and att.active
                  and self._state_ok() else None)
        return TickOutput(self._armed, self._nav, self._ref, sample, adapt, self._landed_state, self.failsafe,
                          tuple(self.drain_statustext()), self._offboard_since, target)

    def _offboard_gate(self, now):
        if self._nav == NavState.OFFBOARD and not self.offboard_signal_fresh(now):
            self._set_nav(now, NavState.AUTO_LOITER, user=False)
            self._fs.offboard.trigger(now, self._param("COM_FAIL_ACT_T"))
            self._say(SEV_WARNING, "Failsafe: offboard signal lost, holding")
        if self._fs.offboard.due(now):
            self._offboard_loss_action(now)
        if self._fs.datalink.due(now):
            self._datalink_action(now)

    def _offboard_loss_action(self, now):
        act = int(self._param("COM_OBL_RC_ACT"))
        name = OBL_ACTIONS.get(act, str(act))
        if act in (0, 1, 2):
            note = "" if act == 0 else f" ({name} not available)"
            self._say(SEV_WARNING, f"Failsafe: offboard signal lost, switching to Position mode{note}")
            self._set_nav(now, NavState.POSCTL, user=False)
        elif act in (3, 4):
            note = " (Return not supported)" if act == 3 else ""
            self._say(SEV_WARNING, f"Failsafe: offboard signal lost, landing{note}")
            self._set_nav(now, NavState.AUTO_LAND, user=False)
        elif act in (6, 7):
            note = " (Terminate not supported)" if act == 6 else ""
            self._say(SEV_CRITICAL, f"Failsafe: offboard signal lost, disarming{note}")
            self._disarm(now, "failsafe")
        else:  # 5 Hold (or an unknown value): stay in Hold
            self._say(SEV_WARNING, "Failsafe: offboard signal lost, action: Hold")

    # ---------------------------------------------------------------- internals
    def _param(self, name):
        """A parameter's current value; its default is the configuration schema's (params.py builds the table
        from geoadapt/config_schema.py), never repeated here."""
        return self.params.get(name)

    def _limits(self, takeoff=False) -> Limits:
        """The reference model's limits from the parameters (takeoff: the climb capped at MPC_TKO_SPEED), built
        again only after a parameter was stored (ParamStore.generation): every setpoint and Hold uses them."""
        name = "limits_takeoff" if takeoff else "limits"
        hit = self._derived_hit(name)
        if hit is not None:
            return hit
        return self._derive(name, self._limits_from_params(takeoff))

    def _derived_hit(self, name):
        """A parameter-derived value built since the last parameter store, or None (`_derive`)."""
        cached = self._derived.get(name)
        if cached is not None and cached[0] is self.params and cached[1] == getattr(self.params, "generation", None):
            return cached[2]
        return None

    def _derive(self, name, value):
        gen = getattr(self.params, "generation", None)
        if gen is not None:  # a parameter table without a generation counter: built at every use
            self._derived[name] = (self.params, gen, value)
        return value

    def _limits_from_params(self, takeoff) -> Limits:
        P = self._param
        v_up = P("MPC_Z_V_AUTO_UP")
        if takeoff:
            v_up = min(v_up, P("MPC_TKO_SPEED"))
        return Limits(P("MPC_XY_CRUISE"), v_up, P("MPC_Z_V_AUTO_DN"), P("MPC_ACC_HOR"),
                      P("MPC_ACC_UP_MAX"), P("MPC_ACC_DOWN_MAX"), math.radians(P("MPC_YAWRAUTO_MAX")),
                      math.radians(P("MPC_YAWRAUTO_ACC")), BLEND_T_MIN)

    def _brake_limits(self) -> BrakeLimits:
        """PX4's braking: MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX reached through MPC_JERK_AUTO (kept until a
        parameter is stored, as `_limits`: the fence checks use them at every setpoint and every FENCE_CHECK_S)."""
        hit = self._derived_hit("brake")
        if hit is not None:
            return hit
        P = self._param
        return self._derive("brake", BrakeLimits(P("MPC_ACC_HOR"), P("MPC_ACC_UP_MAX"), P("MPC_ACC_DOWN_MAX"),
                                                 P("MPC_JERK_AUTO")))

    def _say(self, severity, text):
        self._events.append((int(severity), str(text)))

    def _report_reject(self, now, reason):
        last_reason, last_t = self._last_reject
        if reason != last_reason or now - last_t >= REJECT_TEXT_INTERVAL:
            self._say(SEV_CRITICAL, reason)
            self._last_reject = (reason, now)

    def _state_ok(self) -> bool:
        return self._x is not None and not self._fs.state.active

    def _arm_check(self, now) -> str | None:
        """None if arming may proceed, else the reason (arming.py: PX4's arming checks that apply here)."""
        why = arm_check(self._state_ok(), self._nav, self.offboard_signal_fresh(now), self.gcs_connected,
                        int(self._param("NAV_DLL_ACT")))
        if why is None and self._nav == NavState.AUTO_MISSION:
            why = self._mission_missing()  # PX4's mode check: auto_mission_missing prevents arming in Mission
        return why

    def _arm(self, now) -> str | None:
        """Arm if the checks pass; returns None on success, else the reason."""
        if self._armed:
            return None
        why = self._arm_check(now)
        if why is not None:
            return why
        self._armed = True
        self._taken_off = False
        self._landed_since = None
        self._fs.offboard.clear()
        self._home = (self._x, self._yaw)
        self._ref = BlendedReference.rest(now, self._x, self._yaw)
        self._say(SEV_INFO, "Armed by external command")
        self._activate(now)
        return None

    def _disarm(self, now, reason):
        self._armed = False
        self._goto = None
        if self._mission is not None:
            self._mission.leave()
        self._fs.disarmed()
        self._offboard_since = None
        self._landed_since = None
        self._takeoff_request = (None, None)
        self._nav = self._nav_after_disarm
        self._say(SEV_INFO, f"Disarmed by {reason}")

    def _request_mode(self, now, nav) -> str | None:
        """PX4 UserModeIntention::change: always while disarmed; armed only if the mode can run."""
        if self._armed:
            can_run = (self._state_ok() and (nav != NavState.OFFBOARD or self.offboard_signal_fresh(now))
                       and (nav != NavState.AUTO_MISSION or self._mission_missing() is None))
            if not can_run:
                if nav == NavState.AUTO_MISSION and self._state_ok():
                    self._say(SEV_CRITICAL, self._mission_missing() or NO_MISSION)  # PX4's health report: why
                return f"Switching to {nav.display_name} is currently not available"
            if nav == self._nav and not self._fs.offboard.active and nav != NavState.AUTO_TAKEOFF:
                return None  # already there: nothing to re-plan (keeps offboard_since)
        self._set_nav(now, nav, user=True)
        return None

    def _set_nav(self, now, nav, user):
        if nav != NavState.AUTO_MISSION and self._mission is not None:
            self._mission.leave()
        self._goto = None  # a Hold entered anew brakes and holds (a reposition is given again in Hold)
        self._nav = nav
        if user:
            self._fs.user_mode_change()  # PX4: the failsafe Holds clear on a mode change (or disarm)
            if nav not in PREVENTS_ARMING and nav != NavState.AUTO_TAKEOFF:
                self._nav_after_disarm = nav
        if nav != NavState.OFFBOARD:
            self._offboard_since = None
        if self._armed:
            self._activate(now)

    def _activate(self, now):
        """Entry action of the current mode while armed: re-plan the reference from where it is."""
        nav = self._nav
        if nav == NavState.OFFBOARD:
            self._offboard_since = now
            if self.attitude_offboard.active:
                pass  # attitude flight: `tick` makes the reference the vehicle's state from now on
            elif self._sp is not None:
                self._spref.stream_speed = 2.0 * self._param("MPC_XY_CRUISE")
                self._ref = self._spref.engage(now, self._ref, self._sp, self._sp_time, self._limits())
            else:
                self._ref = hold_plan(now, self._ref, self._limits(), self._brake_limits())
        elif nav == NavState.AUTO_MISSION:
            self._ref, texts = self._mission.enter(now, self._ref, self._vehicle(), self._navigator_params(),
                                                   self._home[0], self._ceiling_z())
            for sev, text in texts:
                self._say(sev, text)
        elif nav == NavState.AUTO_TAKEOFF:
            self._ref = plan_takeoff(now, self._ref, self._takeoff_z(), self._limits(takeoff=True),
                                     self._takeoff_request[1])
        elif nav == NavState.AUTO_LAND:
            v = self._ref.sample(now).v
            if math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > LAND_BRAKE_SPEED:  # stop first (tick lands)
                self._ref = plan_brake(now, self._ref, self._limits(), self._brake_limits(), kind="land_brake")
            else:
                self._ref = plan_land(now, self._ref, self._param("MPC_LAND_SPEED"), self._limits())
        else:  # POSCTL, AUTO_LOITER: brake like PX4 (braking.py) and hold where it stops
            self._ref = hold_plan(now, self._ref, self._limits(), self._brake_limits())

    def _takeoff_z(self, say=True) -> float:
        """NED z of the takeoff target (PX4 navigator Takeoff::set_takeoff_position); say=False: no
        STATUSTEXT (the geofence check computes the target before the command is accepted)."""
        z_now = self._x[2] if self._x is not None else self._ref.sample(self._ref.t0).x[2]
        alt_now = self.origin_alt_m - z_now
        req_alt = self._takeoff_request[0]
        if req_alt is None:
            d = self._param("MIS_TAKEOFF_ALT")
            alt = alt_now + d
            if say:
                self._say(SEV_INFO, f"Using default takeoff altitude: {d:.1f} m")
        else:
            alt = req_alt
        if alt > alt_now + MAX_TAKEOFF_CLIMB:
            alt = alt_now + MAX_TAKEOFF_CLIMB
            if say:
                self._say(SEV_CRITICAL, f"Takeoff altitude limited to {MAX_TAKEOFF_CLIMB:.0f} m above the vehicle")
        if alt < alt_now:
            alt = alt_now
            if say:
                self._say(SEV_CRITICAL, "Already higher than takeoff altitude")
        return self.origin_alt_m - alt
