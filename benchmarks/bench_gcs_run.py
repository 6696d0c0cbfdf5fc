"""Wall time of a whole `gcs run` (default: the full seed scenario, both variants, 60 s each), with the machine's load
beside it, and whether repeated runs give the same numbers (synchronous offboard makes a lockstep run a function of
vehicle time only).

    .venv/bin/python benchmarks/bench_gcs_run.py --repeat 2 --instance 40 [--burners 2] [--set KEY=VALUE ...]
    [--no-sync] [--jobs N]

Prints one JSON document: per run the wall time, the 1-minute load average before and after, and per variant its
real-time factor, the wall time the fcu spent waiting for its synchronous client (boot hold included), the headline
error and m̂; the CPU seconds each kind of process used (fcu and plant per variant, the recorder, the variants'
workers that run the offboard clients, `gcs run` itself; read from /proc every 0.3 s, so a process's last 0.3 s
may be missing); and "identical": whether every run's flight figures equal the first run's bit for bit. ``--burners N``
runs N CPU-burning processes alongside (a loaded machine on purpose).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEED = os.path.join(ROOT, "configs", "scenarios", "seed_lissajous.toml")
FIGURES = ("rms_position_error_last10s_m", "fcu_reference_rms_position_error_last10s_m", "max_position_error_m",
           "final_mass_estimate_kg", "final_inertia_estimate", "final_divergence", "min_eig_P_hat")


CPU_POLL_S = 0.3


def _role(pid: str) -> str | None:
    """What a process of this run is, from its command line: fcu / plant (":variant"), recorder, gcs-run, or
    worker (the variant's process that flies it: the offboard client); None for anything else."""
    try:
        with open(f"/proc/{pid}/cmdline") as fh:
            argv = fh.read().split("\0")
    except OSError:
        return None
    line = " ".join(argv)
    if "fcu.daemon.main" in line:
        role = "fcu"
    elif "plant.daemon.main" in line:
        role = "plant"
    elif "gcs_tools.cli record" in line:
        return "recorder"
    elif "gcs_tools.cli run" in line:
        return "gcs-run"
    elif "multiprocessing" in line:
        return "worker"
    else:
        return None
    return role + (":" + argv[argv.index("--variant") + 1] if "--variant" in argv else "")


def _sample_cpu(seen: dict, root: int) -> None:
    """Update ``seen[pid] = (role, utime + stime s)`` for every descendant of process ``root`` now alive
    (/proc/PID/stat; other processes on the machine, e.g. another test run's daemons, are not counted)."""
    hz = os.sysconf("SC_CLK_TCK")
    stats = {}
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    stats[pid] = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                pass
    for pid, f in stats.items():
        if pid == str(root):
            seen[pid] = ("gcs-run", (int(f[11]) + int(f[12])) / hz)
            continue
        up, hops = f[1], 0  # field 4: the parent's pid
        while up not in (str(root), "0", "1") and up in stats and hops < 16:
            up, hops = stats[up][1], hops + 1
        if up != str(root):
            continue
        role = seen[pid][0] if pid in seen else _role(pid)
        if role is not None:
            seen[pid] = (role, (int(f[11]) + int(f[12])) / hz)


def one_run(args, out) -> dict:
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", args.scenario, "--out", out, "--quiet"]
    if args.instance is not None:
        cmd += ["--instance", str(args.instance)]
    if args.jobs is not None:
        cmd += ["--jobs", str(args.jobs)]
    if args.no_sync:
        cmd.append("--no-sync")
    for s in args.overrides:
        cmd += ["--set", s]
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.burners)]
    try:
        load0 = os.getloadavg()[0]
        t0 = time.monotonic()
        with tempfile.TemporaryFile("w+") as so, tempfile.TemporaryFile("w+") as se:
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=so, stderr=se, text=True)
            cpu: dict[str, tuple[str, float]] = {}
            while proc.poll() is None:  # the CPU each descendant has used, read until it is gone
                _sample_cpu(cpu, proc.pid)
                time.sleep(CPU_POLL_S)
            so.seek(0), se.seek(0)
            r = subprocess.CompletedProcess(cmd, proc.returncode, so.read(), se.read())
        wall = time.monotonic() - t0
        load1 = os.getloadavg()[0]
    finally:
        for b in burners:
            b.kill()
            b.wait()
    by_role: dict[str, float] = {}
    for role, used in cpu.values():
        by_role[role] = round(by_role.get(role, 0.0) + used, 2)
    doc = {"wall_s": round(wall, 2), "exit": r.returncode, "load_before": load0, "load_after": load1,
           "burners": args.burners, "cpu_s": dict(sorted(by_role.items())),
           "cpu_s_total": round(sum(by_role.values()), 2)}
    try:
        with open(os.path.join(out, "summary.json")) as fh:
            summary = json.load(fh)
    except OSError:
        doc["stderr"] = r.stderr[-2000:]
        return doc
    doc["ok"] = summary.get("ok")
    doc["runs"] = {n: {"ok": v.get("ok"), "real_time_factor": v.get("real_time_factor"),
                       "variant_wall_s": round(v.get("wall_time_s", 0.0), 2),
                       "fcu_sync_wait_s": v.get("fcu_sync_wait_s"), "fcu_sync_waits": v.get("fcu_sync_waits"),
                       "rms_position_error_last10s_m": v.get("rms_position_error_last10s_m"),
                       "final_mass_estimate_kg": v.get("final_mass_estimate_kg")}
                   for n, v in summary["runs"].items()}
    doc["_figures"] = {n: {k: v.get(k) for k in FIGURES} for n, v in summary["runs"].items()}
    return doc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=SEED)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--instance", type=int, default=None)
    p.add_argument("--jobs", type=int, default=None)
    p.add_argument("--burners", type=int, default=0)
    p.add_argument("--no-sync", action="store_true")
    p.add_argument("--set", dest="overrides", action="append", default=[])
    args = p.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench-gcs-run-") as tmp:
        for k in range(args.repeat):
            runs.append(one_run(args, os.path.join(tmp, f"run{k}")))
    first = runs[0].get("_figures")
    identical = all(r.get("_figures") == first for r in runs) if first is not None else None
    for r in runs:
        r.pop("_figures", None)
    print(json.dumps({"scenario": os.path.relpath(args.scenario, ROOT), "overrides": args.overrides,
                      "identical": identical, "runs": runs}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
