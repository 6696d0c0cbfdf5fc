"""The plant daemon: the pure lockstep / peer logic, then the real ``plant`` process driven by a fake fcu.

The fake fcu is a UDP socket + geoadapt's codecs in this process. Every daemon gets a random instance N in
1..200 and ``link.plant_port_base`` chosen so that base + N is a free port (likewise the zenoh port), so
tests may run in parallel with others. Every process is killed and every socket / zenoh session closed in a
fixture finaliser, even when a test fails. Conventions: NED (z down), FRD, quaternions w-x-y-z.
"""

from __future__ import annotations

import json
import math
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from geoadapt import plant_link as pl
from geoadapt.mavlink_codec import MavCodec, mavlink2
from plant.daemon.lockstep import Lockstep, Pacer, RateMeter, period_us_for
from plant.daemon.peer import BACK, LOCKED, LOST, RELOCKED, CommandHold, PeerLock, motor_commands

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "scenarios" / "seed_lissajous.toml"
_SCRIPT = Path(sys.executable).with_name("plant")
PLANT_CMD = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "plant.daemon.main"]
LO = "127.0.0.1"
G = 9.81
# seed quad: thrust = 20 N * u^2 per rotor (thrust_model_factor 1), m = 4 kg -> hover u = sqrt(m g / 80)
HOVER_U = math.sqrt(4.0 * G / 80.0)
HOVER = (HOVER_U,) * 4
ZERO = (0.0, 0.0, 0.0, 0.0)


# ============================================================================ pure logic, no sockets


def test_period_is_integer_microseconds():
    assert period_us_for(500) == 2000
    assert period_us_for(300) == 3333
    assert period_us_for(1) == 1_000_000
    for bad in (0, -5, math.nan, math.inf, "x"):
        with pytest.raises(ValueError):
            period_us_for(bad)


def test_lockstep_accepts_only_the_answer_to_the_current_state():
    m = Lockstep(2000, 0.2)
    assert m.t_usec == 0 and not m.waiting
    assert not m.offer(0, "early")  # nothing sent yet
    m.sent(10.0)
    assert m.waiting
    assert not m.offer(2000, "future") and not m.offer(-2000, "past")
    assert m.stale == 3
    assert m.offer(0, "cmd0")
    assert not m.offer(0, "duplicate")  # a second answer to the same state
    assert m.stale == 4
    cmd, stalled_for = m.advance()
    assert cmd == "cmd0" and stalled_for is None
    assert m.t_usec == 2000 and m.k == 1 and not m.waiting
    assert not m.offer(0, "late duplicate of the old state")
    with pytest.raises(RuntimeError):
        m.advance()


def test_lockstep_stall_episodes_and_resends():
    m = Lockstep(4000, 0.2)
    m.sent(100.0)
    assert m.deadline() == pytest.approx(100.2)
    assert not m.due(100.19)
    assert m.due(100.2)
    assert m.stall(100.2) is True  # first re-send starts an episode
    m.sent(100.2)
    assert not m.due(100.3)
    assert m.stall(100.4) is False  # still the same episode
    m.sent(100.4)
    assert (m.stalls, m.stall_episodes) == (2, 1)
    assert m.waited(100.5) == pytest.approx(0.5)  # since the first send of this state
    assert m.offer(0, "late answer")
    assert m.deadline() == math.inf
    _, stalled_for = m.advance()
    assert stalled_for == pytest.approx(0.4)
    m.sent(101.0)
    assert m.offer(4000, "x")
    assert m.advance()[1] is None  # no stall on this one
    assert (m.stalls, m.stall_episodes, m.t_usec) == (2, 1, 8000)
    with pytest.raises(ValueError):
        Lockstep(0, 0.2)
    with pytest.raises(ValueError):
        Lockstep(2000, 0.0)


def test_pacer_sleeps_to_wall_deadlines_and_never_when_behind():
    assert Pacer(0.0).delay(5.0, 1.0) == 0.0  # as fast as possible
    p = Pacer(2.0)  # 2x real time: 1 s simulated per 0.5 s wall
    assert p.delay(0.0, 10.0) == 0.0  # first call fixes the origin
    assert p.delay(1.0, 10.2) == pytest.approx(0.3)
    assert p.delay(1.0, 10.5) == 0.0
    assert p.delay(1.0, 10.55) == 0.0  # 50 ms behind: no sleep, no rebase
    assert p.rebases == 0
    assert p.delay(1.0, 11.0) == 0.0  # 0.5 s behind: origin moves, no sprint afterwards
    assert p.rebases == 1
    assert p.delay(2.0, 11.0) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        Pacer(-1.0)


