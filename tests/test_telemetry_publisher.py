"""TelemetryPublisher never blocks its caller; TelemetrySubscriber copies samples; daemons exit promptly on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from geoadapt.telemetry.publisher import TelemetryPublisher, TelemetrySubscriber
from geoadapt.telemetry.session import daemon_config, tool_config
from geoadapt.telemetry.synthetic import free_port_base, read_event, spawn
from geoadapt.telemetry.types import TYPES


class _Gate:
    """A fake zenoh publisher whose put() blocks until the gate opens (a stalled network)."""

    def __init__(self, log, gate, entered, fail=False):
        self.log, self.gate, self.entered, self.fail = log, gate, entered, fail
        self.matching_status = type("M", (), {"matching": True})()

    def put(self, payload):
        self.entered.set()
        self.gate.wait()
        if self.fail:
            raise RuntimeError("link down")
        self.log.append(payload)

    def undeclare(self):
        pass


class FakeSession:
    def __init__(self, fail_topics=()):
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.log: list[bytes] = []
        self.declared: dict[str, dict] = {}
        self.fail_topics = fail_topics

    def declare_publisher(self, key, **kwargs):
        self.declared[key] = kwargs
        return _Gate(self.log, self.gate, self.entered, fail=key.rsplit("/", 1)[-1] in self.fail_topics)


def test_publish_never_blocks_while_the_network_is_stalled_and_counts_drops():
    fs = FakeSession()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", maxlen=100, period_s=0.001)
    try:
        pub.publish("state", b"first")
        assert fs.entered.wait(5)          # the drain thread is now stuck inside put()
        for i in range(150):               # the caller keeps going: nothing of this may block
            pub.publish("state", b"%d" % i)
        assert pub.queued == 100
        assert pub.dropped == 50           # the 50 oldest were evicted
        assert pub.published == 0
        fs.gate.set()
        assert pub.close(timeout=5)
    finally:
        fs.gate.set()
        pub.close(timeout=5)
    assert fs.log == [b"first"] + [b"%d" % i for i in range(50, 150)]   # order kept, newest kept
    assert pub.published == 101 and pub.errors == 0
    kw = fs.declared["geoadapt/0/fcu/state"]
    # BLOCK: zenoh waits for room instead of dropping silently (it dropped samples of a loaded lockstep run's
    # recording, uncounted); the caller never waits either way, its queue overflows and counts instead
    assert kw["congestion_control"] == zenoh.CongestionControl.BLOCK and kw["express"] is False
    assert str(kw["encoding"]) == "application/cdr;px4_msgs/msg/VehicleOdometry"


def test_publish_many_queues_and_drops_as_publish_one_by_one():
    fs = FakeSession()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", maxlen=20, period_s=0.001)
    try:
        pub.publish("state", b"first")
        assert fs.entered.wait(5)          # the drain thread is stuck inside put(): nothing leaves the queue
        pub.publish_many([("state", b"a%d" % i) for i in range(9)])
        assert pub.queued == 9 and pub.dropped == 0 and pub.dropped_after(11) == 0 and pub.dropped_after(12) == 1
        pub.publish_many([("state", b"b%d" % i) for i in range(9)])
        assert pub.queued == 18 and pub.dropped == 0
        pub.publish_many([("state", b"c%d" % i) for i in range(9)])  # 7 over: the 7 oldest go, as with publish()
        assert pub.queued == 20 and pub.dropped == 7
        fs.gate.set()
        assert pub.close(timeout=5)
    finally:
        fs.gate.set()
        pub.close(timeout=5)
    assert fs.log == [b"first"] + [b"a%d" % i for i in range(7, 9)] + [b"b%d" % i for i in range(9)] + [
        b"c%d" % i for i in range(9)]


def test_lossless_publish_many_waits_for_the_drain_instead_of_dropping():
    """fcu in lockstep (no deadline): with the drain thread stuck, a burst that would fill the queue past half
    waits for it (the caller's vehicle time slows) instead of evicting samples; bounded by lossless_wait_s."""
    fs = FakeSession()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", maxlen=20, period_s=0.001, lossless=True, lossless_wait_s=30.0)
    try:
        pub.publish("state", b"first")
        assert fs.entered.wait(5)          # the drain thread is stuck inside put()
        pub.publish_many([("state", b"a%d" % i) for i in range(9)])  # 9 <= 10: queued at once
        assert pub.queued == 9 and pub.waits == 0
        done = threading.Event()
        t = threading.Thread(target=lambda: (pub.publish_many([("state", b"b%d" % i) for i in range(9)]), done.set()))
        t.start()
        assert not done.wait(0.3) and pub.waits == 1  # 18 > 10: waiting, nothing evicted
        assert pub.queued == 9 and pub.dropped == 0
        fs.gate.set()                      # the drain runs: the burst goes in
        t.join(10)
        assert done.is_set() and pub.dropped == 0
        assert pub.close(timeout=5)
    finally:
        fs.gate.set()
        pub.close(timeout=5)
    assert fs.log == [b"first"] + [b"a%d" % i for i in range(9)] + [b"b%d" % i for i in range(9)]


def test_lossless_wait_is_bounded_then_drops_as_before():
    fs = FakeSession()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", maxlen=20, period_s=0.001, lossless=True, lossless_wait_s=0.05)
    try:
        pub.publish("state", b"first")
        assert fs.entered.wait(5)
        for c in b"abc":
            pub.publish_many([("state", bytes([c]) + b"%d" % i) for i in range(9)])
        assert pub.waits == 2 and pub.queued == 20 and pub.dropped == 7  # as without lossless, once the wait ends
    finally:
        fs.gate.set()
        pub.close(timeout=5)


def test_close_returns_even_if_a_put_hangs():
    fs = FakeSession()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu")
    try:
        pub.publish("state", b"x")
        assert fs.entered.wait(5)
        t0 = time.monotonic()
        assert pub.close(timeout=0.2) is False   # reports the stuck thread instead of hanging
        assert time.monotonic() - t0 < 3
    finally:
        fs.gate.set()


def test_failing_put_is_counted_and_the_thread_survives():
    fs = FakeSession(fail_topics=("errors",))
    fs.gate.set()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", period_s=0.001)
    for i in range(10):
        pub.publish("errors", b"e")
        pub.publish("state", b"%d" % i)
    assert pub.close(timeout=5)
    assert pub.errors == 10 and isinstance(pub.last_error, RuntimeError)
    assert fs.log == [b"%d" % i for i in range(10)] and pub.published == 10


def test_constructor_rejects_bad_arguments():
    with pytest.raises(ValueError):
        TelemetryPublisher(FakeSession(), "p", maxlen=0)
    with pytest.raises(ValueError):
        TelemetryPublisher(FakeSession(), "p", period_s=0)


def test_real_zenoh_in_order_with_encoding_and_subscriber_drop_count():
    port_base = free_port_base()
    router = zenoh.open(daemon_config(0, "fcu", port_base))
    try:
        tool = zenoh.open(tool_config(0, port_base))
        try:
            sub = TelemetrySubscriber(tool, "geoadapt/0/**", clock=time.monotonic_ns)
            small = TelemetrySubscriber(tool, "geoadapt/0/fcu/timing", maxlen=10)
            encs = []
            tool.declare_subscriber("geoadapt/0/fcu/timing", lambda s: encs.append(str(s.encoding)))
            pub = TelemetryPublisher(router, "geoadapt/0/fcu")
            try:
                deadline = time.monotonic() + 5
                while not pub.matching(["timing"]) and time.monotonic() < deadline:
                    time.sleep(0.005)
                lt = TYPES["LoopTiming"]
                t_before = time.monotonic_ns()
                for i in range(200):
                    pub.publish("timing", lt.encode(timestamp=i, period_s=0.002, compute_s=1e-4, overruns=0, steps=i,
                                                    telemetry_dropped=0))
                deadline = time.monotonic() + 5
                while sub.received < 200 and time.monotonic() < deadline:
                    time.sleep(0.01)
            finally:
                assert pub.close()
            got = sub.drain()
            assert [lt.decode(d)["steps"] for _, d, _ in got] == list(range(200))
            assert {k for k, _, _ in got} == {"geoadapt/0/fcu/timing"}
            assert all(t_before <= t <= time.monotonic_ns() for _, _, t in got)   # the clock we asked for
            assert set(encs) == {"application/cdr;geoadapt_msgs/msg/LoopTiming"}
            assert small.received == 200 and small.dropped == 190 and len(small.drain()) == 10
            sub.close()
            small.close()
        finally:
            tool.close()
    finally:
        router.close()


def _wait_exit(proc, timeout):
    t0 = time.monotonic()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"publisher still running {timeout} s after SIGTERM")
    return time.monotonic() - t0


