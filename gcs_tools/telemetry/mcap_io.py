"""MCAP files of geoadapt telemetry: a writer (one channel per zenoh key, ``ros2msg`` schemas, ``cdr`` messages,
the MCAP ``ros2`` profile that Foxglove and ``ros2 bag play`` read) and a reader that turns a file into numpy
columns per topic.

- Channel topic = the ROS 2 name of the zenoh key (``geoadapt/0/fcu/state`` -> ``/geoadapt_0/fcu/state``,
  :func:`geoadapt.telemetry.keys.ros_topic`: ROS 2 forbids a name token that starts with a digit); the key itself
  is kept in the channel metadata as ``zenoh_key``, next to ``offered_qos_profiles`` (required by the MCAP ``ros2``
  profile, https://mcap.dev/spec/registry#ros2).
- Schema name = the ROS 2 type (``px4_msgs/msg/VehicleOdometry``) with the ``.msg`` text as data.
- ``log_time`` = **vehicle time** by default (``log_time="vehicle"``): the message's own ``timestamp`` (vehicle µs)
  x 1000, so a player's timeline runs at simulated time whatever the lockstep speed was; ``log_time="receive"``
  keeps the recorder's receive time (ns since the Unix epoch) instead. ``publish_time`` = the message's
  ``timestamp`` x 1000 in both modes.

Derived for 3D viewers (``tf=True``, the default): every ``plant/truth`` sample also gives a ``/tf`` sample
(tf2_msgs/msg/TFMessage, ``world`` -> ``geoadapt_<N>/base_link`` in ROS's ENU/FLU, gcs_tools/telemetry/mcap_tf.py) with
the same log_time; that channel has no ``zenoh_key`` but ``derived_from`` metadata, and the readers here skip it.

Keys outside geoadapt's types are kept too, on schemaless channels with message encoding
``application/octet-stream`` (outside the ``ros2`` profile: ROS 2 tools skip them); their log_time in vehicle
mode is the latest vehicle time written so far.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from pathlib import Path
from typing import IO, Any, Iterator

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from geoadapt import __version__
from geoadapt.telemetry.cdr import MsgType, TelemetryDecodeError
from geoadapt.telemetry.keys import key_from_ros_topic, ros_topic, split_key

from .mcap_tf import TF_MSG_TEXT, TF_SCHEMA_NAME, TF_TOPIC, tf_from_truth
from geoadapt.telemetry.types import TOPIC_TYPES, TYPES_BY_SCHEMA

RAW_ENCODING = "application/octet-stream"
LOG_TIMES = ("vehicle", "receive")
_U64 = struct.Struct("<Q")

# The QoS a ROS 2 player offers when it republishes a channel (`ros2 bag play`): reliable, volatile, keep last 10,
# deadline / lifespan / lease "default" (0 s), i.e. rclcpp's default publisher profile. A reliable publisher
# matches reliable and best-effort subscribers alike. rosbag2's YAML with the enum values of rmw/types.h
# (history 1 KEEP_LAST, reliability 1 RELIABLE, durability 2 VOLATILE, liveliness 1 AUTOMATIC), the form every
# rosbag2 since Foxy reads from an MCAP channel (`rosbag2_storage_mcap`: metadata version 2 unless a rosbag2
# metadata record says otherwise).
OFFERED_QOS_PROFILES = """- history: 1
  depth: 10
  reliability: 1
  durability: 2
  deadline:
    sec: 0
    nsec: 0
  lifespan:
    sec: 0
    nsec: 0
  liveliness: 1
  liveliness_lease_duration:
    sec: 0
    nsec: 0
  avoid_ros_namespace_conventions: false
