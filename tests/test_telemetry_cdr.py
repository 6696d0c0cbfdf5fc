"""CDR codecs of the telemetry types: round trips, exact layout, errors, and decodability from the .msg text alone.

``independent_decode`` below is written from the ROS 2 CDR rules and the .msg text only (it imports nothing from
geoadapt): if it agrees with ``MsgType.encode`` for every type, any ROS 2 / Foxglove decoder will too.
"""

from __future__ import annotations

import math
import random
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from geoadapt.telemetry.cdr import MsgDefinitionError, MsgType, TelemetryDecodeError, TelemetryEncodeError, parse_msg
from geoadapt.telemetry.types import TOPIC_TYPES, TYPES, TYPES_BY_SCHEMA

MSG_DIR = Path(__file__).resolve().parents[1] / "geoadapt" / "msg"

# ---------------------------------------------------------------------------------------------------------------
# A tiny independent decoder: .msg text + bytes -> dict, per field, with its own alignment arithmetic.
_SIZES = {"bool": (1, "?"), "byte": (1, "B"), "char": (1, "B"), "int8": (1, "b"), "uint8": (1, "B"),
          "int16": (2, "h"), "uint16": (2, "H"), "int32": (4, "i"), "uint32": (4, "I"),
          "int64": (8, "q"), "uint64": (8, "Q"), "float32": (4, "f"), "float64": (8, "d")}


def independent_fields(msg_text: str) -> list[tuple[str, str, int | None]]:
    out = []
    for line in msg_text.splitlines():
        line = line.split("#")[0].strip()
        if not line or "=" in line:  # blank, comment or constant
            continue
        typ, name = line.split()
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", typ)
        out.append((name, m.group(1), int(m.group(2)) if m.group(2) else None))
    return out


def independent_decode(msg_text: str, data: bytes) -> dict:
    assert data[:2] == b"\x00\x01", "CDR little endian encapsulation"
    body = data[4:]
    pos = 0
    out = {}
    for name, typ, count in independent_fields(msg_text):
        size, code = _SIZES[typ]
        pos += (size - pos % size) % size  # align to the element size, relative to the end of the header
        n = count or 1
        vals = struct.unpack_from(f"<{n}{code}", body, pos)
        pos += n * size
        out[name] = vals if count else vals[0]
    assert pos == len(body), f"{len(body) - pos} unread bytes"
    return out


# ---------------------------------------------------------------------------------------------------------------

def random_values(mt: MsgType, rng: random.Random) -> dict:
    def one(t: str):
        if t.startswith("float"):
            return rng.choice([rng.uniform(-1e3, 1e3), rng.uniform(-1, 1), 0.0, -0.0, 1e-30])
        if t == "bool":
            return rng.random() < 0.5
        if t == "int8":
            return rng.randint(-128, 127)
        bits = int(t[4:])
        return rng.choice([0, 2**bits - 1, rng.randrange(2**bits)])

    return {f.name: (one(f.type) if f.count is None else [one(f.type) for _ in range(f.count)])
            for f in mt.fields if f.name != "version"}


def expected(typ: str, v):
    """What a decoder must return: float32 fields round to float32 exactly, the rest is exact."""
    if typ == "float32":
        return float(np.float32(v))
    if typ == "bool":
        return bool(v)
    return v


def assert_matches(mt: MsgType, values: dict, decoded: dict) -> None:
    for f in mt.fields:
        if f.name == "version":
            assert decoded["version"] == mt.version
            continue
        want = values[f.name] if f.count else [values[f.name]]
        got = decoded[f.name] if f.count else [decoded[f.name]]
        assert len(got) == len(want), f.name
        for w, g in zip(want, got):
            e = expected(f.type, w)
            if isinstance(e, float) and math.isnan(e):
                assert math.isnan(g), f.name
            else:
                assert g == e and type(g) is type(e), (mt.schema_name, f.name, w, g)


@pytest.mark.parametrize("name", sorted(TYPES))
def test_round_trip_and_independent_decoder(name):
    mt = TYPES[name]
    rng = random.Random(name)
    for _ in range(200):
        values = random_values(mt, rng)
        data = mt.encode(**values)
        assert data[:4] == b"\x00\x01\x00\x00"
        assert len(data) == mt.size
        assert_matches(mt, values, mt.decode(data))
        assert_matches(mt, values, independent_decode(mt.msg_text, data))
        # The shipped file is what gets decoded (the schema served on zenoh and stored in MCAP).
        assert_matches(mt, values, independent_decode((MSG_DIR / f"{name}.msg").read_text(), data))


