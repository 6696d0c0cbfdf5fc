"""Zenoh key space: ``geoadapt/<N>/<daemon>/<topic>`` (telemetry), ``geoadapt/<N>/schema/<daemon>/<topic>``
(the ``.msg`` text, queryable) and ``geoadapt/<N>/alive/<role>`` (liveliness tokens). Pure string helpers."""

from __future__ import annotations

ROOT = "geoadapt"
DAEMONS = ("fcu", "plant")


def _check_instance(instance: int) -> int:
    if isinstance(instance, bool) or not isinstance(instance, int) or instance < 0:
        raise ValueError(f"instance must be an integer >= 0, got {instance!r}")
    return instance


def instance_prefix(instance: int) -> str:
    """``geoadapt/<N>``."""
    return f"{ROOT}/{_check_instance(instance)}"


def daemon_prefix(instance: int, daemon: str) -> str:
    """``geoadapt/<N>/<daemon>``: the prefix a TelemetryPublisher of that daemon uses."""
    if daemon not in DAEMONS:
        raise ValueError(f"daemon must be one of {DAEMONS}, got {daemon!r}")
    return f"{instance_prefix(instance)}/{daemon}"


def topic_key(instance: int, topic: str) -> str:
    """``geoadapt/<N>/<topic>`` for a topic like ``fcu/state``."""
    return f"{instance_prefix(instance)}/{topic}"


def schema_key(instance: int, topic: str) -> str:
    return f"{instance_prefix(instance)}/schema/{topic}"


def liveliness_key(instance: int, role: str) -> str:
    return f"{instance_prefix(instance)}/alive/{role}"


def all_keys(instance: int) -> str:
    """Key expression matching every telemetry key of an instance."""
    return f"{instance_prefix(instance)}/**"


def split_key(key: str) -> tuple[int, str] | None:
    """``geoadapt/3/fcu/state`` -> ``(3, "fcu/state")``; None if the key is not in geoadapt's key space."""
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT or not parts[1].isdigit():
        return None
    return int(parts[1]), parts[2]