"""


def key_for_topic(topic: str) -> str:
    """The zenoh key of an MCAP channel topic: ``/geoadapt_0/fcu/state`` (this writer) or ``geoadapt/0/fcu/state``
    (recordings made before topics were ROS 2 names) -> ``geoadapt/0/fcu/state``; any other topic unchanged."""
    return key_from_ros_topic(topic) or topic


def type_for_key(key: str) -> MsgType | None:
    parts = split_key(key)
    return TOPIC_TYPES.get(parts[1]) if parts else None


class TelemetryMcapWriter:
    """Write telemetry samples to an MCAP file. ``write(key, data, receive_time_ns)``; ``close()`` finishes the file.

    ``log_time``: "vehicle" (default: log_time = the message's vehicle timestamp) or "receive" (log_time = the
    ``receive_time_ns`` given to ``write``). ``tf``: also derive ``/tf`` from plant/truth. Not thread-safe: call
    from one thread. ``counts`` maps key -> messages written (``derived_counts`` the derived channels).
    """

    def __init__(self, output: str | Path | IO[bytes], *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 log_time: str = "vehicle", tf: bool = True):
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        if log_time not in LOG_TIMES:
            raise ValueError(f"log_time must be one of {LOG_TIMES}, got {log_time!r}")
        self.log_time = log_time
        self.tf = tf
        self._tf_channel: int | None = None
        self._truth = TOPIC_TYPES["plant/truth"]
        self._vehicle_ns = 0  # latest vehicle time written (the log_time of channels without a timestamp)
        self._own_stream = isinstance(output, (str, Path))
        self._stream = open(output, "wb") if self._own_stream else output  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile="ros2", library=f"geoadapt {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, int | None]] = {}  # key -> (channel id, timestamp offset)
        self.counts: dict[str, int] = defaultdict(int)  # per zenoh key
        self.newest_vehicle_ns: dict[str, int] = {}  # per zenoh key with a timestamp: the latest vehicle time written
        self.derived_counts: dict[str, int] = defaultdict(int)  # per derived channel (/tf)
        self._closed = False

    def _channel(self, key: str) -> tuple[int, int | None]:
        mt = type_for_key(key)
        topic = ros_topic(key)
        if mt is None:
            cid = self._writer.register_channel(topic=topic, message_encoding=RAW_ENCODING, schema_id=0,
                                                metadata={"zenoh_key": key})
            entry = (cid, None)
        else:
            sid = self._schemas.get(mt.schema_name)
            if sid is None:
                sid = self._writer.register_schema(name=mt.schema_name, encoding="ros2msg", data=mt.msg_text.encode())
                self._schemas[mt.schema_name] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                                metadata={"offered_qos_profiles": OFFERED_QOS_PROFILES,
                                                          "zenoh_key": key})
            entry = (cid, mt.timestamp_offset if mt.timestamp_offset is not None else None)
        self._channels[key] = entry
        return entry

    def write(self, key: str, data: bytes, receive_time_ns: int, publish_time_ns: int | None = None) -> None:
        """One sample. publish_time (unless given) = the message's vehicle timestamp, else ``receive_time_ns`` in
        receive mode / the latest vehicle time in vehicle mode; log_time per ``self.log_time``."""
        entry = self._channels.get(key) or self._channel(key)
        cid, ts_off = entry
        vehicle_ns = None
        if ts_off is not None and len(data) >= ts_off + 8:
            vehicle_ns = _U64.unpack_from(data, ts_off)[0] * 1000
            self._vehicle_ns = vehicle_ns
            if vehicle_ns > self.newest_vehicle_ns.get(key, -1):
                self.newest_vehicle_ns[key] = vehicle_ns
        if self.log_time == "vehicle":
            log_time_ns = self._vehicle_ns if vehicle_ns is None else vehicle_ns
        else:
            log_time_ns = receive_time_ns
        if publish_time_ns is None:
            publish_time_ns = vehicle_ns if vehicle_ns is not None else log_time_ns
        seq = self.counts[key]
        self.counts[key] = seq + 1
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=data, publish_time=publish_time_ns, sequence=seq)
        if self.tf and ts_off is not None and key.endswith("/plant/truth"):
            self._write_tf(key, data, log_time_ns, publish_time_ns)

    def _write_tf(self, key: str, data: bytes, log_time_ns: int, stamp_ns: int) -> None:
        parts = split_key(key)
        try:
            st = self._truth.decode(data)
        except TelemetryDecodeError:
            return  # a malformed truth sample is kept as it came; it just gives no pose
        if parts is None:
            return
        if self._tf_channel is None:
            sid = self._writer.register_schema(name=TF_SCHEMA_NAME, encoding="ros2msg", data=TF_MSG_TEXT.encode())
            self._tf_channel = self._writer.register_channel(
                topic=TF_TOPIC, message_encoding="cdr", schema_id=sid,
                metadata={"offered_qos_profiles": OFFERED_QOS_PROFILES, "derived_from": "plant/truth"})
        seq = self.derived_counts[TF_TOPIC]
        self.derived_counts[TF_TOPIC] = seq + 1
        self._writer.add_message(channel_id=self._tf_channel, log_time=log_time_ns,
                                 data=tf_from_truth(parts[0], stamp_ns, st["position"], st["q"]),
                                 publish_time=stamp_ns, sequence=seq)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            if self._own_stream:
                self._stream.close()

    def __enter__(self) -> "TelemetryMcapWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iter_messages(path: str | Path) -> Iterator[tuple[str, str | None, int, int, bytes]]:
    """``(zenoh key, schema name or None, log_time ns, publish_time ns, data)`` in log-time order (the recorded
    keys only, not the derived ``/tf``)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if "derived_from" in channel.metadata:
                continue
            key = channel.metadata.get("zenoh_key") or key_for_topic(channel.topic)
            yield key, (schema.name if schema else None), message.log_time, message.publish_time, message.data