def test_rate_meter():
    r = RateMeter(1.0)
    assert r.value == 0.0
    r.update(0.0, 100.0)
    r.update(2.0, 100.5)
    assert r.value == pytest.approx(4.0)  # before the first window: the mean
    r.update(3.0, 101.0)
    assert r.value == pytest.approx(3.0)
    r.update(4.0, 103.0)
    assert r.value == pytest.approx(0.5) and r.mean == pytest.approx(4.0 / 3.0)


def test_peer_lock_first_heartbeat_then_foreign_then_relock_after_silence():
    a, b = ("127.0.0.1", 5000), ("127.0.0.1", 6000)
    p = PeerLock(3.0)
    assert p.open_to(a, 0.0)
    assert p.heartbeat(a, 0.0) == LOCKED and p.addr == a
    assert not p.open_to(b, 1.0)
    assert p.heartbeat(b, 1.0) is None and p.addr == a  # foreign while the peer is alive
    assert p.heard(a, 2.5) is None  # a command keeps it alive too
    assert p.check(5.0) is None
    assert p.check(5.5) == LOST and p.check(6.0) is None  # once
    assert p.heard(a, 6.0) == BACK
    assert p.check(9.5) == LOST
    assert p.open_to(b, 9.5)
    assert p.heartbeat(b, 9.5) == RELOCKED
    assert (p.addr, p.previous, p.relocks) == (b, a, 1)
    assert p.heard(a, 9.6) is None and p.addr == b


def test_peer_lock_fixed_address_never_changes():
    a, b = ("127.0.0.1", 5000), ("127.0.0.1", 6000)
    p = PeerLock(1.0, fixed=a)
    assert p.addr == a and p.check(100.0) is None  # never heard: not "lost"
    assert not p.open_to(b, 100.0) and p.heartbeat(b, 100.0) is None
    assert p.heartbeat(a, 100.0) is None and p.check(101.5) == LOST
    assert p.heartbeat(b, 102.0) is None and p.addr == a


def test_motor_commands_zero_when_disarmed_and_nan_free():
    assert motor_commands((0.5, 0.6, 0.7, 0.8), False) == ZERO
    assert motor_commands((0.5, 0.6, 0.7, 0.8), True) == (0.5, 0.6, 0.7, 0.8)
    assert motor_commands((math.nan, 0.6, math.inf, 0.8), True) == (0.0, 0.6, 0.0, 0.8)


def test_command_hold_times_out_once_and_resumes():
    h = CommandHold(0.5)
    assert h.current(0.0) == (ZERO, False, None)  # nothing yet: motors stopped, nothing to report
    h.update(HOVER, True, 1.0)
    assert h.current(1.4) == (HOVER, True, None)
    assert h.current(1.5) == (ZERO, False, "timeout")
    assert h.current(2.0) == (ZERO, False, None)
    h.update(HOVER, True, 2.1)
    assert h.current(2.2) == (HOVER, True, "resumed")


# ============================================================================ the daemon as a process


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LO, 0))
        return s.getsockname()[1]


