"""The plant daemon's loop: serves plant.core.Plant to the fcu over MAVLink 2 / UDP, lockstep or free-running.

Conventions on the wire and in telemetry: world frame NED (z down), body frame FRD, quaternion w-x-y-z
rotating body FRD -> world NED, SI units, ``time_usec`` = simulated time in microseconds (the plant owns time).

Plant link protocol (the fcu side, fcu/daemon/plant_port.py, is written to match exactly this)
----------------------------------------------------------------------------------------------
Transport: the plant binds UDP ``link.host : link.plant_port_base + N`` (default 127.0.0.1:4560+N). It does
not know the fcu's address in advance.

Locking: the fcu sends HEARTBEAT (compid 1, autopilot MAV_AUTOPILOT_PX4) to the plant port at start and at
1 Hz, as PX4 does "to initiate the SITL simulator to start sending sensor data". The plant locks to the source
address of the first such heartbeat (or to ``plant.fcu_address = "host:port"`` from the start, if configured)
and from then on takes commands only from that address; datagrams from any other address are counted
(``foreign_packets``) and dropped unparsed. The peer is alive while anything valid arrives from it within
``plant.heartbeat_timeout_s`` (default 3 s); once it has been silent that long ("fcu lost", logged), a PX4
HEARTBEAT from a new address takes the link over ("re-locked", logged). A configured address never changes.
Heartbeats that are not from a PX4 autopilot never lock the link.

plant -> fcu (sysid 1+N, compid 200 like Gazebo's plugin, one sequence counter for both messages):

- ODOMETRY (331), geoadapt.plant_link.encode_odometry: ``time_usec = k * period_us`` with
  ``period_us = round(1e6 / plant.rate_hz)``; position and velocity world NED, q body FRD -> NED, body rates
  FRD, all from ``plant.measured_state()`` (the configured noise is applied here, drawn once per step: a
  re-send repeats the same values). frame_id = child_frame_id = MAV_FRAME_LOCAL_NED, covariances NaN.
- HEARTBEAT (0) to the locked peer at once when locking (before the first state), then at 1 Hz wall clock:
  type MAV_TYPE_ONBOARD_CONTROLLER, autopilot MAV_AUTOPILOT_INVALID, base_mode 0, custom_mode 0,
  system_status MAV_STATE_ACTIVE (a component that is not the autopilot must not advertise a mode).

fcu -> plant: HIL_ACTUATOR_CONTROLS (93): ``time_usec`` = the stamp of the state it answers; controls[0..3] =
normalised motor commands 0..1 in PX4 quad-X order; ``mode`` has MAV_MODE_FLAG_SAFETY_ARMED (128) when armed;
``flags`` bit 0 = lockstep. Disarmed -> zero motor commands are applied (motors stopped). A command with a
NaN/Inf control is counted (``nonfinite_commands``, and the codec's ``non_finite`` reject) and applied with
the non-finite motors at 0. Other messages from the peer (e.g. COMMAND_LONG) are counted and ignored.

Launch clamp: the vehicle is held at its initial state (time advances) until the first *armed* command; then
``plant.release()`` ("released launch clamp", logged).

Lockstep (``plant.lockstep = true``, default): send state(t_k); wait for the command whose time_usec == t_k;
step the physics by one period with it; send state(t_{k+1}). Commands with any other stamp, or a second
answer to t_k, are counted (``stale_commands``) and ignored. With no matching answer within
``plant.lockstep_timeout_s`` (wall) the same state is re-sent and a *stall* is counted (one log line per
stall episode, one more when it ends); the plant never advances without a command. A command that answers
no pending state is stale whatever sent it -- in particular the fcu's state-loss safe command, which the
fcu re-sends every 20 ms of wall time stamped with the last state it saw: the plant is the clock, and
letting such a command step the physics would make time run on the fcu's wall clock. So while the fcu
is blind the simulated vehicle does not move (nothing can fall in a world that waits), and a safe command
steps the plant only when it carries the pending stamp (the fcu did see that state but its answer was
lost): then it is that state's answer like any other. Time passing without the fcu's control is the
free-running case below, where the safe command is what holds the vehicle up. With a configured
``plant.fcu_address`` the first state goes out at once and is re-sent that way until the fcu answers. After
each send the plant busy-polls the socket for ``plant.spin_s`` (300 us; the answer usually comes within
~50 us of fcu compute) when ``plant.spin`` lets it (auto: with at least 4 usable CPUs, geoadapt/spin.py),
then sleeps in select(). Speed factor ``plant.speed_factor``: 0 = as
fast as possible; k > 0 = simulated time runs at k x wall time (the next state waits for the wall deadline
origin + t / k; never when behind; more than 0.1 s behind re-bases the origin instead of sprinting).

Free-running (``plant.lockstep = false``): from the moment a peer is known, one step per period on absolute
monotonic deadlines (sleep in select, then spin the last ``plant.spin_s`` if ``plant.spin`` lets it), wall period =
period / speed_factor (speed_factor 0 = 1 here: real time); state sent every step; the newest command held
(stamps are not checked: a state-loss safe command from the fcu is applied like any other);
motors cut (zeros) when no command arrived for ``plant.command_timeout_s`` (logged once, and once when
commands resume): a silent fcu is a dead controller, and its ESCs stop. A loop more than max(0.1 s, 10 periods) late re-synchronises instead of sprinting
(``overruns``).

Robustness: every datagram is handled inside a try block; the fast decoder (geoadapt.plant_link) takes
well-formed commands, anything else goes to geoadapt.mavlink_codec.MavCodec, which counts garbage,
truncated/oversized frames, bad CRC, unknown msgid, non-finite values by reason (``rejects``); one log line per
second at most.
"""

