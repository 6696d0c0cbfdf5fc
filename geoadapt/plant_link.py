"""Fast path for the two plant-link hot-path messages (fcu <-> plant, every control tick).

Hand-rolled MAVLink 2 framing with precompiled ``struct.Struct`` objects, byte-identical to what
pymavlink's ``MAVLink(...).<msg>_encode(...).pack()`` produces (same header, trailing-zero payload
truncation, CRC-16/MCRF4XX with the message's CRC_EXTRA). Unsigned only: the plant link is local.
The slow path (:class:`geoadapt.mavlink_codec.MavCodec`) decodes the same frames; when a fast decoder
returns None the caller should hand the datagram to the slow path, which says *why* (reject counts),
and also handles anything else in the datagram (e.g. HEARTBEAT).

Conventions: world frame NED, body frame FRD, quaternion w-x-y-z rotating body FRD -> world NED, SI
units, time in microseconds of *simulated* time (the plant owns time).

plant -> fcu: ODOMETRY (331), as sent by :func:`encode_odometry`
    ``time_usec`` sim time [us]; ``frame_id = MAV_FRAME_LOCAL_NED`` (1): x, y, z are world NED
    position [m] and q is body FRD -> NED; ``child_frame_id = MAV_FRAME_LOCAL_NED`` (1): the spec
    makes child_frame_id "the frame of the velocity (twist) data", so with it vx, vy, vz are exactly
    the world-NED velocity [m/s] we send (PX4's mavlink_receiver maps child LOCAL_NED to
    VELOCITY_FRAME_NED; BODY_FRD would claim body-frame velocity). rollspeed, pitchspeed, yawspeed are
    the body FRD angular rates Omega [rad/s] (PX4 reads them as body rates whatever the frames).
    pose_covariance and velocity_covariance are all NaN: the spec's "unknown" (it asks for NaN in
    the first element; all NaN also keeps PX4 from reading 0 variances out of the others).
    ``estimator_type = MAV_ESTIMATOR_TYPE_MOCAP`` (6): ground truth from the simulator is what a
    motion-capture system gives, and PX4 routes MOCAP odometry to its mocap input. ``quality = 100``.
    ``reset_counter`` as given (0..255).

fcu -> plant: HIL_ACTUATOR_CONTROLS (93), as sent by :func:`encode_actuators`
    ``time_usec`` = time_usec of the state it answers; ``controls[0..3]`` = motors 0..3 in PX4's
    quad-X order, normalised [0, 1]; ``controls[4..15] = 0``; ``mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    (1) | MAV_MODE_FLAG_SAFETY_ARMED (128) if armed``; ``flags`` bit 0 = lockstep.

Decoders take exactly one frame (the whole datagram) and return None on anything malformed: wrong
length, not MAVLink 2, signed or unknown incompat flags, wrong msgid, bad CRC, non-finite floats, and
for ODOMETRY frames other than LOCAL_NED/LOCAL_NED (their numbers would mean something else).
Encoders raise ValueError on non-finite input (NaN never goes on the wire from here).
"""

from __future__ import annotations

import math
import struct

from geoadapt.mavlink_codec import crc16_mcrf4xx, mavlink2

try:  # the CRC's C function itself, for the 500 Hz decode (crc16_mcrf4xx wraps it)
    from fastcrc.crc16 import mcrf4xx as _crc_raw
except ImportError:  # pragma: no cover - as geoadapt.mavlink_codec's fallback
    def _crc_fallback(data, initial: int | None = None) -> int:
        c = mavlink2.x25crc(b"")
        c.crc = 0xFFFF if initial is None else initial
        c.accumulate(bytes(data))
        return c.crc

    _crc_raw = _crc_fallback

