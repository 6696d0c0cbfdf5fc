"""PX4-style commander of the fcu, as pure code (no sockets, no clock, no globals).

Modules, one concern each: `modes` (nav states, HEARTBEAT encoding, mode requests), `setpoint`
(PX4's reading of SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET), `polynomials` (C⁴ blend
basis), `reference_model` (smooth goto/hold/takeoff/land references), `setpoint_reference` (the
OFFBOARD reference from streamed setpoints), `params` (parameter store and protocol semantics),
`landed` (landed-state detection), `commander` (ties it together).

Conventions: world NED, body FRD, SI units, quaternions w-x-y-z body FRD → world NED, yaw ψ about
+z (down) with b1d = (cos ψ, sin ψ, 0); all times are vehicle time in seconds.
"""
from .commander import DAEMON_COMMANDS, CommandResult, Commander, FailsafeFlags, TickOutput, command_target_ok
from .landed import LandDetector
from .modes import NavState
from .params import ParamSpec, ParamStore, build_param_store, decode_param_value, encode_param_value
from .reference_model import BlendedReference, Limits
from .setpoint import SetpointDecode, TrajectorySetpoint, decode_position_target_local_ned

__all__ = [
    "BlendedReference", "CommandResult", "Commander", "DAEMON_COMMANDS", "FailsafeFlags", "LandDetector",
    "Limits", "NavState", "ParamSpec", "ParamStore", "SetpointDecode", "TickOutput", "TrajectorySetpoint",
    "build_param_store", "command_target_ok", "decode_param_value", "decode_position_target_local_ned",
    "encode_param_value",
]
