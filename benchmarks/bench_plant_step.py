"""The plant daemon's cost per lockstep step, in one process, split by phase (issue 14): the real PlantServer (its
UDP endpoint, lockstep loop, physics and telemetry) answered by an in-process fake fcu that flies the seed trajectory
with the real controller (fcu.core), so the physics and the payload events are those of a flight.

The fake fcu answers each state synchronously, from inside the plant's own ``send_to`` (its time is taken out of
every figure), so the plant never waits: what is left is the plant's own work per step, without the cost of
sleeping and being woken (that is the wait policy's, see benchmarks/bench_lockstep.py for the whole daemon).

Run:  .venv/bin/python benchmarks/bench_plant_step.py --steps 20000 --instance 40 [--telemetry] [--set key=value]
Prints one JSON line: steps, whole-step cost (median / p99 / mean µs), its thread CPU per step (time.thread_time over
the whole run, the fake fcu's part taken out), the CPU per step of the process's other threads (with ``--telemetry``:
the publisher's drain thread and zenoh's; ~0 without), and per phase median / p99 / mean µs:

- ``wait``: readiness checks before a receive (``UdpEndpoint.wait_readable``: select(), clock reads and a MSG_PEEK;
  or ``UdpEndpoint.readable``: one select());
- ``receive``: reading the datagrams (``UdpEndpoint.recv_all`` / ``recv_one``: the recvfrom calls, the last one of
  ``recv_all`` failing with EAGAIN);
- ``decode``: handling them (``PlantServer._on_datagram``): decode, peer lock, the lockstep offer;
- ``physics``: ``Plant.step`` (the RK4 step, rotors, payload);
- ``encode``: the state to send (``measured_state`` and the ODOMETRY frame);
- ``send``: the ``sendto`` of the state (and, at 1 Hz wall, of the plant's HEARTBEAT);
- ``telemetry``: queueing the step's Zenoh samples (encoding included; ``--telemetry`` only: the plant's session
  is a client of a router opened in this process, with no subscriber);
- ``other``: the rest: the loop, the lockstep machine, housekeeping, the clock reads, and the phase timers.

``--no-phases`` times the whole step only (the phase timers themselves cost ~0.5 µs each, counted in ``other``).
Phases are timed with ``time.perf_counter_ns`` (a vDSO read, ~0.1 µs) rather than ``time.thread_time`` (a system
call, 1-6 µs on this VM, which would weigh on the small phases): in a loop that never blocks, wall time is CPU time
except when the thread is preempted, which the median ignores. The mean thread CPU per step is the cross-check.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SEED = os.path.join(ROOT, "configs", "scenarios", "seed_lissajous.toml")
PHASES = ("wait", "receive", "decode", "physics", "encode", "send", "telemetry", "other")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="lockstep steps to measure (after a 10 %% warm-up)")
    ap.add_argument("--instance", type=int, default=40)
    ap.add_argument("--set", action="append", default=[], help="extra config override")
    ap.add_argument("--telemetry", action="store_true", help="publish telemetry through a router in this process")
    ap.add_argument("--no-phases", action="store_true", help="time the whole step only (no phase timers)")
    args = ap.parse_args()

    import socket

    from fcu.core.controller import AdaptiveGeometricController
    from fcu.core.reference import reference_from_config
    from geoadapt import plant_link as pl
    from geoadapt.config import load_config
    from geoadapt.udp import UdpEndpoint
    from plant.core.plant import Plant
    from plant.daemon.server import PlantServer
    from plant.daemon.telemetry import make_telemetry

    inst = args.instance
    cfg0 = load_config(SEED, list(args.set), variant="adaptive")
    host = cfg0["link.host"]
    fcu_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fcu_sock.bind((host, 0))
    fcu_sock.setblocking(False)
    fcu_addr = fcu_sock.getsockname()
    cfg = load_config(SEED, [*args.set, f'plant.fcu_address="{fcu_addr[0]}:{fcu_addr[1]}"',
                             "plant.lockstep_timeout_s=5.0"], variant="adaptive")
    plant = Plant.from_config(cfg)
    plant.clamped = True  # as plant/daemon/main.py: held until the first armed command
    ctrl = AdaptiveGeometricController.from_config(cfg)
    ref = reference_from_config(cfg)
    dt = 1.0 / cfg["fcu.rate_hz"]
    plant_port = (host, cfg["link.plant_port_base"] + inst)
    ep = UdpEndpoint(host, plant_port[1], track_peers=False, rcvbuf=1 << 20)

    router = telemetry = None
    if args.telemetry:
        from geoadapt.telemetry.session import daemon_config, open_session
        router = open_session(daemon_config(inst, "fcu", cfg["link.zenoh_port_base"], host), timeout=20)
        telemetry = make_telemetry(True, inst, host, cfg["link.zenoh_port_base"])
        t_end = time.monotonic() + 20
        while not telemetry.ready and time.monotonic() < t_end:
            time.sleep(0.05)
        if not telemetry.ready:
            raise SystemExit("telemetry did not open")

    server = PlantServer(cfg, inst, ep, plant, fcu_addr=fcu_addr, telemetry=telemetry, log=lambda s: None)
    clock = time.perf_counter_ns
    cpu = time.thread_time
    now_ns = dict.fromkeys(PHASES, 0)
    excluded = [0, 0.0]  # fake fcu: wall ns, thread CPU s (this step / in total)
    excluded_cpu = [0.0]
    seq = [0]

    def fake_fcu(frame) -> None:
        """The fcu's side of one exchange: the state in, the controller, the answer out (outside every figure)."""
        w0 = clock()
        c0 = cpu()
        got = pl.decode_odometry(frame)
        if got is not None:
            t_usec, x, q, v, w = got[3], got[4], got[5], got[6], got[7]
            out = ctrl.step(x, v, q, w, ref.sample(t_usec * 1e-6), dt)
            seq[0] = (seq[0] + 1) & 0xFF
            fcu_sock.sendto(pl.encode_actuators(seq[0], 1, 1, t_usec, out.mix.commands, True, True), plant_port)
        excluded_cpu[0] += cpu() - c0
        excluded[0] += clock() - w0

    def timed(obj, attr, name, after=None):
        f = getattr(obj, attr)

        def wrapper(*a, **kw):
            t0 = clock()
            e0 = excluded[0]
            try:
                return f(*a, **kw)
            finally:
                now_ns[name] += clock() - t0 - (excluded[0] - e0)
                if after is not None:
                    after(*a)
        setattr(obj, attr, wrapper)

    timed(ep, "send_to", "send", after=lambda frame, addr: fake_fcu(frame))
    if not args.no_phases:
        for name, phase in (("wait_readable", "wait"), ("readable", "wait"), ("recv_all", "receive"),
                            ("recv_one", "receive")):
            if hasattr(ep, name):  # the names before and after issue 14's changes
                timed(ep, name, phase)
        timed(server, "_on_datagram", "decode")
        timed(plant, "step", "physics")
        timed(server, "_send_state", "encode")  # includes send: taken out below
        timed(server.telemetry, "publish_step", "telemetry")

    n_warm = args.steps // 10
    total = n_warm + args.steps
    per_step: dict[str, list[float]] = {k: [] for k in (*PHASES, "step")}
    state = {"k": 0, "t0": clock(), "x0": 0, "cpu0": 0.0, "xcpu0": 0.0}

    real_step = server._step

    def step_hook(*a):
        real_step(*a)
        k = state["k"] = state["k"] + 1
        t = clock()
        if k == n_warm:
            state["cpu0"], state["xcpu0"], state["pcpu0"] = cpu(), excluded_cpu[0], time.process_time()
        if k > n_warm:
            whole = t - state["t0"] - (excluded[0] - state["x0"])
            enc = now_ns["encode"] - now_ns["send"]
            phases = {**now_ns, "encode": enc}
            phases["other"] = whole - sum(v for n, v in phases.items() if n != "other")
            for name in PHASES:
                per_step[name].append(phases[name] / 1000)
            per_step["step"].append(whole / 1000)
        for name in now_ns:
            now_ns[name] = 0
        state["t0"], state["x0"] = clock(), excluded[0]

    server._step = step_hook
    t_wall = time.monotonic()
    try:
        server.run(lambda: state["k"] >= total)
        thread_cpu = cpu() - state["cpu0"]
        cpu_total = thread_cpu - (excluded_cpu[0] - state["xcpu0"])
        others_cpu = time.process_time() - state["pcpu0"] - thread_cpu  # the telemetry drain and zenoh threads
    finally:
        if telemetry is not None:
            telemetry.close()
        if router is not None:
            router.close()
        ep.close()
        fcu_sock.close()
    wall = time.monotonic() - t_wall
    st = server.stats()
    if st["stalls"] or st["internal_errors"] or st["rejects"] and any(st["rejects"].values()):
        raise SystemExit(f"the run was not clean: {st}")

    def summary(v):
        s = sorted(v)
        return {"median_us": round(statistics.median(s), 2), "p99_us": round(s[int(0.99 * len(s))], 2),
                "mean_us": round(statistics.fmean(s), 2)}

    err = max(abs(a - b) for a, b in zip(plant.state.position, ref.sample(server.t_usec * 1e-6).x))
    out = {"steps": len(per_step["step"]), "telemetry": bool(args.telemetry), "step": summary(per_step["step"]),
           "thread_cpu_us_per_step": round(cpu_total / len(per_step["step"]) * 1e6, 1),
           "other_threads_cpu_us_per_step": round(others_cpu / len(per_step["step"]) * 1e6, 1),
           "phases": {} if args.no_phases else {name: summary(per_step[name]) for name in PHASES},
           "telemetry_published": st["telemetry_published"], "wall_s": round(wall, 2),
           "final_position_error_m": round(err, 4), "load": os.getloadavg()[0]}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