def load_topics(path: str | Path, instance: int | None = None, topics=None) -> dict[str, dict[str, np.ndarray]]:
    """Decode a recording into ``{topic: {field: array}}`` for one instance (default: the lowest present).

    ``topic`` is relative (``fcu/state``); scalar fields give shape (n,), arrays (n, k), all float64; extra
    columns ``_log_time`` (ns; vehicle or receive time, as recorded) and ``_t`` (the message timestamp in seconds, vehicle time). Samples that fail to
    decode are skipped and counted in the ``"_errors"`` entry (``{"count": array([n])}``). ``topics``: only these
    relative topics (default all). Rows are in log-time order per topic.

    Reads with `mcap_scan` (one pass, vectorised CDR decoding); a file that scanner does not understand is read
    with the `mcap` library instead, with the same result.
    """
    from .mcap_scan import McapScanError, scan_mcap

    try:
        scan = scan_mcap(path)
        streams = [(key_for_topic(ch.topic), scan.schema_name(ch), ch.log_times, ch.data)
                   for ch in scan.channels.values()]
    except McapScanError:
        streams = _streams_with_library(path)
    by_instance: dict[int, list] = defaultdict(list)
    for key, schema_name, log_times, datas in streams:
        parts = split_key(key)
        if parts is not None:
            by_instance[parts[0]].append((parts[1], schema_name, log_times, datas))
    if instance is None:
        if not by_instance:
            return {"_errors": {"count": np.array([0])}}
        instance = min(by_instance)
    wanted = None if topics is None else set(topics)
    out: dict[str, dict[str, np.ndarray]] = {}
    errors = 0
    for topic, schema_name, log_times, datas in by_instance.get(instance, []):
        if wanted is not None and topic not in wanted:
            continue
        mt = TYPES_BY_SCHEMA.get(schema_name or "") or TOPIC_TYPES.get(topic)
        if mt is None:
            continue
        cols, bad = _decode_column(mt, log_times, datas)
        errors += bad
        if cols is not None:
            out[topic] = cols
    out["_errors"] = {"count": np.array([errors])}
    return out


