"""Serve the ``.msg`` text of every topic on ``geoadapt/<N>/schema/<topic>`` (a zenoh queryable).

A tool that has never seen geoadapt can ``session.get("geoadapt/0/schema/**")`` and receive one reply per
topic: key ``geoadapt/0/schema/fcu/state``, payload the ROS 2 ``.msg`` text, encoding
``text/plain;px4_msgs/msg/VehicleOdometry`` (the schema name after the ';').
"""

from __future__ import annotations

from typing import Any, Iterable

import zenoh

from geoadapt.telemetry.keys import instance_prefix, schema_key
from geoadapt.telemetry.types import TOPIC_TYPES


def schema_encoding(schema_name: str) -> zenoh.Encoding:
    return zenoh.Encoding.TEXT_PLAIN.with_schema(schema_name)


def declare_schema_queryable(session: zenoh.Session, instance: int, topics: Iterable[str] | None = None) -> Any:
    """Declare a queryable on ``geoadapt/<N>/schema/**`` answering with the ``.msg`` text of ``topics``
    (default: every topic; a daemon may pass only its own, e.g. ``types.FCU_TOPICS``).
    Returns the Queryable (undeclared when the session closes)."""
    chosen = list(TOPIC_TYPES) if topics is None else list(topics)
    unknown = [t for t in chosen if t not in TOPIC_TYPES]
    if unknown:
        raise ValueError(f"unknown telemetry topic(s) {unknown}; known: {sorted(TOPIC_TYPES)}")
    entries = [
        (zenoh.KeyExpr(schema_key(instance, t)), TOPIC_TYPES[t].msg_text.encode("utf-8"), schema_encoding(TOPIC_TYPES[t].schema_name))
        for t in chosen
    ]

    def on_query(query: zenoh.Query) -> None:
        # Runs on a zenoh callback thread: tiny, and it must never raise (an error would only be printed).
        try:
            asked = query.key_expr
            for key, payload, encoding in entries:
                if asked.intersects(key):
                    query.reply(key, payload, encoding=encoding)
        except Exception:  # noqa: BLE001 - a broken query must not kill the queryable
            pass

    return session.declare_queryable(f"{instance_prefix(instance)}/schema/**", on_query, complete=True)


def fetch_schemas(session: zenoh.Session, instance: int, timeout: float = 1.0) -> dict[str, tuple[str, str]]:
    """Query ``geoadapt/<N>/schema/**``: topic -> (schema name, .msg text)."""
    prefix = f"{instance_prefix(instance)}/schema/"
    out: dict[str, tuple[str, str]] = {}
    for reply in session.get(f"{prefix}**", timeout=timeout):
        if reply.ok is None:
            continue
        sample = reply.ok
        key = str(sample.key_expr)
        if not key.startswith(prefix):
            continue
        enc = str(sample.encoding)
        schema_name = enc.split(";", 1)[1] if ";" in enc else ""
        out[key[len(prefix):]] = (schema_name, sample.payload.to_string())
    return out
