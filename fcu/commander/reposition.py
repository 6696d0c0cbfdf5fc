"""MAV_CMD_DO_REPOSITION (192, "goto"): where to go, as PX4 reads the command. Pure.

PX4 splits it: the commander switches to Hold (AUTO.LOITER) if param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
(bit 0) and answers the command; the navigator (navigator_main.cpp, VEHICLE_CMD_DO_REPOSITION) takes the point,
only while armed, and Loiter flies there and holds. The navigator's reading, reproduced by `decode_reposition`:

- p5, p6 latitude/longitude (deg; COMMAND_INT carries degE7, the receiver divides), p7 altitude: AMSL for
  MAV_FRAME_GLOBAL(_INT) and COMMAND_LONG; above home for MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT).
- lat and lon finite → go there, at p7 if finite, else at the vehicle's current altitude.
- lat/lon NaN but p7 or p4 finite → keep the current Hold setpoint's horizontal position (the target the
  reference rests at, else the vehicle's position) and change the altitude (p7) and/or the heading (p4).
- all NaN → pause: stop where braking now would stop (PX4 preproject_stop_point), at the current altitude.
- p4 yaw (rad, as PX4 reads it; NaN keeps the heading).
- p1 ground speed (m/s) if finite and > 0 (at most MPC_XY_VEL_MAX here), else the default cruise speed
  (MPC_XY_CRUISE) when entering Hold, or the speed already set when in Hold.
- ±Inf in p5, p6 or p7 is refused (ours: PX4 reads it like NaN, "keep"); NaN in only one of lat/lon too.
- The target must pass the geofence (PX4 geofence_allows_position: "Reposition is outside geofence"); PX4 then
  ignores the point after the commander already accepted the command; here the command is refused (DENIED),
  as the commander refuses a NAV_TAKEOFF outside the fence, so the client learns it at once.

Flying it is a leg (leg.py) from the current reference to the target that ends at rest there: the Hold.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .geofence import Geofence, check_point
from .map_projection import FRAME_GLOBAL, FRAME_GLOBAL_INT, RELATIVE_FRAMES, global_to_ned

CHANGE_MODE_FLAG = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


class Reposition(NamedTuple):
    """accepted: the command is answered ACCEPTED. target: NED point to fly to and hold (None: nothing to fly,
    e.g. disarmed). yaw: rad or None (keep). speed: m/s (horizontal cruise). change_mode: switch to Hold.
    reason: why it was refused, or a note."""

    accepted: bool
    target: tuple | None = None
    yaw: float | None = None
    speed: float | None = None
    change_mode: bool = True
    reason: str | None = None


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _infinite(v) -> bool:
    try:
        return math.isinf(float(v))
    except (TypeError, ValueError):
        return False


def decode_reposition(params7, origin, home_z: float, vehicle_x, hold_target=None, stop_point=None,
                      frame: int = FRAME_GLOBAL, armed: bool = True, in_hold: bool = False,
                      current_speed: float | None = None, default_speed: float = 5.0, max_speed: float = 12.0,
                      fence: Geofence | None = None) -> Reposition:
    """The reposition PX4 would fly (module docstring). params7: p1..p7 (p5, p6 in degrees); origin: the local
    frame's (lat0, lon0, alt0 AMSL); home_z: home's NED z; vehicle_x: NED position; hold_target: the NED point
    the current reference rests at (or None); stop_point: where braking now would stop (NED; default the
    vehicle position)."""
    p = []
    for c in list(params7)[:7]:
        try:
            p.append(float(c))
        except (TypeError, ValueError):
            p.append(math.nan)
    p += [math.nan] * (7 - len(p))
    p1, p2, _, p4, lat, lon, alt = p
    change_mode = _finite(p2) and (int(p2) & CHANGE_MODE_FLAG) != 0
    if not armed:  # PX4's navigator takes the point only while armed; the mode change still happens
        return Reposition(True, None, None, None, change_mode, "not armed: mode change only")
    if frame not in RELATIVE_FRAMES and frame not in (FRAME_GLOBAL, FRAME_GLOBAL_INT):
        return Reposition(False, reason=f"DO_REPOSITION: frame {frame} not supported (global frames only)")
    if any(_infinite(c) for c in (lat, lon, alt)):  # NaN means "keep"; ±Inf is no value at all (ours: PX4 keeps)
        return Reposition(False, reason="DO_REPOSITION: latitude/longitude/altitude infinite")
    if _finite(lat) != _finite(lon):
        return Reposition(False, reason="DO_REPOSITION: latitude and longitude must both be given or both NaN")
    if _finite(lat) and not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return Reposition(False, reason="DO_REPOSITION: latitude/longitude out of range")
    if _finite(alt) and not abs(alt) <= 1e5:
        return Reposition(False, reason="DO_REPOSITION: altitude out of range")
    x = tuple(float(c) for c in vehicle_x)
    if _finite(lat):
        tx, ty, tz = global_to_ned(origin, lat, lon, alt if _finite(alt) else 0.0, frame, home_z)
        target = (tx, ty, tz if _finite(alt) else x[2])
    elif _finite(alt) or _finite(p4):
        h = hold_target if hold_target is not None and all(_finite(c) for c in hold_target[:2]) else x
        tz = global_to_ned(origin, math.nan, math.nan, alt, frame, home_z)[2] if _finite(alt) else x[2]
        target = (float(h[0]), float(h[1]), tz)
    else:
        s = stop_point if stop_point is not None else x
        target = (float(s[0]), float(s[1]), x[2])
    if _finite(p1) and p1 > 0.0:
        speed = min(p1, max_speed)
    else:
        speed = current_speed if (in_hold and current_speed is not None) else default_speed
    yaw = float(p4) if _finite(p4) else None
    if fence is not None and fence.enabled:
        why = check_point(fence, target, "reposition target")
        if why is not None:
            return Reposition(False, target, yaw, speed, change_mode, "Reposition is outside geofence")
    return Reposition(True, target, yaw, speed, change_mode)
