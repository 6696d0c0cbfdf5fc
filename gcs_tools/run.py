"""`gcs run SCENARIO --out DIR`: the main job in one command.

For every variant: start `plant` and `fcu` as child processes on a free instance number, wait until the
fcu's heartbeat arrives and its vehicle clock runs (the plant is locked to it), record the instance's Zenoh
telemetry to DIR/<variant>.mcap, fly the scenario's trajectory through the PX4 offboard client (arm in
OFFBOARD, stream, Hold at the end), stop everything, then compute the same per-run figures as
`gcs simulate` from the recording and write figures, DIR/summary.json and DIR/report.md.
A child that dies is reported by name with its exit code and last log lines; Ctrl-C stops everything.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from fcu.core.reference import reference_from_config
from geoadapt.config import ConfigError, load_scenario

from .flight import fly_trajectory
from .metrics import FlightLog, summarize
from .offboard_client import CommandError, OffboardClient, offboard_url
from .progress import Progress

UDP_BASES = ("link.plant_port_base", "link.offboard_port_base", "link.gcs_port_base",
             "link.offboard_local_port_base", "link.gcs_local_port_base")


class ChildDied(RuntimeError):
    pass


def _port_free(kind, port, host="127.0.0.1") -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def find_free_instance(cfg, start: int = 0) -> int:
    """Lowest instance N >= start whose every port is free (N <= 249: the system id 1 + N is a MAV_SYS_ID)."""
    for n in range(start, 250):
        if all(_port_free(socket.SOCK_DGRAM, cfg[k] + n) for k in UDP_BASES) and \
                _port_free(socket.SOCK_STREAM, cfg["link.zenoh_port_base"] + n):
            return n
    raise RuntimeError("no free instance number (all ports 0..249 taken)")


class Children:
    """The two daemons of one variant; logs go to DIR/logs/<variant>-<name>.log."""

    def __init__(self, scenario_path, variant, instance, overrides, log_dir):
        self.procs, self.logs = {}, {}
        os.makedirs(log_dir, exist_ok=True)
        for name in ("plant", "fcu"):
            cmd = [sys.executable, "-m", f"{name}.daemon.main", "--config", scenario_path, "--variant", variant,
                   "--instance", str(instance)]
            for o in overrides:
                cmd += ["--set", o]
            path = os.path.join(log_dir, f"{variant}-{name}.log")
            self.logs[name] = path
            with open(path, "w") as fh:
                self.procs[name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                                    env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                                    start_new_session=True)  # Ctrl-C is ours to forward

    def check(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise ChildDied(f"{name} exited with code {p.returncode}:\n{self.tail(name)}")

    def tail(self, name, n=8) -> str:
        try:
            with open(self.logs[name]) as fh:
                return "".join(fh.readlines()[-n:])
        except OSError:
            return ""

    def stop(self, timeout=5.0) -> dict:
        codes = {}
        for name in ("fcu", "plant"):
            p = self.procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
            codes[name] = p.returncode
        return codes

    def plant_stats(self) -> dict:
        try:
            with open(self.logs["plant"]) as fh:
                lines = [ln for ln in fh if " stats {" in ln]
            return json.loads(lines[-1].split(" stats ", 1)[1]) if lines else {}
        except (OSError, ValueError):
            return {}


def flight_log_from_recording(path, instance, t0, duration) -> FlightLog:
    """The same FlightLog `gcs simulate` keeps, from a recording; time = trajectory time (vehicle t - t0)."""
    from .mcap_io import load_topics
    from .plot import zero_order_hold

    d = load_topics(path, instance)
    truth, ref, est, err, inert = d["plant/truth"], d["fcu/reference"], d["fcu/estimate"], d["fcu/errors"], \
        d["plant/inertia"]
    t_ref = ref["_t"] - t0
    keep = (t_ref >= 0) & (t_ref <= duration + 1e-9)
    t = t_ref[keep]
    x = np.column_stack([np.interp(ref["_t"][keep], truth["_t"], truth["position"][:, i]) for i in range(3)])
    xd = ref["position"][keep]
    eR = np.column_stack([np.interp(ref["_t"][keep], err["_t"], err["e_r"][:, i]) for i in range(3)])
    m_hat = np.interp(ref["_t"][keep], est["_t"], est["m_hat"])
    J_hat = np.column_stack([np.interp(ref["_t"][keep], est["_t"], est["j_hat"][:, i]) for i in range(6)])
    eig = np.interp(ref["_t"][keep], est["_t"], est["p_hat_eigenvalues"][:, 0])
    m_true = zero_order_hold(ref["_t"][keep], inert["_t"], inert["mass"])
    J_true = zero_order_hold(ref["_t"][keep], inert["_t"], inert["j"])
    # before the plant's first inertia sample the truth is the first sample (it only changes at payload events)
    m_true = np.where(np.isnan(m_true), inert["mass"][0], m_true)
    J_true = np.where(np.isnan(J_true), inert["j"][0], J_true)
    timing = d.get("fcu/timing", {})
    return FlightLog(t, x, xd, eR, m_hat, J_hat, m_true, J_true, eig,
                     extra={"period_s": timing.get("period_s"), "dropped": timing.get("telemetry_dropped")})


def run_variant(scenario, name, cfg, out_dir, overrides, instance, quiet=False) -> dict:
    from .record import record_to_mcap
    from geoadapt.telemetry.session import tool_config

    mcap_path = os.path.join(out_dir, f"{name}.mcap")
    duration = cfg["scenario.duration_s"]
    kids = Children(scenario.path, name, instance, overrides, os.path.join(out_dir, "logs"))
    stop_rec = threading.Event()
    rec_result = {}

    def record():
        rec_result["stats"] = record_to_mcap(tool_config(instance, cfg["link.zenoh_port_base"]), mcap_path, stop_rec,
                                             instance=instance, connect_timeout=30)

    rec = threading.Thread(target=record, name="recorder", daemon=True)
    client = None
    wall0 = time.monotonic()
    try:
        rec.start()
        client = OffboardClient(offboard_url(instance))
        end = time.monotonic() + 30
        while client.target_system is None or client.vehicle_ms == 0:  # fcu up and the plant feeding it
            kids.check()
            if time.monotonic() > end:
                raise TimeoutError("the vehicle did not come up within 30 s")
            client.pump(0.05)
        prog = None if quiet else Progress(f"{scenario.name}/{name}", duration)

        def progress(t):
            kids.check()
            if prog is not None:
                prog.update(t)

        try:
            flight = fly_trajectory(client, reference_from_config(cfg), duration, progress=progress)
        except (TimeoutError, CommandError):
            kids.check()  # a child that died explains a stopped clock or a lost command better
            raise
        client.pump(0.3)  # let the last telemetry arrive
        if prog is not None:
            prog.done()
    finally:
        if client is not None:
            client.close()
        stop_rec.set()
        rec.join(10)
        codes = kids.stop()
    wall = time.monotonic() - wall0
    if any(c != 0 for c in codes.values()):
        bad = [k for k, c in codes.items() if c != 0]
        raise ChildDied(f"{bad[0]} exited with code {codes[bad[0]]} at shutdown:\n{kids.tail(bad[0])}")
    log = flight_log_from_recording(mcap_path, instance, flight["t0_vehicle_s"], duration)
    run = summarize(log)
    pstats = kids.plant_stats()
    dropped = log.extra.get("dropped")
    run.update({
        "sim_time_s": float(log.t[-1]) if len(log.t) else 0.0, "wall_time_s": wall,
        "steps": int(pstats.get("steps", 0)), "lockstep_stalls": int(pstats.get("stalls", 0)),
        "dropped_telemetry": int(dropped[-1]) if dropped is not None and len(dropped) else 0,
        "real_time_factor": float(pstats.get("mean_real_time_factor", float("nan"))),
        "adaptation_enabled": cfg["fcu.adaptation.enabled"], "recording": mcap_path,
        "recorded_samples": sum(rec_result.get("stats").counts.values()) if rec_result.get("stats") else 0,
        "client_rms_position_error_last10s_m": flight["rms_position_error_last10s_m"],
    })
    return run, log


class PortTaken(RuntimeError):
    pass


def check_instance_ports(cfg, n) -> None:
    for k in UDP_BASES:
        if not _port_free(socket.SOCK_DGRAM, cfg[k] + n):
            raise PortTaken(f"instance {n}: UDP port 127.0.0.1:{cfg[k] + n} ({k} + {n}) is already in use")
    if not _port_free(socket.SOCK_STREAM, cfg["link.zenoh_port_base"] + n):
        raise PortTaken(f"instance {n}: TCP port 127.0.0.1:{cfg['link.zenoh_port_base'] + n} (zenoh) is already in use")


def run_scenario_daemons(path, out_dir, overrides=(), speed=None, quiet=False, instance=None) -> dict:
    overrides = list(overrides)
    if speed is not None:
        overrides.append(f"plant.speed_factor={speed}")
    scenario = load_scenario(path, overrides)
    os.makedirs(out_dir, exist_ok=True)
    result = {"scenario": scenario.name, "runs": {}}
    logs = {}
    for name, cfg in scenario.variants.items():
        if instance is None:
            n = find_free_instance(cfg)
        else:
            check_instance_ports(cfg, instance)
            n = instance
        run, log = run_variant(scenario, name, cfg, out_dir, overrides, n, quiet)
        result["runs"][name] = run
        logs[name] = log
    from .report import write_report
    result["figures"] = write_report(result, logs, out_dir)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(result, fh, indent=2)
    return result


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
                   help="use this instance number (fail if its ports are taken); default: the first free one")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        result = run_scenario_daemons(args.scenario, args.out, args.overrides, args.speed, args.quiet, args.instance)
    except ConfigError as e:
        print(f"gcs run: config error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"gcs run: {e}", file=sys.stderr)
        return 2
    except PortTaken as e:
        print(f"gcs run: {e}", file=sys.stderr)
        return 2
    except ChildDied as e:
        print(f"gcs run: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("gcs run: interrupted, daemons stopped", file=sys.stderr)
        return 130
    except (CommandError, TimeoutError) as e:
        print(f"gcs run: flight failed: {e}", file=sys.stderr)
        return 1
    for name, r in result["runs"].items():
        print(f"{name}: rms error last 10 s {r['rms_position_error_last10s_m'] * 1000:.1f} mm, "
              f"m_hat {r['final_mass_estimate_kg']:.4f} kg, {r['real_time_factor']:.1f}x real time")
    print(f"report: {os.path.join(args.out, 'report.md')}")
    return 0
