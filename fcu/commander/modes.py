"""PX4 navigation states the fcu supports, their HEARTBEAT encoding, and mode-request decoding.

HEARTBEAT (MAVLink minimal.xml HEARTBEAT; PX4 src/modules/mavlink/streams/HEARTBEAT.hpp, `ModeUtil/control_mode.cpp`):
- custom_mode = (main << 16) | (sub << 24) (the px4_custom_mode union, little-endian;
  PX4 src/modules/commander/px4_custom_mode.h).
- base_mode = CUSTOM_MODE_ENABLED (1) | SAFETY_ARMED (128) if armed | the control-mode flags:
  POSCTL → MANUAL_INPUT (64) | STABILIZE (16); AUTO.* → AUTO (4) | GUIDED (8) | STABILIZE (16);
  OFFBOARD → STABILIZE (16) once any position/velocity/acceleration setpoint has been received
  (PX4 derives it from the last offboard_control_mode), else nothing.
- system_status: STANDBY (3) disarmed, ACTIVE (4) armed, CRITICAL (5) armed in failsafe; UNINIT (0)
  before the first vehicle state (PX4: arming state INIT).

Mode requests (PX4 src/modules/commander/Commander.cpp `handle_command` VEHICLE_CMD_DO_SET_MODE): with param1 bit 0
(CUSTOM_MODE_ENABLED) param2 is the main mode and param3 the sub mode (floats, rounded here; PX4
truncates); AUTO with sub 0 means MISSION; an AUTO sub mode PX4 does not know → "Unsupported auto
mode". Without bit 0: AUTO flag → MISSION, MANUAL_INPUT + GUIDED → POSCTL, + STABILIZE → STABILIZED,
MANUAL_INPUT alone → MANUAL. SET_MODE (id 11) is the same with param1 = base_mode and main/sub bytes
taken from custom_mode. p4..p7 are ignored (MAVSDK sends NaN).
"""
from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

# MAV_MODE_FLAG bits (MAVLink common.xml; PX4 vehicle_status / VehicleCommand.msg VEHICLE_MODE_FLAG_*)
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
MAIN_RATTITUDE, MAIN_SIMPLE, MAIN_TERMINATION = 8, 9, 10
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
SUB_FOLLOW_TARGET, SUB_PRECLAND, SUB_VTOL_TAKEOFF = 8, 9, 10

_MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL", MAIN_AUTO: "AUTO",
               MAIN_ACRO: "ACRO", MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED",
               MAIN_RATTITUDE: "RATTITUDE", MAIN_SIMPLE: "SIMPLE", MAIN_TERMINATION: "TERMINATION"}
# AUTO sub modes PX4's DO_SET_MODE accepts (others: "Unsupported auto mode")
_AUTO_SUB_NAMES = {SUB_TAKEOFF: "TAKEOFF", SUB_LOITER: "LOITER", SUB_MISSION: "MISSION", SUB_RTL: "RTL",
                   SUB_LAND: "LAND", SUB_FOLLOW_TARGET: "FOLLOW_TARGET", SUB_PRECLAND: "PRECLAND",
                   **{11 + i: f"EXTERNAL{i + 1}" for i in range(8)}}

# MAV_STATE (MAVLink common.xml): HEARTBEAT.system_status
STATE_UNINIT = 0
STATE_STANDBY = 3
STATE_ACTIVE = 4
STATE_CRITICAL = 5


class NavState(IntEnum):
    """Supported PX4 navigation states (values = PX4 vehicle_status NAVIGATION_STATE_*)."""

    POSCTL = 2  # "Position": here a position hold without sticks
    AUTO_MISSION = 3  # "Mission": the uploaded mission (auto_mission.py)
    AUTO_LOITER = 4  # "Hold"
    OFFBOARD = 14
    AUTO_TAKEOFF = 17
    AUTO_LAND = 18

    @property
    def main_sub(self) -> tuple:
        return _MAIN_SUB[self]

    @property
    def label(self) -> str:
        """PX4 mode string as in pymavlink/QGC (e.g. "AUTO.LOITER")."""
        return _LABELS[self]

    @property
    def display_name(self) -> str:
        """PX4's nav_state_names entry (what PX4 prints, e.g. "Hold")."""
        return _DISPLAY[self]


_MAIN_SUB = {NavState.POSCTL: (MAIN_POSCTL, 0), NavState.AUTO_LOITER: (MAIN_AUTO, SUB_LOITER),
             NavState.AUTO_MISSION: (MAIN_AUTO, SUB_MISSION),
             NavState.OFFBOARD: (MAIN_OFFBOARD, 0), NavState.AUTO_TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
             NavState.AUTO_LAND: (MAIN_AUTO, SUB_LAND)}
_LABELS = {NavState.POSCTL: "POSCTL", NavState.AUTO_LOITER: "AUTO.LOITER", NavState.AUTO_MISSION: "AUTO.MISSION",
           NavState.OFFBOARD: "OFFBOARD",
           NavState.AUTO_TAKEOFF: "AUTO.TAKEOFF", NavState.AUTO_LAND: "AUTO.LAND"}
_DISPLAY = {NavState.POSCTL: "Position", NavState.AUTO_LOITER: "Hold", NavState.AUTO_MISSION: "Mission",
            NavState.OFFBOARD: "Offboard",
            NavState.AUTO_TAKEOFF: "Takeoff", NavState.AUTO_LAND: "Land"}
