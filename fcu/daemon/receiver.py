"""The incoming half of the seam between MAVLink and the commander (PX4 src/modules/mavlink/mavlink_receiver.cpp):
every datagram from a GCS link becomes either a typed input of the commander (fcu/commander/topics.py,
setpoint.py), a parameter operation of the ParamStore, or something the link answers itself (streams.py).

Where each message goes:

- HEARTBEAT of type GCS → `Commander.on_gcs_heartbeat` (the GCS connection; the clock is the daemon's).
- SET_POSITION_TARGET_LOCAL_NED → setpoint_decode.py (PX4's reading, BODY_NED rotated with the commander's
  last attitude) → `Commander.on_trajectory_setpoint`, or `Commander.reject_input` with the reason.
- SET_ATTITUDE_TARGET → `AttitudeSetpoint` → `Commander.on_attitude_setpoint` (attitude offboard,
  fcu/commander/attitude_offboard.py), or `Commander.reject_input` with the reason.
- COMMAND_LONG / COMMAND_INT → `VehicleCommand`, routed by the one table `LINK_COMMANDS`: those the link
  answers (streams.py `Streams.link_command`), every other one `Commander.handle_command`.
- SET_MODE → `Commander.handle_set_mode` (not ACKed, as PX4; clients confirm via HEARTBEAT).
- PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET → the ParamStore; the answers go out through Streams.
- The mission protocol (MISSION_COUNT, MISSION_REQUEST(_INT), MISSION_ITEM(_INT), MISSION_ACK,
  MISSION_REQUEST_LIST, MISSION_CLEAR_ALL, MISSION_SET_CURRENT, the partial lists: mission_link.MISSION_MESSAGE_IDS)
  → mission_manager.py, to the transfer of the link it came on (one per link, one plan store, as PX4).
- PING, TIMESYNC, FILE_TRANSFER_PROTOCOL (the "no files" answers of gcs_messages.py) are answered here, on the
  link they came from.

Messages from our own system/component are dropped (PX4 ignores its own messages), so are messages from a
sysid outside fcu.gcs.allowed_sysids (counted). Pure decoding (`vehicle_command`, `route_command`,
`deliver_setpoint`, ...) is separate from the `Receiver`, which holds the links' context.
"""
from __future__ import annotations

from typing import Callable

from pymavlink.dialects.v20 import common as mav

from fcu.commander.setpoint import SetpointDecode
from fcu.commander.topics import RESULT_ACCEPTED, RESULT_FAILED, SEV_WARNING, VehicleCommand

from . import gcs_messages as gm
from .mission_link import MISSION_MESSAGE_IDS, command_position
from .setpoint_decode import decode_attitude_target, decode_position_target_local_ned

# The one command-routing table: the commands the link answers itself, as PX4's mavlink module does in
# MavlinkReceiver::handle_message_command_both (message intervals, message requests, capabilities, home).
# Every other command goes to the commander, which answers UNSUPPORTED for those it does not know.
LINK_COMMANDS = frozenset({mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_GET_MESSAGE_INTERVAL,
                           mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           mav.MAV_CMD_GET_HOME_POSITION})
# Commands whose accepted outcome changes what HEARTBEAT says: a HEARTBEAT goes out at once after the ACK.
HEARTBEAT_AFTER = frozenset({mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_NAV_TAKEOFF,
                             mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_MISSION_START, mav.MAV_CMD_DO_REPOSITION})

ROUTE_IGNORE = "ignore"  # not ours (another system, or our own echo): no ACK
ROUTE_FAILED = "failed"  # addressed wrongly for this command: ACK FAILED (PX4 evaluate_target_ok)
ROUTE_LINK = "link"  # LINK_COMMANDS
ROUTE_COMMANDER = "commander"


def command_target_ok(command: int, target_system: int, target_component: int, sysid: int, compid: int) -> bool:
    """PX4 MavlinkReceiver::evaluate_target_ok: capability/protocol requests accept system 0 or ours (any
    component); everything else needs our system and our component or 0. A mismatch is answered with FAILED."""
    if command in (mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mav.MAV_CMD_REQUEST_PROTOCOL_VERSION):
        return target_system in (0, sysid)
    return target_system == sysid and target_component in (compid, 0)


