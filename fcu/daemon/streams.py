"""What the fcu sends on its GCS links: per-link stream schedules on the vehicle clock (SET_MESSAGE_INTERVAL
semantics), and `Streams`, which turns the typed state of the commander, the controller and the vehicle into
outgoing MAVLink messages (the outgoing half of the seam; the incoming half is receiver.py).

PX4 runs its streams on its own clock, which in lockstep is simulated time: a run at 10x real time sends
10x as many messages per wall second, and every one is stamped with the vehicle time it describes.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from fcu.core.inertia import J_bar

from fcu.commander import mission_protocol as mp
from geoadapt.mavlink_packers import FAST

from . import gcs_messages as gm
from . import mission_link

# PX4 defaults per link mode (PX4 src/modules/mavlink/mavlink_main.cpp `configure_streams_to_default`, modes
# ONBOARD and NORMAL): the onboard/offboard-API link and the normal/GCS link.
ONBOARD_RATES_HZ = {
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 10.0,
}
GCS_RATES_HZ = {
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
    mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 10.0,
}


def link_rates(cfg) -> tuple[dict, dict]:
    """(offboard-API link, GCS link) default stream rates in Hz: PX4's defaults, with the estimate channel
    (NAMED_VALUE_FLOAT) at fcu.estimate_rate_hz on both."""
    nvf = mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
    off, gcs = dict(ONBOARD_RATES_HZ), dict(GCS_RATES_HZ)
    off[nvf] = gcs[nvf] = cfg["fcu.estimate_rate_hz"]
    return off, gcs


class StreamSchedule:
    """Which messages are due at vehicle time ``now`` (s). ``supported`` limits what 511 may enable."""

    def __init__(self, defaults_hz: dict[int, float], supported=None):
        self.defaults = {k: 1.0 / v for k, v in defaults_hz.items() if v > 0}
        self.supported = set(supported) if supported is not None else set(defaults_hz)
        self.interval = dict(self.defaults)
        self.next_due = {k: 0.0 for k in self.interval}
        self._earliest = 0.0

    def due(self, now: float) -> list[int]:
        if now < self._earliest:
            return []
        out = []
        for msgid, nxt in self.next_due.items():
            if now >= nxt:
                out.append(msgid)
                iv = self.interval[msgid]
                # Keep the phase, but never queue a burst after a pause (e.g. a lockstep stall).
                self.next_due[msgid] = nxt + iv if now - nxt < iv else now + iv
        self._earliest = min(self.next_due.values()) if self.next_due else float("inf")
        return out

    def set_interval(self, msgid: int, interval_us: float, now: float = 0.0) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: interval µs, -1 disables, 0 restores the default. False if unsupported."""
        if msgid not in self.supported:
            return False
        if interval_us < 0:
            self.interval.pop(msgid, None)
            self.next_due.pop(msgid, None)
        else:
            iv = self.defaults.get(msgid) if interval_us == 0 else interval_us * 1e-6
            if iv is None:
                self.interval.pop(msgid, None)
                self.next_due.pop(msgid, None)
            else:
                self.interval[msgid] = max(iv, 1e-4)
                self.next_due[msgid] = now
        self._earliest = min(self.next_due.values()) if self.next_due else float("inf")
        return True

    def interval_us(self, msgid: int) -> float:
        """Current interval (µs) as MESSAGE_INTERVAL reports it: -1 = disabled."""
        iv = self.interval.get(msgid)
        return -1.0 if iv is None else iv * 1e6


ALWAYS = frozenset({mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                    mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                    mav.MAVLINK_MSG_ID_HOME_POSITION})
WITH_STATE = frozenset({mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                        mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT})
STREAM_SLOTS_PER_S = 100  # stream service period 10 ms of vehicle time (PX4's mavlink loop runs at about that)
STREAM_SLACK_S = 0.0049  # a message due within half a slot goes out in this slot
ESTIMATE_NAMES = ("m_hat", "Jxx_hat", "Jyy_hat", "Jzz_hat", "Jxy_hat", "Jxz_hat", "Jyz_hat")