__all__ = [
    "MSG_ID_ODOMETRY",
    "MSG_ID_HIL_ACTUATOR_CONTROLS",
    "MAV_FRAME_LOCAL_NED",
    "MAV_ESTIMATOR_TYPE_MOCAP",
    "MODE_CUSTOM_ENABLED",
    "MODE_SAFETY_ARMED",
    "encode_odometry",
    "decode_odometry",
    "encode_actuators",
    "encode_actuators_raw",
    "decode_actuators",
    "frame_v2",
]

MSG_ID_ODOMETRY = 331
MSG_ID_HIL_ACTUATOR_CONTROLS = 93
MAV_FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED  # 1
MAV_ESTIMATOR_TYPE_MOCAP = mavlink2.MAV_ESTIMATOR_TYPE_MOCAP  # 6
MODE_CUSTOM_ENABLED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MODE_SAFETY_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # 128
ODOMETRY_QUALITY = 100

_ODOM_CLS = mavlink2.MAVLink_odometry_message
_ACT_CLS = mavlink2.MAVLink_hil_actuator_controls_message
_ODOM_EXTRA = bytes((_ODOM_CLS.crc_extra,))  # 91
_ACT_EXTRA = bytes((_ACT_CLS.crc_extra,))  # 47

# header without the 0xFD magic (the CRC covers exactly these 9 bytes + payload + CRC_EXTRA):
# len, incompat_flags, compat_flags, seq, sysid, compid, msgid (24 bit little endian)
_HDR9 = struct.Struct("<BBBBBBHB")
_CRC = struct.Struct("<H")

# ODOMETRY payload (wire order, pymavlink's "<Qfff4fffffff21f21fBBBBb"): 233 B
#   0: time_usec Q | 8: x y z q[4] vx vy vz rollspeed pitchspeed yawspeed (13 f)
#   60: pose_covariance[21] | 144: velocity_covariance[21]
#   228: frame_id child_frame_id reset_counter estimator_type (B) quality (b)
_ODOM_LEN = _ODOM_CLS.unpacker.size
_ODOM_HEAD = struct.Struct("<Q13f")
_ODOM_TAIL = struct.Struct("<BBBBb")
_ODOM_TAIL_AT = _ODOM_LEN - _ODOM_TAIL.size
_ODOM_COV_NAN = struct.pack("<42f", *([math.nan] * 42))
_ODOM_TAILS = tuple(
    _ODOM_TAIL.pack(MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED, r, MAV_ESTIMATOR_TYPE_MOCAP, ODOMETRY_QUALITY)
    for r in range(256)
)

_ODOM_HDR_HEAD = struct.Struct("<BBBBBBHBQ13f")  # _HDR9 then _ODOM_HEAD, for encode_odometry
_ODOM_COV_TAILS = tuple(_ODOM_COV_NAN + tail for tail in _ODOM_TAILS)
assert _ODOM_HDR_HEAD.size == _HDR9.size + _ODOM_HEAD.size

# HIL_ACTUATOR_CONTROLS payload (wire order "<QQ16fB"): time_usec, flags, controls[16], mode: 81 B
_ACT_LEN = _ACT_CLS.unpacker.size
_ACT = struct.Struct("<QQ16fB")
_ACT_ZERO12 = (0.0,) * 12

assert _ODOM_LEN == 233 and _ODOM_HEAD.size + 168 + _ODOM_TAIL.size == 233
assert _ACT_LEN == 81 == _ACT.size
_ACT_FRAME_LEN = 12 + _ACT_LEN  # magic, 9-byte header, payload, CRC
_ACT_HEAD3 = bytes((0xFD, _ACT_LEN, 0))  # magic, full payload length, incompat_flags 0 (unsigned)
_ACT_MSGID3 = bytes((MSG_ID_HIL_ACTUATOR_CONTROLS, 0, 0))

_isfinite = math.isfinite