class Daemon:
    """A running ``plant`` process; stderr is collected line by line on a thread."""

    def __init__(self, *sets: str, telemetry: bool = False, instance: int | None = None, port: int | None = None,
                 extra: tuple[str, ...] = ()):
        self.instance = random.randint(1, 200) if instance is None else instance
        self.port = _free_port(socket.SOCK_DGRAM) if port is None else port
        self.addr = (LO, self.port)
        args = PLANT_CMD + ["--config", str(CONFIG), "--instance", str(self.instance),
                            "--set", f"link.plant_port_base={self.port - self.instance}"]
        for s in sets:
            args += ["--set", s]
        if not telemetry:
            args.append("--no-telemetry")
        args += list(extra)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def text(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_line(self, pattern: str, timeout: float = 5.0) -> str:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines:
                    if rx.search(line):
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(f"no log line matching {pattern!r}; log:\n" + "\n".join(self.lines))
                self._cond.wait(min(left, 0.05))

    def count(self, pattern: str) -> int:
        rx = re.compile(pattern)
        return sum(1 for line in self.text.splitlines() if rx.search(line))

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> tuple[int, dict]:
        """Signal, wait for the exit, return (exit code, final stats)."""
        self.proc.send_signal(sig)
        rc = self.proc.wait(timeout)
        self._reader.join(2.0)
        line = self.wait_line(r" stats \{", 0.1)
        return rc, json.loads(line[line.index("stats ") + 6:])

    def wait_exit(self, timeout: float = 10.0) -> int:
        rc = self.proc.wait(timeout)
        self._reader.join(2.0)
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(5)
        finally:
            for f in (self.proc.stdout, self.proc.stderr):
                if f:
                    f.close()


class FakeFcu:
    """The fcu side of the plant link, minimal: heartbeats, decodes ODOMETRY, answers HIL_ACTUATOR_CONTROLS."""

    def __init__(self, plant_addr: tuple):
        self.plant_addr = plant_addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LO, 0))
        self.addr = self.sock.getsockname()
        self.codec = MavCodec(1, 1)
        self.heartbeats: list = []  # the plant's HEARTBEAT messages
        self.seq = 0

    def heartbeat(self) -> None:
        self.sock.sendto(self.codec.encode(self.codec.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            0, mavlink2.MAV_STATE_STANDBY)), self.plant_addr)

    def state(self, timeout: float = 2.0):
        """Next ODOMETRY as plant_link.decode_odometry's tuple, or None on timeout (heartbeats recorded)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data, addr = self.sock.recvfrom(4096)
            except socket.timeout:
                return None
            except ConnectionRefusedError:  # ICMP from a heartbeat sent before the plant had bound
                continue
            assert addr == self.plant_addr, f"datagram from {addr}, expected only the plant {self.plant_addr}"
            got = pl.decode_odometry(data)
            if got is not None:
                return got
            for msg in self.codec.decode_datagram(data):
                if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
                    self.heartbeats.append(msg)

    def latest(self, timeout: float = 1.0):
        """The newest state: waits for one, then takes whatever is already queued behind it (no waiting)."""
        got = self.state(timeout)
        assert got is not None, "no state"
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    data, _ = self.sock.recvfrom(4096)
                except (BlockingIOError, ConnectionRefusedError):
                    return got
                nxt = pl.decode_odometry(data)
                if nxt is not None:
                    got = nxt
        finally:
            self.sock.setblocking(True)

    def connect(self, timeout: float = 10.0):
        """Heartbeat until the first state arrives (the daemon may still be starting); return that state."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.heartbeat()
            got = self.state(0.1)
            if got is not None:
                return got
        raise AssertionError("the plant sent no state")

    def answer(self, t_usec: int, controls=ZERO, armed: bool = False) -> None:
        self.sock.sendto(pl.encode_actuators(self.seq, 1, 1, t_usec, controls, armed, True), self.plant_addr)
        self.seq = (self.seq + 1) & 0xFF

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.plant_addr)

    def step(self, state, controls=ZERO, armed: bool = False, timeout: float = 2.0):
        """Answer ``state`` and return the next one (which must come)."""
        self.answer(state[3], controls, armed)
        nxt = self.state(timeout)
        assert nxt is not None, f"no state after answering t={state[3]}"
        return nxt

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def spawn():
    """spawn(*sets, **kw) -> Daemon; every daemon killed at teardown, even on failure."""
    made: list[Daemon] = []

    def _spawn(*sets: str, **kw) -> Daemon:
        d = Daemon(*sets, **kw)
        made.append(d)
        return d

    yield _spawn
    for d in made:
        d.kill()


@pytest.fixture
def fcu_factory():
    made: list[FakeFcu] = []

    def _make(plant_addr: tuple) -> FakeFcu:
        f = FakeFcu(plant_addr)
        made.append(f)
        return f

    yield _make
    for f in made:
        f.close()


