"""The typed values that cross the seam between the fcu's MAVLink receiver (fcu/daemon/receiver.py) and the
commander, as PX4's uORB topics cross it between `mavlink_receiver` and `commander`. Pure data, no pymavlink.

In (receiver → commander): `VehicleCommand` (PX4 msg/VehicleCommand.msg: COMMAND_LONG / COMMAND_INT after the
receiver's target check), `TrajectorySetpoint` and `AttitudeSetpoint` (fcu/commander/setpoint.py; PX4
msg/TrajectorySetpoint.msg, VehicleAttitudeSetpoint.msg), a mode request (SET_MODE's base and custom mode), a
GCS heartbeat (`Commander.on_gcs_heartbeat`). Parameter set / request go to the ParamStore (params.py).
Out (commander → streams): `CommandResult` (PX4 msg/VehicleCommandAck.msg), the `TickOutput` of each control
step and the STATUSTEXTs queued as (severity, text).

The numbers are MAVLink's, as PX4's uORB definitions repeat them (VehicleCommand.msg VEHICLE_CMD_*,
VehicleCommandAck.msg VEHICLE_CMD_RESULT_*): the MAV_CMD, MAV_RESULT and MAV_SEVERITY enums of MAVLink's
message_definitions/v1.0/common.xml. tests/test_commander_topics.py checks every one against pymavlink's.
"""
from __future__ import annotations

import math
from typing import NamedTuple

# MAV_CMD (common.xml) = PX4 vehicle_command_s::VEHICLE_CMD_*
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_REPOSITION = 192
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400

# MAV_RESULT (common.xml) = PX4 vehicle_command_ack_s::VEHICLE_CMD_RESULT_*
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4

# MAV_SEVERITY (common.xml): STATUSTEXT severities
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_INFO = 6


class VehicleCommand(NamedTuple):
    """One COMMAND_LONG / COMMAND_INT as the commander gets it (PX4 vehicle_command_s): the MAV_CMD number,
    param1..param7 as floats (NaN = unused; COMMAND_INT's x, y already scaled to degrees by the receiver), and
    who sent it to whom. The receiver has already checked the target (PX4 MavlinkReceiver::evaluate_target_ok)."""

    command: int
    params: tuple  # 7 floats
    source_system: int = 255
    source_component: int = 190
    target_system: int = 1
    target_component: int = 1
    frame: int = 0  # COMMAND_INT's MAV_FRAME; COMMAND_LONG: MAV_FRAME_GLOBAL (0), as PX4's receiver sets it

    @classmethod
    def of(cls, command, params7=(), source=(255, 190), target=(1, 1), frame=0) -> "VehicleCommand":
        """From loose values: params7 padded with NaN to 7; anything that is not a number reads as NaN (unused),
        as a garbage parameter must not crash the commander."""
        p = []
        for c in tuple(params7)[:7]:
            try:
                p.append(float(c))
            except (TypeError, ValueError):
                p.append(math.nan)
        p += [math.nan] * (7 - len(p))
        return cls(int(command), tuple(p), int(source[0]), int(source[1]), int(target[0]), int(target[1]), int(frame))


class CommandResult(NamedTuple):
    """result: MAV_RESULT for the COMMAND_ACK. text: the outcome in words when there is one (a refusal, "Landing
    at current position", ...). Do not send it: every STATUSTEXT is already queued (tick().statustexts /
    drain_statustext())."""

    result: int
    text: str | None = None