from __future__ import annotations

import json
import math
import struct
import time
from typing import Any, Callable

from geoadapt.mavlink_codec import MavCodec, mavlink2
from geoadapt.plant_link import MSG_ID_HIL_ACTUATOR_CONTROLS, decode_actuators, encode_odometry
from geoadapt.spin import describe as describe_spin
from geoadapt.spin import spin_window_s, usable_cpus
from geoadapt.realtime import Outcome, make_loop_realtime
from geoadapt.udp import UdpEndpoint

from .lockstep import Lockstep, Pacer, RateMeter, period_us_for
from .peer import BACK, LOCKED, LOST, RELOCKED, CommandHold, PeerLock, motor_commands
from .telemetry import NullTelemetry

__all__ = ["PlantServer", "PLANT_COMPID", "format_addr"]

PLANT_COMPID = 200  # like Gazebo's mavlink_interface plugin (PX4-SITL_gazebo-classic src/mavlink_interface.cpp)
HEARTBEAT_PERIOD_S = 1.0
HOUSEKEEPING_PERIOD_S = 0.01  # heartbeat due / peer loss / rate meter checks
REJECT_LOG_PERIOD_S = 1.0
_MAX_WAIT_S = 0.05  # longest single sleep: bounds the reaction to SIGTERM
_MAX_DRAIN = 16 * 64  # datagrams handled per wake-up at most (_drain: 16 batches of 64)

