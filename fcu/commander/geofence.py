"""The geofence: a box in the local NED frame and a speed limit that setpoints must respect. Pure.

Issue 7: anything that moves the reference is checked *when it arrives* (never per control tick) and
refused with a reason if it would leave the fence:

- SET_POSITION_TARGET_LOCAL_NED (`check_setpoint`): every given position component must lie inside
  [box_min, box_max] (NED, m; +z is down, so box_min[2] is the ceiling and box_max[2] the floor), and
  the norm of the given velocity components must not exceed `max_speed` (m/s).
- The reference a setpoint would start (`check_point`, called by the commander on the point where the new
  reference would come to rest if this were the last setpoint: it coasts COM_OF_LOSS_T, then the offboard
  failsafe's Hold brakes it): a velocity-only stream, or position setpoints with a velocity feed-forward,
  extrapolate until that Hold stops them, so a setpoint is also refused when that path leaves the box.
  (Checked at the end of the coast and at the stop; an acceleration feed-forward that turns the tail
  round within COM_OF_LOSS_T could reach slightly further in between.)
- NAV_TAKEOFF and AUTO.TAKEOFF (`check_point` on the takeoff target: the vehicle's x, y and the target z).

Reasons are fixed strings per fence and axis, so the commander's rate limit (one STATUSTEXT per reason
per second) applies to a stream of refusals. Setpoints that are refused are not valid offboard
setpoints: they do not refresh the offboard signal, as any other rejected setpoint.

Not a PX4 feature in this form: PX4's geofence is a cylinder around home with a breach action
(GF_ACTION); here the fence refuses what would breach it, so nothing in OFFBOARD is ever flown outside.
Land, Hold and the failsafe actions are never refused (they must work whatever the fence says).
"""
from __future__ import annotations

import math
from typing import NamedTuple

AXES = ("north", "east", "down")


class Geofence(NamedTuple):
    """enabled: check anything at all; box_min / box_max: NED corners (m), box_min < box_max per axis;
    max_speed: limit on the norm of a setpoint's velocity (m/s)."""

    enabled: bool = False
    box_min: tuple = (-math.inf, -math.inf, -math.inf)
    box_max: tuple = (math.inf, math.inf, math.inf)
    max_speed: float = math.inf

    @classmethod
    def from_config(cls, cfg) -> "Geofence":
        """From the `fcu.geofence.*` keys; ValueError (naming the key) if the box is empty."""
        lo = tuple(float(c) for c in cfg["fcu.geofence.box_min"])
        hi = tuple(float(c) for c in cfg["fcu.geofence.box_max"])
        return cls.checked(bool(cfg["fcu.geofence.enabled"]), lo, hi, float(cfg["fcu.geofence.max_speed"]))

    @classmethod
    def checked(cls, enabled, box_min, box_max, max_speed) -> "Geofence":
        lo, hi = tuple(box_min), tuple(box_max)
        if len(lo) != 3 or len(hi) != 3:
            raise ValueError("fcu.geofence.box_min/box_max: 3 numbers each (NED, m)")
        for i, name in enumerate(AXES):
            if not lo[i] < hi[i]:
                raise ValueError(f"fcu.geofence.box_min: {name} {lo[i]:g} must be < box_max {hi[i]:g} (NED, m)")
        if not max_speed > 0.0:
            raise ValueError(f"fcu.geofence.max_speed: must be > 0 (got {max_speed!r})")
        return cls(bool(enabled), lo, hi, float(max_speed))

    def reason_outside(self, axis: int, what: str = "setpoint") -> str:
        """The refusal text for `axis` (0 north, 1 east, 2 down), constant for a fence."""
        return (f"Geofence: {what} {AXES[axis]} outside [{self.box_min[axis]:g}, {self.box_max[axis]:g}] m, "
                "refused")

    def reason_speed(self) -> str:
        return f"Geofence: setpoint speed above {self.max_speed:g} m/s, refused"


def check_point(fence: Geofence, x, what: str = "setpoint") -> str | None:
    """None if the NED point `x` (m; NaN components = unconstrained, not checked) is inside the fence,
    else the reason. Always None for a disabled fence."""
    if not fence.enabled:
        return None
    lo, hi = fence.box_min, fence.box_max
    for i in range(3):
        c = x[i]
        if c == c and not lo[i] <= c <= hi[i]:  # NaN compares False: skipped; ±inf is outside any box
            return fence.reason_outside(i, what)
    return None


def check_setpoint(fence: Geofence, sp) -> str | None:
    """Static check of a `TrajectorySetpoint` (NaN = unused entry): given position inside the box, given
    velocity no faster than max_speed. None if it passes (or the fence is off), else the reason."""
    if not fence.enabled:
        return None
    why = check_point(fence, sp.position)
    if why is not None:
        return why
    s2 = 0.0
    for c in sp.velocity:
        if c == c:
            s2 += c * c
    if s2 > fence.max_speed * fence.max_speed:
        return fence.reason_speed()
    return None


def stopping_point(x, v, brake_h: float, brake_up: float, brake_down: float, factor: float = 1.0,
                   t_min: float = 0.0) -> tuple:
    """Where a reference at x moving at v (NED, m and m/s) comes to rest if it brakes now, all axes in one
    common time T (as the reference model plans them): T = max(t_min, factor·|v_h|/brake_h,
    factor·|v_z|/a_z) with a_z = brake_up for a descent (v_z > 0 is braked upwards) else brake_down (m/s²),
    and each axis covers v·T/2. factor 1, t_min 0 on one axis: the ideal stop v²/(2a). The commander uses
    factor and t_min to bound its Hold's smooth C⁴ stop from above."""
    vx, vy, vz = v
    a_z = brake_up if vz > 0.0 else brake_down
    T = max(t_min, factor * math.hypot(vx, vy) / brake_h if brake_h > 0.0 else 0.0,
            factor * abs(vz) / a_z if a_z > 0.0 else 0.0)
    h = 0.5 * T
    return (x[0] + vx * h, x[1] + vy * h, x[2] + vz * h)