def _streams_with_library(path):
    chans: dict[str, tuple] = {}
    for key, schema_name, log_time, _pub, data in iter_messages(path):
        entry = chans.get(key)
        if entry is None:
            entry = chans[key] = (key, schema_name, [], [])
        entry[2].append(log_time)
        entry[3].append(data)
    return list(chans.values())


def _numpy_dtype(mt: MsgType) -> np.dtype:
    """The CDR layout of ``mt`` as a numpy structured dtype (header included), for exact-length messages."""
    from geoadapt.telemetry.cdr import PRIMITIVES

    codes = {"?": "?", "B": "u1", "b": "i1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8",
             "Q": "<u8", "f": "<f4", "d": "<f8"}
    names, formats, offsets = ["_hdr"], [("u1", (2,))], [0]
    for f in mt.fields:
        base = codes[PRIMITIVES[f.type][0]]
        names.append(f.name)
        formats.append(base if f.count is None else (base, (f.count,)))
        offsets.append(4 + mt.layout.offsets[f.name])
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": mt.size})


def _decode_column(mt: MsgType, log_times: list, datas: list):
    """Columns of one topic, and how many samples failed to decode (the checks of ``MsgType.decode``)."""
    n = len(datas)
    if n == 0:
        return None, 0
    lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
    exact = lengths == mt.size
    t_log = np.asarray(log_times, dtype=np.int64)
    rows_idx = np.flatnonzero(exact)
    arr = np.frombuffer(b"".join(datas[i] for i in rows_idx) if not exact.all() else b"".join(datas),
                        dtype=_numpy_dtype(mt))
    ok = (arr["_hdr"][:, 0] == 0) & (arr["_hdr"][:, 1] == 1)
    if mt.versioned:
        ok &= arr["version"] == mt.version
    cols_parts = {f.name: arr[f.name][ok].astype(float) for f in mt.fields}
    t_parts = t_log[rows_idx][ok]
    bad = int((~ok).sum())
    odd = np.flatnonzero(~exact)  # other lengths: the per-message decoder (trailing padding allowed)
    if odd.size:
        vals, t_odd = [], []
        for i in odd:
            try:
                vals.append(mt.unpack(datas[i]))
                t_odd.append(t_log[i])
            except TelemetryDecodeError:
                bad += 1
        if vals:
            flat = np.array(vals, dtype=float)
            j = 0
            for f in mt.fields:
                k = f.n_values
                extra = flat[:, j] if f.count is None else flat[:, j:j + k]
                cols_parts[f.name] = np.concatenate([cols_parts[f.name], extra])
                j += k
            t_parts = np.concatenate([t_parts, np.asarray(t_odd, dtype=np.int64)])
    if t_parts.size == 0:
        return None, bad
    order = np.argsort(t_parts, kind="stable") if (odd.size or np.any(np.diff(t_parts) < 0)) else None
    cols = {name: (c if order is None else c[order]) for name, c in cols_parts.items()}
    if "timestamp" in cols:
        cols["_t"] = cols["timestamp"] * 1e-6  # vehicle µs -> s (float64 is exact for µs up to 2^53)
    cols["_log_time"] = t_parts if order is None else t_parts[order]
    return cols, bad


def summary(path: str | Path, derived: bool = False) -> dict[str, Any]:
    """Channels by zenoh key, with their ROS 2 topic, schema names and message counts (from the summary section).
    ``derived``: also the channels the recorder derived (``/tf``), by topic."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        if s is None:
            raise ValueError(f"{path}: no summary section (file not finished?)")
        counts = s.statistics.channel_message_counts if s.statistics else {}
        out = {}
        for cid, ch in s.channels.items():
            if "derived_from" in ch.metadata and not derived:
                continue
            sch = s.schemas.get(ch.schema_id)
            out[ch.metadata.get("zenoh_key") or key_for_topic(ch.topic)] = {
                "topic": ch.topic,
                "schema": sch.name if sch else None,
                "schema_encoding": sch.encoding if sch else None,
                "message_encoding": ch.message_encoding,
                "messages": counts.get(cid, 0),
            }
        return out