def vehicle_command(msg) -> VehicleCommand:
    """COMMAND_LONG or COMMAND_INT → VehicleCommand (COMMAND_INT's x, y: degE7 → degrees, INT32_MAX → NaN, and
    its frame, as PX4's receiver; mission_link.command_position)."""
    p, frame = command_position(msg)  # x, y INT32_MAX (unused) → NaN, and COMMAND_INT's frame (DO_REPOSITION)
    return VehicleCommand.of(msg.command, p, (msg.get_srcSystem(), msg.get_srcComponent()),
                             (msg.target_system, msg.target_component), frame)


def route_command(cmd: VehicleCommand, sysid: int, compid: int) -> str:
    """Who answers `cmd` (ROUTE_*): our own echo and commands for another system get no answer; a target the
    command does not accept → FAILED; then LINK_COMMANDS → the link, everything else → the commander."""
    if (cmd.source_system, cmd.source_component) == (sysid, compid):
        return ROUTE_IGNORE
    if cmd.target_system not in (0, sysid):
        return ROUTE_IGNORE
    if not command_target_ok(cmd.command, cmd.target_system, cmd.target_component, sysid, compid):
        return ROUTE_FAILED
    return ROUTE_LINK if cmd.command in LINK_COMMANDS else ROUTE_COMMANDER


def decode_setpoint(msg, attitude, sysid: int, compid: int) -> SetpointDecode:
    """SET_POSITION_TARGET_LOCAL_NED (pymavlink message or dict of fields) → SetpointDecode; attitude: (yaw, R)
    for BODY_NED setpoints or None. A message whose fields do not read as numbers is refused with a reason."""
    yaw, R = attitude if attitude is not None else (None, None)
    try:
        return decode_position_target_local_ned(msg, yaw, R, sysid, compid)
    except (TypeError, ValueError) as e:
        return SetpointDecode(False, reason=f"SET_POSITION_TARGET_LOCAL_NED malformed: {e}")


def deliver_setpoint(commander, now: float, msg, attitude=None) -> SetpointDecode:
    """Decode a SET_POSITION_TARGET_LOCAL_NED and hand the result to the commander at vehicle time `now`: the
    typed setpoint, or the refusal's reason; not addressed to us → nothing. attitude (yaw, R) defaults to the
    commander's last vehicle state (PX4's receiver reads vehicle_attitude). Returns the outcome."""
    dec = decode_setpoint(msg, attitude if attitude is not None else commander.attitude, commander.sysid,
                          commander.compid)
    if dec.ignored:
        return dec
    if not dec.accepted:
        commander.reject_input(now, dec.reason)
        return dec
    return commander.on_trajectory_setpoint(now, dec.setpoint)


def deliver_attitude_target(commander, now: float, msg) -> SetpointDecode:
    """SET_ATTITUDE_TARGET → the commander's attitude offboard, or its refusal's reason (counted with the
    commander's own refusals in `attitude_offboard.refused`)."""
    try:
        dec = decode_attitude_target(msg, commander.sysid, commander.compid)
    except (TypeError, ValueError) as e:
        dec = SetpointDecode(False, reason=f"SET_ATTITUDE_TARGET malformed: {e}")
    if dec.ignored:
        return dec
    if not dec.accepted:
        commander.attitude_offboard.refused += 1
        commander.reject_input(now, dec.reason)
        return dec
    return commander.on_attitude_setpoint(now, dec.setpoint)


def _text(field) -> str:
    if isinstance(field, bytes):
        field = field.decode(errors="replace")
    return field.split("\x00", 1)[0]


