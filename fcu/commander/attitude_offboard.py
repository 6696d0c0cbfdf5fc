"""Attitude offboard: what the commander does with SET_ATTITUDE_TARGET (issue 19). Pure: no sockets, no clock.

PX4 (src/modules/mavlink/mavlink_receiver.cpp `handle_message_set_attitude_target`, PX4-Autopilot d96ba2d;
src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp):
- attitude = !(type_mask & ATTITUDE_IGNORE 128); body_rates = !(mask & 1) && !(mask & 2). With an attitude PX4
  publishes offboard_control_mode{attitude} and, in OFFBOARD only, the attitude setpoint (q_d, yaw_sp_move_rate
  = body_yaw_rate unless bit 4, thrust_body = (0, 0, −thrust) for a multicopter unless THROTTLE_IGNORE 64, or
  thrust_body[] with THRUST_BODY_SET 32); with body rates only, offboard_control_mode{body_rate} and the rate
  setpoint; neither: nothing (the message is dropped).
- The offboard signal is the last offboard_control_mode, whichever setpoint type published it: fresh for
  COM_OF_LOSS_T. So a stream of attitudes keeps OFFBOARD alive exactly like a stream of positions, the last type
  received is the one flown, and when the attitudes stop (and nothing else comes) the offboard-loss failsafe fires.

Here (`AttitudeOffboard`, called from Commander.on_attitude_setpoint / on_trajectory_setpoint / tick):
- A valid SET_ATTITUDE_TARGET refreshes the offboard signal (also outside OFFBOARD: pre-streaming), and makes
  attitude the flown setpoint type; a valid position/velocity/acceleration setpoint makes it position again.
- In OFFBOARD with attitude flown, each tick gives the controller the `AttitudeTarget` (Lee's attitude mode,
  fcu/core/attitude_control.py) and sets the commander's reference to the vehicle's own state (`state_reference`):
  position and velocity as measured, acceleration g e3 − (f/m̂) R e3 (what the commanded thrust does), heading as
  flown. Everything that starts from the reference then starts from the vehicle: a switch back to position
  setpoints blends from where the vehicle is and what it does (with the position controller's A = m̂(ẍ_d − g e3)
  = −f R e3 at the switch, i.e. the same thrust and tilt: no jump), the Hold of the offboard-loss failsafe, of a
  user mode change and of the geofence brakes from it, and the geofence monitor predicts the stop from it.
- Refused, with a reason (STATUSTEXT, rate limited with the other refusals), counted (`refused`), and without
  refreshing the offboard signal, so nothing of it reaches the motors (our additions to PX4, which would fly
  them): a quaternion with a non-finite entry or a norm off 1 by more than QUAT_NORM_TOL (PX4 reads q as is);
  a non-finite thrust or one outside [0, 1] (MAVLink: "normalized to 0 .. 1 (-1 .. 1 for vehicles capable of
  reverse thrust)"; these rotors are not); a thrust_body with a non-finite entry or a z outside [−1, 0]; an
  infinite or absurd (> MAX_RATE) body rate. Neither attitude nor body rates: refused by the receiver's decoder
  (PX4 drops it silently).

Conventions: NED/FRD, e3 down, quaternions w-x-y-z (body FRD → NED), SI units.
"""
from __future__ import annotations

import math

from fcu.core.attitude_control import attitude_setpoint_from_decode

from .reference_model import BlendedReference

QUAT_NORM_TOL = 0.1  # |‖q‖ − 1| above this: not a unit quaternion (refused); below: normalised
MAX_RATE = 1e3  # rad/s: a body rate beyond this is garbage (as setpoint_decode.MAX_YAW_RATE)
PREFIX = "SET_ATTITUDE_TARGET "


def check_attitude_setpoint(sp) -> str | None:
    """Why `sp` (fcu.commander.setpoint.AttitudeSetpoint) cannot be flown, or None."""
    if sp.attitude:
        q = sp.q
        if not all(math.isfinite(c) for c in q):
            return PREFIX + "non-finite quaternion"
        n = math.sqrt(sum(c * c for c in q))
        if abs(n - 1.0) > QUAT_NORM_TOL:
            return PREFIX + f"quaternion norm {n:.3g} is not 1"
    if any(math.isinf(r) or abs(r) > MAX_RATE for r in sp.rates):  # NaN = not given (passes both tests)
        return PREFIX + "body rate out of range"
    tb = sp.thrust_body
    if all(math.isnan(c) for c in tb):
        return None  # THROTTLE_IGNORE: PX4's thrust 0
    if not all(math.isfinite(c) for c in tb):
        return PREFIX + "non-finite thrust"
    if not -1.0 <= tb[2] <= 0.0:
        return PREFIX + f"thrust {-tb[2]:.3g} outside [0, 1]"
    return None


class AttitudeOffboard:
    """The attitude setpoint being flown and the bookkeeping around it (module docstring). `gravity` (m/s²) is
    the world's g, for the acceleration of `state_reference`."""

    def __init__(self, gravity: float = 9.81):
        self.gravity = float(gravity)
        self.active = False  # the last valid offboard setpoint was an attitude one
        self.setpoint = None  # AttitudeSetpointRef, from its arrival time
        self.accepted = 0
        self.refused = 0
        self._Rd_now = None  # R_d sampled at the last target(): set while the setpoint is flown

    def accept(self, now: float, sp, vehicle_R=None) -> str | None:
        """A decoded SET_ATTITUDE_TARGET at vehicle time `now`: None if taken (attitude now the flown type), else the
        reason it is refused (counted). vehicle_R: the vehicle's attitude (rows), where a body-rate-only setpoint
        starts when no attitude is being tracked."""
        why = check_attitude_setpoint(sp)
        if why is None and not sp.attitude and self._Rd_now is None and vehicle_R is None:
            why = PREFIX + "body rates need the vehicle's attitude"
        if why is not None:
            self.refused += 1
            return why
        # body rates alone continue from the R_d being flown, at `now` (not at the last tick: a 20 ms stream would
        # lose a control step of turning per message), or, when none is flown, from the vehicle's attitude
        flown = self.active and self._Rd_now is not None and self.setpoint is not None
        Rd_now = self.setpoint.sample(now).Rd if flown else vehicle_R
        self.setpoint = attitude_setpoint_from_decode(now, sp, Rd_now)
        self.active = True
        self.accepted += 1
        return None

    def position_setpoint(self) -> None:
        """A valid position/velocity/acceleration setpoint was taken: position is the flown type again."""
        self.active = False
        self._Rd_now = None

    def target(self, now: float):
        """The AttitudeTarget at vehicle time `now`."""
        tgt = self.setpoint.sample(now)
        self._Rd_now = tgt.Rd
        return tgt

    def state_reference(self, now, x, v, R, yaw, thrust, hover_thrust) -> BlendedReference:
        """The vehicle's own state as a reference from `now` (module docstring): tails (x, v, a) per axis with
        a = g e3 − (f/m̂) R e3 (f = thrust, m̂ = hover_thrust / g; a = 0 before a thrust is known), heading yaw."""
        g = self.gravity
        a = (0.0, 0.0, 0.0)
        if thrust is not None and hover_thrust is not None and hover_thrust > 0.0 and math.isfinite(thrust):
            k = g * thrust / hover_thrust  # f / m̂
            a = (-k * R[0][2], -k * R[1][2], g - k * R[2][2])
        tails = tuple((x[i], v[i], a[i]) for i in range(3)) + ((yaw, 0.0, 0.0),)
        return BlendedReference(now, now, tails, kind="attitude")