def test_locks_to_the_first_heartbeat_and_holds_the_clamp_while_disarmed(spawn, fcu_factory):
    d = spawn("plant.initial_state.position=[1.0, 2.0, -3.0]", "plant.lockstep_timeout_s=5.0",
              "plant.payload_events=[{t_s = 0.01, mass_scale = 1.25}]")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    assert s[3] == 0
    assert s[4] == (1.0, 2.0, -3.0) and s[5] == (1.0, 0.0, 0.0, 0.0) and s[6] == (0.0, 0.0, 0.0)
    assert (s[1], s[2]) == (1 + d.instance, 200)
    d.wait_line(rf"locked to fcu at 127\.0\.0\.1:{fcu.addr[1]}$")
    start = d.wait_line(r"plant link udp")
    assert f"127.0.0.1:{d.port}" in start and "lockstep" in start and f"sysid {1 + d.instance}" in start
    assert "rate 500 Hz" in start and "as fast as possible" in start
    for i in range(10):
        s = fcu.step(s, ZERO, armed=False)
        assert s[3] == (i + 1) * 2000  # exactly one period per answer
        assert s[4] == (1.0, 2.0, -3.0) and s[6] == (0.0, 0.0, 0.0)  # clamped: no fall under gravity
    # payload events count from the launch (the clamp's release), not from the start of the run
    assert not any("payload event fired" in ln for ln in d.lines)
    for _ in range(10):
        s = fcu.step(s, ZERO, armed=True)  # released at t = 0.020 s
    d.wait_line(r"payload event fired at t=0\.030 s: mass 5 kg")
    assert fcu.heartbeats, "the plant heartbeats its peer"
    hb = fcu.heartbeats[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1 + d.instance, 200)
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID and hb.base_mode == 0 and hb.custom_mode == 0
    rc, st = d.stop()
    assert rc == 0
    assert st["steps"] == 20 and st["sim_time_s"] == pytest.approx(0.04) and st["clamped"] is False
    assert st["released_at_s"] == pytest.approx(0.02)
    assert st["stalls"] == 0 and st["stale_commands"] == 0 and st["internal_errors"] == 0


def test_armed_command_releases_the_clamp_and_disarmed_means_zero_thrust(spawn, fcu_factory):
    d = spawn("plant.lockstep_timeout_s=5.0")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    for _ in range(5):
        s = fcu.step(s, HOVER, armed=False)  # disarmed: hover commands are not applied
    assert s[4] == (0.0, 0.0, 0.0)
    for _ in range(50):
        s = fcu.step(s, HOVER, armed=True)
    d.wait_line(r"released launch clamp at t=0\.010 s \(first armed command\)")
    assert max(abs(v) for v in s[6]) < 1e-4 and max(abs(x) for x in s[4]) < 1e-5  # hover holds
    t0 = s[3]
    for _ in range(50):
        s = fcu.step(s, HOVER, armed=False)  # disarmed in flight: motors stopped -> free fall
    dt = (s[3] - t0) * 1e-6
    assert dt == pytest.approx(0.1)
    assert s[6][2] == pytest.approx(G * dt, rel=1e-4)  # +z is down
    assert s[4][2] == pytest.approx(0.5 * G * dt * dt, rel=1e-3)
    rc, st = d.stop()
    assert rc == 0 and st["released_at_s"] == pytest.approx(0.01) and st["clamped"] is False


def test_wrong_stamps_and_duplicates_do_not_advance(spawn, fcu_factory):
    d = spawn("plant.lockstep_timeout_s=5.0")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    s = fcu.step(s)
    assert s[3] == 2000
    fcu.answer(4000)  # a future stamp
    fcu.answer(0)  # an old one
    assert fcu.state(0.3) is None  # nothing advanced (and nothing re-sent: the timeout is 5 s)
    fcu.answer(2000)
    fcu.answer(2000)  # duplicate answer: must not step twice
    s = fcu.state()
    assert s[3] == 4000
    assert fcu.state(0.3) is None
    rc, st = d.stop()
    assert rc == 0 and st["stale_commands"] == 3 and st["steps"] == 2


def test_no_answer_resends_the_same_state_and_reports_one_stall_episode(spawn, fcu_factory):
    d = spawn("plant.lockstep_timeout_s=0.2")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    s = fcu.step(s)
    t_sent = time.monotonic()
    again = fcu.state(2.0)
    assert again is not None and again[3] == s[3] == 2000 and again[4] == s[4]  # the same state, re-sent
    assert time.monotonic() - t_sent >= 0.15
    third = fcu.state(2.0)
    assert third is not None and third[3] == 2000
    d.wait_line(r"lockstep stall at t=0\.002 s: no command for 0\.2 s, re-sending \(stalls=1\)")
    nxt = fcu.step(third)
    assert nxt[3] == 4000
    d.wait_line(r"lockstep resumed at t=0\.002 s")
    assert d.count(r"lockstep stall") == 1  # one line per episode, not per re-send
    rc, st = d.stop()
    assert rc == 0 and st["stalls"] >= 2 and st["stall_episodes"] == 1 and st["steps"] == 2