def frame_v2(seq: int, sysid: int, compid: int, msgid: int, crc_extra: bytes, payload: bytes) -> bytes:
    """Unsigned MAVLink 2 frame around ``payload`` (trailing zero bytes dropped, at least 1 kept)."""
    if payload[-1] == 0:
        payload = payload.rstrip(b"\x00") or b"\x00"
    h9 = _HDR9.pack(len(payload), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    body = h9 + payload
    return b"\xfd" + body + _CRC.pack(crc16_mcrf4xx(body, crc_extra))


def _payload(buf, msgid_lo: int, msgid_hi: int, extra: bytes, full_len: int):
    """``(source, offset)`` of the checked payload of one unsigned MAVLink 2 frame ``buf``, or None.

    ``source[offset:offset + full_len]`` is the payload, zero-padded if the sender truncated it.
    """
    n = len(buf)
    if n < 12 or buf[0] != 0xFD or buf[2] != 0:  # not v2, or signed/unknown incompat flags
        return None
    plen = buf[1]
    if n != plen + 12 or plen > full_len or buf[7] != msgid_lo or buf[8] != msgid_hi or buf[9] != 0:
        return None
    if crc16_mcrf4xx(buf[1 : n - 2], extra) != (buf[n - 2] | (buf[n - 1] << 8)):
        return None
    if plen == full_len:
        return buf, 10
    # MAVLink 2 trailing-zero truncation: restore the zeros
    return bytes(buf[10 : n - 2]) + bytes(full_len - plen), 0


# ---------------------------------------------------------------------------- ODOMETRY
def encode_odometry(
    seq: int,
    sysid: int,
    compid: int,
    t_usec: int,
    pos,
    q,
    vel,
    rates,
    reset_counter: int = 0,
) -> bytes:
    """ODOMETRY frame: ``pos`` (x, y, z) [m] world NED, ``q`` (w, x, y, z) body FRD -> NED,
    ``vel`` (vx, vy, vz) [m/s] **world NED**, ``rates`` (p, q, r) [rad/s] body FRD, ``t_usec`` sim time.

    See the module docstring for the frame ids and constants. Raises ValueError on non-finite input
    (and struct.error/OverflowError on out-of-range integers or floats beyond float32).
    """
    x, y, z = pos
    qw, qx, qy, qz = q
    vx, vy, vz = vel
    p, qq, r = rates
    # a sum of float32-range values is finite iff every term is (no overflow in double)
    if not _isfinite(x + y + z + qw + qx + qy + qz + vx + vy + vz + p + qq + r):
        raise ValueError("encode_odometry: non-finite value in pos/q/vel/rates")
    # header and the state in one pack, the constant covariances and tail appended (the plant sends this at
    # 500 Hz); the tail always ends in quality=100, so no trailing-zero truncation can apply
    body = _ODOM_HDR_HEAD.pack(
        _ODOM_LEN, 0, 0, seq & 0xFF, sysid, compid, MSG_ID_ODOMETRY, 0, t_usec, x, y, z, qw, qx, qy, qz, vx, vy, vz, p, qq, r
    ) + _ODOM_COV_TAILS[reset_counter]
    return b"\xfd" + body + _CRC.pack(crc16_mcrf4xx(body, _ODOM_EXTRA))


def decode_odometry(buf):
    """Decode one ODOMETRY frame.

    Returns ``(seq, sysid, compid, t_usec, (x, y, z), (qw, qx, qy, qz), (vx, vy, vz), (p, q, r),
    reset_counter)`` in the conventions of :func:`encode_odometry`, or None if ``buf`` is not exactly
    one valid, finite, unsigned MAVLink 2 ODOMETRY frame with frame_id = child_frame_id = LOCAL_NED.
    Covariances, estimator_type and quality are not returned (they are not part of the state).
    """
    got = _payload(buf, 0x4B, 0x01, _ODOM_EXTRA, _ODOM_LEN)  # 331 = 0x014B
    if got is None:
        return None
    src, off = got
    fid, cfid, reset, _est, _quality = _ODOM_TAIL.unpack_from(src, off + _ODOM_TAIL_AT)
    if fid != MAV_FRAME_LOCAL_NED or cfid != MAV_FRAME_LOCAL_NED:
        return None
    t, x, y, z, qw, qx, qy, qz, vx, vy, vz, p, qq, r = _ODOM_HEAD.unpack_from(src, off)
    if not _isfinite(x + y + z + qw + qx + qy + qz + vx + vy + vz + p + qq + r):
        return None
    return (buf[4], buf[5], buf[6], t, (x, y, z), (qw, qx, qy, qz), (vx, vy, vz), (p, qq, r), reset)


# ---------------------------------------------------------------------------- HIL_ACTUATOR_CONTROLS
def encode_actuators_raw(seq: int, sysid: int, compid: int, t_usec: int, controls16, mode: int, flags: int) -> bytes:
    """HIL_ACTUATOR_CONTROLS frame with all 16 controls, mode and flags given (no checks beyond struct)."""
    payload = _ACT.pack(t_usec, flags, *controls16, mode)
    return frame_v2(seq, sysid, compid, MSG_ID_HIL_ACTUATOR_CONTROLS, _ACT_EXTRA, payload)


def encode_actuators(seq: int, sysid: int, compid: int, t_usec: int, controls4, armed: bool, lockstep: bool) -> bytes:
    """HIL_ACTUATOR_CONTROLS frame: ``controls4`` = motors 0..3 (PX4 quad-X order, [0, 1]),
    ``t_usec`` = time of the state answered. Raises ValueError if a control is non-finite.
    """
    c0, c1, c2, c3 = controls4
    if not _isfinite(c0 + c1 + c2 + c3):
        raise ValueError("encode_actuators: non-finite motor command")
    mode = (MODE_CUSTOM_ENABLED | MODE_SAFETY_ARMED) if armed else MODE_CUSTOM_ENABLED
    # mode is never 0, so the payload never ends in a zero byte: no truncation to do
    payload = _ACT.pack(t_usec, 1 if lockstep else 0, c0, c1, c2, c3, *_ACT_ZERO12, mode)
    h9 = _HDR9.pack(_ACT_LEN, 0, 0, seq & 0xFF, sysid, compid, MSG_ID_HIL_ACTUATOR_CONTROLS, 0)
    body = h9 + payload
    return b"\xfd" + body + _CRC.pack(crc16_mcrf4xx(body, _ACT_EXTRA))


def decode_actuators(buf):
    """Decode one HIL_ACTUATOR_CONTROLS frame.

    Returns ``(seq, sysid, compid, t_usec, (c0, c1, c2, c3), armed, lockstep)`` or None if ``buf`` is
    not exactly one valid unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame with all 16 controls finite.
    ``armed`` is the SAFETY_ARMED bit of ``mode``; ``lockstep`` is bit 0 of ``flags``.
    """
    if len(buf) == _ACT_FRAME_LEN and buf[:3] == _ACT_HEAD3 and buf[7:10] == _ACT_MSGID3:
        # the frame the fcu sends at every step (full length, unsigned): the checks of _payload, inline
        if _crc_raw(_ACT_EXTRA, _crc_raw(buf[1:_ACT_FRAME_LEN - 2], 0xFFFF)) != _CRC.unpack_from(buf, _ACT_FRAME_LEN - 2)[0]:
            return None
        vals = _ACT.unpack_from(buf, 10)
    else:
        got = _payload(buf, MSG_ID_HIL_ACTUATOR_CONTROLS, 0, _ACT_EXTRA, _ACT_LEN)
        if got is None:
            return None
        vals = _ACT.unpack_from(*got)
    if not _isfinite(sum(vals[2:18])):
        return None
    return (
        buf[4],
        buf[5],
        buf[6],
        vals[0],
        vals[2:6],
        bool(vals[18] & MODE_SAFETY_ARMED),
        bool(vals[1] & 1),
    )
