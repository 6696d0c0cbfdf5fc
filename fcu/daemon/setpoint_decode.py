"""PX4's reading of SET_POSITION_TARGET_LOCAL_NED (id 84) and SET_ATTITUDE_TARGET (id 82), as pure functions: the
receiver's half of the seam (fcu/daemon/receiver.py), which hands the commander the typed setpoints of
fcu/commander/setpoint.py.

Follows PX4 src/modules/mavlink/mavlink_receiver.cpp `handle_message_set_position_target_local_ned`, and
MAVLink common.xml (SET_POSITION_TARGET_LOCAL_NED, POSITION_TARGET_TYPEMASK):

- Target ids: accepted iff target_system ∈ {own sysid, 0} and target_component ∈ {own compid, 0};
  otherwise the message is silently ignored (no log, does not refresh the offboard signal).
- MAV_FRAME_LOCAL_NED (1): each of x/y/z, vx/vy/vz, afx/afy/afz is its value unless its own ignore bit
  is set (then NaN).
- MAV_FRAME_BODY_NED (8): position is always NaN. Velocity is used only if *none* of the VX/VY/VZ
  ignore bits is set (PX4 tests `type_mask & (VX|VY|VZ)`, so one set bit drops all three), and is
  rotated by the current yaw only: vN = cosψ vx − sinψ vy, vE = sinψ vx + cosψ vy, vD = vz.
  Acceleration likewise needs none of AX/AY/AZ ignored and is rotated by the full attitude R
  (body FRD → NED). (Read as "any not ignored" the velocity rule would differ; the PX4 code says all;
  we follow the code.)
- Any other frame → rejected: "SET_POSITION_TARGET_LOCAL_NED coordinate frame %d unsupported".
- yaw = NaN if YAW_IGNORE (1024) else the value (absolute NED yaw in both frames); yaw_rate likewise
  with YAW_RATE_IGNORE (2048).
- Acceleration used and FORCE_SET (512) → rejected: "SET_POSITION_TARGET_LOCAL_NED force not supported".
- None of position/velocity/acceleration → rejected: "SET_POSITION_TARGET_LOCAL_NED invalid".

Additions to PX4 for safety: an infinite value in a used field rejects the message ("... non-finite
value"), since PX4's NaN-means-unused convention cannot express ±inf; so does an absurd magnitude
("... value out of range": |position| > 1e5 m, |velocity| or |acceleration| > 1e3, |yaw| > 1e4 rad,
|yaw_rate| > 1e3 rad/s).

Conventions: world NED, body FRD, SI units, yaw about +z (down) with b1d = (cos ψ, sin ψ, 0);
R is the 3×3 rotation body FRD → world NED as row tuples.
"""
from __future__ import annotations

import math
from functools import partial

from pymavlink.dialects.v20 import common as mavlink2

from fcu.commander.setpoint import AttitudeSetpoint, SetpointDecode, TrajectorySetpoint, yaw_from_R

NAN = math.nan

X_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE  # 1
Y_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE  # 2
Z_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE  # 4
VX_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE  # 8
VY_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE  # 16
VZ_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE  # 32
AX_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE  # 64
AY_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE  # 128
AZ_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE  # 256
FORCE_SET = mavlink2.POSITION_TARGET_TYPEMASK_FORCE_SET  # 512
YAW_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE  # 1024
YAW_RATE_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE  # 2048

FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED  # 1
FRAME_BODY_NED = mavlink2.MAV_FRAME_BODY_NED  # 8

ATT_ROLL_RATE_IGNORE = 1
ATT_PITCH_RATE_IGNORE = 2
ATT_YAW_RATE_IGNORE = 4
ATT_THRUST_BODY_SET = 32
ATT_THROTTLE_IGNORE = 64
ATT_ATTITUDE_IGNORE = 128