@pytest.mark.parametrize("subscriber", ["missing", "killed"])
def test_publisher_process_exits_within_1s_of_sigterm(subscriber):
    port_base = free_port_base()
    pub = spawn("fcu", port_base, "--rate", "500")
    sub = None
    try:
        assert read_event(pub)["event"] == "ready"
        if subscriber == "killed":
            code = ("import sys, time, zenoh\n"
                    "from geoadapt.telemetry.session import tool_config, open_session\n"
                    f"s = open_session(tool_config(0, {port_base}), timeout=10)\n"
                    "sub = s.declare_subscriber('geoadapt/0/**', zenoh.handlers.FifoChannel(16))\n"
                    "sub.recv(); print('receiving', flush=True); time.sleep(60)\n")
            sub = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
            assert sub.stdout.readline().strip() == "receiving"
            sub.send_signal(signal.SIGKILL)   # dead without closing its session: its link just vanishes
            sub.wait(5)
            time.sleep(0.3)
        time.sleep(0.2)
        pub.send_signal(signal.SIGTERM)
        elapsed = _wait_exit(pub, 1.0)
        assert pub.returncode == 0, elapsed
        done = read_event(pub, timeout=2)
        assert done["event"] == "done" and done["closed"] is True and done["ticks"] > 0
    finally:
        for p in (pub, sub):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
            if p is not None and p.stdout:
                p.stdout.close()