class Receiver:
    """Dispatches the messages of the GCS links (module docstring). The daemon gives it its clocks:
    now() → vehicle time (s); datalink_clock(heartbeat) → the COM_DL_LOSS_T clock (app.py); timesync_ns() → our
    TIMESYNC time; snapshot() → (vehicle state, reference) for the link's answers. missions: the
    MissionManager (mission_manager.py); without one a MISSION_REQUEST_LIST is answered with an empty plan."""

    def __init__(self, sysid: int, compid: int, allowed_sysids, commander, params, streams,
                 now: Callable[[], float], datalink_clock: Callable[[bool], float], timesync_ns: Callable[[], int],
                 snapshot: Callable[[], tuple], log, missions=None):
        self.sysid, self.compid = sysid, compid
        self.allowed_sysids = frozenset(allowed_sysids)
        self.commander, self.params, self.streams = commander, params, streams
        self.now, self.datalink_clock, self.timesync_ns, self.snapshot = now, datalink_clock, timesync_ns, snapshot
        self.log = log
        self.missions = missions

    def accepts_source(self, src_system: int, src_component: int) -> bool:
        """False for our own echo and for senders outside fcu.gcs.allowed_sysids (the caller counts those)."""
        if (src_system, src_component) == (self.sysid, self.compid):
            return False
        return not (self.allowed_sysids and src_system not in self.allowed_sysids)

    def handle(self, link, msg, addr) -> None:
        mid = msg.get_msgId()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.sysid, self.compid):
            return  # PX4 ignores its own messages
        if self.allowed_sysids and src[0] not in self.allowed_sysids:
            link.codec.rejects["sysid_not_allowed"] += 1  # counted; the next rate-limited log line names it
            return
        cmdr, streams, t = self.commander, self.streams, self.now()
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.type == mav.MAV_TYPE_GCS:  # PX4 counts only GCS heartbeats as the GCS connection
                if cmdr.on_gcs_heartbeat(t, self.datalink_clock(True)):
                    self.log(f"GCS connection regained at t={t:.3f} s (from {src[0]}/{src[1]} on {link.name})")
                    streams.flush_texts()
                    streams.heartbeats()
        elif mid == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            deliver_setpoint(cmdr, t, msg)
            streams.flush_texts()
        elif mid == mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            deliver_attitude_target(cmdr, t, msg)  # MAVSDK set_attitude / set_attitude_rate
            streams.flush_texts()
        elif mid in (mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT):
            self._command(link, vehicle_command(msg), addr, t)
        elif mid == mav.MAVLINK_MSG_ID_SET_MODE:
            if msg.target_system in (0, self.sysid):
                cmdr.handle_set_mode(t, msg.base_mode, msg.custom_mode)
                streams.flush_texts()
                streams.heartbeats()
        elif mid in (mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                     mav.MAVLINK_MSG_ID_PARAM_SET):
            if msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid):
                self._param(link, mid, msg, addr)
        elif mid == mav.MAVLINK_MSG_ID_PING:
            if msg.target_system == 0 and msg.target_component == 0:
                link.send_to(link.mav.ping_encode(msg.time_usec, msg.seq, src[0], src[1]), addr)
        elif mid == mav.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                link.send_to(link.mav.timesync_encode(self.timesync_ns(), msg.ts1, src[0], src[1]), addr)
        elif mid in MISSION_MESSAGE_IDS:
            if self.missions is not None:
                self.missions.on_message(link, msg, addr)
                streams.flush_texts()  # a fence upload's texts (a shape dropped at load)
            elif mid == mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
                link.send_to(link.mav.mission_count_encode(src[0], src[1], 0, msg.mission_type), addr)
        elif mid == mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            if msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid):
                reply = gm.ftp_reply(msg.payload)
                if reply is not None:
                    link.send_to(gm.file_transfer_protocol(link.mav, src[0], src[1], reply), addr)

    def _param(self, link, mid, msg, addr) -> None:
        params, streams = self.params, self.streams
        if mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for pv in params.list_messages():
                streams.param_value(link, pv, addr)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            pv = params.read(_text(msg.param_id), msg.param_index)
            if pv is not None:
                streams.param_value(link, pv, addr)
        else:
            pv, text = params.set(msg.param_id, msg.param_value, msg.param_type)
            if text:
                streams.statustext_to(link, addr, SEV_WARNING, text)
            if pv is not None:
                streams.param_value_all(pv)  # PX4 broadcasts the new value

    def _command(self, link, cmd: VehicleCommand, addr, t: float) -> None:
        route = route_command(cmd, self.sysid, self.compid)
        if route == ROUTE_IGNORE:
            return
        after = None
        if route == ROUTE_FAILED:
            result = RESULT_FAILED
        elif route == ROUTE_LINK:
            st, ref = self.snapshot()
            result, after = self.streams.link_command(link, cmd.command, cmd.params, addr, t, st, ref)
        else:
            result = self.commander.handle_command(t, cmd).result
            self.streams.flush_texts()
        self.streams.command_ack(link, cmd.command, result, (cmd.source_system, cmd.source_component), addr)
        if after is not None:
            after()
        if cmd.command in HEARTBEAT_AFTER and result == RESULT_ACCEPTED:
            self.streams.heartbeats()  # clients confirm modes and arming from the heartbeat