def test_foreign_sender_is_ignored(spawn, fcu_factory):
    d = spawn("plant.lockstep_timeout_s=5.0")
    fcu = fcu_factory(d.addr)
    other = fcu_factory(d.addr)
    d.wait_line(r"plant link udp")  # bound: the next datagram reaches it
    gcs = other.codec.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    other.send(other.codec.encode(gcs))  # not a PX4 autopilot: must not lock the link
    assert other.state(0.3) is None
    s = fcu.connect()
    other.heartbeat()
    other.answer(s[3], HOVER, armed=True)  # the right stamp, from the wrong address
    assert fcu.state(0.3) is None and other.state(0.1) is None
    s = fcu.step(s)
    assert s[3] == 2000 and s[4] == (0.0, 0.0, 0.0)  # not released by the foreign armed command
    rc, st = d.stop()
    assert rc == 0 and st["foreign_packets"] == 3 and st["clamped"] is True and st["fcu"] == f"127.0.0.1:{fcu.addr[1]}"


def test_bad_datagrams_are_counted_and_nan_commands_apply_zero_thrust(spawn, fcu_factory):
    d = spawn("plant.lockstep_timeout_s=5.0")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    good = pl.encode_actuators(0, 1, 1, s[3], HOVER, True, True)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    for junk in (b"", b"hello plant", good[:20], bad_crc, b"\xfd" * 3000, bytes(range(256))):
        fcu.send(junk)
    for i in range(200):  # a flood: counted, logged at most once a second
        fcu.send(b"garbage %d" % i)
    assert fcu.state(0.3) is None  # none of it is a command
    nan4 = (math.nan, math.inf, -math.inf, math.nan) + (0.0,) * 12
    fcu.send(pl.encode_actuators_raw(1, 1, 1, s[3], nan4, 129, 1))  # armed, every motor non-finite
    s = fcu.state()
    assert s is not None and s[3] == 2000  # treated as zero thrust: the step happened...
    assert all(math.isfinite(v) for v in s[4] + s[5] + s[6] + s[7])  # ...and no NaN reached the plant
    s = fcu.step(s, ZERO, armed=True)
    assert s[3] == 4000 and s[6][2] == pytest.approx(G * 0.004, rel=1e-4)  # released, falling at g
    d.wait_line(r"dropped bad input from 127\.0\.0\.1:")
    rc, st = d.stop()
    assert d.count(r"dropped bad input|more problem\(s\)") <= 3  # rate-limited, not 200+ lines
    assert rc == 0 and st["internal_errors"] == 0 and st["nonfinite_commands"] == 1
    rej = st["rejects"]
    for reason in ("empty", "truncated", "bad_crc", "oversized", "non_finite"):
        assert rej.get(reason, 0) >= 1, (reason, rej)
    assert rej["garbage"] >= 201


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_0_quickly_with_stats(spawn, fcu_factory, sig):
    d = spawn("plant.lockstep_timeout_s=0.2")
    fcu = fcu_factory(d.addr)
    fcu.step(fcu.connect())
    t0 = time.monotonic()
    rc, st = d.stop(sig, timeout=5.0)
    assert rc == 0 and st["steps"] == 1
    assert time.monotonic() - t0 < 3.0
    d.wait_line(rf"{signal.Signals(sig).name}: shutting down", 0.1)


def test_signal_while_waiting_for_an_fcu(spawn):
    d = spawn()
    d.wait_line(r"plant link udp")
    rc, st = d.stop()
    assert rc == 0 and st["steps"] == 0 and st["fcu"] == "-"


@pytest.mark.parametrize(
    "override, key",
    [
        ("plant.lockstep_timeout_s=-1", "plant.lockstep_timeout_s"),
        ("plant.rate_hz=0", "plant.rate_hz"),
        ("plant.no_such_key=1", "plant.no_such_key"),
        ("plant.fcu_address=nonsense", "plant.fcu_address"),
    ],
)
def test_bad_config_exits_2_naming_the_key_before_binding(spawn, override, key):
    d = spawn(override)
    rc = d.wait_exit()
    assert rc == 2
    assert key in d.text
    assert "plant link udp" not in d.text
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(d.addr)  # the port was never taken


