"""A small PX4 offboard client on pymavlink: what MAVSDK's Action/Offboard/Telemetry plugins do, in one class.

Everything here is plain PX4 protocol (docs/protocol.md, which names the PX4 and MAVSDK sources): HEARTBEAT from the autopilot (compid 1),
COMMAND_LONG + COMMAND_ACK with MAVSDK's retry rule, DO_SET_MODE with PX4 custom modes, a
SET_POSITION_TARGET_LOCAL_NED stream in MAV_FRAME_LOCAL_NED with PX4's type_mask, PARAM_SET/READ, and
NAMED_VALUE_FLOAT read-out. Nothing is specific to geoadapt's fcu: pointed at a PX4 SITL on the same
ports it would fly it.

Time: trajectories are evaluated on the **vehicle clock** (the largest `time_boot_ms` seen in the
vehicle's messages), never the local clock, so a lockstep run at any speed sees the right setpoints.
Frames: NED positions (m), yaw in rad about +z down.

Two ways to stream setpoints:
- `start_stream` (PX4's way, what MAVSDK does): a setpoint every 1/rate of vehicle time as the client sees it,
  stamped with the vehicle time seen; the vehicle applies each one when it arrives.
- `start_sync_stream` (synchronous offboard, an fcu with GA_OFB_SYNC = 1; docs/protocol.md): setpoints on a
  fixed grid of vehicle time, each stamped with the vehicle time it was computed for and sent `lead_s` ahead of
  the vehicle; commands can be placed in the stream right after the setpoint of a given grid time
  (`schedule_command`), so the vehicle handles them exactly at that vehicle time.
"""
from __future__ import annotations

import math
import os
import select
import time

os.environ.setdefault("MAVLINK20", "1")  # before importing mavutil: MAVLink 2 framing
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

# PX4 custom modes (main, sub): PX4 src/modules/commander/px4_custom_mode.h (PX4_CUSTOM_MAIN_MODE_*,
# PX4_CUSTOM_SUB_MODE_AUTO_*), sent as DO_SET_MODE param2, param3
PX4_MODES = {
    "POSCTL": (3, 0),
    "OFFBOARD": (6, 0),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "HOLD": (4, 3),
    "AUTO.LAND": (4, 6),
    "AUTO.RTL": (4, 5),
    "AUTO.MISSION": (4, 4),
}
MODE_NAMES = {(3, 0): "POSCTL", (6, 0): "OFFBOARD", (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER",
              (4, 6): "AUTO.LAND", (4, 5): "AUTO.RTL", (4, 4): "AUTO.MISSION", (1, 0): "MANUAL",
              (2, 0): "ALTCTL", (7, 0): "STABILIZED"}
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}

# type_mask bits (1 = ignore): POSITION_TARGET_TYPEMASK, https://mavlink.io/en/messages/common.html#POSITION_TARGET_TYPEMASK
IGNORE_POS, IGNORE_VEL, IGNORE_ACC = 0b111, 0b111000, 0b111000000
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
ESTIMATE_NAMES = ("m_hat", "Jxx_hat", "Jyy_hat", "Jzz_hat", "Jxy_hat", "Jxz_hat", "Jyz_hat")


class CommandError(RuntimeError):
    def __init__(self, command, result, text=""):
        self.command, self.result, self.text = command, result, text
        name = RESULT_NAMES.get(result, str(result)) if result is not None else "TIMEOUT"
        super().__init__(f"command {command} {name}" + (f": {text}" if text else ""))


SYNC_RESEND_US = 200_000  # vehicle time after which an unacknowledged scheduled command is sent again
SYNC_RESENDS = 3  # re-sends of a scheduled command at most (MAVSDK's 3 retries)


