"""Hold with a DO_REPOSITION target (MAVSDK action.goto_location): fly to the point with a smooth reference, then
hold there. Pure.

PX4 (Commander.cpp VEHICLE_CMD_DO_REPOSITION, navigator_main.cpp, loiter.cpp): the commander switches to Hold if
param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (refused mode change → TEMPORARILY_REJECTED, "Switching to Hold is
currently not available"), and the navigator's Loiter flies to the point and holds, only while armed and in Hold.
The point is read by reposition.decode_reposition (NaN = keep the current value; a refused point → DENIED with
the reason, nothing moves). In any other mode without the flag the command is accepted and the point ignored
(PX4's Loiter is not running then). The flight is one Leg (leg.py: cruise, brake, final goto; continuous up to
snap) that ends at rest at the point: the Hold. A new Hold entry (a mode change) drops it.
"""
from __future__ import annotations

from .leg import Leg


class Goto:
    """The reposition being flown in Hold: `update(now)` → the reference; `target`, `speed` (m/s) for the next one."""

    def __init__(self, now, ref, target, yaw, limits, brake, speed):
        self.leg = Leg(now, ref, target, yaw, limits, brake, speed, kind="goto")
        self.target = self.leg.target
        self.speed = self.leg.speed_xy

    @property
    def ref(self):
        return self.leg.ref

    def update(self, now):
        return self.leg.update(now)
