"""The setpoints the commander flies or refuses, as typed values (PX4's uORB trajectory_setpoint and
vehicle_attitude_setpoint). Pure data: the MAVLink messages they come from are read by the receiver
(fcu/daemon/setpoint_decode.py, PX4 mavlink_receiver.cpp), which rotates body-frame setpoints into NED.

Conventions: world NED, body FRD, SI units, yaw about +z (down) with b1d = (cos ψ, sin ψ, 0);
R is the 3×3 rotation body FRD → world NED as row tuples; NaN marks an unused entry.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

NAN = math.nan


class TrajectorySetpoint(NamedTuple):
    """PX4 `trajectory_setpoint`: NED position (m), velocity (m/s), acceleration (m/s²), yaw (rad),
    yaw_rate (rad/s); NaN marks an unused entry."""

    position: tuple
    velocity: tuple
    acceleration: tuple
    yaw: float
    yaw_rate: float

    @property
    def has_position(self) -> bool:
        return any(map(math.isfinite, self.position))

    @property
    def has_velocity(self) -> bool:
        return any(map(math.isfinite, self.velocity))

    @property
    def has_acceleration(self) -> bool:
        return any(map(math.isfinite, self.acceleration))

    def same_as(self, other) -> bool:
        """Equality with NaN == NaN (a resend of the same setpoint)."""
        if other is None:
            return False
        a = self.position + self.velocity + self.acceleration + (self.yaw, self.yaw_rate)
        b = other.position + other.velocity + other.acceleration + (other.yaw, other.yaw_rate)
        return all(x == y or (x != x and y != y) for x, y in zip(a, b))


class SetpointDecode(NamedTuple):
    """Outcome of decoding one message.

    accepted: the message refreshes the offboard signal (PX4 publishes offboard_control_mode).
    setpoint: the decoded setpoint when accepted.
    reason: why it was rejected (PX4's log text) — None when accepted or silently ignored.
    ignored: True when the message was not addressed to us (silently dropped, PX4 behaviour).
    """

    accepted: bool
    setpoint: Any = None
    reason: str | None = None
    ignored: bool = False


def yaw_from_R(R) -> float:
    """ZYX Euler yaw of R (body FRD → NED), as PX4's matrix::Eulerf(R)(2)."""
    return math.atan2(R[1][0], R[0][0])


class AttitudeSetpoint(NamedTuple):
    """PX4's reading of SET_ATTITUDE_TARGET: q_d (w, x, y, z; NED → body FRD per MAVLink, i.e. the
    body attitude), body rates (rad/s, NaN = unused), thrust_body (normalised, FRD; NaN = unused)."""

    attitude: bool
    body_rates: bool
    q: tuple
    rates: tuple
    thrust_body: tuple
