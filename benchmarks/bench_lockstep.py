"""Two-process lockstep throughput (and a free-running real-time flight) over MAVLink/UDP.

Starts the real `plant` and `fcu` daemons, flies the seed trajectory through the offboard client and reports the
plant's real-time factor (simulated seconds per wall second), the fcu's per-step compute time, and the CPU time each
process used during the flight (fcu, plant, and this process: the offboard client), in total and per control step,
which says where a lockstep step's wall time goes.

Run:  .venv/bin/python benchmarks/bench_lockstep.py --duration 30            # lockstep, as fast as possible
      .venv/bin/python benchmarks/bench_lockstep.py --free-running --duration 20   # real time, period statistics
      add --no-telemetry to run both daemons without Zenoh
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from daemons import SEED, Daemons  # noqa: E402


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far, all its threads (/proc/PID/stat fields 14, 15)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="flight time, vehicle seconds")
    ap.add_argument("--free-running", action="store_true", help="free-running fcu and plant at real time")
    ap.add_argument("--no-telemetry", action="store_true")
    ap.add_argument("--set", action="append", default=[], help="extra config override for both daemons")
    ap.add_argument("--subscribe", action="store_true",
                    help="subscribe to every key of the pair (geoadapt/N/**, as `gcs run`'s recorder does) from a "
                         "`gcs record` process writing to /dev/null, so that every topic is published")
    args = ap.parse_args()
    from fcu.core.reference import reference_from_config
    from gcs_tools.flying.flight import fly_trajectory
    from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
    from geoadapt.config import load_config

    overrides = list(args.set)
    if args.free_running:
        overrides += ["plant.lockstep=false", "fcu.lockstep=false"]
    extra = ["--no-telemetry"] if args.no_telemetry else []
    cfg = load_config(SEED, overrides, variant="adaptive")
    periods = []
    with Daemons(variant="adaptive", overrides=overrides, fcu_args=extra, plant_args=extra) as d:
        sub = None
        if args.free_running and not args.no_telemetry:
            from geoadapt.telemetry.publisher import TelemetrySubscriber
            from geoadapt.telemetry.session import open_session, tool_config
            session = open_session(tool_config(d.instance), timeout=20)
            sub = TelemetrySubscriber(session, f"geoadapt/{d.instance}/fcu/timing")
        rec = None
        if args.subscribe:
            import subprocess
            rec = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "record", "/dev/null", "--instance",
                                    str(d.instance), "--compression", "none"], cwd=ROOT,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        c = OffboardClient(offboard_url(d.instance))
        c.wait_vehicle(20)
        c.wait_vehicle_time(1.0)
        pids = {"fcu": d.procs["fcu"].pid, "plant": d.procs["plant"].pid}
        cpu0 = {k: _cpu_s(pid) for k, pid in pids.items()}
        client0 = time.process_time()
        wall0 = time.monotonic()
        summary = fly_trajectory(c, reference_from_config(cfg), args.duration)
        wall = time.monotonic() - wall0
        cpu = {k: round(_cpu_s(pid) - cpu0[k], 2) for k, pid in pids.items()}
        cpu["client"] = round(time.process_time() - client0, 2)
        c.close()
        if rec is not None:
            rec.terminate()
            rec.wait(20)
        if sub is not None:
            from geoadapt.telemetry.types import TOPIC_TYPES
            dec = TOPIC_TYPES["fcu/timing"].decode
            for _k, payload, _t in sub.drain():
                m = dec(payload)
                periods.append((m["period_s"], m["compute_s"], m["overruns"]))
            sub.close()
            session.close()
        d.stop()
        fcu_log, plant_log = d.log("fcu"), d.log("plant")
    line = [ln for ln in fcu_log.splitlines() if "exiting" in ln][-1]
    stats = json.loads([ln for ln in plant_log.splitlines() if " stats {" in ln][-1].split(" stats ", 1)[1])
    out = {"mode": "free-running" if args.free_running else "lockstep", "telemetry": not args.no_telemetry,
           "flight_vehicle_s": args.duration, "flight_wall_s": round(wall, 2),
           "real_time_factor_flight": round(args.duration / wall, 2),
           "plant_mean_real_time_factor": stats.get("mean_real_time_factor"), "stalls": stats.get("stalls"),
           "cpu_s": cpu, "cpu_us_per_step": {k: round(v / (args.duration * cfg["fcu.rate_hz"]) * 1e6, 1)
                                                for k, v in cpu.items()},
           "fcu": line.split("exiting: ", 1)[1], "m_hat": summary["final_mass_estimate_kg"],
           "rms_error_last10s_m": summary["rms_position_error_last10s_m"]}
    if periods:
        import numpy as np
        p = np.array([x[0] for x in periods]) * 1e6
        cpt = np.array([x[1] for x in periods]) * 1e6
        out["period_us"] = {"p50": float(np.median(p)), "p99": float(np.percentile(p, 99)), "max": float(p.max()),
                            "mean_hz": float(1e6 / p.mean())}
        out["compute_us"] = {"p50": float(np.median(cpt)), "p99": float(np.percentile(cpt, 99))}
        out["overruns"] = int(periods[-1][2])
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
