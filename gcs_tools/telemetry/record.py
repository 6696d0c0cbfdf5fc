"""``gcs record OUT.mcap``: record every telemetry key of an instance to an MCAP file that Foxglove and ROS 2 play.

One channel per zenoh key (topic = its ROS 2 name, ``/geoadapt_<N>/fcu/state``), ``ros2msg`` schemas with the
``.msg`` text, ``cdr`` messages, ``offered_qos_profiles`` metadata; log_time = the message's vehicle time (or the
receive time with ``--log-time receive``), publish_time = the message's ``timestamp`` (vehicle µs) in ns.
Stops at SIGINT/SIGTERM, after ``--duration`` seconds, once nothing arrived for ``--until-quiet`` seconds
(counted from the first message), or, with ``--stdin-control``, once every key named on a line ``until T_S SUFFIX
...`` read from stdin has been recorded up to vehicle time T_S (`gcs run` asks for its flight's end this way: a
recorder stopped at a wall-clock moment loses what its daemons, lagging under load, had not delivered yet); it
always finishes the file and closes the session. Exits 1 if no router
answered within ``--connect-timeout`` (default 10 s) or nothing was recorded.

In-process use (scenario runner): ``record_to_mcap(session_or_config, path, stop_event, key_expr)``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from gcs_tools.errors import GcsError, UsageError
from gcs_tools.telemetry.mcap_io import LOG_TIMES, TelemetryMcapWriter
from geoadapt.telemetry.keys import all_keys
from geoadapt.telemetry.publisher import TelemetrySubscriber
from geoadapt.telemetry.session import add_connection_arguments, open_session, tool_config_from_args

DRAIN_PERIOD_S = 0.02
CONNECT_TIMEOUT_S = 10.0  # `gcs record` gives up when no router answers within this (--connect-timeout)


@dataclass
class RecordStats:
    path: str
    messages: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    dropped: int = 0          # samples evicted from the subscriber queue before they could be written
    duration_s: float = 0.0
    stopped_by: str = ""      # "stop_event", "duration", "until_quiet", "vehicle_time", "vehicle_time_timeout",
    #                           "no_session"
    lagging: dict[str, float | None] = field(default_factory=dict)  # vehicle_time_timeout: suffix → newest s


class VehicleTimeTarget:
    """Where to stop: every recorded key ending in ``/SUFFIX`` written up to vehicle time ``t_s`` (a key not seen
    yet lags). Set from another thread (the stdin reader); gives up ``timeout_s`` of wall time after it is set."""

    def __init__(self, timeout_s: float = 20.0) -> None:
        self.timeout_s = timeout_s
        self.value: tuple[int, tuple[str, ...], float] | None = None  # (t_ns, suffixes, monotonic when set)

    def set(self, t_s: float, suffixes) -> None:
        self.value = (int(round(t_s * 1e9)), tuple(suffixes), time.monotonic())  # one assignment: atomic

    def lagging(self, newest_ns: dict[str, int]) -> dict[str, float | None]:
        """suffix → the newest vehicle time (s) recorded for it, for every suffix not there yet (None: no key)."""
        if self.value is None:
            return {}
        t_ns, suffixes, _ = self.value
        out: dict[str, float | None] = {}
        for suf in suffixes:
            have = [v for k, v in newest_ns.items() if k.endswith("/" + suf)]
            if not have or min(have) < t_ns:
                out[suf] = min(have) * 1e-9 if have else None
        return out


def parse_control_line(line: str) -> tuple[float, list[str]]:
    """``until T_S SUFFIX [SUFFIX ...]`` → (T_S, suffixes); ValueError naming what is wrong."""
    words = line.split()
    if len(words) < 3 or words[0] != "until":
        raise ValueError(f"expected 'until T_S SUFFIX [SUFFIX ...]', got {line.strip()!r}")
    t_s = float(words[1])
    if not t_s == t_s or t_s in (float("inf"), float("-inf")) or t_s < 0:
        raise ValueError(f"vehicle time must be finite and >= 0, got {words[1]!r}")
    return t_s, words[2:]


def record_to_mcap(
    session_or_config: zenoh.Session | zenoh.Config | dict[str, Any],
    path: str | Path,
    stop_event: threading.Event,
    key_expr: str | None = None,
    *,
    instance: int = 0,
    duration: float | None = None,
    until_quiet: float | None = None,
    connect_timeout: float | None = None,
    compression: str = "zstd",
    log_time: str = "vehicle",
    on_ready=None,
    until_vehicle: VehicleTimeTarget | None = None,
) -> RecordStats:
    """Record ``key_expr`` (default ``geoadapt/<instance>/**``) to ``path`` until ``stop_event`` is set,
    ``duration`` s have passed, or (after the first sample) no sample arrived for ``until_quiet`` s.

    Given a Session it is used and left open; given a Config (or config dict) a session is opened (retrying
    until the router is up, ``connect_timeout`` s at most, None = until stopped) and always closed.
    ``log_time``: "vehicle" (MCAP log_time = the message's vehicle time) or "receive" (the receive wall time).
    The MCAP file is always finished, also on errors. Returns counts per key. ``on_ready()`` is called once
    the subscriber is declared (from then on nothing published is missed). ``until_vehicle``: once set, stop when
    its keys are recorded up to its vehicle time (`VehicleTimeTarget`), or its timeout passed.
    """
    key_expr = key_expr or all_keys(instance)
    stats = RecordStats(path=str(path))
    t0 = time.monotonic()
    own_session = not isinstance(session_or_config, zenoh.Session)
    if own_session:
        session = open_session(session_or_config, timeout=connect_timeout, stop_event=stop_event)
        if session is None:
            stats.stopped_by = "stop_event" if stop_event.is_set() else "no_session"
            stats.duration_s = time.monotonic() - t0
            return stats
    else:
        session = session_or_config
    writer = None
    sub = None
    try:
        writer = TelemetryMcapWriter(path, compression=compression, log_time=log_time)
        sub = TelemetrySubscriber(session, key_expr)
        if on_ready is not None:
            on_ready()
        t_start = time.monotonic()
        last_rx: float | None = None
        while True:
            batch = sub.drain()
            now = time.monotonic()
            for key, data, log_time in batch:
                writer.write(key, data, log_time)
            if batch:
                last_rx = now
            if stop_event.is_set():
                stats.stopped_by = "stop_event"
                break
            if duration is not None and now - t_start >= duration:
                stats.stopped_by = "duration"
                break
            if until_quiet is not None and last_rx is not None and now - last_rx >= until_quiet:
                stats.stopped_by = "until_quiet"
                break
            if until_vehicle is not None and until_vehicle.value is not None:
                lag = until_vehicle.lagging(writer.newest_vehicle_ns)
                if not lag:
                    stats.stopped_by = "vehicle_time"
                    break
                if now - until_vehicle.value[2] >= until_vehicle.timeout_s:
                    stats.stopped_by, stats.lagging = "vehicle_time_timeout", lag
                    break
            stop_event.wait(DRAIN_PERIOD_S)
        sub.close()
        for key, data, log_time in sub.drain():  # whatever arrived before the undeclare
            writer.write(key, data, log_time)
    finally:
        try:
            if writer is not None:
                writer.close()
        finally:
            if sub is not None:
                sub.close()
                stats.dropped = sub.dropped
            if own_session:
                session.close()
    stats.counts = dict(writer.counts)
    stats.messages = sum(stats.counts.values())
    stats.duration_s = time.monotonic() - t0
    return stats


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("record", help="record telemetry to an MCAP file (Foxglove and ROS 2, vehicle time)",
                              description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("out", metavar="OUT.mcap", help="output file")
    add_connection_arguments(p)
    p.add_argument("--key", default=None, help="key expression (default geoadapt/<instance>/**)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: at SIGINT/SIGTERM)")
    p.add_argument("--until-quiet", type=float, default=None,
                   help="stop once nothing arrived for S seconds (default: never)")
    p.add_argument("--stdin-control", action="store_true",
                   help="read 'until T_S SUFFIX [SUFFIX ...]' from stdin: stop once every key ending in a SUFFIX "
                        "(e.g. plant/truth) is recorded up to vehicle time T_S seconds")
    p.add_argument("--until-timeout", type=float, default=20.0,
                   help="with --stdin-control: give up S seconds after the 'until' line (default: 20)")
    p.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT_S,
                   help=f"exit 1 if no router answers within S seconds (default: {CONNECT_TIMEOUT_S:g})")
    p.add_argument("--log-time", choices=LOG_TIMES, default="vehicle",
                   help="MCAP log_time: the message's vehicle time, so players run on simulated time whatever the "
                        "lockstep speed (default), or the recorder's receive wall time")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression (default: zstd)")
    p.add_argument("--parent-pid", type=int, default=None, metavar="PID",
                   help="finish the file and exit once PID (the process that started this one) is gone")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name in ("duration", "until_quiet", "connect_timeout", "until_timeout"):
        v = getattr(args, name, None)
        if v is not None and not v > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0")
    out = Path(args.out)
    if not out.parent.exists():
        raise UsageError(f"directory {out.parent} does not exist")
    stop = threading.Event()
    parent = getattr(args, "parent_pid", None)
    if parent is not None:
        def watch_parent():  # reparented (our parent died without stopping us): stop like on SIGTERM
            while not stop.wait(0.5):
                if os.getppid() != parent:
                    stop.set()
                    time.sleep(10.0)  # a recording finishes well within this; a zenoh.open that blocks does not
                    from geoadapt.process_exit import hard_exit

                    hard_exit(1)

        threading.Thread(target=watch_parent, name="parent-watch", daemon=True).start()
    target = None
    if getattr(args, "stdin_control", False):
        target = VehicleTimeTarget(args.until_timeout)

        def read_stdin():  # EOF (the parent closed its end) ends the thread; a bad line is said and ignored
            for line in sys.stdin:
                if not line.strip():
                    continue
                try:
                    target.set(*parse_control_line(line))
                except ValueError as exc:
                    print(f"gcs record: stdin: {exc}", file=sys.stderr, flush=True)

        threading.Thread(target=read_stdin, name="stdin-control", daemon=True).start()
    previous = {}
    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            cfg = tool_config_from_args(args)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        print(f"gcs record: {cfg['connect']['endpoints'][0]} -> {out}", file=sys.stderr)
        stats = record_to_mcap(cfg, out, stop, args.key, instance=args.instance, duration=args.duration,
                               until_quiet=args.until_quiet, connect_timeout=args.connect_timeout,
                               compression=args.compression, log_time=args.log_time, until_vehicle=target,
                               on_ready=lambda: print("gcs record: subscribed", file=sys.stderr, flush=True))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if stats.stopped_by == "no_session":
        raise GcsError(f"no zenoh router at {cfg['connect']['endpoints'][0]} within {args.connect_timeout:g} s "
                       "(is the fcu running?); nothing recorded")
    print(f"gcs record: {stats.messages} messages on {len(stats.counts)} channels in {stats.duration_s:.1f} s "
          f"({stats.stopped_by}), {stats.dropped} dropped -> {out}", file=sys.stderr)
    if stats.lagging:
        lag = ", ".join(f"{k} at {'nothing' if v is None else f'{v:.3f} s'}" for k, v in stats.lagging.items())
        print(f"gcs record: vehicle time {target.value[0] * 1e-9 if target and target.value else 0:.3f} s not "
              f"reached within {args.until_timeout:g} s: {lag}", file=sys.stderr)
    if stats.messages == 0:
        raise GcsError(f"nothing was recorded (no sample on {args.key or all_keys(args.instance)})")
    return 0
