"""Telemetry benchmarks.

pytest-benchmark (codec and publish micro-costs):

    .venv/bin/pytest benchmarks/bench_telemetry.py --benchmark-enable

Loop study (caller cost per tick, loop period jitter with telemetry off / queued / direct puts, pub->sub latency),
the numbers in docs/telemetry.md:

    .venv/bin/python benchmarks/bench_telemetry.py --seconds 10

The loop is a control-like 500 Hz loop (absolute deadlines, sleep then spin the last 300 µs, ~100 µs of
plain-Python work per tick) publishing the fcu's 9 topics every tick; a subscriber runs in another process
(a tool: client of the loop's router session) and measures one-way latency from a monotonic stamp in the
payload (CLOCK_MONOTONIC is system-wide on one host).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time

import pytest

from geoadapt.telemetry.synthetic import sample
from geoadapt.telemetry.types import FCU_TOPICS, TOPIC_TYPES, TYPES

SAMPLE_TOPIC = {mt.name: t for t, mt in TOPIC_TYPES.items()}


# --- pytest-benchmark ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(TYPES))
def test_encode(benchmark, name):
    mt = TYPES[name]
    fields = {k: v for k, v in sample(SAMPLE_TOPIC[name], 123).items()}
    benchmark(lambda: mt.encoder(**fields))


@pytest.mark.parametrize("name", sorted(TYPES))
def test_decode(benchmark, name):
    mt = TYPES[name]
    data = mt.encode(**sample(SAMPLE_TOPIC[name], 123))
    benchmark(mt.decoder, data)


def test_publish_9_keys_per_tick(benchmark):
    """Caller cost of TelemetryPublisher.publish for the fcu's 9 topics (payloads pre-encoded), real zenoh session."""
    import zenoh

    from geoadapt.telemetry.publisher import TelemetryPublisher
    from geoadapt.telemetry.session import daemon_config
    from geoadapt.telemetry.synthetic import free_port_base

    session = zenoh.open(daemon_config(0, "fcu", free_port_base()))
    pub = TelemetryPublisher(session, "geoadapt/0/fcu", maxlen=100_000)
    try:
        payloads = [(t.split("/", 1)[1], TOPIC_TYPES[t].encode(**sample(t, 1))) for t in FCU_TOPICS]
        publish = pub.publish

        def tick():
            for topic, data in payloads:
                publish(topic, data)

        benchmark(tick)
    finally:
        pub.close()
        session.close()


# --- loop study (script) ----------------------------------------------------------------------------------------

def _pct(xs, p):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    return xs[min(len(xs) - 1, int(math.ceil(p / 100 * len(xs))) - 1)]


def _stats_us(xs_ns, tails=False):
    us = [x / 1000 for x in xs_ns]
    out = {"median": round(statistics.median(us), 1), "p99": round(_pct(us, 99), 1), "max": round(max(us), 1),
           "n": len(us)}
    if tails:  # share of ticks more than 100 / 500 µs off: steadier across runs than p99 on a noisy host
        out["over_100us_pct"] = round(100 * sum(u > 100 for u in us) / len(us), 2)
        out["over_500us_pct"] = round(100 * sum(u > 500 for u in us) / len(us), 2)
    return out


def _work(n=60):
    """~100 µs of plain-Python float arithmetic, a stand-in for one controller step."""
    acc = 0.0
    for i in range(n):
        a = (i * 0.1, i * 0.2, i * 0.3)
        b = (a[1] * a[2] - a[2] * a[1], a[2] * a[0] - a[0] * a[2], a[0] * a[1] - a[1] * a[0])
        acc += math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2] + a[0] * a[0])
    return acc