MSG_INVALID = "SET_POSITION_TARGET_LOCAL_NED invalid"
MSG_FORCE = "SET_POSITION_TARGET_LOCAL_NED force not supported"
MSG_FRAME = "SET_POSITION_TARGET_LOCAL_NED coordinate frame {} unsupported"
MSG_NONFINITE = "SET_POSITION_TARGET_LOCAL_NED non-finite value"
MSG_RANGE = "SET_POSITION_TARGET_LOCAL_NED value out of range"
# Sanity bounds (ours, not PX4's): beyond these a setpoint is garbage, not a flight plan.
MAX_POSITION = 1e5  # m
MAX_VELOCITY = 1e3  # m/s
MAX_ACCELERATION = 1e3  # m/s²
MAX_YAW = 1e4  # rad (any heading, but not a float-precision wreck)
MAX_YAW_RATE = 1e3  # rad/s


_VALUE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


def _field(msg, name, default=0):
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)


def target_ok(target_system: int, target_component: int, sysid: int, compid: int) -> bool:
    """PX4's setpoint addressing: own id or broadcast (0), for both system and component."""
    return target_system in (sysid, 0) and target_component in (compid, 0)


def decode_position_target_local_ned(msg, current_yaw: float | None = None, current_R=None, sysid: int = 1,
                                     compid: int = 1) -> SetpointDecode:
    """Decode a SET_POSITION_TARGET_LOCAL_NED (pymavlink message object or a dict of its fields).

    current_yaw (rad) and current_R (body → NED) are the vehicle's attitude now; needed only for
    MAV_FRAME_BODY_NED (yaw defaults to the yaw of R when only R is given; with neither, a BODY_NED
    message using velocity/acceleration is rejected).
    """
    get = msg.get if isinstance(msg, dict) else partial(getattr, msg)  # `_field`, resolved once per message
    if not target_ok(int(get("target_system", 0)), int(get("target_component", 0)), sysid, compid):
        return SetpointDecode(False, ignored=True)
    mask = int(get("type_mask", 0))
    frame = int(get("coordinate_frame", 0))
    x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate = [float(get(n, NAN)) for n in _VALUE_FIELDS]
    if frame == FRAME_LOCAL_NED:
        pos = (NAN if mask & X_IGNORE else x, NAN if mask & Y_IGNORE else y, NAN if mask & Z_IGNORE else z)
        vel = (NAN if mask & VX_IGNORE else vx, NAN if mask & VY_IGNORE else vy, NAN if mask & VZ_IGNORE else vz)
        acc = (NAN if mask & AX_IGNORE else ax, NAN if mask & AY_IGNORE else ay, NAN if mask & AZ_IGNORE else az)
    elif frame == FRAME_BODY_NED:
        pos = (NAN, NAN, NAN)
        use_vel = not (mask & (VX_IGNORE | VY_IGNORE | VZ_IGNORE))
        use_acc = not (mask & (AX_IGNORE | AY_IGNORE | AZ_IGNORE))
        if (use_vel or use_acc) and current_yaw is None and current_R is not None:
            current_yaw = yaw_from_R(current_R)
        if use_vel:
            if current_yaw is None:
                return SetpointDecode(False, reason="SET_POSITION_TARGET_LOCAL_NED BODY_NED needs the attitude")
            c, s = math.cos(current_yaw), math.sin(current_yaw)
            vel = (c * vx - s * vy, s * vx + c * vy, vz)
        else:
            vel = (NAN, NAN, NAN)
        if use_acc:
            if current_R is None:
                return SetpointDecode(False, reason="SET_POSITION_TARGET_LOCAL_NED BODY_NED needs the attitude")
            R = current_R
            acc = tuple(R[i][0] * ax + R[i][1] * ay + R[i][2] * az for i in range(3))
        else:
            acc = (NAN, NAN, NAN)
    else:
        return SetpointDecode(False, reason=MSG_FRAME.format(frame))
    yaw_sp = NAN if mask & YAW_IGNORE else yaw
    yaw_rate_sp = NAN if mask & YAW_RATE_IGNORE else yaw_rate
    sp = TrajectorySetpoint(pos, vel, acc, yaw_sp, yaw_rate_sp)
    # The checks below are TrajectorySetpoint.has_* and any() over the fields, written out (issue 14): the same
    # outcome, in the same order of precedence (tests/test_setpoint_decode_*.py).
    isfinite, isinf = math.isfinite, math.isinf
    has_acc = isfinite(acc[0]) or isfinite(acc[1]) or isfinite(acc[2])
    if has_acc and mask & FORCE_SET:
        return SetpointDecode(False, reason=MSG_FORCE)
    if not (has_acc or isfinite(pos[0]) or isfinite(pos[1]) or isfinite(pos[2]) or isfinite(vel[0])
            or isfinite(vel[1]) or isfinite(vel[2])):
        return SetpointDecode(False, reason=MSG_INVALID)
    for v in (*pos, *vel, *acc, yaw_sp, yaw_rate_sp):
        if isinf(v):
            return SetpointDecode(False, reason=MSG_NONFINITE)
    for values, bound in ((pos, MAX_POSITION), (vel, MAX_VELOCITY), (acc, MAX_ACCELERATION)):
        for v in values:
            if abs(v) > bound:  # NaN compares False: unused entries pass
                return SetpointDecode(False, reason=MSG_RANGE)
    if abs(yaw_sp) > MAX_YAW or abs(yaw_rate_sp) > MAX_YAW_RATE:
        return SetpointDecode(False, reason=MSG_RANGE)
    return SetpointDecode(True, sp)


