"""The telemetry message types, compiled from the ``.msg`` files shipped in ``geoadapt/msg/``.

The ``.msg`` text is the single source of truth: the byte layout is derived from it (``cdr.MsgType``),
the same text is served on ``geoadapt/<N>/schema/<topic>`` and stored as the MCAP ``ros2msg`` schema.

- ``px4_msgs/msg/{VehicleOdometry, TrajectorySetpoint, ActuatorMotors}`` mirror px4_msgs field for field
  (float32, PX4's layout), so PX4/ROS 2 tooling reads them as-is; they are versioned by px4_msgs
  (``MESSAGE_VERSION = 0`` constant, nothing on the wire).
- ``geoadapt_msgs/msg/*`` are geoadapt's own types (float64). Versioning: each carries a ``uint8 version``
  first field equal to its ``MESSAGE_VERSION`` constant, so any decoder can tell a layout change from the
  bytes alone; ``decode`` rejects other versions. Bump the constant whenever a field changes.

Conventions at this boundary: world frame NED, body frame FRD, e3 = [0, 0, 1] down, thrust along -R e3,
SI units, quaternions w-x-y-z (body FRD -> world NED), timestamps in vehicle (simulated) microseconds.
"""

from __future__ import annotations

from importlib import resources

from geoadapt.telemetry.cdr import MsgType

PX4_MIRRORS = ("VehicleOdometry", "TrajectorySetpoint", "ActuatorMotors")
OWN_TYPES = (
    "AttitudeReference",
    "TrackingError",
    "ControlOutput",
    "InertiaEstimate",
    "LoopTiming",
    "VehicleStatus",
    "TrueInertia",
    "Wind",
    "SimStatus",
)
OWN_PACKAGE = "geoadapt_msgs"
PX4_PACKAGE = "px4_msgs"


def msg_text(name: str) -> str:
    """The shipped ``.msg`` text of a type (``geoadapt/msg/<name>.msg``)."""
    return (resources.files("geoadapt") / "msg" / f"{name}.msg").read_text(encoding="utf-8")


def _load() -> dict[str, MsgType]:
    types: dict[str, MsgType] = {}
    for name in PX4_MIRRORS:
        types[name] = MsgType(name, PX4_PACKAGE, msg_text(name))
    for name in OWN_TYPES:
        mt = MsgType(name, OWN_PACKAGE, msg_text(name))
        if not mt.versioned:
            raise RuntimeError(f"{mt.schema_name}: own types must start with 'uint8 version'")
        types[name] = mt
    return types


TYPES: dict[str, MsgType] = _load()
TYPES_BY_SCHEMA: dict[str, MsgType] = {t.schema_name: t for t in TYPES.values()}

# Topic (key below geoadapt/<N>/) -> message type.
TOPIC_TYPES: dict[str, MsgType] = {
    "fcu/state": TYPES["VehicleOdometry"],
    "fcu/reference": TYPES["TrajectorySetpoint"],
    "fcu/attitude_reference": TYPES["AttitudeReference"],
    "fcu/errors": TYPES["TrackingError"],
    "fcu/control": TYPES["ControlOutput"],
    "fcu/actuator_motors": TYPES["ActuatorMotors"],
    "fcu/estimate": TYPES["InertiaEstimate"],
    "fcu/timing": TYPES["LoopTiming"],
    "fcu/status": TYPES["VehicleStatus"],
    "plant/truth": TYPES["VehicleOdometry"],
    "plant/inertia": TYPES["TrueInertia"],
    "plant/wind": TYPES["Wind"],
    "plant/sim": TYPES["SimStatus"],
}

FCU_TOPICS = tuple(t for t in TOPIC_TYPES if t.startswith("fcu/"))
PLANT_TOPICS = tuple(t for t in TOPIC_TYPES if t.startswith("plant/"))
