"""Zenoh telemetry: typed ROS 2 CDR payloads, session configs, a non-blocking publisher, schema serving.

Key space (instance N): ``geoadapt/<N>/fcu/<topic>``, ``geoadapt/<N>/plant/<topic>``; schemas on
``geoadapt/<N>/schema/<daemon>/<topic>``; liveliness ``geoadapt/<N>/alive/<role>``. See docs/telemetry.md.
Conventions: world NED, body FRD, e3 down, thrust along -R e3, SI units, quaternions w-x-y-z body->world,
timestamps in vehicle microseconds.
"""

from geoadapt.telemetry.cdr import MsgType, TelemetryDecodeError, TelemetryEncodeError
from geoadapt.telemetry.keys import all_keys, daemon_prefix, split_key, topic_key
from geoadapt.telemetry.types import FCU_TOPICS, PLANT_TOPICS, TOPIC_TYPES, TYPES, TYPES_BY_SCHEMA

__all__ = [
    "MsgType",
    "TelemetryDecodeError",
    "TelemetryEncodeError",
    "TYPES",
    "TYPES_BY_SCHEMA",
    "TOPIC_TYPES",
    "FCU_TOPICS",
    "PLANT_TOPICS",
    "all_keys",
    "daemon_prefix",
    "split_key",
    "topic_key",
]
