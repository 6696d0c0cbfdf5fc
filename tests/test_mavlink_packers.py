"""The precompiled packers (geoadapt/mavlink_packers.py) give pymavlink's frame byte for byte: every message of the
common dialect with random field values (and all zeros: the payload truncation), through MavCodec.encode with
the same sequence numbers, unsigned and signed; the fcu's stream builders through both."""
from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from fcu.daemon import gcs_messages as gm
from geoadapt.mavlink_codec import MavCodec
from geoadapt.mavlink_packers import FAST, Fields

INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
              "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-2**63, 2**63 - 1)}
CLASSES = sorted(set(mav.mavlink_map.values()), key=lambda c: c.id)


def _value(rng, ftype, n, zero):
    if ftype == "char":
        return b"" if zero else bytes(rng.randrange(32, 127) for _ in range(rng.randint(0, n or 1)))

    def one():
        if zero or rng.random() < 0.2:
            return 0 if ftype in INT_RANGES else 0.0
        if ftype in INT_RANGES:
            return rng.randint(*INT_RANGES[ftype])
        x = rng.uniform(-1e4, 1e4) * 10.0 ** rng.randint(-6, 3)
        return struct.unpack("<f", struct.pack("<f", x))[0] if ftype == "float" else x
    return [one() for _ in range(n)] if n else one()


def _args(rng, cls, zero=False):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [_value(rng, t, lengths[name], zero) for name, t in zip(cls.fieldnames, cls.fieldtypes)]


def _name(cls):
    return cls.__name__[len("MAVLink_"):-len("_message")]


def test_every_common_message_frames_as_pymavlink():
    rng = random.Random(14)
    fast, slow = MavCodec(7, 42), MavCodec(7, 42)
    assert len(CLASSES) > 200
    for cls in CLASSES:
        name = _name(cls)
        for trial in range(4):
            args = _args(rng, cls, zero=trial == 0)
            want = slow.encode(getattr(slow.mav, f"{name}_encode")(*args))
            f = getattr(FAST, f"{name}_encode")(*args)
            assert isinstance(f, Fields) and f.get_type() == cls.msgname
            assert fast.encode(f) == want, (cls.msgname, args)
    assert fast.mav.seq == slow.mav.seq and fast.mav.total_bytes_sent == slow.mav.total_bytes_sent


def test_signed_links_sign_the_same_frame():
    key = bytes(range(32))
    fast, slow = MavCodec(3, 1, clock=lambda: 1.7e9), MavCodec(3, 1, clock=lambda: 1.7e9)
    for c in (fast, slow):
        c.enable_signing(key, 2, initial_timestamp=123456789)
    for t_ms in range(5):
        q, w = (0.9, 0.1, -0.2, 0.3), (0.01, -0.02, 0.03)
        assert fast.encode(gm.attitude(FAST, t_ms, q, w)) == slow.encode(gm.attitude(slow.mav, t_ms, q, w))
        assert (fast.encode(gm.named_value_float(FAST, t_ms, "Jxx_hat", 0.25))
                == slow.encode(gm.named_value_float(slow.mav, t_ms, "Jxx_hat", 0.25)))


def test_the_stream_builders_through_both():
    origin, x, v, q, w = (47.4, 8.5, 488.0), (1.5, -2.25, -10.0), (0.5, -0.25, 0.125), (0.9, 0.1, -0.2, 0.3), (
        0.01, -0.02, 0.03)
    ref = type("Ref", (), {"x": x, "v": v, "a": (0.1, 0.2, -0.3), "yaw": 0.4, "yaw_rate": -0.05})()
    builds = [
        lambda m: gm.heartbeat(m, 29, 393216, 4),
        lambda m: gm.local_position_ned(m, 1234, x, v),
        lambda m: gm.attitude_quaternion(m, 1234, q, w),
        lambda m: gm.attitude(m, 1234, q, w),
        lambda m: gm.global_position_int(m, 1234, origin, -1.0, x, v, q),
        lambda m: gm.home_position(m, 1234567, origin, x),
        lambda m: gm.sys_status(m, armable=True, fence=True),
        lambda m: gm.extended_sys_state(m, 2),
        lambda m: gm.position_target_local_ned(m, 1234, ref),
        lambda m: gm.autopilot_version(m, uid=0x6765_6F01),
        lambda m: gm.named_value_float(m, 1234, "m_hat", 4.0),
    ]
    fast, slow = MavCodec(2, 1), MavCodec(2, 1)
    for build in builds:
        assert fast.encode(build(FAST)) == slow.encode(build(slow.mav))


def test_unknown_message_is_an_attribute_error():
    with pytest.raises(AttributeError):
        FAST.no_such_message_encode(1, 2)


def test_defaults_and_keywords_as_pymavlink():
    fast, slow = MavCodec(2, 1), MavCodec(2, 1)
    assert fast.encode(FAST.heartbeat_encode(2, 12, 29, 0, 4)) == slow.encode(slow.mav.heartbeat_encode(2, 12, 29, 0, 4))
    assert (fast.encode(FAST.command_ack_encode(176, 0, target_system=3))
            == slow.encode(slow.mav.command_ack_encode(176, 0, target_system=3)))
    with pytest.raises(TypeError):
        FAST.heartbeat_encode(2)
