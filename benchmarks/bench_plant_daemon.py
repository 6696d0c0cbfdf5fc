"""Lockstep exchanges per second between the real ``plant`` daemon and a trivial fake fcu that answers at once.

One exchange = the plant sends ODOMETRY(t_k), the fake fcu decodes it and answers HIL_ACTUATOR_CONTROLS(t_k)
(armed, hover commands), the plant decodes that, steps the physics by one period and sends ODOMETRY(t_k+1).
The plant runs as a separate process (``plant --no-telemetry``, speed factor 0, instance/port chosen free);
the fake fcu busy-polls its socket (``--fcu-wait spin``, the fastest answer, like an fcu spinning for its
state) or blocks in recvfrom (``block``, one extra wake-up per exchange).

Run as a script (prints the numbers):
    .venv/bin/python benchmarks/bench_plant_daemon.py [--exchanges 20000] [--fcu-wait spin|block]
or with pytest-benchmark (one round = 2000 exchanges):
    .venv/bin/pytest benchmarks/bench_plant_daemon.py --benchmark-enable -q
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geoadapt import plant_link as pl  # noqa: E402
from geoadapt.mavlink_codec import MavCodec, mavlink2  # noqa: E402

CONFIG = ROOT / "configs" / "scenarios" / "seed_lissajous.toml"
PLANT = [str(Path(sys.executable).with_name("plant"))]
HOVER = (0.7004, 0.7004, 0.7004, 0.7004)  # sqrt(4 kg * 9.81 / 4 / 20 N) with thrust = 20 u^2


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeFcu:
    """Starts the plant daemon and answers its states; ``exchanges(n)`` runs n lockstep exchanges."""

    def __init__(self, wait: str = "spin", extra: tuple[str, ...] = (), telemetry: bool = False):
        self.wait = wait
        instance = random.randint(1, 200)
        port = _free_udp_port()
        tele = ["--set", f"link.zenoh_port_base={_free_tcp_port() - instance}"] if telemetry else ["--no-telemetry"]
        self.proc = subprocess.Popen(
            PLANT + ["--config", str(CONFIG), "--instance", str(instance), *tele,
                     "--set", f"link.plant_port_base={port - instance}", *extra],
            stderr=subprocess.PIPE, text=True,
        )
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.plant_addr = ("127.0.0.1", port)
        self.codec = MavCodec(1, 1)
        self.seq = 0
        self.last_t = None
        try:
            self._connect()
        except BaseException:
            self.close()
            raise
        self.sock.setblocking(wait != "spin")

    def _connect(self) -> None:
        hb = self.codec.encode(self.codec.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 1, 0, mavlink2.MAV_STATE_ACTIVE))
        self.sock.settimeout(0.2)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            self.sock.sendto(hb, self.plant_addr)  # the daemon may not be bound yet: repeat
            try:
                while True:
                    data, _ = self.sock.recvfrom(2048)
                    got = pl.decode_odometry(data)
                    if got is not None:
                        self.last_t = got[3]
                        return
            except socket.timeout:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"plant exited: {self.proc.stderr.read()}")
        raise RuntimeError("no state from the plant within 10 s")

    def _answer(self, t: int) -> None:
        self.sock.sendto(pl.encode_actuators(self.seq, 1, 1, t, HOVER, True, True), self.plant_addr)
        self.seq = (self.seq + 1) & 0xFF

    def exchanges(self, n: int) -> None:
        recv = self.sock.recv
        decode = pl.decode_odometry
        self._answer(self.last_t)
        done = 0
        while done < n:
            try:
                data = recv(2048)
            except BlockingIOError:
                continue
            got = decode(data)
            if got is None:
                continue  # the plant's heartbeat
            self.last_t = got[3]
            done += 1
            if done < n:
                self._answer(got[3])
        # leave the plant waiting on last_t: the next exchanges() answers it

    def close(self) -> str:
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
            _, err = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        finally:
            self.sock.close()
        return err


def test_plant_daemon_lockstep_exchange(benchmark):
    """One round = 2000 lockstep exchanges; exchanges/s is in extra_info (2000 / round time)."""
    fcu = FakeFcu("spin")
    try:
        fcu.exchanges(2000)  # warm-up
        benchmark.pedantic(fcu.exchanges, args=(2000,), rounds=5, iterations=1)
        st = benchmark.stats.stats if hasattr(benchmark.stats, "stats") else None
        if st is not None:
            benchmark.extra_info["exchanges_per_s_mean"] = round(2000 / st.mean)
            benchmark.extra_info["exchanges_per_s_best"] = round(2000 / st.min)
    finally:
        err = fcu.close()
    assert " stats " in err


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--exchanges", type=int, default=20000)
    ap.add_argument("--fcu-wait", choices=("spin", "block"), default="spin")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], help="extra plant --set overrides")
    ap.add_argument("--telemetry", action="store_true",
                    help="plant publishes zenoh telemetry (to a router that is not there: encode + queue cost)")
    args = ap.parse_args()
    extra = tuple(x for kv in args.set for x in ("--set", kv))
    fcu = FakeFcu(args.fcu_wait, extra, args.telemetry)
    try:
        fcu.exchanges(2000)  # warm-up
        rates = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fcu.exchanges(args.exchanges)
            rates.append(args.exchanges / (time.perf_counter() - t0))
    finally:
        err = fcu.close()
    stats_line = next((line for line in err.splitlines() if " stats " in line), "")
    print(f"fake fcu waits by {args.fcu_wait}; telemetry {'on' if args.telemetry else 'off'}; "
          f"{args.exchanges} exchanges x {args.repeat} (CPUs: {os.cpu_count()})")
    for r in rates:
        print(f"  {r:9.0f} exchanges/s  ({1e6 / r:6.1f} us each, {r * 0.002:6.1f}x real time at 500 Hz)")
    print(f"  best {max(rates):.0f} exchanges/s")
    print(stats_line[stats_line.index("stats "):] if stats_line else err[-2000:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
