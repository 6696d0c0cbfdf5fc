"""A recording of the real daemons plays in the ROS 2 ecosystem's own readers.

The daemons run in lockstep at 4x real time (so vehicle time and wall time differ), the vehicle is armed (so every
topic is published), `record_to_mcap` (what `gcs record` runs) records until 3 s of vehicle time have passed
since arming (a length in vehicle time, so the sample counts do not depend on the machine's load). Then:

- every channel has a ROS 2-valid topic name (checked against the design article's rules written out here, not
  with geoadapt's own validator) that maps back to its zenoh key, and the ``offered_qos_profiles`` metadata the
  MCAP ``ros2`` profile requires, which rosbags parses;
- ``mcap-ros2-support`` (the decoder Foxglove's ROS 2 support follows) decodes every message of every channel,
  with the values geoadapt's own decoder gives;
- ``rosbags`` (an independent ROS 2 bag reader and CDR serializer) reads the file as a rosbag2 MCAP, deserializes
  every message, and its serializer gives back the recorded bytes exactly;
- every message's log_time is its vehicle time (the message's ``timestamp`` x 1000), not the receive wall time;
- the derived ``/tf`` channel (for 3D viewers) holds one transform per plant/truth sample, world ENU -> body FLU,
  equal to the truth converted with rotation matrices written out here.
"""
from __future__ import annotations

import math
import re
import threading

import numpy as np

import pytest
from mcap.reader import make_reader

from daemons import Daemons
from gcs_tools.telemetry.mcap_io import key_for_topic
from gcs_tools.telemetry.mcap_tf import TF_SCHEMA_NAME, TF_TOPIC
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from gcs_tools.telemetry.record import record_to_mcap
from geoadapt.telemetry.keys import ros_topic, split_key
from geoadapt.telemetry.session import tool_config
from geoadapt.telemetry.types import FCU_TOPICS, PLANT_TOPICS, TOPIC_TYPES

pytestmark = pytest.mark.integration

# http://design.ros2.org/articles/topic_and_service_names.html: a fully qualified name starts with "/", its tokens
# are [A-Za-z0-9_]+ and must not start with a digit, no "//", no repeated "_", no trailing "/".
ROS2_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("ros2") / "daemons.mcap"
    with Daemons(overrides=["plant.speed_factor=4"]) as d:
        ready, stop, res = threading.Event(), threading.Event(), {}
        rec = threading.Thread(target=lambda: res.setdefault("stats", record_to_mcap(
            tool_config(d.instance), path, stop, instance=d.instance, connect_timeout=20, on_ready=ready.set)))
        rec.start()
        try:
            assert ready.wait(20), "recorder did not subscribe"
            c = OffboardClient(offboard_url(d.instance))
            try:  # armed: the controller's topics are published too
                c.wait_vehicle(20)
                c.wait_vehicle_time(0.1)  # the plant feeds the fcu (its HEARTBEAT can come first under load)
                c.arm()
                c.wait_vehicle_time(c.vehicle_time_s + 3.0, timeout_s=60)
                c.pump(0.2)  # the last samples reach the recorder
            finally:
                c.close()
        finally:
            stop.set()
            rec.join(30)
    stats = res["stats"]
    assert stats.messages > 1000, stats
    return path, d.instance


def _channels(path):
    with open(path, "rb") as f:
        summ = make_reader(f).get_summary()
    return summ.channels, summ.schemas


def _type(channel):
    """geoadapt's MsgType of a recorded key's channel; None for the derived /tf."""
    if channel.topic == TF_TOPIC:
        assert channel.metadata["derived_from"] == "plant/truth" and "zenoh_key" not in channel.metadata
        return None
    return TOPIC_TYPES[split_key(channel.metadata["zenoh_key"])[1]]


def _stamp_ns(channel, data, ros_msg=None):
    mt = _type(channel)
    if mt is not None:
        return mt.decode(data)["timestamp"] * 1000
    st = ros_msg.transforms[0].header.stamp
    return st.sec * 10**9 + st.nanosec


