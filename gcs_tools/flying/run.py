"""`gcs run SCENARIO --out DIR`: the main job in one command.

For every variant, in its own worker process: start `plant` and `fcu` as child processes on a free instance
number (one per variant), record the instance's Zenoh telemetry to DIR/<variant>.mcap, fly the scenario's
trajectory through the offboard client (arm in OFFBOARD, stream, Hold at the end), stop everything, then compute
the same per-run figures as `gcs simulate` from the recording and write figures, DIR/summary.json and
DIR/report.md.

Synchronous offboard (`fcu.offboard.synchronous`, docs/protocol.md) is on by default in lockstep: the fcu waits
for the client's setpoints instead of timing them out, so each run is a function of vehicle time only and the
variants may fly concurrently (one per core by default) without changing their results. `--no-sync` flies
PX4's way; then, and free-running, concurrency could change the results, so the variants fly one at a time
unless --jobs says otherwise.

A flight is judged while it flies (gcs_tools/flying/flight_watch.py) and once more from its recording
(`recorded_failure`): a failsafe, a mode change or disarm the flight did not command, a refused setpoint, a
stalled clock or a gap in the setpoint stream stops it and makes it *failed*: ``"ok": false`` and a
``"failure"`` (what, vehicle time, STATUSTEXT) in summary.json, the failure at the top of report.md, one line on
the terminal and exit code 3. The headline error (``rms_position_error_last10s_m``) is the plant's true position
(plant/truth) against the scenario's commanded trajectory at trajectory time, as `gcs simulate` computes it;
the error against the fcu's own reference is kept beside it (``fcu_reference_*``).
A child that dies is reported by name with its exit code and last log lines; Ctrl-C stops everything.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time


from fcu.core.reference import reference_from_config
from geoadapt.config import load_scenario
from geoadapt.startup import validate_links

from gcs_tools.analysis.metrics import summarize
from gcs_tools.errors import EXIT_FLIGHT, EXIT_OK, UsageError
from gcs_tools.progress import MultiProgress, Progress
from gcs_tools.telemetry.flight_log import flight_log_from_recording

from .children import (ChildDied, Children, PortTaken, check_instance_ports, find_free_instance, finish_recorder,
                       launch_recorder, stop_recorder, wait_recorder)
from .flight import fly_trajectory, vehicle_param
from .flight_watch import FlightFailure, FlightWatch, describe, recorded_failure
from .offboard_client import OffboardClient, offboard_url


# what the summary and the figures are computed from (flight_log_from_recording, recorded_failure)
RECORDED_KEYS = ("plant/truth", "fcu/reference", "fcu/estimate", "fcu/errors", "fcu/status")


def run_variant(scenario, name, cfg, out_dir, overrides, instance, quiet=False, progress=None) -> dict:
    """Fly one variant on `instance`; returns (summary fields, FlightLog or None). ``progress(t)``: called with
    the trajectory time while flying (default: a Progress display unless quiet). A flight that did not fly the
    scenario returns ``ok`` False and its ``failure`` (module docstring) with whatever the recording holds; a
    daemon or the recorder dying raises ChildDied."""
    from gcs_tools.telemetry.mcap_io import load_topics
    from gcs_tools.telemetry.mcap_io import summary as mcap_summary

    mcap_path = os.path.join(out_dir, f"{name}.mcap")
    duration = cfg["scenario.duration_s"]
    ref = reference_from_config(cfg)
    log_dir = os.path.join(out_dir, "logs")
    os.makedirs(log_dir, exist_ok=True)
    rec_log = os.path.join(log_dir, f"{name}-record.log")
    wall0 = time.monotonic()
    rec = launch_recorder(mcap_path, instance, cfg["link.zenoh_port_base"], rec_log)
    client = watch = None
    clean = False
    failure = flight = None
    try:
        kids = Children(scenario.path, name, instance, overrides, log_dir)
    except BaseException:
        stop_recorder(rec, timeout=3.0)
        raise
    try:
        wait_recorder(rec, rec_log, check=kids.check)
        client = OffboardClient(offboard_url(instance))
        end = time.monotonic() + 30
        while client.target_system is None:  # the fcu is up
            kids.check()
            if time.monotonic() > end:
                raise TimeoutError("the vehicle did not come up within 30 s")
            client.pump(0.05)
        # A synchronous fcu holds vehicle time at 0 until we stream; otherwise wait for the plant to feed it.
        while vehicle_param(client, "GA_OFB_SYNC") != 1 and client.vehicle_ms == 0:
            kids.check()
            if time.monotonic() > end:
                raise TimeoutError("the vehicle clock did not start within 30 s")
            client.pump(0.05)
        prog = None if quiet or progress is not None else Progress(f"{scenario.name}/{name}", duration)

        def on_progress(t):
            kids.check()
            if prog is not None:
                prog.update(t)
            if progress is not None:
                progress(t)

        watch = FlightWatch(client)
        try:
            flight = fly_trajectory(client, ref, duration, progress=on_progress, on_idle=kids.check, watch=watch,
                                    synchronous=synchronous_lockstep(cfg))
        except FlightFailure as e:
            kids.check()  # a child that died explains a stopped clock or a lost link better
            failure = e.failure
        if prog is not None:
            prog.done("FAILED" if failure else "")
        clean = True
    finally:
        if client is not None:
            client.close()
        # A flight that ended as commanded is recorded to its last vehicle time, however late its telemetry
        # comes; after a crash the recording is lost anyway: do not wait long for a recorder that never connected.
        if clean and failure is None and flight is not None:
            rec_code = finish_recorder(rec, flight["t0_vehicle_s"] + duration, RECORDED_KEYS)
        else:
            rec_code = stop_recorder(rec, timeout=20.0 if clean else 3.0)
        codes = kids.stop()
    wall = time.monotonic() - wall0
    if rec_code != 0:
        raise ChildDied(f"recorder exited with code {rec_code}")
    if any(c != 0 for c in codes.values()):
        bad = [k for k, c in codes.items() if c != 0]
        raise ChildDied(f"{bad[0]} exited with code {codes[bad[0]]} at shutdown:\n{kids.tail(bad[0])}")
    t0 = flight["t0_vehicle_s"] if flight is not None else watch.t0
    data = load_topics(mcap_path, instance)
    if failure is None:  # the live watch saw nothing: the recording must agree
        failure = recorded_failure(data.get("fcu/status"), t0, t0 + duration)
    elif t0 is not None:  # what the recording shows, with its exact vehicle time
        seen = recorded_failure(data.get("fcu/status"), t0, t0 + duration)
        if seen is not None:
            failure["recorded"] = seen
            if seen["vehicle_time_s"] <= failure["vehicle_time_s"] + 0.05:  # the same event, timed exactly
                failure["detected_at_vehicle_time_s"] = failure["vehicle_time_s"]
                failure["vehicle_time_s"] = seen["vehicle_time_s"]
                failure["trajectory_time_s"] = seen["trajectory_time_s"]
    pstats = kids.plant_stats()
    run = {"ok": failure is None}
    if failure is not None:
        run["failure"] = failure
    log = None
    if t0 is not None and "plant/truth" in data and "fcu/reference" in data:
        log = flight_log_from_recording(mcap_path, instance, t0, duration, ref, data=data,
                                        lockstep=cfg["fcu.lockstep"] and cfg["plant.lockstep"])
    if log is not None and len(log.t):
        run.update(summarize(log))
    dropped = log.extra.get("dropped") if log is not None else None
    run.update({
        "sim_time_s": float(log.t[-1]) if log is not None and len(log.t) else 0.0, "wall_time_s": wall,
        "steps": int(pstats.get("steps", 0)), "lockstep_stalls": int(pstats.get("stalls", 0)),
        "dropped_telemetry": int(dropped[-1]) if dropped is not None and len(dropped) else 0,
        "real_time_factor": float(pstats.get("mean_real_time_factor", float("nan"))),
        "adaptation_enabled": cfg["fcu.adaptation.enabled"], "recording": mcap_path,
        "recorded_samples": sum(ch["messages"] for ch in mcap_summary(mcap_path).values()),
        "synchronous_offboard": watch.synchronous if watch is not None else None,
        "truth_samples_missing": log.extra["truth_samples_missing"] if log is not None else None,
        "recorded_until_s": log.extra["recorded_until_s"] if log is not None else None, "duration_s": duration,
        "t0_vehicle_s": t0,
    })
    fstats = kids.fcu_exit_stats()
    if "sync_waits" in fstats:  # how often, and how long, the fcu waited for the client (wall clock)
        run["fcu_sync_waits"], run["fcu_sync_wait_s"] = fstats["sync_waits"], fstats.get("sync_wait_s")
        run["fcu_sync_lapses"] = fstats.get("sync_lapses")
    if flight is not None:
        run["client_rms_position_error_last10s_m"] = flight["rms_position_error_last10s_m"]
        run["stream_start_vehicle_time_s"] = flight.get("stream_start_vehicle_time_s")
    return run, log if log is not None and len(log.t) else None


def spin_overrides(jobs: int, cpus: int | None = None) -> list:
    """Busy-polling a socket (fcu.spin_s, plant.spin_s) only pays when a core is free for it. Each variant keeps
    three processes busy (plant, fcu, and this process's recorder and client); when they outnumber the cores
    the spinning daemon takes CPU from the one doing the work: measured on 2 cores, one variant ran 3.1x real
    time spinning and 4.3-5.2x without (docs/benchmarks.md). User --set values come later and win."""
    cpus = cpus or os.cpu_count() or 1
    return ["fcu.spin_s=0", "plant.spin_s=0"] if 3 * jobs > cpus else []


def _raise_exit(signum, frame):
    raise SystemExit(128 + signum)


def _variant_worker(conn, path, name, overrides, out_dir, instance) -> None:
    """One variant in its own process (so variants fly concurrently without sharing a GIL): fly, summarise,
    draw its figures; report progress and the result through `conn` (one end of a pipe)."""
    signal.signal(signal.SIGTERM, _raise_exit)  # terminate() → the finally blocks stop the daemons
    try:
        from gcs_tools.telemetry.plot import plot_mcap

        scenario = load_scenario(path, overrides)
        cfg = scenario.variants[name]
        last = [0.0]

        def progress(t):
            now = time.monotonic()
            if now - last[0] >= 0.2:
                last[0] = now
                conn.send(("progress", name, t))

        run, log = run_variant(scenario, name, cfg, out_dir, overrides, instance, quiet=True, progress=progress)
        figures = [os.path.relpath(str(p), out_dir)
                   for p in plot_mcap(run["recording"], os.path.join(out_dir, name), log=lambda *_: None)]
        conn.send(("result", name, run, log, figures))
    except KeyboardInterrupt:
        conn.send(("error", name, "KeyboardInterrupt", "interrupted"))
    except BaseException as e:  # noqa: BLE001 - reported to the parent, which exits with the right code
        conn.send(("error", name, type(e).__name__, str(e)))


class FlightFailed(RuntimeError):
    """A command was refused or timed out in a worker (its CommandError, as text)."""


ERRORS = {"ChildDied": ChildDied, "PortTaken": PortTaken, "CommandError": FlightFailed, "TimeoutError": TimeoutError,
          "KeyboardInterrupt": KeyboardInterrupt}

SYNC_OVERRIDES = ["fcu.offboard.synchronous=true",
                  # the fcu holds vehicle time at 0 until our client streams; a run starts several processes on
                  # a loaded machine, so give it time (the run stops the daemons itself if the client is gone)
                  "fcu.offboard.sync_start_timeout_s=120"]


def synchronous_lockstep(cfg) -> bool:
    """Does this variant fly in lockstep with synchronous offboard (results independent of the machine's load)?"""
    return bool(cfg["fcu.lockstep"] and cfg["plant.lockstep"] and cfg["fcu.offboard.synchronous"])


def _instances(scenario, instance) -> dict:
    """An instance number per variant: `instance`, `instance`+1, ... (each must be free), or the free ones."""
    out, nxt = {}, 0
    for k, (name, cfg) in enumerate(scenario.variants.items()):
        if instance is None:
            nxt = find_free_instance(cfg, nxt)
            out[name] = nxt
            nxt += 1
        else:
            validate_links(cfg, instance + k)
            check_instance_ports(cfg, instance + k)
            out[name] = instance + k
    return out


def run_scenario_daemons(path, out_dir, overrides=(), speed=None, quiet=False, instance=None, jobs=None,
                         synchronous=True) -> dict:
    """Every variant of the scenario, each on its own instance and in its own worker process, up to `jobs` at a
    time (default: one per core when every variant flies synchronous lockstep, else one at a time: module
    docstring); then the comparison figures, summary.json and report.md. ``synchronous``: pass
    fcu.offboard.synchronous = true to the daemons (user overrides still win)."""
    import multiprocessing as mp
    from multiprocessing import connection as mp_connection

    overrides = (list(SYNC_OVERRIDES) if synchronous else []) + list(overrides)
    if speed is not None:
        overrides.append(f"plant.speed_factor={speed}")
    scenario = load_scenario(path, overrides)
    names = list(scenario.variants)
    independent = all(synchronous_lockstep(c) for c in scenario.variants.values())
    jobs = max(1, min(len(names), jobs or (os.cpu_count() or 1 if independent else 1)))
    overrides = spin_overrides(jobs) + overrides
    os.makedirs(out_dir, exist_ok=True)
    instances = _instances(scenario, instance)
    result = {"scenario": scenario.name, "runs": {}}
    logs, figures = {}, {}
    ctx = mp.get_context("spawn")
    prog = None if quiet else MultiProgress(scenario.name, {n: scenario.variants[n]["scenario.duration_s"]
                                                            for n in names})
    pending, running, conns, started = list(names), {}, {}, {}
    failure = None
    try:
        while pending or running:
            while pending and len(running) < jobs and failure is None:
                name = pending.pop(0)
                rx, tx = ctx.Pipe(duplex=False)  # a pipe per worker: nothing shared to leak when one is stopped
                p = ctx.Process(target=_variant_worker, name=f"gcs-run-{name}",
                                args=(tx, scenario.path, name, overrides, out_dir, instances[name]))
                p.start()
                tx.close()
                running[name], conns[name], started[name] = p, rx, time.monotonic()
            if not running:
                break
            ready = mp_connection.wait(list(conns.values()), timeout=0.5)
            for name in [n for n, c in conns.items() if c in ready]:
                try:
                    msg = conns[name].recv()
                except EOFError:  # the worker is gone without a result
                    conns.pop(name).close()
                    p = running.pop(name)
                    p.join(10)
                    failure = failure or ChildDied(f"worker for {name} exited with code {p.exitcode}")
                    continue
                kind = msg[0]
                if kind == "progress":
                    if prog is not None:
                        prog.update(name, msg[2])
                    continue
                conns.pop(name).close()
                running.pop(name).join(10)
                if kind == "result":
                    result["runs"][name], logs[name], figures[name] = msg[2], msg[3], msg[4]
                    if prog is not None:
                        prog.done(name, time.monotonic() - started[name])
                else:
                    failure = failure or ERRORS.get(msg[2], RuntimeError)(msg[3])
                    for p in running.values():  # one failed: stop the others (their finally blocks stop the daemons)
                        p.terminate()
                    pending.clear()
    except KeyboardInterrupt:
        for p in running.values():
            if p.is_alive():
                os.kill(p.pid, signal.SIGINT)
        for p in running.values():
            p.join(15)
            if p.is_alive():
                p.terminate()
                p.join(10)
        raise
    if failure is not None:
        _write_crash_summary(out_dir, result, failure)
        raise failure
    result["runs"] = {n: result["runs"][n] for n in names}  # scenario order
    failed = [(n, r["failure"]) for n, r in result["runs"].items() if not r.get("ok", True)]
    result = {"scenario": result["scenario"], "ok": not failed,
              **({"failure": dict(failed[0][1], variant=failed[0][0])} if failed else {}),
              "concurrent_jobs": jobs, "results_independent_of_load": independent, "runs": result["runs"]}
    from gcs_tools.telemetry.report import write_report
    result["figures"] = write_report(result, {n: logs[n] for n in names if logs[n] is not None}, out_dir, figures)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(result, fh, indent=2)
    return result


def _write_crash_summary(out_dir, result, error) -> None:
    """A run that could not finish (a daemon died, a port was taken, Ctrl-C) still leaves a summary.json that
    says so: nothing in it may be mistaken for a result."""
    if isinstance(error, (PortTaken, KeyboardInterrupt)):
        return
    doc = {"scenario": result["scenario"], "ok": False,
           "failure": {"what": f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}",
                       "vehicle_time_s": None, "trajectory_time_s": None, "statustext": None},
           "runs": result["runs"]}
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(doc, fh, indent=2)


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="start the daemons, fly every variant, record, and write a report with figures",
        description="Start plant and fcu as child processes on a free instance for each variant of SCENARIO, fly "
                    "it through the PX4 offboard client, record the Zenoh telemetry to DIR/<variant>.mcap, and "
                    "write DIR/summary.json, figures and DIR/report.md. Example: gcs run "
                    "configs/scenarios/seed_lissajous.toml --out results/seed",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key in every variant (TOML value), repeatable")
    p.add_argument("--speed", type=float, default=None,
                   help="plant speed factor (1 = real time, 0 = as fast as possible); default: the scenario's")
    p.add_argument("--instance", type=int, default=None,
                   help="instance number of the first variant, N+1 for the next, ... (fail if a port is taken); "
                        "default: the first free ones")
    p.add_argument("--jobs", type=int, default=None,
                   help="variants flown at the same time, each in its own process (default: one per CPU core with "
                        "synchronous offboard in lockstep, where that cannot change the results; else 1)")
    p.add_argument("--no-sync", dest="synchronous", action="store_false",
                   help="fly PX4's way (fcu.offboard.synchronous = false): setpoints apply when they arrive and "
                        "COM_OF_LOSS_T runs on the vehicle clock, so a loaded machine can fail the flight")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args) -> int:
    """Bad input raises (ConfigError, StartupError, PortTaken, FileNotFoundError: exit 2), so does a daemon that
    died (ChildDied) or a vehicle that never came up (FlightFailed, CommandError, TimeoutError: exit 3);
    gcs_tools/cli.py maps them. A flight that did not fly the scenario is in the result: exit 3 too."""
    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs must be >= 1")
    result = run_scenario_daemons(args.scenario, args.out, args.overrides, args.speed, args.quiet, args.instance,
                                  args.jobs, synchronous=args.synchronous)
    from gcs_tools.telemetry.report import incomplete_text

    for name, r in result["runs"].items():
        if not r.get("ok", True):
            print(f"gcs run: {name} FAILED: {describe(r['failure'])}", file=sys.stderr)
            continue
        print(f"{name}: rms error vs commanded trajectory, last 10 s {r['rms_position_error_last10s_m'] * 1000:.3g} mm"
              f", m_hat {r['final_mass_estimate_kg']:.4f} kg, {r['real_time_factor']:.1f}x real time")
        if (text := incomplete_text(name, r)) is not None:
            print(f"gcs run: warning: {text}", file=sys.stderr)
    print(f"report: {os.path.join(args.out, 'report.md')}")
    return EXIT_OK if result["ok"] else EXIT_FLIGHT
