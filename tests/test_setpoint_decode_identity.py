"""setpoint_decode.decode_position_target_local_ned, made cheaper for issue 14 (fields read once, its checks written
out), decides every message as it did before: the code as first written is kept here, the long way, and both read
many random messages (dicts and pymavlink messages, every frame and mask bit, NaN, ±inf, out-of-range values and
fields that are not numbers)."""
from __future__ import annotations

import math
import random

from pymavlink.dialects.v20 import common as mav

from fcu.commander.setpoint import SetpointDecode, TrajectorySetpoint, yaw_from_R
from fcu.core.linalg import quat_to_R
from fcu.daemon.setpoint_decode import (AX_IGNORE, AY_IGNORE, AZ_IGNORE, FORCE_SET, FRAME_BODY_NED, FRAME_LOCAL_NED,
                                        MAX_ACCELERATION, MAX_POSITION, MAX_VELOCITY, MAX_YAW, MAX_YAW_RATE,
                                        MSG_FORCE, MSG_FRAME, MSG_INVALID, MSG_NONFINITE, MSG_RANGE, NAN, VX_IGNORE,
                                        VY_IGNORE, VZ_IGNORE, X_IGNORE, Y_IGNORE, YAW_IGNORE, YAW_RATE_IGNORE,
                                        Z_IGNORE, _field, decode_position_target_local_ned, target_ok)


def _decode_as_before(msg, current_yaw: float | None = None, current_R=None, sysid: int = 1,
                                     compid: int = 1) -> SetpointDecode:
    """Decode a SET_POSITION_TARGET_LOCAL_NED (pymavlink message object or a dict of its fields).

    current_yaw (rad) and current_R (body → NED) are the vehicle's attitude now; needed only for
    MAV_FRAME_BODY_NED (yaw defaults to the yaw of R when only R is given; with neither, a BODY_NED
    message using velocity/acceleration is rejected).
    """
    if not target_ok(int(_field(msg, "target_system")), int(_field(msg, "target_component")), sysid, compid):
        return SetpointDecode(False, ignored=True)
    mask = int(_field(msg, "type_mask"))
    frame = int(_field(msg, "coordinate_frame"))
    vals = [float(_field(msg, n, NAN)) for n in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw",
                                                  "yaw_rate")]
    x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate = vals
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
    if sp.has_acceleration and mask & FORCE_SET:
        return SetpointDecode(False, reason=MSG_FORCE)
    if not (sp.has_position or sp.has_velocity or sp.has_acceleration):
        return SetpointDecode(False, reason=MSG_INVALID)
    if any(math.isinf(v) for v in pos + vel + acc + (yaw_sp, yaw_rate_sp)):
        return SetpointDecode(False, reason=MSG_NONFINITE)
    for values, bound in ((pos, MAX_POSITION), (vel, MAX_VELOCITY), (acc, MAX_ACCELERATION), ((yaw_sp,), MAX_YAW),
                          ((yaw_rate_sp,), MAX_YAW_RATE)):
        if any(abs(v) > bound for v in values):  # NaN compares False: unused entries pass
            return SetpointDecode(False, reason=MSG_RANGE)
    return SetpointDecode(True, sp)



FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


def _outcome(f, *args):
    try:
        return repr(f(*args))  # repr: NaN entries compare as text, bits of every float included
    except (TypeError, ValueError) as e:
        return type(e).__name__


def test_setpoint_decode_is_the_long_way():
    rng = random.Random(22)
    link = mav.MAVLink(None, srcSystem=245, srcComponent=190)
    link.robust_parsing = True

    def value():
        if rng.random() < 0.85:
            return rng.uniform(-10, 10)
        return rng.choice((rng.uniform(-10, 10), rng.uniform(-2e5, 2e5), rng.uniform(-2e3, 2e3), 0.0, -0.0, NAN,
                           math.inf, -math.inf, 1e4 + 1.0, rng.uniform(-1, 1) * 1e38))
    seen = set()
    for i in range(6000):
        fields = {n: value() for n in FIELDS}
        mask = rng.getrandbits(12) if rng.random() < 0.7 else rng.choice((0, 2552, 3576, 0b110111000111, 512 | 63))
        frame = rng.choice((FRAME_LOCAL_NED, FRAME_LOCAL_NED, FRAME_BODY_NED, 0, 7, 9))
        tgt = rng.choice(((1, 1), (1, 1), (0, 0), (2, 1), (1, 5)))
        msg = dict(fields, target_system=tgt[0], target_component=tgt[1], coordinate_frame=frame, type_mask=mask)
        if i % 3 == 0:  # a pymavlink message (float32 fields, as on the wire)
            msg = mav.MAVLink_set_position_target_local_ned_message(1, tgt[0], tgt[1], frame, mask,
                                                                    *(fields[n] for n in FIELDS))
        elif i % 7 == 0:  # garbage and missing fields
            msg[rng.choice(FIELDS + ("type_mask", "coordinate_frame"))] = rng.choice(("x", None, "1.5", [1.0]))
            msg.pop(rng.choice(FIELDS + ("target_system",)), None)
        q = [rng.uniform(-1, 1) for _ in range(4)]
        n = math.sqrt(sum(c * c for c in q))
        R = quat_to_R([c / n for c in q])
        yaw, R = rng.choice(((None, None), (yaw_from_R(R), R), (None, R), (0.3, None)))
        want = _outcome(_decode_as_before, msg, yaw, R, 1, 1)
        assert _outcome(decode_position_target_local_ned, msg, yaw, R, 1, 1) == want, msg
        if want.startswith("SetpointDecode(accepted=True"):
            seen.add("accepted")
        elif "ignored=True" in want:
            seen.add("ignored")
        else:
            seen.add(want.split("reason=")[-1].split(",")[0] if "reason=" in want else want)
    # every outcome came up: accepted, ignored, each refusal, malformed
    assert {"accepted", "ignored", "'SET_POSITION_TARGET_LOCAL_NED invalid'",
            "'SET_POSITION_TARGET_LOCAL_NED force not supported'",
            "'SET_POSITION_TARGET_LOCAL_NED non-finite value'", "'SET_POSITION_TARGET_LOCAL_NED value out of range'",
            "'SET_POSITION_TARGET_LOCAL_NED BODY_NED needs the attitude'", "TypeError", "ValueError"} <= seen, seen