def test_bad_instance_exits_2(spawn):
    d = spawn(instance=300)
    assert d.wait_exit() == 2 and "--instance" in d.text


def test_port_in_use_exits_2_naming_host_and_port(spawn):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LO, 0))
        port = s.getsockname()[1]
        d = spawn(port=port)
        assert d.wait_exit() == 2
    assert f"127.0.0.1:{port}" in d.text and "in use" in d.text


def test_relocks_to_a_new_fcu_after_the_old_one_goes_silent(spawn, fcu_factory):
    d = spawn("plant.heartbeat_timeout_s=0.5", "plant.lockstep_timeout_s=0.2")
    a = fcu_factory(d.addr)
    s = a.connect()
    s = a.step(s)
    s = a.step(s)
    assert s[3] == 4000
    b = fcu_factory(d.addr)
    b.heartbeat()  # a alive: b is foreign
    assert b.state(0.2) is None
    d.wait_line(r"fcu at 127\.0\.0\.1:\d+ lost: nothing received for 0\.5 s", 3.0)
    got = b.connect(3.0)
    assert got[3] == 4000  # the current state, at once
    d.wait_line(rf"re-locked to fcu at 127\.0\.0\.1:{b.addr[1]} \(previous fcu 127\.0\.0\.1:{a.addr[1]}")
    nxt = b.step(got)
    assert nxt[3] == 6000
    a.answer(nxt[3])  # the old fcu is now foreign: its answer must not advance the plant
    late = b.state(0.1)
    assert late is None or late[3] == 6000  # at most a re-send of the unanswered state
    rc, st = d.stop()
    assert rc == 0 and st["relocks"] == 1 and st["steps"] == 3 and st["foreign_packets"] >= 2


def test_configured_fcu_address_gets_state_without_a_heartbeat(spawn, fcu_factory):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind((LO, 0))
    port = probe.getsockname()[1]
    probe.close()
    d = spawn(f'plant.fcu_address="127.0.0.1:{port}"', "plant.lockstep_timeout_s=0.3")
    fcu = fcu_factory(d.addr)
    fcu.sock.close()
    fcu.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fcu.sock.bind((LO, port))
    fcu.addr = fcu.sock.getsockname()
    s = fcu.state(5.0)
    assert s is not None and s[3] == 0  # no heartbeat was sent
    intruder = fcu_factory(d.addr)
    intruder.heartbeat()
    assert intruder.state(0.2) is None
    s = fcu.step(s)
    assert s[3] == 2000
    rc, st = d.stop()
    assert rc == 0 and st["fcu"] == f"127.0.0.1:{port}" and st["foreign_packets"] >= 1


def test_free_running_streams_holds_commands_and_cuts_motors(spawn, fcu_factory):
    d = spawn("plant.lockstep=false", "plant.rate_hz=200", "plant.command_timeout_s=0.3")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    stamps = [s[3]]
    for _ in range(10):  # no answers needed: the state streams
        s = fcu.state(1.0)
        assert s is not None
        stamps.append(s[3])
    assert all(b > a for a, b in zip(stamps, stamps[1:])) and all(t % 5000 == 0 for t in stamps)
    assert s[4] == (0.0, 0.0, 0.0)  # clamped until armed
    for _ in range(20):
        fcu.answer(s[3], HOVER, armed=True)
        s = fcu.state(1.0)
    d.wait_line(r"released launch clamp")
    d.wait_line(r"warning: the fcu's commands say lockstep=True but the plant runs free-running")
    assert abs(s[6][2]) < 1e-3  # hovering on the held command
    d.wait_line(r"no command for 0\.3 s at t=\d+\.\d+ s: motors cut", 3.0)
    deadline = time.monotonic() + 2.0
    s1 = fcu.state(1.0)
    while s1[6][2] <= 1e-3 and time.monotonic() < deadline:  # the stream reaches the cut
        s1 = fcu.state(1.0)
    time.sleep(0.1)
    s2 = fcu.latest()
    assert s2[3] > s1[3] and s2[6][2] > s1[6][2] > 1e-3  # motors cut: falling ever faster (+z down)
    start = d.wait_line(r"plant link udp")
    assert "free-running" in start and "real time" in start
    rc, st = d.stop()
    assert rc == 0 and st["mode"] == "free-running" and st["steps"] > 20
    assert 0.0 < st["mean_real_time_factor"] < 3.0  # paced by the wall clock, not flat out (~40x here)


