"""Non-blocking telemetry publishing for a 500 Hz control loop, and a copying subscriber for tools.

Why a queue and a thread: an isolated zenoh ``put()`` costs ~28 µs of the caller's CPU (it wakes zenoh's
runtime threads with an eventfd write + futex wake), while back-to-back puts cost ~1 µs each
(measured with zenoh 1.10; docs/telemetry.md "Publishing without stalling the loop" has the per-tick CPU figures). So :meth:`TelemetryPublisher.publish` only appends to a bounded
deque (~0.2 µs); a background thread wakes about every ``period_s`` (2 ms), drains the deque and does the
puts back to back with one declared publisher per key (batched, not express), so a slow or absent subscriber
can never stall the caller. When the deque is full the oldest sample is dropped and counted in ``dropped``.

Congestion control BLOCK (the default): when zenoh's transmission queue is full, ``put`` waits (it releases the
GIL, so the caller runs on) and the deque absorbs the backlog. With DROP, zenoh discards a sample once its
queue has been full for 1 ms (``wait_before_drop``), silently: a recorder on a loaded 2-core machine lost
100-260 ms stretches of plant/truth and fcu/reference that way, while ``dropped`` said 0 (issue 13, a
`gcs run` recording; docs/telemetry.md). BLOCK makes every loss visible here instead.

Phase locking (measured, benchmarks/bench_telemetry.py): the drain thread needs the GIL, and when it holds
it just as the control loop wakes up, the loop waits for a GIL hand-off (a thread wake-up, ~0.1 ms here):
with a free-running 2 ms drain ~2.5 % more ticks were >100 µs late. So the thread times its drains to
start ``quiet_s`` after the caller's latest publish (the caller is then sleeping until its next tick) and
never in the second half of the caller's period, when the caller is about to wake: see :func:`drain_delay`.
A sample is never held back longer than ~2 ``period_s`` (a caller that never pauses still gets drained).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, Callable, Iterable

import zenoh

from geoadapt.telemetry.keys import split_key
from geoadapt.telemetry.types import TOPIC_TYPES


_monotonic_ns = time.monotonic_ns


def drain_delay(since_s: float, period_s: float, quiet_s: float) -> float:
    """Seconds the drain thread should still wait, given the time since the caller's latest publish (pure).

    The caller is assumed to publish one burst per ``period_s`` and to sleep right after it. Wait until
    ``quiet_s`` after its latest publish (draining mid-burst would fight it for the GIL); drain in the first
    half of its period; never in the second half (its next wake-up is near: wait for its next burst instead);
    and drain anyway once it is overdue by ``quiet_s`` (not periodic, or stopped: do not hold samples back).
    """
    if since_s < quiet_s:
        return quiet_s - since_s
    if since_s <= 0.5 * period_s or since_s >= period_s + quiet_s:
        return 0.0
    return period_s + quiet_s - since_s


def cdr_encoding(key: str) -> zenoh.Encoding | None:
    """``application/cdr;<schema name>`` for a known geoadapt key, else None."""
    parts = split_key(key)
    mt = TOPIC_TYPES.get(parts[1]) if parts else None
    return zenoh.Encoding.APPLICATION_CDR.with_schema(mt.schema_name) if mt else None


def undeclare_all(entities: Iterable[Any]) -> None:
    """Undeclare zenoh entities (publishers, listeners, tokens), ignoring those the session already dropped."""
    for e in entities:
        try:
            e.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be closed
            pass


class TelemetryPublisher:
    """Publishes ``payload_bytes`` on ``<prefix>/<topic>`` without ever blocking the caller.

    ``prefix`` is e.g. ``geoadapt/0/fcu`` (see ``keys.daemon_prefix``). Thread model: ``publish`` may be called
    from one thread (the control loop); the drain thread owns the zenoh publishers. ``close()`` flushes what is
    queued, joins the thread (bounded by ``timeout``) and undeclares the publishers; it does not close the
    session, which its owner must do.

    Counters: ``dropped`` (samples discarded because the queue was full), ``published`` (puts done),
    ``errors`` (puts that raised, e.g. after the session closed), ``last_error``.
    """

    def __init__(
        self,
        session: zenoh.Session,
        prefix: str,
        *,
        maxlen: int = 8192,
        period_s: float = 0.002,
        quiet_s: float = 100e-6,
        congestion_control: zenoh.CongestionControl = zenoh.CongestionControl.BLOCK,
        priority: zenoh.Priority = zenoh.Priority.DATA,
        lossless: bool = False,
        lossless_wait_s: float = 1.0,
    ):
        if maxlen < 1:
            raise ValueError("maxlen must be >= 1")
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        if not 0 <= quiet_s < period_s / 2:
            raise ValueError("quiet_s must be >= 0 and < period_s / 2")
        self._session = session
        self.prefix = prefix.rstrip("/")
        self.maxlen = maxlen
        self.period_s = period_s
        self.quiet_s = quiet_s
        self._last_ns = 0
        self._cc = congestion_control
        # Lockstep callers have no deadline: rather than drop, publish_many waits (bounded) for the drain thread
        # once the queue is half full. A starved drain thread (a loaded machine) then slows vehicle time instead
        # of losing samples; free-running callers keep the never-blocking behaviour.
        self.lossless = bool(lossless)
        self.lossless_wait_s = float(lossless_wait_s)
        self.waits = 0  # times publish_many waited for the drain thread (lossless)
        self._priority = priority
        self._queue: deque[tuple[str, Any]] = deque(maxlen=maxlen)
        self._publishers: dict[str, Any] = {}
        self._listeners: list[Any] = []
        # topic -> "a subscriber matches it now", kept by zenoh matching listeners (see `wanted`)
        self.wanted: dict[str, bool] = {}
        self._declare_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self.dropped = 0
        self.published = 0
        self.errors = 0
        self.last_error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"telemetry {self.prefix}", daemon=True)
        self._thread.start()

    # --- caller side (hot path) -------------------------------------------------------------------
    def publish(self, topic: str, payload: bytes) -> None:
        """Queue ``payload`` for ``<prefix>/<topic>``. O(1), never blocks, never raises for a full queue."""
        q = self._queue
        if len(q) == self.maxlen:  # the append below evicts the oldest sample (may over-count by one if the
            self.dropped += 1      # drain thread pops between this check and the append: no lock on the hot path)
        q.append((topic, payload))
        self._last_ns = _monotonic_ns()  # lets the drain thread phase-lock to the caller's bursts

    def publish_many(self, items: list[tuple[str, Any]]) -> None:
        """Queue several ``(topic, payload)`` at once: one deque extend and one clock read for a whole tick's burst
        (the fcu queues 9 samples a tick). Same drops and counts as calling :meth:`publish` for each."""
        q = self._queue
        if self.lossless and len(q) + len(items) > self.maxlen // 2:
            self.wait_below(self.maxlen // 4, self.lossless_wait_s)
        over = len(q) + len(items) - self.maxlen
        if over > 0:
            self.dropped += over
        q.extend(items)
        self._last_ns = _monotonic_ns()

    def wait_below(self, n: int, timeout_s: float) -> bool:
        """Wake the drain thread and wait until fewer than ``n`` samples are queued, at most ``timeout_s``
        (sleeping, so the drain thread gets the GIL). True if the queue got there."""
        q = self._queue
        if len(q) < n:
            return True
        self.waits += 1
        self._wake.set()
        end = time.monotonic() + timeout_s
        while len(q) >= n:
            if self._closed or not self._thread.is_alive() or time.monotonic() > end:
                return False
            time.sleep(0.0002)
        return True

    def dropped_after(self, n: int) -> int:
        """``dropped`` as it will be once ``n`` more samples are queued (for a tick that reports it in a sample)."""
        return self.dropped + max(0, len(self._queue) + n - self.maxlen)

    def flush(self) -> None:
        """Drain now instead of at the next phase-locked slot (costs the caller one thread wake-up, ~25 µs here)."""
        self._wake.set()

    @property
    def queued(self) -> int:
        return len(self._queue)

    def declare(self, topics: list[str] | tuple[str, ...]) -> None:
        """Declare the zenoh publishers for ``topics`` up front (otherwise on first publish, in the thread)."""
        for t in topics:
            self._publisher(t)

    def wants(self, topic: str) -> bool:
        """Does a subscriber (local, a peer's, or one behind a router) match ``topic`` now? A caller may skip
        encoding a sample nobody would receive: zenoh drops it at the publisher anyway. Kept current by a matching
        listener per declared topic (zenoh ``Publisher.declare_matching_listener``): a subscriber declared mid-run
        gets samples from the moment zenoh routes them to it, as without the check. Undeclared topic: True."""
        return self.wanted.get(topic, True)

    def matching(self, topics: list[str] | tuple[str, ...]) -> bool:
        """True when every topic's publisher has a matching subscriber (declares them if needed)."""
        return all(self._publisher(t).matching_status.matching for t in topics)

    # --- drain thread -----------------------------------------------------------------------------
    def _publisher(self, topic: str) -> Any:
        pub = self._publishers.get(topic)
        if pub is not None:
            return pub
        with self._declare_lock:  # declare() / matching() may run on the caller's thread meanwhile
            pub = self._publishers.get(topic)
            if pub is not None:
                return pub
            key = f"{self.prefix}/{topic}"
            kwargs: dict[str, Any] = {"congestion_control": self._cc, "priority": self._priority, "express": False}
            enc = cdr_encoding(key)
            if enc is not None:
                kwargs["encoding"] = enc
            pub = self._session.declare_publisher(key, **kwargs)
            wanted = self.wanted

            def on_matching(_status: Any, pub: Any = pub, topic: str = topic) -> None:
                try:  # read the status now rather than the event's: two quick changes cannot leave it stale
                    wanted[topic] = bool(pub.matching_status.matching)
                except Exception:  # noqa: BLE001 - undeclared meanwhile: publish as without the check
                    wanted[topic] = True

            try:
                self._listeners.append(pub.declare_matching_listener(on_matching))
                on_matching(None)
            except Exception:  # noqa: BLE001 - no matching status: publish everything
                wanted[topic] = True
            self._publishers[topic] = pub
            return pub

    def _drain(self) -> None:
        popleft = self._queue.popleft
        while True:
            try:
                topic, payload = popleft()
            except IndexError:
                return
            try:
                self._publisher(topic).put(payload)
                self.published += 1
            except Exception as exc:  # noqa: BLE001 - telemetry must never take the daemon down
                self.errors += 1
                self.last_error = exc

    def _run(self) -> None:
        wait, clear, queue = self._wake.wait, self._wake.clear, self._queue
        period, quiet = self.period_s, self.quiet_s
        max_hold_ns = int(2 * period * 1e9)  # a caller that never pauses (lockstep flat out) must not starve us
        last_drain = _monotonic_ns()
        while not self._stopping:
            now = _monotonic_ns()
            since = (now - self._last_ns) * 1e-9
            if queue:
                delay = 0.0 if now - last_drain >= max_hold_ns else drain_delay(since, period, quiet)
            else:  # drained: sleep until just after the caller's next expected burst (or poll if it is idle)
                delay = period + quiet - since if since < period + quiet else period
            if delay > 0:
                if wait(delay):  # flush() or close(): drain now, whatever the phase
                    clear()
                    self._drain()
                    last_drain = _monotonic_ns()
                continue
            self._drain()
            last_drain = _monotonic_ns()
        self._drain()  # flush what was queued before close()

    # --- lifecycle --------------------------------------------------------------------------------
    def close(self, timeout: float = 0.5) -> bool:
        """Flush, stop and join the drain thread, undeclare publishers. Returns False if the thread did not
        finish within ``timeout`` (it is a daemon thread; publishers are then left to the session's close)."""
        if self._closed:
            return True
        self._closed = True
        self._stopping = True
        self._wake.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            return False
        undeclare_all(self._listeners)
        self._listeners.clear()
        undeclare_all(self._publishers.values())
        self._publishers.clear()
        return True

    def __enter__(self) -> "TelemetryPublisher":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TelemetrySubscriber:
    """Subscribes ``key_expr`` and copies every sample as ``(key, payload bytes, recv_time)`` into a deque.

    The callback runs on a zenoh-owned Python thread and does only the copy (an exception there is only printed by
    zenoh and never reaches the main thread, so it is caught and counted in ``errors``);
    ``recv_time`` comes from ``clock`` (default ``time.time_ns``: wall-clock ns, what MCAP ``log_time`` uses).
    When ``maxlen`` samples are waiting the oldest is evicted and counted in ``dropped``.
    Read with :meth:`drain` (everything so far, oldest first). Close with :meth:`close` (or close the session).
    """

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        *,
        maxlen: int = 1_000_000,
        clock: Callable[[], int] = time.time_ns,
    ):
        self.key_expr = key_expr
        self.maxlen = maxlen
        self._queue: deque[tuple[str, bytes, int]] = deque(maxlen=maxlen)
        self.received = 0
        self.dropped = 0
        self.errors = 0
        self.last_error: BaseException | None = None
        q, append = self._queue, self._queue.append

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                if len(q) == maxlen:
                    self.dropped += 1
                append((str(sample.key_expr), sample.payload.to_bytes(), clock()))
                self.received += 1
            except Exception as exc:  # noqa: BLE001 - record, never raise into zenoh
                self.errors += 1
                self.last_error = exc

        self._sub = session.declare_subscriber(key_expr, on_sample)

    def drain(self) -> list[tuple[str, bytes, int]]:
        out = []
        popleft = self._queue.popleft
        while True:
            try:
                out.append(popleft())
            except IndexError:
                return out

    def __len__(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - already undeclared / session closed
            pass