def run_loop(mode, seconds, session, rate=500, spin_s=300e-6):
    """mode: off (encode only), queued (TelemetryPublisher, 2 ms drain), queued10 (10 ms drain),
    queued-flush (2 ms drain + flush() after each tick's publishes), direct (declared publishers, put() in the loop)."""
    import zenoh

    from geoadapt.telemetry.publisher import TelemetryPublisher

    topics = [t.split("/", 1)[1] for t in FCU_TOPICS]
    encoders = [(t, TOPIC_TYPES[f"fcu/{t}"].encoder, sample(f"fcu/{t}", 7)) for t in topics]
    queued = mode.startswith("queued")
    pub = TelemetryPublisher(session, "geoadapt/0/fcu", maxlen=100_000,
                             period_s=0.010 if mode == "queued10" else 0.002) if queued else None
    flush = mode == "queued-flush"
    direct = {t: session.declare_publisher(f"geoadapt/0/fcu/{t}", congestion_control=zenoh.CongestionControl.DROP)
              for t in topics} if mode == "direct" else None
    period = 1_000_000_000 // rate
    periods, costs, publish_costs = [], [], []
    warmup = rate  # 1 s
    n = int(seconds * rate) + warmup
    mono = time.monotonic_ns
    next_t = mono() + period
    cpu0 = thr0 = None
    last = None
    for i in range(n):
        # sleep to (deadline - spin), then spin: the loop of docs/transport-facts.md section 4
        remaining = (next_t - mono()) / 1e9 - spin_s
        if remaining > 0:
            time.sleep(remaining)
        while mono() < next_t:
            pass
        now = mono()
        if i == warmup:
            cpu0, thr0 = time.process_time_ns(), time.thread_time_ns()
        if last is not None and i > warmup:
            periods.append(abs(now - last - period))
        last = now
        _work()
        t0 = mono()
        stamp_us = t0 // 1000
        enc = []
        for topic, encoder, fields in encoders:
            if topic == "state":
                fields = dict(fields, timestamp_sample=stamp_us, timestamp=i)
            enc.append((topic, encoder(**fields)))
        t1 = mono()
        if pub is not None:
            for topic, data in enc:
                pub.publish(topic, data)
            if flush:
                pub.flush()
        elif direct is not None:
            for topic, data in enc:
                direct[topic].put(data)
        t2 = mono()
        if i > warmup:
            costs.append(t2 - t0)
            publish_costs.append(t2 - t1)
        next_t += period
        if mono() > next_t:  # overran: re-anchor rather than burst to catch up
            next_t = mono() + period
    ticks = n - warmup
    main_cpu = (time.thread_time_ns() - thr0) / ticks / 1000
    proc_cpu = (time.process_time_ns() - cpu0) / ticks / 1000
    dropped = 0
    if pub is not None:
        pub.close()
        dropped = pub.dropped
    if direct is not None:
        for p in direct.values():
            p.undeclare()
    return {"mode": mode, "period_jitter_us": _stats_us(periods, tails=True), "encode_plus_publish_us": _stats_us(costs),
            "publish_only_us": _stats_us(publish_costs), "cpu_per_tick_us": {"main_thread": round(main_cpu, 1),
            "process": round(proc_cpu, 1)}, "dropped": dropped}


def subscriber_main(port_base, seconds):
    """Child process: a tool client measuring one-way latency of fcu/state (timestamp_sample = sender monotonic µs)."""
    from geoadapt.telemetry.publisher import TelemetrySubscriber
    from geoadapt.telemetry.session import open_session, tool_config

    s = open_session(tool_config(0, port_base), timeout=10)
    lat, total = [], 0
    try:
        sub = TelemetrySubscriber(s, "geoadapt/0/**", clock=time.monotonic_ns)
        print(json.dumps({"event": "ready"}), flush=True)
        state = TYPES["VehicleOdometry"]
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            time.sleep(0.05)
            for key, data, t_rx in sub.drain():
                total += 1
                if key.endswith("/fcu/state"):
                    lat.append(t_rx - state.decode(data)["timestamp_sample"] * 1000)
        sub.close()
    finally:
        s.close()
    print(json.dumps({"event": "latency", "received": total, "latency_us": _stats_us(lat) if lat else None}), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description="telemetry loop study")
    ap.add_argument("--seconds", type=float, default=10.0, help="measured seconds per mode (plus 1 s warm-up)")
    ap.add_argument("--modes", default="off,queued,direct", help="comma list: off, queued, queued10, queued-flush, direct")
    ap.add_argument("--rounds", type=int, default=2, help="repeat the off/queued/direct sequence")
    ap.add_argument("--subscriber", nargs=2, type=float, metavar=("PORT_BASE", "SECONDS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.subscriber:
        subscriber_main(int(args.subscriber[0]), args.subscriber[1])
        return 0

    import timeit

    import zenoh

    from geoadapt.telemetry.session import daemon_config
    from geoadapt.telemetry.synthetic import free_port_base

    print("encode / decode µs per message (best of 5 x 20000):")
    for name, mt in sorted(TYPES.items()):
        fields = sample(SAMPLE_TOPIC[name], 123)
        data = mt.encode(**fields)
        enc = min(timeit.repeat(lambda: mt.encoder(**fields), number=20000, repeat=5)) / 20000 * 1e6
        dec = min(timeit.repeat(lambda: mt.decoder(data), number=20000, repeat=5)) / 20000 * 1e6
        print(f"  {mt.schema_name:<40} {mt.size:4d} B  encode {enc:5.2f}  decode {dec:5.2f}")

    port_base = free_port_base()
    session = zenoh.open(daemon_config(0, "fcu", port_base))
    results = []
    try:
        for mode in args.modes.split(",") * args.rounds:
            sub = subprocess.Popen([sys.executable, __file__, "--subscriber", str(port_base), str(args.seconds + 2.5)],
                                   stdout=subprocess.PIPE, text=True)
            try:
                assert json.loads(sub.stdout.readline())["event"] == "ready"
                time.sleep(0.3)
                r = run_loop(mode, args.seconds, session)
                out, _ = sub.communicate(timeout=args.seconds + 30)
                r["subscriber"] = json.loads(out.strip().splitlines()[-1])
            finally:
                if sub.poll() is None:
                    sub.kill()
                    sub.wait()
            results.append(r)
            print(json.dumps(r), flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