_BY_MAIN_SUB = {v: k for k, v in _MAIN_SUB.items()}

# Modes that may not be armed in (PX4 mode_req_prevent_arming: RTL, LAND, DESCEND, ...)
PREVENTS_ARMING = frozenset({NavState.AUTO_LAND})


def custom_mode(nav: NavState) -> int:
    """HEARTBEAT.custom_mode: (main << 16) | (sub << 24)."""
    main, sub = _MAIN_SUB[nav]
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom: int) -> tuple:
    """(main, sub) from a HEARTBEAT/SET_MODE custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


def base_mode(nav: NavState, armed: bool, offboard_signal_seen: bool = True) -> int:
    """HEARTBEAT.base_mode as PX4 fills it for `nav`."""
    m = CUSTOM_MODE_ENABLED
    if armed:
        m |= SAFETY_ARMED
    if nav == NavState.POSCTL:
        m |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
    elif nav == NavState.OFFBOARD:
        if offboard_signal_seen:
            m |= STABILIZE_ENABLED
    else:  # AUTO.*
        m |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
    return m


def system_status(armed: bool, failsafe: bool, initialized: bool = True) -> int:
    """HEARTBEAT.system_status (MAV_STATE)."""
    if armed:
        return STATE_CRITICAL if failsafe else STATE_ACTIVE
    return STATE_STANDBY if initialized else STATE_UNINIT


def mode_label(main: int, sub: int) -> str:
    """Readable PX4 mode name for (main, sub), e.g. "AUTO.RTL", "MANUAL", "main 42"."""
    name = _MAIN_NAMES.get(main)
    if name is None:
        return f"main {main}"
    if main == MAIN_AUTO:
        return "AUTO." + _AUTO_SUB_NAMES.get(sub, "READY" if sub == SUB_READY else f"sub {sub}")
    return name


class ModeRequest(NamedTuple):
    """A decoded mode request.

    nav_state: the supported NavState requested, or None.
    label: PX4 name of what was asked for ("AUTO.RTL", "ALTCTL", ...), for messages.
    error: None if `nav_state` is set; else why it is not a mode we fly (PX4's text where PX4 has one).
    rtl: AUTO.RTL was requested (the commander maps it to Land).
    """

    nav_state: NavState | None
    label: str
    error: str | None = None
    rtl: bool = False


def lround(x: float) -> int:
    """C lroundf: to nearest, halves away from zero (Python's round() would round half to even)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _to_byte(x) -> int | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(x):
        return None
    r = lround(x)
    return r if 0 <= r <= 255 else None


def decode_main_sub(main: int, sub: int) -> ModeRequest:
    label = mode_label(main, sub)
    if main == MAIN_AUTO:
        if sub == 0:
            sub = SUB_MISSION
            label = "AUTO.MISSION"
        elif sub not in _AUTO_SUB_NAMES:
            return ModeRequest(None, label, "Unsupported auto mode")
        if sub == SUB_RTL:
            return ModeRequest(None, label, "Return mode not supported", rtl=True)
    elif main == MAIN_POSCTL:
        sub = 0  # PX4 maps the POSCTL main mode to POSCTL whatever the sub mode
    elif main == MAIN_OFFBOARD:
        sub = 0
    nav = _BY_MAIN_SUB.get((main, sub))
    if nav is not None:
        return ModeRequest(nav, nav.label)
    if main in _MAIN_NAMES:
        return ModeRequest(None, label, f"Mode {label} not supported by this vehicle")
    return ModeRequest(None, label, f"Unknown mode (main {main}, sub {sub})")


def decode_do_set_mode(param1, param2, param3) -> ModeRequest:
    """MAV_CMD_DO_SET_MODE (176) params → ModeRequest (p4..p7 are not read)."""
    base = _to_byte(param1)
    if base is None:
        return ModeRequest(None, "?", "DO_SET_MODE: invalid mode flags (param1)")
    if base & CUSTOM_MODE_ENABLED:
        main, sub = _to_byte(param2), _to_byte(param3)
        if main is None or sub is None:
            return ModeRequest(None, "?", "DO_SET_MODE: invalid custom mode (param2/param3)")
        return decode_main_sub(main, sub)
    # base-mode flags only (PX4's fallback path)
    if base & AUTO_ENABLED:
        return ModeRequest(NavState.AUTO_MISSION, NavState.AUTO_MISSION.label)
    if base & MANUAL_INPUT_ENABLED:
        if base & GUIDED_ENABLED:
            return ModeRequest(NavState.POSCTL, NavState.POSCTL.label)
        name = "STABILIZED" if base & STABILIZE_ENABLED else "MANUAL"
        return ModeRequest(None, name, f"Mode {name} not supported by this vehicle")
    return ModeRequest(None, "?", "DO_SET_MODE: no mode given (param1 has neither custom nor base mode flags)")


def decode_set_mode(base: int, custom: int) -> ModeRequest:
    """SET_MODE (11) → ModeRequest, as PX4 turns it into DO_SET_MODE(base, main byte, sub byte)."""
    main, sub = decode_custom_mode(int(custom))
    return decode_do_set_mode(int(base) & 0xFF, main, sub)