_HB_ID = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
_PX4 = mavlink2.MAV_AUTOPILOT_PX4
_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def format_addr(addr: tuple | None) -> str:
    if addr is None:
        return "-"
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class PlantServer:
    """One plant served on one bound UdpEndpoint. ``run(should_stop)`` blocks until ``should_stop()`` is true.

    ``cfg``: a geoadapt Config (keys plant.*); ``fcu_addr``: resolved fixed peer address or None;
    ``log``: one-line messages (state changes); ``clock``/``sleep``: monotonic seconds / sleeping.
    """

    def __init__(
        self,
        cfg: Any,
        instance: int,
        endpoint: UdpEndpoint,
        plant: Any,
        *,
        fcu_addr: tuple | None = None,
        telemetry: Any = None,
        log: Callable[[str], None] = print,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.instance = instance
        self.sysid = 1 + instance
        self.compid = PLANT_COMPID
        self.ep = endpoint
        self.plant = plant
        self.log = log
        self.clock = clock
        self.sleep = sleep
        self.telemetry = telemetry if telemetry is not None else NullTelemetry()
        self.lockstep = bool(cfg["plant.lockstep"])
        self.rate_hz = cfg["plant.rate_hz"]
        self.period_us = period_us_for(self.rate_hz)
        self.dt = self.period_us * 1e-6
        self.speed_factor = float(cfg["plant.speed_factor"])
        self.spin_s = float(cfg["plant.spin_s"])
        self.spin_mode, self.cpus = cfg["plant.spin"], usable_cpus()
        # the busy-poll window of every wait: the fcu's answer, the pacer's and the free-running deadlines
        self.spin_window_s = spin_window_s(self.spin_mode, self.spin_s, self.cpus)  # geoadapt/spin.py
        self.realtime_mode, self.realtime_priority = cfg["plant.realtime"], int(cfg["plant.realtime_priority"])
        self.realtime: Outcome | None = None  # set by apply_realtime(), on the thread that will run the loop
        self.machine = Lockstep(self.period_us, float(cfg["plant.lockstep_timeout_s"]))
        self.pacer = Pacer(self.speed_factor)
        self.hold = CommandHold(float(cfg["plant.command_timeout_s"]))
        self.peer = PeerLock(float(cfg["plant.heartbeat_timeout_s"]), fixed=fcu_addr)
        self.meter = RateMeter(1.0)
        self.codec = MavCodec(self.sysid, self.compid)
        self._raw = mavlink2.MAVLink(None)  # decodes CRC-valid commands the codec refused as non-finite
        self._seq = 0
        self.k = 0  # steps taken (free-running; lockstep uses machine.k)
        self._meas: Any = None  # measured state of the current step, drawn once
        self._next_hb = 0.0
        self._next_hk = 0.0
        self._next_reject_log = 0.0
        self._rejects_seen = 0
        self._suppressed = 0
        self._mode_warned = False
        self._fired = len(plant.payload.fired)
        self._start_wall: float | None = None
        # counters
        self.steps = 0
        self.foreign_packets = 0
        self.commands = 0
        self.nonfinite_commands = 0
        self.ignored_messages = 0
        self.heartbeats_rx = 0
        self.internal_errors = 0
        self.encode_errors = 0
        self.states_sent = 0
        self.overruns = 0
        self.telemetry_errors = 0
        self.released_at_s: float | None = None

    # ------------------------------------------------------------------ time / state
    @property
    def t_usec(self) -> int:
        return self.machine.t_usec if self.lockstep else self.k * self.period_us

    @property
    def mode_name(self) -> str:
        return "lockstep" if self.lockstep else "free-running"

    def apply_realtime(self) -> Outcome:
        """The loop thread's scheduling as ``plant.realtime`` says (geoadapt/realtime.py). Call on the thread that
        will call :meth:`run`, after the telemetry threads exist; raises RealtimeRefused for a refused ``on``."""
        self.realtime = make_loop_realtime(self.realtime_mode, self.realtime_priority, "plant.realtime",
                                           free_running=not self.lockstep)
        return self.realtime

    def describe(self) -> str:
        """The start-up line."""
        host, port = self.ep.local_addr[0], self.ep.local_addr[1]
        wait = "lockstep wait" if self.lockstep else "deadline wait"
        fcu = format_addr(self.peer.addr) if self.peer.fixed else "first PX4 HEARTBEAT"
        speed = "as fast as possible" if self.speed_factor == 0.0 else f"{self.speed_factor:g}x real time"
        if not self.lockstep and self.speed_factor == 0.0:
            speed = "real time"
        return (
            f"plant instance {self.instance}: plant link udp {format_addr((host, port))} (fcu: {fcu}), "
            f"sysid {self.sysid} compid {self.compid}, {self.mode_name}"
            + f" ({describe_spin(self.spin_mode, self.spin_window_s, self.cpus, what=wait)}"
            + (f", {self.realtime.describe('plant.realtime')})" if self.realtime is not None else ")")
            + f", speed {speed}, "
            f"rate {self.rate_hz} Hz (period {self.period_us} us), telemetry {self.telemetry.describe()}"
        )

    # ------------------------------------------------------------------ stats
    def stats(self) -> dict:
        rejects = dict(self.codec.rejects)
        udp = dict(self.ep.errors)
        m = self.machine
        return {
            "mode": self.mode_name,
            "steps": self.steps,
            "sim_time_s": self.t_usec * 1e-6,
            "states_sent": self.states_sent,
            "commands": self.commands,
            "stalls": m.stalls,
            "stall_episodes": m.stall_episodes,
            "stale_commands": m.stale,
            "foreign_packets": self.foreign_packets,
            "nonfinite_commands": self.nonfinite_commands,
            "ignored_messages": self.ignored_messages,
            "heartbeats_rx": self.heartbeats_rx,
            "rejects": rejects,
            "udp_errors": udp,
            "internal_errors": self.internal_errors,
            "encode_errors": self.encode_errors,
            "overruns": self.overruns,
            "pacing_rebases": self.pacer.rebases,
            "relocks": self.peer.relocks,
            "fcu": format_addr(self.peer.addr),
            "clamped": bool(self.plant.clamped),
            "released_at_s": self.released_at_s,
            "real_time_factor": round(self.meter.value, 4),
            "mean_real_time_factor": round(self.meter.mean, 4),
            "telemetry_published": self.telemetry.published,
            "telemetry_dropped": self.telemetry.dropped,
            "telemetry_errors": self.telemetry_errors,
        }

    def stats_line(self) -> str:
        return "stats " + json.dumps(self.stats(), sort_keys=True)

    # ------------------------------------------------------------------ receive
    def _drain(self, now: float, batch: list | None = None) -> None:
        """Handle ``batch`` (if given) and every datagram waiting; nothing raises out of here."""
        ep = self.ep
        for _ in range(16):  # bounded: a flood cannot starve the loop
            if batch is None:
                try:
                    batch = ep.recv_all(64)
                except OSError as e:  # socket-level trouble: counted by the endpoint, or a closed socket
                    self.internal_errors += 1
                    self._log_rate_limited(now, f"receive failed: {e}")
                    return
            for data, addr in batch:
                try:
                    self._on_datagram(data, addr, now)
                except Exception as e:  # noqa: BLE001 - a daemon never dies of its input
                    self.internal_errors += 1
                    self._log_rate_limited(now, f"internal error on a datagram from {format_addr(addr)}: {e!r}")
            if len(batch) < 64:
                return
            batch = None

    def _wait_for_answer(self, timeout: float, spin: float) -> None:
        """Lockstep: busy-poll the socket for up to ``spin`` s, then sleep in select() for the rest of
        ``timeout``; handle what arrives, one datagram at a time, until the pending state has its answer.

        Each poll is a plain receive (no readiness check before it), and a wake-up from select() goes straight to
        the receive (no MSG_PEEK, no clock reads): the answer costs one recvfrom. Datagrams behind the answer stay
        queued for the next wait (they are handled in the same order, one step later: a second answer to this
        state is stale then as it would be now, since the next state is not out yet)."""
        recv_one = self.ep.recv_one
        if spin > 0.0:
            clock = self.clock
            start = clock()
            end = start + (spin if spin < timeout else timeout)
            while True:
                got = recv_one()
                if got is not None:
                    self._handle_until_answered(got, clock())
                    return
                now = clock()
                if now >= end:
                    break
            timeout -= now - start
        if timeout > 0.0 and self.ep.readable(timeout if timeout < _MAX_WAIT_S else _MAX_WAIT_S):
            try:
                got = recv_one()
            except OSError as e:  # a closed socket: as _drain
                self.internal_errors += 1
                self._log_rate_limited(self.clock(), f"receive failed: {e}")
                return
            if got is not None:
                self._handle_until_answered(got, self.clock())

    def _handle_until_answered(self, got: tuple, now: float) -> None:
        """Handle datagram ``got`` and those waiting behind it until the lockstep state has its answer (bounded
        as _drain: a flood cannot starve the loop); nothing raises out of here."""
        m = self.machine
        recv_one = self.ep.recv_one
        on_datagram = self._on_datagram
        for _ in range(_MAX_DRAIN):
            data, addr = got
            try:
                on_datagram(data, addr, now)
            except Exception as e:  # noqa: BLE001 - a daemon never dies of its input
                self.internal_errors += 1
                self._log_rate_limited(now, f"internal error on a datagram from {format_addr(addr)}: {e!r}")
            if m.answered:
                return
            try:
                got = recv_one()
            except OSError as e:
                self.internal_errors += 1
                self._log_rate_limited(now, f"receive failed: {e}")
                return
            if got is None:
                return

    def _on_datagram(self, data: bytes, addr: tuple, now: float) -> None:
        peer = self.peer
        if addr != peer.addr:
            if not peer.open_to(addr, now):
                self.foreign_packets += 1
                return
            # no live peer: only a PX4 HEARTBEAT from here matters
            for msg in self._decode_slow(data, addr, now):
                if msg.get_msgId() == _HB_ID and msg.autopilot == _PX4:
                    self._on_peer_event(peer.heartbeat(addr, now), now)
                    self.heartbeats_rx += 1
                    return
            self.foreign_packets += 1
            return
        got = decode_actuators(data)
        if got is not None:
            ev = peer.heard(addr, now)
            if ev is not None:
                self._on_peer_event(ev, now)
            self._on_command(got[3], got[4], got[5], got[6], now)
            return
        for msg in self._decode_slow(data, addr, now):
            ev = peer.heard(addr, now)
            if ev is not None:
                self._on_peer_event(ev, now)
            mid = msg.get_msgId()
            if mid == _HB_ID:
                self.heartbeats_rx += 1
            elif mid == MSG_ID_HIL_ACTUATOR_CONTROLS:
                c = msg.controls
                armed, lockstep = bool(msg.mode & _ARMED), bool(msg.flags & 1)
                self._on_command(msg.time_usec, (c[0], c[1], c[2], c[3]), armed, lockstep, now)
            else:
                self.ignored_messages += 1

    def _decode_slow(self, data: bytes, addr: tuple, now: float) -> list:
        """MavCodec decode (rejects counted by reason); a CRC-valid HIL_ACTUATOR_CONTROLS refused only for
        NaN/Inf comes back with those controls set to 0 (counted in nonfinite_commands)."""
        codec = self.codec
        nonfinite_before = codec.rejects["non_finite"]
        msgs = codec.decode_datagram(data)
        if codec.rejects["non_finite"] != nonfinite_before:
            msg = self._nonfinite_command(data)
            if msg is not None:
                msgs.append(msg)
        total = sum(codec.rejects.values())
        if total != self._rejects_seen:
            self._rejects_seen = total
            self._log_rate_limited(
                now, f"dropped bad input from {format_addr(addr)}: {codec.last_reject} (rejects so far: "
                f"{json.dumps(dict(codec.rejects), sort_keys=True)})"
            )
        return msgs

    def _nonfinite_command(self, data: bytes):
        # one unsigned MAVLink 2 frame, msgid 93: the codec already checked its CRC before refusing the floats
        if len(data) < 12 or data[0] != 0xFD or data[2] != 0 or len(data) != 12 + data[1]:
            return None
        if (data[7], data[8], data[9]) != (MSG_ID_HIL_ACTUATOR_CONTROLS, 0, 0):
            return None
        try:
            msg = self._raw.decode(bytearray(data))
        except Exception:  # noqa: BLE001
            return None
        self.nonfinite_commands += 1
        msg.controls = [c if math.isfinite(c) else 0.0 for c in msg.controls]
        return msg

    def _on_command(self, t_usec: int, controls: tuple, armed: bool, lockstep_flag: bool, now: float) -> None:
        self.commands += 1
        if lockstep_flag != self.lockstep and not self._mode_warned:
            self._mode_warned = True
            self.log(
                f"warning: the fcu's commands say lockstep={lockstep_flag} but the plant runs {self.mode_name} "
                "(check plant.lockstep / fcu.lockstep)"
            )
        if self.lockstep:
            self.machine.offer(t_usec, (controls, armed))
        else:
            self.hold.update(controls, armed, now)

    def _on_peer_event(self, event: str | None, now: float) -> None:
        peer = self.peer
        if event is None:
            return
        if event == LOCKED:
            self.log(f"locked to fcu at {format_addr(peer.addr)}")
            self._next_hb = now + HEARTBEAT_PERIOD_S
            self._send_heartbeat()  # introduce ourselves before the first state
        elif event == RELOCKED:
            self.log(
                f"re-locked to fcu at {format_addr(peer.addr)} (previous fcu {format_addr(peer.previous)} "
                f"silent > {peer.timeout_s:g} s) at t={self.t_usec * 1e-6:.3f} s"
            )
            self._next_hb = now + HEARTBEAT_PERIOD_S
            self._send_heartbeat()
            self._resend_now = True
        elif event == BACK:
            self.log(f"fcu at {format_addr(peer.addr)} is back")
        elif event == LOST:
            self.log(
                f"fcu at {format_addr(peer.addr)} lost: nothing received for {peer.timeout_s:g} s "
                f"(t={self.t_usec * 1e-6:.3f} s); a PX4 HEARTBEAT from another address may now take over"
                if not peer.fixed else
                f"fcu at {format_addr(peer.addr)} lost: nothing received for {peer.timeout_s:g} s "
                f"(t={self.t_usec * 1e-6:.3f} s)"
            )

    _resend_now = False

    # ------------------------------------------------------------------ send
    def _send(self, frame: bytes) -> None:
        addr = self.peer.addr
        if addr is not None:
            self.ep.send_to(frame, addr)

    def _send_state(self) -> bool:
        s = self._meas
        if s is None:
            s = self._meas = self.plant.measured_state()
        p, v, q, w = s  # RigidBodyState: position, velocity, attitude, body_rates
        t_usec = self.machine.k * self.period_us if self.lockstep else self.k * self.period_us  # = self.t_usec
        try:
            frame = encode_odometry(self._seq, self.sysid, self.compid, t_usec, p, q, v, w)
        except (ValueError, OverflowError, struct.error) as e:
            self.encode_errors += 1
            self._log_rate_limited(self.clock(), f"cannot encode state at t={t_usec * 1e-6:.3f} s: {e}")
            return False
        self._seq = (self._seq + 1) & 0xFF
        addr = self.peer.addr
        if addr is not None:
            self.ep.send_to(frame, addr)
        self.states_sent += 1
        return True

    def _send_heartbeat(self) -> None:
        codec = self.codec
        codec.mav.seq = self._seq
        frame = codec.encode(
            codec.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
        )
        self._seq = codec.mav.seq
        self._send(frame)

    # ------------------------------------------------------------------ step
    def _step(self, controls: tuple, armed: bool, t0_usec: int) -> None:
        """Step the plant from t0_usec by one period with the command answering the state of t0_usec (the
        caller has already moved ``t_usec`` on to t0_usec + period_us)."""
        plant = self.plant
        if armed and plant.clamped:
            plant.release()
            self.released_at_s = t0_usec * 1e-6
            self.log(f"released launch clamp at t={self.released_at_s:.3f} s (first armed command)")
        plant.step(motor_commands(controls, armed), self.dt)
        self.steps += 1
        self._meas = None
        fired = len(plant.payload.fired)
        if fired != self._fired:
            self._fired = fired
            J = plant.inertia
            self.log(
                f"payload event fired at t={self.t_usec * 1e-6:.3f} s: mass {plant.mass:g} kg, inertia diag "
                f"({J[0][0]:g}, {J[1][1]:g}, {J[2][2]:g}) kg m^2"
            )
        try:
            self.telemetry.publish_step(t0_usec + self.period_us, plant, self.steps, self.machine.stalls, self.meter)
        except Exception as e:  # noqa: BLE001 - telemetry never takes the plant down
            self.telemetry_errors += 1
            self._log_rate_limited(
                self.clock(), f"telemetry: cannot publish step at t={self.t_usec * 1e-6:.3f} s: {e!r}"
            )

    # ------------------------------------------------------------------ housekeeping
    def _housekeeping(self, now: float) -> None:
        self._next_hk = now + HOUSEKEEPING_PERIOD_S
        peer = self.peer
        if peer.addr is not None and now >= self._next_hb:
            self._next_hb = now + HEARTBEAT_PERIOD_S
            self._send_heartbeat()
        ev = peer.check(now)
        if ev is not None:
            self._on_peer_event(ev, now)
        if self._start_wall is not None:
            self.meter.update(self.t_usec * 1e-6, now)
        if self._suppressed and now >= self._next_reject_log:
            n, self._suppressed = self._suppressed, 0
            self._next_reject_log = now + REJECT_LOG_PERIOD_S
            rejects = json.dumps(dict(self.codec.rejects), sort_keys=True)
            self.log(f"... {n} more problem(s) in the last second (rejects: {rejects})")

    def _log_rate_limited(self, now: float, text: str) -> None:
        if now >= self._next_reject_log:
            self._next_reject_log = now + REJECT_LOG_PERIOD_S
            self.log(text)
        else:
            self._suppressed += 1

    # ------------------------------------------------------------------ loops
    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve until ``should_stop()``; exceptions from the loop itself (not from input) propagate."""
        if self.lockstep:
            self._run_lockstep(should_stop)
        else:
            self._run_free(should_stop)

    def _wait_unlocked(self) -> None:
        if self.ep.wait_readable(_MAX_WAIT_S):
            self._drain(self.clock())

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        m = self.machine
        clock = self.clock
        spin = answer_spin = self.spin_window_s
        pacer = self.pacer
        paced = pacer.speed_factor != 0.0  # unpaced: Pacer.delay is always 0
        need_send = True
        while not should_stop():
            now = clock()
            if now >= self._next_hk:
                self._housekeeping(now)
            if self.peer.addr is None:
                self._wait_unlocked()
                continue
            if need_send:
                delay = pacer.delay(m.t_s, now) if paced else 0.0
                if delay > 0.0:
                    if delay > spin:
                        self.sleep(min(delay - spin, _MAX_WAIT_S))
                    continue  # re-check stop / housekeeping; spins out the last `spin` seconds
                if self._start_wall is None:
                    self._start_wall = now
                    self.meter.update(m.t_s, now)
                if self._send_state():
                    m.sent(clock())
                    need_send = False
                    self._resend_now = False
                else:
                    self.sleep(_MAX_WAIT_S)  # the state cannot be encoded (diverged): do not spin on it
                    continue
            if self._resend_now:  # a new fcu took the link: give it the current state now
                self._resend_now = False
                if self._send_state():
                    m.sent(clock())
            now = clock()
            timeout = min(m.deadline(), self._next_hk) - now
            if timeout > 0.0:
                # spin only right after a send: that is when the answer comes (~50 us of fcu compute)
                since = now - m.sent_at if m.sent_at is not None else answer_spin
                self._wait_for_answer(timeout, answer_spin - since if since < answer_spin else 0.0)
            if m.answered:
                (controls, armed), stalled_for = m.advance()
                if stalled_for is not None:
                    self.log(
                        f"lockstep resumed at t={m.t_s - self.dt:.3f} s after {stalled_for:.3f} s "
                        f"(stalls={m.stalls})"
                    )
                self._step(controls, armed, m.t_usec - self.period_us)
                need_send = True
            else:
                now = clock()
                if m.due(now):
                    waited = m.waited(now)
                    if m.stall(now):
                        self.log(
                            f"lockstep stall at t={m.t_s:.3f} s: no command for {waited:.1f} s, re-sending "
                            f"(stalls={m.stalls})"
                        )
                    self._send_state()
                    m.sent(now)  # even if it could not be encoded: next try after another timeout

    def _run_free(self, should_stop: Callable[[], bool]) -> None:
        ep = self.ep
        clock = self.clock
        spin = self.spin_window_s
        wall_period = self.dt / (self.speed_factor if self.speed_factor > 0.0 else 1.0)
        max_late = max(0.1, 10.0 * wall_period)
        hold = self.hold
        next_t: float | None = None
        while not should_stop():
            now = clock()
            if now >= self._next_hk:
                self._housekeeping(now)
            if self.peer.addr is None:
                self._wait_unlocked()
                continue
            if next_t is None:  # first state goes out as soon as the peer is known
                self._start_wall = now
                self.meter.update(0.0, now)
                self._send_state()
                next_t = now + wall_period
                continue
            remaining = next_t - now
            if remaining > spin:
                if ep.wait_readable(min(remaining - spin, _MAX_WAIT_S, max(0.0, self._next_hk - now))):
                    self._drain(clock())
                continue
            while clock() < next_t:  # spin out the last few hundred microseconds
                pass
            now = clock()
            if now - next_t > max_late:
                self.overruns += 1
                self._log_rate_limited(now, f"free-running loop {now - next_t:.3f} s late: re-synchronised")
                next_t = now
            self._drain(now)
            controls, armed, event = hold.current(now)
            if event == "timeout":
                self.log(
                    f"no command for {hold.timeout_s:g} s at t={self.t_usec * 1e-6:.3f} s: motors cut"
                )
            elif event == "resumed":
                self.log(f"commands resumed at t={self.t_usec * 1e-6:.3f} s")
            self.k += 1
            self._step(controls, armed, self.t_usec - self.period_us)
            self._send_state()
            next_t += wall_period