def test_drain_delay_phase_locks_to_the_callers_bursts():
    from geoadapt.telemetry.publisher import drain_delay

    P, q = 0.002, 100e-6
    assert drain_delay(0.0, P, q) == pytest.approx(q)            # caller mid-burst: wait until it is quiet
    assert drain_delay(40e-6, P, q) == pytest.approx(60e-6)
    assert drain_delay(q, P, q) == 0.0                           # just after the burst: drain now
    assert drain_delay(0.5 * P, P, q) == 0.0
    assert drain_delay(0.6 * P, P, q) == pytest.approx(0.4 * P + q)   # caller wakes soon: after its next burst
    assert drain_delay(P + q, P, q) == 0.0                       # caller overdue (not periodic): do not hold back
    assert drain_delay(10.0, P, q) == 0.0
    with pytest.raises(ValueError):
        TelemetryPublisher(FakeSession(), "p", period_s=0.002, quiet_s=0.0015)


def test_a_caller_that_never_pauses_is_still_drained():
    """Lockstep at full speed publishes without the quiet gaps the phase lock waits for: samples must still go out
    (after at most ~2 periods). Every gap here (hashing 64 KiB, GIL released, ~0.1-0.3 ms) is far below quiet_s."""
    import hashlib

    fs = FakeSession()
    fs.gate.set()
    pub = TelemetryPublisher(fs, "geoadapt/0/fcu", maxlen=1_000_000, period_s=0.1, quiet_s=0.04)
    blob = bytes(65536)
    try:
        t_end = time.monotonic() + 0.5
        n = 0
        while time.monotonic() < t_end:
            pub.publish("timing", b"x")
            n += 1
            hashlib.sha256(blob).digest()
        published_while_busy = pub.published
    finally:
        assert pub.close(timeout=5)
    assert published_while_busy > 0
    assert pub.published == n and pub.dropped == 0


def _until(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.005)
    return cond()


def test_wants_follows_the_subscribers_that_match_a_topic():
    """`wants(topic)` (the fcu skips encoding what nobody receives) is False with no subscriber, True once one
    matches (an exact key or a wildcard, from a client behind the router), False again when it leaves; and a
    topic the publisher never declared is always wanted."""
    port_base = free_port_base()
    router = zenoh.open(daemon_config(0, "fcu", port_base))
    try:
        pub = TelemetryPublisher(router, "geoadapt/0/fcu")
        tool = zenoh.open(tool_config(0, port_base))
        try:
            pub.declare(["timing", "status"])
            assert _until(lambda: pub.wanted.keys() >= {"timing", "status"})
            assert not pub.wants("timing") and not pub.wants("status")
            assert pub.wants("never_declared")
            one = TelemetrySubscriber(tool, "geoadapt/0/fcu/timing")
            assert _until(lambda: pub.wants("timing"))
            assert not pub.wants("status")
            every = TelemetrySubscriber(tool, "geoadapt/0/**")
            assert _until(lambda: pub.wants("status"))
            every.close()
            assert _until(lambda: not pub.wants("status"))
            assert pub.wants("timing")
            one.close()
            assert _until(lambda: not pub.wants("timing"))
        finally:
            assert pub.close()
            tool.close()
    finally:
        router.close()