@pytest.mark.parametrize("name", sorted(TYPES))
def test_positional_tuple_and_keyword_forms_agree(name):
    mt = TYPES[name]
    values = random_values(mt, random.Random(7))
    ordered = tuple(values[n] for n in mt.value_names)
    by_kw = mt.encode(**values)
    assert mt.encode(ordered) == by_kw
    assert mt.encode(*ordered) == by_kw
    assert mt.encoder(*ordered) == by_kw
    flat = mt.unpack(by_kw)
    assert len(flat) == sum(f.n_values for f in mt.fields)


def test_known_layouts():
    # px4_msgs/VehicleOdometry: 8+8+1 (+3 pad) +12+16+1 (+3 pad) +12*5 +1+1 = 114 body bytes.
    odo = TYPES["VehicleOdometry"]
    assert odo.size == 4 + 114
    assert odo.layout.offsets["position"] == 20 and odo.layout.offsets["velocity"] == 52
    assert odo.layout.offsets["quality"] == 113
    # Own types: uint8 version, 7 pad bytes, then the uint64 timestamp at body offset 8.
    for name in ("InertiaEstimate", "Wind", "VehicleStatus"):
        assert TYPES[name].layout.offsets["timestamp"] == 8
        assert TYPES[name].timestamp_offset == 12
    st = TYPES["VehicleStatus"].layout.offsets
    assert (st["armed"], st["nav_state"], st["custom_mode"], st["failsafe"], st["failsafe_flags"], st["landed_state"]) == (
        16, 17, 20, 24, 28, 32)
    assert TYPES["ActuatorMotors"].layout.offsets["control"] == 20  # uint16 at 16, 2 pad bytes


def test_golden_bytes_wind():
    data = TYPES["Wind"].encode(timestamp=0x0102030405060708, force=(1.0, -2.0, 0.5))
    want = (b"\x00\x01\x00\x00" + b"\x01" + b"\x00" * 7 + bytes.fromhex("0807060504030201")
            + struct.pack("<3d", 1.0, -2.0, 0.5))
    assert data == want


def test_nan_reaches_the_wire_for_unused_motors():
    am = TYPES["ActuatorMotors"]
    data = am.encode(timestamp=1, timestamp_sample=1, reversible_flags=0, control=[0.5] * 4 + [float("nan")] * 8)
    ctl = am.decode(data)["control"]
    assert ctl[:4] == (0.5,) * 4 and all(math.isnan(c) for c in ctl[4:])


def test_schema_names_and_topics():
    assert TYPES["VehicleOdometry"].schema_name == "px4_msgs/msg/VehicleOdometry"
    assert TYPES["TrajectorySetpoint"].schema_name == "px4_msgs/msg/TrajectorySetpoint"
    assert TYPES["ActuatorMotors"].schema_name == "px4_msgs/msg/ActuatorMotors"
    assert TYPES["InertiaEstimate"].schema_name == "geoadapt_msgs/msg/InertiaEstimate"
    assert set(TOPIC_TYPES) == {
        "fcu/state", "fcu/reference", "fcu/attitude_reference", "fcu/errors", "fcu/control", "fcu/actuator_motors",
        "fcu/estimate", "fcu/timing", "fcu/status", "plant/truth", "plant/inertia", "plant/wind", "plant/sim"}
    assert TOPIC_TYPES["plant/truth"] is TYPES["VehicleOdometry"] is TOPIC_TYPES["fcu/state"]
    assert TYPES_BY_SCHEMA["geoadapt_msgs/msg/Wind"] is TYPES["Wind"]
    # every shipped .msg is a registered type and vice versa
    assert {p.stem for p in MSG_DIR.glob("*.msg")} == set(TYPES)
    # own types are versioned on the wire, px4 mirrors are not
    for mt in TYPES.values():
        assert mt.versioned == (mt.package == "geoadapt_msgs")
        assert ("float32" in {f.type for f in mt.fields}) == (mt.package == "px4_msgs")


def test_px4_mirrors_have_px4_field_order():
    assert [f.name for f in TYPES["VehicleOdometry"].fields] == [
        "timestamp", "timestamp_sample", "pose_frame", "position", "q", "velocity_frame", "velocity",
        "angular_velocity", "position_variance", "orientation_variance", "velocity_variance", "reset_counter", "quality"]
    assert [(f.name, f.type, f.count) for f in TYPES["TrajectorySetpoint"].fields] == [
        ("timestamp", "uint64", None), ("position", "float32", 3), ("velocity", "float32", 3),
        ("acceleration", "float32", 3), ("jerk", "float32", 3), ("yaw", "float32", None), ("yawspeed", "float32", None)]
    assert [(f.name, f.type, f.count) for f in TYPES["ActuatorMotors"].fields] == [
        ("timestamp", "uint64", None), ("timestamp_sample", "uint64", None), ("reversible_flags", "uint16", None),
        ("control", "float32", 12)]


