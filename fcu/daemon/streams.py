"""Per-link telemetry stream schedule on the vehicle clock, with SET_MESSAGE_INTERVAL semantics.

PX4 runs its streams on its own clock, which in lockstep is simulated time: a run at 10x real time sends
10x as many messages per wall second, and every one is stamped with the vehicle time it describes.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

# PX4 defaults per link mode (protocol-facts §3.4): the onboard/offboard-API link and the normal/GCS link.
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