class Streams:
    """Everything the fcu sends on its GCS links, built from the typed state of its owners (PX4's mavlink streams,
    src/modules/mavlink/streams/*.hpp): the commander (mode, arming, failsafe flags, landed state, home), the
    controller (the estimate m̂, Ĵ), the estimator health monitor, the vehicle state and the reference the
    control step used. Owns the STATUSTEXT chunk ids and the 10 ms stream slot; each link owns its schedule.

    The messages themselves are built by gcs_messages.py; nothing is built unless it is due (the control step
    pays one integer comparison per step, and a slot's work every 10 ms of vehicle time)."""

    def __init__(self, links, sysid: int, origin, commander, controller, health, feed_ok, log):
        self.links = links
        self.sysid = sysid
        self.origin = origin
        self.commander = commander
        self.controller = controller
        self.health = health
        self.feed_ok = feed_ok  # () -> bool: the state feed is not lost (SYS_STATUS sensor health)
        self.log = log
        self._slot = -1
        self._text_id = 0

    # ---- events ------------------------------------------------------------------------------------
    def heartbeats(self) -> None:
        """HEARTBEAT on every link now (clients confirm modes and arming from it)."""
        base, custom, status = self.commander.heartbeat()
        for link in self.links:
            link.send(gm.heartbeat(link.mav, base, custom, status))

    def statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT (chunked when long) on every link, and the log line."""
        self.log(f"statustext: {text}")
        self._text_id = self._text_id % 65535 + 1  # id of a chunked text: 1..65535, 0 = single message
        for link in self.links:
            for msg in gm.statustext_chunks(link.mav, severity, text, self._text_id):
                link.send(msg)

    def statustext_to(self, link, addr, severity: int, text: str) -> None:
        """A STATUSTEXT to one sender only (a refused PARAM_SET), not logged."""
        self._text_id = self._text_id % 65535 + 1
        for m in gm.statustext_chunks(link.mav, severity, text, self._text_id):
            link.send_to(m, addr)

    def flush_texts(self) -> None:
        """STATUSTEXTs the commander queued outside a control step (e.g. a refused command)."""
        for sev, text in self.commander.drain_statustext():
            self.statustext(sev, text)

    def param_value(self, link, pv, addr) -> None:
        link.send_to(link.mav.param_value_encode(*pv.mavlink_args()), addr)

    def param_value_all(self, pv) -> None:
        """A changed parameter's new value on every link (PX4 broadcasts it)."""
        for link in self.links:
            link.send(link.mav.param_value_encode(*pv.mavlink_args()))

    def command_ack(self, link, command: int, result: int, target, addr) -> None:
        link.send_to(gm.command_ack(link.mav, command, result, target[0], target[1]), addr)

    def mission(self, link, typed, addr=None) -> None:
        """What a link's mission transfer returned (fcu/commander/mission_protocol.py), through mission_link.encode:
        the protocol's answers (COUNT, REQUEST, ITEM, ACK) to the partner at `addr` (the link's remotes if None),
        MISSION_CURRENT and MISSION_ITEM_REACHED on the link, STATUSTEXT on every link (PX4's mavlink_log)."""
        for t in typed:
            if isinstance(t, mp.StatusText):
                self.statustext(t.severity, t.text)
                continue
            msg = mission_link.encode(link.mav, t)
            if msg is None:
                continue
            if addr is None or isinstance(t, (mp.MissionCurrent, mp.MissionItemReached)):
                link.send(msg)
            else:
                link.send_to(msg, addr)

    def set_estimate_rate(self, hz: float, now: float) -> None:
        """GA_EST_RATE: the NAMED_VALUE_FLOAT estimate stream on every link."""
        for link in self.links:
            link.streams.set_interval(mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1e6 / max(float(hz), 1e-3), now)

    # ---- the streams ---------------------------------------------------------------------------------
    def service(self, t: float, st, ref) -> None:
        """Stream messages due at vehicle time t, serviced on a 10 ms grid of vehicle time, so everything due in
        one slot leaves in one datagram per link. st: the vehicle state; ref: the reference sample (or None)."""
        slot = int(t * STREAM_SLOTS_PER_S)
        if slot == self._slot:
            return
        self._slot = slot
        t_ms = int(t * 1000) & 0xFFFFFFFF
        for link in self.links:
            for msgid in link.streams.due(t + STREAM_SLACK_S):
                self.send_message(link, msgid, t, t_ms, st, ref, queue=True)
            link.flush()

    @staticmethod
    def can_send(msgid, st, ref) -> bool:
        if msgid in ALWAYS:
            return True
        if msgid in WITH_STATE:
            return st is not None
        if msgid == mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            return ref is not None
        return False

    def send_message(self, link, msgid, t, t_ms, st, ref, addr=None, queue=False) -> bool:
        """Build message `msgid` from the state now and send it (queue: into the slot's datagram, through the
        precompiled packers, geoadapt/mavlink_packers.py: the same frames as pymavlink's, ~6x cheaper)."""
        m = FAST if queue else link.mav
        send = link.queue if queue else (link.send if addr is None else (lambda msg: link.send_to(msg, addr)))
        if msgid == mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            law = self.controller.law
            for name, value in zip(ESTIMATE_NAMES, (law.m_hat,) + tuple(J_bar(law.J_hat))):
                send(gm.named_value_float(m, t_ms, name, value))
            return True
        cmdr = self.commander
        if msgid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            send(gm.autopilot_version(m, uid=0x6765_6F00 + self.sysid))
            return True
        if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base, custom, status = cmdr.heartbeat()
            send(gm.heartbeat(m, base, custom, status))
            return True
        if msgid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            send(gm.sys_status(m, armable=cmdr.armable(), healthy=self.feed_ok(), fence=cmdr.geofence.enabled,
                               fence_breached=cmdr.failsafe.geofence, estimator_healthy=not self.health.tripped))
            return True
        if msgid == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            send(gm.extended_sys_state(m, cmdr.extended_sys_state()[1]))
            return True
        if msgid == mav.MAVLINK_MSG_ID_HOME_POSITION:
            home = cmdr.home
            if home is None:
                home = st.x if st is not None else (0.0, 0.0, 0.0)
            send(gm.home_position(m, int(t * 1e6), self.origin, home))
            return True
        if st is None:
            return False
        if msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            send(gm.local_position_ned(m, t_ms, st.x, st.v))
        elif msgid == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            send(gm.attitude_quaternion(m, t_ms, st.q, st.w))
        elif msgid == mav.MAVLINK_MSG_ID_ATTITUDE:
            send(gm.attitude(m, t_ms, st.q, st.w))
        elif msgid == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            home = cmdr.home or (0.0, 0.0, 0.0)
            send(gm.global_position_int(m, t_ms, self.origin, home[2], st.x, st.v, st.q))
        elif msgid == mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            if ref is None:
                return False
            send(gm.position_target_local_ned(m, t_ms, ref))
        else:
            return False
        return True

    # ---- commands the link answers (receiver.py LINK_COMMANDS) ---------------------------------------------------
    def link_command(self, link, command: int, p, addr, t: float, st, ref):
        """(MAV_RESULT, what to do after the ACK or None) for one of LINK_COMMANDS; p: param1..param7."""
        t_ms = int(t * 1000) & 0xFFFFFFFF
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, interval = _round(p[0]), p[1]
            if msgid is None or not math.isfinite(interval):
                return mav.MAV_RESULT_DENIED, None
            ok = link.streams.set_interval(msgid, interval, t)
            return (mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_UNSUPPORTED), None
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = _round(p[0])
            iv = link.streams.interval_us(msgid) if msgid is not None else -1
            return mav.MAV_RESULT_ACCEPTED, (lambda: link.send_to(link.mav.message_interval_encode(msgid or 0, int(iv)),
                                                                  addr))
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            msgid = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            msgid = mav.MAVLINK_MSG_ID_HOME_POSITION
        else:
            msgid = _round(p[0])
        if msgid is None:
            return mav.MAV_RESULT_DENIED, None
        # Answer after the ACK, as PX4 does; unknown messages are UNSUPPORTED.
        if not self.can_send(msgid, st, ref):
            return mav.MAV_RESULT_UNSUPPORTED, None
        return mav.MAV_RESULT_ACCEPTED, (lambda: self.send_message(link, msgid, t, t_ms, st, ref, addr))


def _round(x):
    if x is None or not math.isfinite(x):
        return None
    return int(round(x))