def test_speed_factor_paces_simulated_time(spawn, fcu_factory):
    d = spawn("plant.speed_factor=1.0", "plant.rate_hz=100")
    fcu = fcu_factory(d.addr)
    s = fcu.connect()
    t0 = time.monotonic()
    for _ in range(30):
        s = fcu.step(s)
    wall = time.monotonic() - t0
    assert s[3] == 300_000
    assert wall >= 0.25  # 0.3 s of simulated time cannot pass in much less wall time at 1x
    rc, st = d.stop()
    assert rc == 0 and st["mean_real_time_factor"] < 1.3


def test_telemetry_truth_inertia_wind_sim_on_zenoh(spawn, fcu_factory):
    import zenoh
    from geoadapt.telemetry.publisher import TelemetrySubscriber
    from geoadapt.telemetry.session import daemon_config
    from geoadapt.telemetry.types import TOPIC_TYPES

    instance = random.randint(1, 200)
    zbase = _free_port(socket.SOCK_STREAM) - instance
    router = zenoh.open(daemon_config(instance, "fcu", zbase))  # stands in for the fcu's router
    sub = None
    try:
        sub = TelemetrySubscriber(router, f"geoadapt/{instance}/plant/**")
        d = spawn(f"link.zenoh_port_base={zbase}", "plant.lockstep_timeout_s=5.0",
                  "plant.wind.force=[0.5, -0.25, 0.0]", telemetry=True, instance=instance)
        fcu = fcu_factory(d.addr)
        s = fcu.connect()
        samples: list = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # the plant's session opens in the background
            s = fcu.step(s)
            samples += sub.drain()
            if any(k.endswith("/truth") for k, _, _ in samples) and any(k.endswith("/sim") for k, _, _ in samples):
                break
        for _ in range(5):
            s = fcu.step(s)
        time.sleep(0.2)
        samples += sub.drain()
        by_topic: dict[str, list] = {}
        for key, payload, _ in samples:
            by_topic.setdefault(key.split("/plant/")[1], []).append(payload)
        assert {"truth", "inertia", "wind", "sim"} <= set(by_topic), sorted(by_topic)
        truth = [TOPIC_TYPES["plant/truth"].decode(p) for p in by_topic["truth"]]
        assert all(m["timestamp"] % 2000 == 0 for m in truth)
        assert [m["timestamp"] for m in truth] == sorted(m["timestamp"] for m in truth)
        assert truth[-1]["timestamp"] == s[3] and truth[-1]["position"] == pytest.approx(s[4])  # no noise
        inertia = TOPIC_TYPES["plant/inertia"].decode(by_topic["inertia"][-1])
        assert inertia["mass"] == 4.0 and inertia["j"] == pytest.approx((0.08, 0.08, 0.14, 0.0, 0.0, 0.0))
        wind = TOPIC_TYPES["plant/wind"].decode(by_topic["wind"][-1])
        assert wind["force"] == pytest.approx((0.5, -0.25, 0.0))
        sim = TOPIC_TYPES["plant/sim"].decode(by_topic["sim"][-1])
        assert sim["steps"] >= 1 and sim["lockstep_stalls"] == 0
        t0 = time.monotonic()
        rc, st = d.stop(timeout=5.0)
        assert rc == 0 and time.monotonic() - t0 < 3.0  # the zenoh session was closed
        assert st["telemetry_published"] > 0
    finally:
        if sub is not None:
            sub.close()
        router.close()


def test_help_version_and_import_boundary():
    out = subprocess.run(PLANT_CMD + ["--help"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "--config" in out.stdout and "example:" in out.stdout
    out = subprocess.run(PLANT_CMD + ["--version"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "plant" in out.stdout
    code = (
        "import sys, plant.daemon.main, plant.daemon.server, plant.daemon.telemetry, plant.daemon.lockstep, "
        "plant.daemon.peer; print(sorted(m for m in sys.modules if m.split('.')[0] in ('fcu', 'gcs_tools')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