def _rot(q):
    """Rotation matrix of a unit quaternion w-x-y-z."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_every_channel_has_a_ros2_name_and_qos_metadata(recording):
    from rosbags.rosbag2.metadata import parse_qos

    path, n = recording
    channels, _schemas = _channels(path)
    keys = {f"geoadapt/{n}/{t}" for t in FCU_TOPICS + PLANT_TOPICS}
    recorded = [ch for ch in channels.values() if ch.topic != TF_TOPIC]
    assert {ch.metadata["zenoh_key"] for ch in recorded} == keys  # every key of both daemons
    assert len(channels) == len(keys) + 1  # and the derived /tf
    for ch in channels.values():
        qos = parse_qos(ch.metadata["offered_qos_profiles"])
        assert len(qos) == 1
        q = qos[0]
        assert (q.history.name, q.depth, q.reliability.name, q.durability.name, q.liveliness.name) == \
            ("KEEP_LAST", 10, "RELIABLE", "VOLATILE", "AUTOMATIC"), q
        assert ROS2_NAME.match(ch.topic) and "__" not in ch.topic, ch.topic
    for ch in recorded:
        name, key = ch.topic, ch.metadata["zenoh_key"]
        assert ROS2_NAME.match(name) and "__" not in name, name
        assert name == f"/geoadapt_{n}/{split_key(key)[1]}" == ros_topic(key)  # the documented mapping
        assert key_for_topic(name) == key                                       # and back


def test_log_time_is_vehicle_time(recording):
    from mcap_ros2.decoder import DecoderFactory

    path, _n = recording
    seen = 0
    with open(path, "rb") as f:
        for _schema, channel, message, ros_msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            stamp = _stamp_ns(channel, message.data, ros_msg)
            assert message.log_time == message.publish_time == stamp, channel.topic
            seen += 1
    assert seen > 1000
    # vehicle time since the plant started, not the Unix epoch (a receive time would be ~1.8e18 ns)
    with open(path, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert 0 <= stats.message_start_time < stats.message_end_time < 3600 * 10**9


def test_mcap_ros2_support_decodes_every_message(recording):
    from mcap_ros2.decoder import DecoderFactory

    path, _n = recording
    per_topic: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
            mt = _type(channel)
            if mt is None:
                assert schema.name == TF_SCHEMA_NAME and len(ros_msg.transforms) == 1
                continue  # its values: test_tf_is_the_truth_in_enu_flu
            assert schema.name == mt.schema_name and schema.encoding == "ros2msg"
            ours = mt.decode(message.data)
            for name, value in ours.items():
                got = getattr(ros_msg, name)
                if isinstance(value, tuple):
                    assert len(got) == len(value), (channel.topic, name)
                    assert all(a == b or (a != a and b != b) for a, b in zip(got, value)), (channel.topic, name)
                else:
                    assert got == value or (got != got and value != value), (channel.topic, name, got, value)
    channels, _ = _channels(path)
    assert set(per_topic) == {ch.topic for ch in channels.values()}


def test_rosbags_reads_deserializes_and_reserializes_every_message(recording):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    path, _n = recording
    store = get_typestore(Stores.EMPTY)
    with Reader(path) as reader:
        types = {}
        for conn in reader.connections:
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        store.register(types)
        assert {c.topic for c in reader.connections} == {ch.topic for ch in _channels(path)[0].values()}
        assert all(c.msgcount > 0 for c in reader.connections)
        count = 0
        for conn, timestamp, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == TF_TOPIC:
                stamp = msg.transforms[0].header.stamp
                assert timestamp == stamp.sec * 10**9 + stamp.nanosec
            else:
                assert timestamp == msg.timestamp * 1000, conn.topic        # bag time = vehicle time
            assert store.serialize_cdr(msg, conn.msgtype) == bytes(raw), conn.topic  # byte for byte
            count += 1
        assert count == reader.message_count > 1000


def test_tf_is_the_truth_in_enu_flu(recording):
    """/tf: one transform world -> geoadapt_<N>/base_link per plant/truth sample, at its vehicle time; the
    translation is the NED position as ENU, the rotation R_ENU_FLU = T R_NED_FRD F (T: NED -> ENU axes, F: FRD ->
    FLU), compared as rotation matrices. Also: a body FLU +z (up) axis points up while the vehicle is level."""
    from mcap_ros2.decoder import DecoderFactory

    path, n = recording
    truth, tf = {}, {}
    T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    F = np.diag([1.0, -1.0, -1.0])
    with open(path, "rb") as f:
        for _schema, channel, message, ros_msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=[TF_TOPIC, f"/geoadapt_{n}/plant/truth"]):
            if channel.topic == TF_TOPIC:
                (tr,) = ros_msg.transforms
                assert tr.header.frame_id == "world" and tr.child_frame_id == f"geoadapt_{n}/base_link"
                tf[message.log_time] = tr.transform
            else:
                truth[message.log_time] = ros_msg
    assert len(tf) == len(truth) > 1000
    for t, st in truth.items():
        tr = tf[t]
        x, y, z = st.position
        assert (tr.translation.x, tr.translation.y, tr.translation.z) == pytest.approx((y, x, -z), abs=1e-9)
        r = tr.rotation
        R = _rot((r.w, r.x, r.y, r.z))
        assert np.allclose(R, T @ _rot(st.q) @ F, atol=1e-6)
        assert math.isclose(r.w ** 2 + r.x ** 2 + r.y ** 2 + r.z ** 2, 1.0, rel_tol=1e-6)
    first = truth[min(truth)]
    assert np.allclose(_rot(first.q), np.eye(3), atol=1e-3)  # the seed starts level, facing north
    r = tf[min(truth)].rotation
    R = _rot((r.w, r.x, r.y, r.z))
    assert (R @ [0, 0, 1])[2] > 0.99   # body up (FLU z) is world up (ENU z)
    assert (R @ [1, 0, 0])[1] > 0.99   # body forward (FLU x) is north (ENU y)


def test_shipped_foxglove_layout_is_current():
    from pathlib import Path

    from gcs_tools.telemetry.foxglove_layout import render

    shipped = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "geoadapt.json"
    assert shipped.read_text(encoding="utf-8") == render(0), \
        "regenerate: python -m gcs_tools.telemetry.foxglove_layout > docs/foxglove/geoadapt.json"


def test_foxglove_layout_topics_and_fields_exist_in_the_recording(recording):
    """Every topic the layout shows exists in the recording, and every plotted path (``/topic.field[i]``)
    resolves to a number in that topic's decoded messages (the layout for the recording's instance)."""
    from mcap_ros2.decoder import DecoderFactory

    from gcs_tools.telemetry.foxglove_layout import layout, message_paths

    path, n = recording
    doc = layout(n)
    assert doc == json_roundtrip(doc)
    paths = message_paths(doc)
    assert len(paths) >= 6 + 2 + 12 + 2
    wanted: dict[str, list] = {}
    for p in paths:
        m = re.fullmatch(r"(/[A-Za-z0-9_/]+)\.([a-z_0-9]+)(?:\[(\d+)\])?", p)
        assert m, p
        wanted.setdefault(m.group(1), []).append((m.group(2), m.group(3)))
    shown_3d = {t for cfg in doc["configById"].values() for t in cfg.get("topics", {})}
    channels, _ = _channels(path)
    topics = {ch.topic for ch in channels.values()}
    assert set(wanted) | shown_3d <= topics, sorted((set(wanted) | shown_3d) - topics)
    resolved = set()
    with open(path, "rb") as f:
        for _s, channel, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=sorted(wanted)):
            for field, index in wanted[channel.topic]:
                value = getattr(msg, field)
                if index is not None:
                    value = value[int(index)]
                assert isinstance(value, float), (channel.topic, field, index, value)
                resolved.add((channel.topic, field, index))
    assert len(resolved) == len(paths)


def json_roundtrip(doc):
    import json

    return json.loads(json.dumps(doc))