def decode_attitude_target(msg, sysid: int = 1, compid: int = 1) -> SetpointDecode:
    """Decode SET_ATTITUDE_TARGET as PX4 does (mavlink_receiver.cpp `handle_message_set_attitude_target`;
    ATTITUDE_TARGET_TYPEMASK of common.xml); the commander flies it (fcu/commander/attitude_offboard.py).

    attitude = !(mask & 128); body_rates = !(mask & 1) && !(mask & 2). Neither → rejected (PX4 drops
    it silently; we give a reason). Thrust: THRUST_BODY_SET → thrust_body[], else unless
    THROTTLE_IGNORE a quadrotor's thrust_body = (0, 0, -thrust).
    """
    if not target_ok(int(_field(msg, "target_system")), int(_field(msg, "target_component")), sysid, compid):
        return SetpointDecode(False, ignored=True)
    mask = int(_field(msg, "type_mask"))
    attitude = not (mask & ATT_ATTITUDE_IGNORE)
    body_rates = not (mask & ATT_ROLL_RATE_IGNORE) and not (mask & ATT_PITCH_RATE_IGNORE)
    if not (attitude or body_rates):
        return SetpointDecode(False, reason="SET_ATTITUDE_TARGET: neither attitude nor body rates")
    q = tuple(float(c) for c in _field(msg, "q", (1.0, 0.0, 0.0, 0.0)))
    rates = (NAN if mask & ATT_ROLL_RATE_IGNORE else float(_field(msg, "body_roll_rate")),
             NAN if mask & ATT_PITCH_RATE_IGNORE else float(_field(msg, "body_pitch_rate")),
             NAN if mask & ATT_YAW_RATE_IGNORE else float(_field(msg, "body_yaw_rate")))
    if mask & ATT_THRUST_BODY_SET and attitude:
        thrust = tuple(float(c) for c in _field(msg, "thrust_body", (NAN, NAN, NAN)))
    elif not mask & ATT_THROTTLE_IGNORE:
        thrust = (0.0, 0.0, -float(_field(msg, "thrust")))
    else:
        thrust = (NAN, NAN, NAN)
    return SetpointDecode(True, AttitudeSetpoint(attitude, body_rates, q if attitude else (NAN,) * 4, rates,
                                                 thrust))