class SyncStream:
    """State of a synchronous setpoint stream (see OffboardClient.start_sync_stream); times in integer µs."""

    def __init__(self, setpoint_at_us, period_us: int, lead_us: int, start_us: int, end_us: int | None):
        self.setpoint_at_us, self.period_us, self.lead_us = setpoint_at_us, int(period_us), int(lead_us)
        self.next_us, self.end_us = int(start_us), end_us
        self.commands: dict[int, list] = {}  # grid time -> [(command, params)] sent right after its setpoint
        self.unacked: list[list] = []  # [command, params, vehicle time of the next re-send (µs), confirmation]
        self.sent = 0
        self.resent = 0


def decode_px4_mode(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main != 4:
        sub = 0
    return MODE_NAMES.get((main, sub), f"UNKNOWN({main},{sub})")


def offboard_url(instance: int = 0, host: str = "127.0.0.1") -> str:
    """Where a PX4 (or the fcu) instance N sends its offboard-API link: udpin on 14540 + N."""
    return f"udpin:{host}:{14540 + instance}"


class OffboardClient:
    """Connect, wait for the vehicle, arm, take off, stream setpoints, switch modes, land, read the estimate."""

    def __init__(self, url: str, source_system: int = 255, source_component: int = 190,
                 ack_timeout_s: float = 0.5, retries: int = 3):
        self.conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                               dialect="common", autoreconnect=False)
        self.ack_timeout_s, self.retries = ack_timeout_s, retries
        self.target_system = None
        self.vehicle_ms = 0  # vehicle clock, ms (largest time_boot_ms seen)
        self.mode = None
        self.armed = False
        self.landed_state = 0
        self.position = (math.nan,) * 3
        self.velocity = (math.nan,) * 3
        self.attitude_q = (1.0, 0.0, 0.0, 0.0)
        self.estimate: dict[str, float] = {}
        self.statustext: list[str] = []
        self.params: dict[str, float] = {}
        self.param_types: dict[str, int] = {}
        self._acks: dict[int, tuple] = {}
        self._last_hb_sent = 0.0
        self._stream = None  # [setpoint_at, t0 or None, period, next_due] while a setpoint stream runs
        self.samples: list[tuple] = []  # (vehicle t s, x, y, z) from LOCAL_POSITION_NED while recording
        self.recording = False
        self.observers: list = []  # callables(msg), called after each message from the vehicle is handled
        self._sync = None  # SyncStream while a synchronous stream runs
        # Setpoint stream health (vehicle time, s): the largest gap between two setpoints of a PX4-style stream,
        # and how late a synchronous one was sent (vehicle time already past its stamp); with where it happened.
        self.stream_gap = (0.0, None)
        self.stream_late = (0.0, None)

    # ---- receive ---------------------------------------------------------------------------------------
    def _handle(self, m) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        if t == "HEARTBEAT":
            if m.get_srcComponent() == 1 and m.autopilot != mav.MAV_AUTOPILOT_INVALID:
                if self.target_system is None:
                    # our first heartbeat went nowhere (udpin: the vehicle's address was unknown); answer now,
                    # so a vehicle that needs a GCS to arm (NAV_DLL_ACT != 0) sees one at once
                    self._last_hb_sent = 0.0
                self.target_system = m.get_srcSystem()
                self.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                if m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                    self.mode = decode_px4_mode(m.custom_mode)
            return
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None and t in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION",
                                    "GLOBAL_POSITION_INT", "NAMED_VALUE_FLOAT", "POSITION_TARGET_LOCAL_NED"):
            self.vehicle_ms = max(self.vehicle_ms, tb)
        if t == "LOCAL_POSITION_NED":
            self.position, self.velocity = (m.x, m.y, m.z), (m.vx, m.vy, m.vz)
            if self.recording:
                self.samples.append((m.time_boot_ms / 1000.0, m.x, m.y, m.z))
        elif t == "ATTITUDE_QUATERNION":
            self.attitude_q = (m.q1, m.q2, m.q3, m.q4)
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif t == "NAMED_VALUE_FLOAT":
            name = m.name.decode() if isinstance(m.name, bytes) else m.name
            self.estimate[name.rstrip("\x00")] = m.value
        elif t == "COMMAND_ACK":
            self._acks[m.command] = (m.result, time.monotonic())
        elif t == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else m.text
            self.statustext.append(text.rstrip("\x00"))
        elif t == "PARAM_VALUE":
            pid = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
            self.params[pid.rstrip("\x00")] = m.param_value
            self.param_types[pid.rstrip("\x00")] = m.param_type
        for obs in self.observers:
            obs(m)

    def pump(self, duration_s: float = 0.0) -> None:
        """Handle everything pending, then keep handling messages for duration_s wall seconds. With
        duration 0 it still waits (up to 10 ms) for at least one datagram, so loops built on it sleep in
        the kernel instead of spinning; a running setpoint stream is serviced after every batch."""
        end = time.monotonic() + duration_s
        fd = self.conn.port.fileno()
        while True:
            now = time.monotonic()
            if now - self._last_hb_sent >= 1.0:
                self._last_hb_sent = now
                self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
            got = 0
            while True:  # drain without blocking
                m = self.conn.recv_match(blocking=False)
                if m is None:
                    break
                got += 1
                self._handle(m)
            self._service_stream()
            now = time.monotonic()
            if got and now >= end:
                return
            if not got:
                try:
                    select.select([fd], [], [], max(0.0, min(0.01, end - now)) if now < end else 0.01)
                except InterruptedError:
                    pass
                if now >= end:
                    return

    def wait_vehicle(self, timeout_s: float = 10.0) -> int:
        """Block until an autopilot heartbeat (compid 1) and a vehicle timestamp have been seen."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.05)
            if self.target_system is not None and self.mode is not None:
                return self.target_system
        raise TimeoutError(f"no autopilot heartbeat within {timeout_s} s")

    @property
    def vehicle_time_s(self) -> float:
        return self.vehicle_ms / 1000.0

    def wait_vehicle_time(self, t_s: float, timeout_s: float = 30.0) -> None:
        end = time.monotonic() + timeout_s
        while self.vehicle_time_s < t_s:
            if time.monotonic() > end:
                raise TimeoutError(f"vehicle clock did not reach {t_s} s (at {self.vehicle_time_s} s)")
            self.pump(0.002)

    # ---- commands --------------------------------------------------------------------------------------
    def command(self, command: int, *params: float, accept=(mav.MAV_RESULT_ACCEPTED,)) -> int:
        """COMMAND_LONG to the autopilot with MAVSDK's rule (0.5 s timeout, 3 retries, confirmation++)."""
        p = list(params) + [math.nan] * (7 - len(params))
        for confirmation in range(self.retries + 1):
            self._acks.pop(command, None)
            n_text = len(self.statustext)
            self.conn.mav.command_long_send(self.target_system or 1, 1, command, confirmation, *p)
            end = time.monotonic() + self.ack_timeout_s
            while time.monotonic() < end:
                self.pump(0.005)
                if command in self._acks:
                    result = self._acks[command][0]
                    if result == mav.MAV_RESULT_IN_PROGRESS:
                        end = time.monotonic() + self.ack_timeout_s
                        continue
                    if result in accept:
                        return result
                    raise CommandError(command, result, "; ".join(self.statustext[n_text:]))
        raise CommandError(command, None)

    def arm(self) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def disarm(self, force: bool = False) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else math.nan)

    def set_mode(self, name: str) -> None:
        main, sub = PX4_MODES[name.upper()]
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.command(mav.MAV_CMD_DO_SET_MODE, float(base), float(main), float(sub))

    def wait_mode(self, name: str, timeout_s: float = 5.0) -> None:
        end = time.monotonic() + timeout_s
        while self.mode != name:
            if time.monotonic() > end:
                raise TimeoutError(f"mode is {self.mode}, not {name}, after {timeout_s} s")
            self.pump(0.01)

    def takeoff(self, altitude_m: float | None = None) -> None:
        """MAVSDK's way on PX4: set MIS_TAKEOFF_ALT, then NAV_TAKEOFF with NaN params."""
        if altitude_m is not None:
            self.set_param("MIS_TAKEOFF_ALT", float(altitude_m))
        self.command(mav.MAV_CMD_NAV_TAKEOFF)

    def land(self) -> None:
        self.command(mav.MAV_CMD_NAV_LAND)

    # ---- parameters ------------------------------------------------------------------------------------
    def set_param(self, name: str, value: float, param_type=mav.MAV_PARAM_TYPE_REAL32, timeout_s=2.0) -> float:
        self.params.pop(name, None)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.param_set_send(self.target_system or 1, 1, name.encode(), float(value), param_type)
            self.pump(0.1)
            if name in self.params:
                return self.params[name]
        raise TimeoutError(f"no PARAM_VALUE for {name}")

    def get_param(self, name: str, timeout_s=2.0) -> float:
        self.params.pop(name, None)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.param_request_read_send(self.target_system or 1, 1, name.encode(), -1)
            self.pump(0.1)
            if name in self.params:
                return self.params[name]
        raise TimeoutError(f"no PARAM_VALUE for {name}")

    # ---- setpoints -------------------------------------------------------------------------------------
    def send_setpoint(self, position=None, velocity=None, acceleration=None, yaw=None, yaw_rate=None,
                      time_boot_ms: int | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; None fields are ignored via type_mask.
        time_boot_ms: the stamp (default: the vehicle time seen, as PX4 clients stamp their own uptime)."""
        mask = 0
        if position is None:
            mask |= IGNORE_POS
            position = (0.0, 0.0, 0.0)
        if velocity is None:
            mask |= IGNORE_VEL
            velocity = (0.0, 0.0, 0.0)
        if acceleration is None:
            mask |= IGNORE_ACC
            acceleration = (0.0, 0.0, 0.0)
        if yaw is None:
            mask |= IGNORE_YAW
            yaw = 0.0
        if yaw_rate is None:
            mask |= IGNORE_YAW_RATE
            yaw_rate = 0.0
        stamp = self.vehicle_ms if time_boot_ms is None else int(time_boot_ms)
        self.conn.mav.set_position_target_local_ned_send(
            stamp & 0xFFFFFFFF, self.target_system or 1, 1, mav.MAV_FRAME_LOCAL_NED, mask,
            *position, *velocity, *acceleration, yaw, yaw_rate)

    # A setpoint stream runs inside pump(), so it keeps going while commands wait for their ACKs, as
    # MAVSDK's offboard plugin keeps its 20 Hz resend timer running.
    def start_stream(self, setpoint_at, rate_hz: float = 50.0, t0_s: float | None = None) -> None:
        """Stream ``setpoint_at(t)`` (a dict of send_setpoint kwargs) at rate_hz of vehicle time, with
        t = vehicle time - t0. Until ``set_stream_origin`` is called (t0 None) it streams setpoint_at(0)."""
        self._sync = None
        self._stream = [setpoint_at, t0_s, 1.0 / rate_hz, -1.0, None]
        self._service_stream()

    def set_stream_origin(self, t0_s: float | None = None) -> float:
        """Trajectory time 0 = now on the vehicle clock (or t0_s); returns it."""
        t0 = self.vehicle_time_s if t0_s is None else t0_s
        if self._stream is not None:
            self._stream[1] = t0
        return t0

    def stop_stream(self) -> None:
        self._stream = None
        self._sync = None

    def _service_stream(self) -> None:
        if self._sync is not None:
            self._service_sync()
        s = self._stream
        if s is None:
            return
        now = self.vehicle_time_s
        if now >= s[3]:
            fn, t0, period, nxt, last = s
            if last is not None and now - last > self.stream_gap[0]:
                self.stream_gap = (now - last, last)
            self.send_setpoint(**fn(0.0 if t0 is None else max(0.0, now - t0)))
            s[3] = nxt + period if now - nxt < period else now + period
            s[4] = now

    # ---- synchronous stream ------------------------------------------------------------------------------
    def start_sync_stream(self, setpoint_at_us, period_us: int = 20_000, lead_s: float = 0.5,
                          start_us: int | None = None, end_us: int | None = None, commands=()) -> int:
        """Stream ``setpoint_at_us(s)`` (send_setpoint kwargs for vehicle time s, integer µs) for every grid time
        s = k · period_us from ``start_us`` (default: the first grid time at or after the vehicle time seen) to
        ``end_us`` (default: no end), each stamped time_boot_ms = s / 1000 and sent once the vehicle time seen
        is within ``lead_s`` of it. ``commands``: (grid time, command, *params) to send right after that grid
        time's setpoint (as `schedule_command`, before anything is sent). Returns the first grid time.
        period_us must be a whole number of ms."""
        if period_us <= 0 or period_us % 1000:
            raise ValueError(f"period_us must be a positive whole number of milliseconds, got {period_us}")
        if start_us is None:
            v = self.vehicle_ms * 1000
            start_us = -(-v // period_us) * period_us
        if start_us % period_us:
            raise ValueError(f"start_us {start_us} is not on the {period_us} µs grid")
        self._stream = None
        self._sync = SyncStream(setpoint_at_us, period_us, int(round(lead_s * 1e6)), start_us, end_us)
        for at_us, command, *params in commands:
            self.schedule_command(at_us, command, *params)
        self._service_sync()
        return start_us

    def schedule_command(self, at_us: int, command: int, *params: float) -> None:
        """Send COMMAND_LONG ``command`` right after the synchronous stream's setpoint for vehicle time ``at_us``
        (a grid time not sent yet): a synchronous fcu handles it at exactly that vehicle time. Wait for its
        ACK with `wait_command`."""
        st = self._sync
        if st is None:
            raise RuntimeError("schedule_command needs a synchronous stream (start_sync_stream)")
        if at_us % st.period_us or at_us < st.next_us or (st.end_us is not None and at_us > st.end_us):
            raise ValueError(f"vehicle time {at_us} µs is not a grid time still to be sent "
                             f"(next {st.next_us} µs, period {st.period_us} µs, end {st.end_us})")
        p = [float(x) for x in params] + [math.nan] * (7 - len(params))
        if not any(command == c for cmds in st.commands.values() for c, _ in cmds):
            self._acks.pop(command, None)  # (one already scheduled may have its ACK on the way)
        st.commands.setdefault(at_us, []).append((command, p))

    def sync_ack_slack_s(self) -> float:
        """Vehicle time after a scheduled command's grid time by which its ACK has come if any will: the first
        send and SYNC_RESENDS re-sends, each answered lead_s after it is sent."""
        st = self._sync
        lead = st.lead_us * 1e-6 if st is not None else 0.0
        return SYNC_RESEND_US * 1e-6 + SYNC_RESENDS * (lead + SYNC_RESEND_US * 1e-6) + 0.5

    @property
    def acks(self) -> dict:
        """COMMAND_ACKs received: command -> (result, wall time); an entry is dropped when the command is sent
        again."""
        return self._acks

    def wait_command(self, command: int, at_us: int, timeout_s: float = 60.0, vehicle_slack_s: float = 2.0,
                     on_tick=None) -> int:
        """Pump (streaming) until the ACK of a scheduled ``command`` arrives; CommandError if it is not ACCEPTED,
        or if there is none by ``vehicle_slack_s`` of vehicle time after ``at_us`` (or ``timeout_s`` wall).
        ``on_tick()`` is called after every pump (it may raise)."""
        end = time.monotonic() + timeout_s
        n_text = len(self.statustext)
        while True:
            self.pump(0.005)
            if on_tick is not None:
                on_tick()
            if command in self._acks:
                result = self._acks[command][0]
                if result == mav.MAV_RESULT_IN_PROGRESS:
                    self._acks.pop(command)
                    continue
                if result != mav.MAV_RESULT_ACCEPTED:
                    raise CommandError(command, result, "; ".join(self.statustext[n_text:]))
                del self._acks[command]  # consumed: a later scheduled command of the same id waits for its own
                return result
            if self.vehicle_ms * 1000 > at_us + vehicle_slack_s * 1e6 or time.monotonic() > end:
                raise CommandError(command, None, f"no ACK for the command sent at vehicle time {at_us * 1e-6:.3f} s")

    def _service_sync(self) -> None:
        st = self._sync
        v_us = self.vehicle_ms * 1000
        # Past end_us the stream goes on to SYNC_RESEND_US past the next re-send of a command still unanswered: a
        # synchronous fcu whose final Hold was lost holds the vehicle clock until it has setpoints, so without them
        # the clock would never reach the re-send time; and we learn that time only from the fcu's messages, some of
        # which a lossy link drops (one setpoint past it was too few: with 10 % loss the messages showing the
        # clock's last 20 ms were lost, the re-send never came, and the fcu lapsed). (Without loss these setpoints
        # are sent seconds before the fcu reaches the Hold and are applied at their stamps after it, in Hold,
        # where they change nothing.)
        end_us = st.end_us
        if end_us is not None and st.unacked:
            end_us = max(end_us, max(u[2] for u in st.unacked) + SYNC_RESEND_US)
        while st.next_us <= v_us + st.lead_us and (end_us is None or st.next_us <= end_us):
            s = st.next_us
            if v_us - s > self.stream_late[0]:
                self.stream_late = ((v_us - s) * 1e-6, s * 1e-6)
            self.send_setpoint(**st.setpoint_at_us(s), time_boot_ms=s // 1000)
            for command, p in st.commands.pop(s, ()):
                self.conn.mav.command_long_send(self.target_system or 1, 1, command, 0, *p)
                st.unacked.append([command, p, s + SYNC_RESEND_US, 1])
            st.sent += 1
            st.next_us = s + st.period_us
        # A scheduled command whose ACK has not come once the vehicle clock is SYNC_RESEND_US past it was lost (or
        # its ACK was): the fcu sends the ACK at that vehicle time, before the later messages that told us the
        # time, so without loss nothing is re-sent and the run stays a function of vehicle time. Re-send it with
        # confirmation + 1 (MAVLink's command protocol; PX4 answers a repeated arm or mode change ACCEPTED).
        # A re-sent command is queued behind the setpoints already sent (the fcu's rule for a synchronous client),
        # so it is handled, and answered, lead_s later: the next re-send waits for that.
        for u in st.unacked[:]:
            if u[0] in self._acks or u[3] > SYNC_RESENDS:
                st.unacked.remove(u)
            elif v_us >= u[2]:
                self.conn.mav.command_long_send(self.target_system or 1, 1, u[0], u[3], *u[1])
                u[2], u[3] = v_us + st.lead_us + SYNC_RESEND_US, u[3] + 1
                st.resent += 1

    def fly_for(self, duration_s: float, on_progress=None, stall_timeout_s: float = 10.0, on_idle=None) -> None:
        """Pump (streaming, if a stream runs) until the vehicle clock advanced by duration_s. ``on_idle()`` is
        called every 0.25 s (wall) while the clock stands still, e.g. to notice a dead daemon before the
        stall timeout; it may raise."""
        end = self.vehicle_time_s + duration_s
        last, last_wall = self.vehicle_ms, time.monotonic()
        idle_at = last_wall + 0.25
        while self.vehicle_time_s < end:
            self.pump(0.0)
            if self.vehicle_ms != last:
                last, last_wall = self.vehicle_ms, time.monotonic()
                idle_at = last_wall + 0.25
                if on_progress is not None:
                    on_progress(self.vehicle_time_s)
                continue
            now = time.monotonic()
            if now - last_wall > stall_timeout_s:
                raise TimeoutError(f"vehicle clock stopped at {self.vehicle_time_s:.3f} s")
            if on_idle is not None and now >= idle_at:
                idle_at = now + 0.25
                on_idle()

    def close(self) -> None:
        self.conn.close()
