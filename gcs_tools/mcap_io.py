"""MCAP files of geoadapt telemetry: a writer (one channel per zenoh key, ``ros2msg`` schemas, ``cdr`` messages,
Foxglove-compatible ``ros2`` profile) and a reader that turns a file into numpy columns per topic.

Channel topic = the zenoh key (``geoadapt/0/fcu/state``); schema name = the ROS 2 type
(``px4_msgs/msg/VehicleOdometry``) with the ``.msg`` text as data; ``log_time`` = receive time, ns since the
Unix epoch; ``publish_time`` = the message's own ``timestamp`` (vehicle µs) x 1000, i.e. vehicle time in ns.
Keys outside geoadapt's types are kept too, on schemaless channels with message encoding
``application/octet-stream``.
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
from geoadapt.telemetry.keys import split_key
from geoadapt.telemetry.types import TOPIC_TYPES, TYPES_BY_SCHEMA

RAW_ENCODING = "application/octet-stream"
_U64 = struct.Struct("<Q")


def type_for_key(key: str) -> MsgType | None:
    parts = split_key(key)
    return TOPIC_TYPES.get(parts[1]) if parts else None


class TelemetryMcapWriter:
    """Write telemetry samples to an MCAP file. ``write(key, data, log_time_ns)``; ``close()`` finishes the file.

    Not thread-safe: call from one thread. ``counts`` maps key -> messages written.
    """

    def __init__(self, output: str | Path | IO[bytes], *, compression: str = "zstd", chunk_size: int = 1 << 20):
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self._own_stream = isinstance(output, (str, Path))
        self._stream = open(output, "wb") if self._own_stream else output  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile="ros2", library=f"geoadapt {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, int | None]] = {}  # key -> (channel id, timestamp offset)
        self.counts: dict[str, int] = defaultdict(int)
        self._closed = False

    def _channel(self, key: str) -> tuple[int, int | None]:
        mt = type_for_key(key)
        if mt is None:
            cid = self._writer.register_channel(topic=key, message_encoding=RAW_ENCODING, schema_id=0)
            entry = (cid, None)
        else:
            sid = self._schemas.get(mt.schema_name)
            if sid is None:
                sid = self._writer.register_schema(name=mt.schema_name, encoding="ros2msg", data=mt.msg_text.encode())
                self._schemas[mt.schema_name] = sid
            cid = self._writer.register_channel(topic=key, message_encoding="cdr", schema_id=sid)
            entry = (cid, mt.timestamp_offset if mt.timestamp_offset is not None else None)
        self._channels[key] = entry
        return entry

    def write(self, key: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        entry = self._channels.get(key) or self._channel(key)
        cid, ts_off = entry
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
            if ts_off is not None and len(data) >= ts_off + 8:
                publish_time_ns = _U64.unpack_from(data, ts_off)[0] * 1000
        seq = self.counts[key]
        self.counts[key] = seq + 1
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=data, publish_time=publish_time_ns, sequence=seq)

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
    """``(key, schema name or None, log_time ns, publish_time ns, data)`` in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            yield channel.topic, (schema.name if schema else None), message.log_time, message.publish_time, message.data


def load_topics(path: str | Path, instance: int | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Decode a recording into ``{topic: {field: array}}`` for one instance (default: the lowest present).

    ``topic`` is relative (``fcu/state``); scalar fields give shape (n,), arrays (n, k); extra columns
    ``_log_time`` (ns) and ``_t`` (the message timestamp in seconds, vehicle time). Samples that fail to
    decode are skipped and counted in the ``"_errors"`` entry (``{"count": array([n])}``).
    """
    if instance is None:
        present = sorted({p[0] for p in (split_key(k) for k in summary(path)) if p is not None})
        if not present:
            return {"_errors": {"count": np.array([0])}}
        instance = present[0]
    rows: dict[str, list[tuple]] = defaultdict(list)
    log_times: dict[str, list[int]] = defaultdict(list)
    types: dict[str, MsgType] = {}
    errors = 0
    for key, schema_name, log_time, _pub, data in iter_messages(path):
        parts = split_key(key)
        if parts is None or parts[0] != instance:
            continue
        topic = parts[1]
        mt = TYPES_BY_SCHEMA.get(schema_name or "") or TOPIC_TYPES.get(topic)
        if mt is None:
            continue
        try:
            values = mt.unpack(data)
        except TelemetryDecodeError:
            errors += 1
            continue
        types[topic] = mt
        rows[topic].append(values)
        log_times[topic].append(log_time)
    out: dict[str, dict[str, np.ndarray]] = {}
    for topic, vals in rows.items():
        mt = types[topic]
        flat = np.array(vals, dtype=float)
        cols: dict[str, np.ndarray] = {}
        i = 0
        for f in mt.fields:
            n = f.n_values
            cols[f.name] = flat[:, i] if f.count is None else flat[:, i:i + n]
            i += n
        if "timestamp" in cols:
            cols["_t"] = cols["timestamp"] * 1e-6  # vehicle µs -> s (float64 is exact for µs up to 2^53)
        cols["_log_time"] = np.array(log_times[topic], dtype=np.int64)
        out[topic] = cols
    out["_errors"] = {"count": np.array([errors])}
    return out


def summary(path: str | Path) -> dict[str, Any]:
    """Channels with their schema names and message counts (from the file's summary section)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        if s is None:
            raise ValueError(f"{path}: no summary section (file not finished?)")
        counts = s.statistics.channel_message_counts if s.statistics else {}
        out = {}
        for cid, ch in s.channels.items():
            sch = s.schemas.get(ch.schema_id)
            out[ch.topic] = {
                "schema": sch.name if sch else None,
                "schema_encoding": sch.encoding if sch else None,
                "message_encoding": ch.message_encoding,
                "messages": counts.get(cid, 0),
            }
        return out