# --- bad input ----------------------------------------------------------------------------------------------------

def test_encode_errors_name_the_field():
    wind = TYPES["Wind"]
    with pytest.raises(TelemetryEncodeError, match=r"Wind\.force: expected 3 values, got 2"):
        wind.encode(timestamp=1, force=(1.0, 2.0))
    with pytest.raises(TelemetryEncodeError, match=r"Wind\.force: expected 3 values, got 4"):
        wind.encode(timestamp=1, force=(1.0, 2.0, 3.0, 4.0))
    with pytest.raises(TelemetryEncodeError, match=r"Wind\.force: 'x' is not a valid float64"):
        wind.encode(timestamp=1, force=(1.0, 2.0, "x"))
    with pytest.raises(TelemetryEncodeError, match=r"Wind\.timestamp: -1 is not a valid uint64"):
        wind.encode(timestamp=-1, force=(0, 0, 0))
    with pytest.raises(TelemetryEncodeError, match="unknown field 'forse'"):
        wind.encode(timestamp=1, forse=(0, 0, 0))
    with pytest.raises(TelemetryEncodeError, match="missing field"):
        wind.encode(timestamp=1)
    with pytest.raises(TelemetryEncodeError, match="version must be 1"):
        wind.encode(timestamp=1, force=(0, 0, 0), version=2)
    with pytest.raises(TelemetryEncodeError, match="3 positional values"):
        wind.encode(1, (0, 0, 0), 5)
    with pytest.raises(TelemetryEncodeError, match=r"Wind\.force: expected a sequence"):
        wind.encode(timestamp=1, force=3.0)
    st = TYPES["VehicleStatus"]
    with pytest.raises(TelemetryEncodeError, match=r"VehicleStatus\.nav_state: 256 is not a valid uint8"):
        st.encode(timestamp=1, armed=True, nav_state=256, custom_mode=0, failsafe=False, failsafe_flags=0, landed_state=0)
    # version=MESSAGE_VERSION is accepted, so a decoded dict encodes back unchanged
    good = wind.encode(timestamp=5, force=(1, 2, 3))
    assert wind.encode(**wind.decode(good)) == good


def test_decode_errors():
    wind = TYPES["Wind"]
    good = wind.encode(timestamp=5, force=(1, 2, 3))
    with pytest.raises(TelemetryDecodeError, match="43 bytes, expected 44"):
        wind.decode(good[:-1])
    with pytest.raises(TelemetryDecodeError, match="expected 44"):
        wind.decode(good + b"\x00" * 8)
    assert wind.decode(good + b"\x00" * 3)["force"] == (1.0, 2.0, 3.0)  # RTPS alignment padding is tolerated
    with pytest.raises(TelemetryDecodeError, match="big-endian"):
        wind.decode(b"\x00\x00\x00\x00" + good[4:])
    with pytest.raises(TelemetryDecodeError, match="not a CDR"):
        wind.decode(b"\x07\x01\x00\x00" + good[4:])
    with pytest.raises(TelemetryDecodeError, match="version 2 on the wire"):
        wind.decode(good[:4] + b"\x02" + good[5:])
    with pytest.raises(TelemetryDecodeError, match="expected 118"):
        TYPES["VehicleOdometry"].decode(good)
    assert wind.decode(bytearray(good)) == wind.decode(memoryview(good)) == wind.decode(good)


@pytest.mark.parametrize("text, match", [
    ("string name", "not a fixed-size"),
    ("float64[] xs", "not a fixed-size"),
    ("float64[<=3] xs", "not a fixed-size"),
    ("geometry_msgs/Point p", "not a fixed-size"),
    ("float64 Rd", "lower_snake_case"),
    ("float64 e__x", "lower_snake_case"),
    ("float64 x 1.0", "TYPE NAME"),
    ("uint8 bad_const=1", "UPPER_CASE"),
    ("uint8 BIG=300", "bad uint8 constant"),
    ("float64 a\nfloat64 a", "duplicate"),
    ("# only a comment", "no fields"),
])
def test_msg_parser_rejects_unsupported(text, match):
    with pytest.raises(MsgDefinitionError, match=match):
        parse_msg(text, "t")


def test_shipped_msg_files_follow_ros2_naming():
    field_re = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
    for mt in TYPES.values():
        for f in mt.fields:
            assert field_re.match(f.name), (mt.schema_name, f.name)
        assert "MESSAGE_VERSION" in mt.constant_values
