"""`gcs simulate`: close the loop in one process (no network) for every variant of a scenario.

Fixed-rate control at `fcu.rate_hz`: at each tick the controller reads the (optionally noisy) plant state,
and its motor commands are held over the tick while the plant integrates (zero-order hold), exactly what
the two daemons do in lockstep. Frames: NED/FRD, SI, quaternions w-x-y-z.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from fcu.core.controller import AdaptiveGeometricController
from fcu.core.inertia import J_bar
from fcu.core.reference import reference_from_config
from geoadapt.config import ConfigError, load_scenario
from plant.core.plant import Plant

from .metrics import FlightLog, summarize
from .progress import Progress

LOG_RATE_HZ = 100.0  # samples kept for figures and summaries; the loop itself runs at fcu.rate_hz


def _min_eig(law) -> float:
    return float(min(law.m_hat, np.linalg.eigvalsh(np.array(law.Sigma_hat))[0]))


def simulate_variant(cfg, progress: Progress | None = None) -> tuple[FlightLog, dict]:
    """Run one variant; returns the flight log and its run statistics (sim/wall time, steps)."""
    plant = Plant.from_config(cfg)
    plant.release()  # in process there is no arming: the run starts at t = 0
    ctrl = AdaptiveGeometricController.from_config(cfg)
    ref = reference_from_config(cfg)
    rate = cfg["fcu.rate_hz"]
    dt = 1.0 / rate
    steps = int(round(cfg["scenario.duration_s"] * rate))
    every = max(1, int(round(rate / LOG_RATE_HZ)))
    n_log = steps // every + 1
    t_log = np.empty(n_log)
    x_log, xd_log, eR_log = np.empty((n_log, 3)), np.empty((n_log, 3)), np.empty((n_log, 3))
    m_log, J_log = np.empty(n_log), np.empty((n_log, 6))
    mt_log, Jt_log, eig_log = np.empty(n_log), np.empty((n_log, 6)), np.empty(n_log)
    sat = 0
    law = ctrl.law
    k_log = 0
    wall0 = time.perf_counter()
    step = ctrl.step
    sample = ref.sample
    measure = plant.measured_state
    pstep = plant.step
    for k in range(steps + 1):
        t = k * dt
        s = measure()
        r = sample(t)
        if k % every == 0:
            truth = plant.state
            t_log[k_log] = t
            x_log[k_log] = truth.position
            xd_log[k_log] = r.x
            m_log[k_log] = law.m_hat
            J_log[k_log] = J_bar(law.J_hat)
            mt_log[k_log] = plant.mass
            Jt_log[k_log] = J_bar(plant.inertia)
            eig_log[k_log] = _min_eig(law)
        if k == steps:
            break
        out = step(s.position, s.velocity, s.attitude, s.body_rates, r, dt)
        if k % every == 0:
            eR_log[k_log] = out.tracking.e_R
            k_log += 1
        sat += out.mix.saturated
        pstep(out.mix.commands, dt)
        if progress is not None and k % 500 == 0:
            progress.update(t)
    if steps % every == 0:  # the final state was logged at k == steps but had no control step: reuse e_R
        eR_log[k_log] = eR_log[k_log - 1] if k_log else 0.0
        k_log += 1
    wall = time.perf_counter() - wall0
    log = FlightLog(t_log[:k_log], x_log[:k_log], xd_log[:k_log], eR_log[:k_log], m_log[:k_log], J_log[:k_log],
                    mt_log[:k_log], Jt_log[:k_log], eig_log[:k_log])
    stats = {"sim_time_s": steps * dt, "wall_time_s": wall, "steps": steps,
             "real_time_factor": steps * dt / wall if wall > 0 else math.inf,
             "saturated_steps": int(sat), "rejected_adaptation_steps": law.rejected_steps}
    return log, stats


def run_scenario(path, overrides=(), plot_dir=None, quiet=False) -> dict:
    scenario = load_scenario(path, list(overrides))
    result = {"scenario": scenario.name, "runs": {}}
    for name, cfg in scenario.variants.items():
        progress = None if quiet else Progress(f"{scenario.name}/{name}", cfg["scenario.duration_s"])
        log, stats = simulate_variant(cfg, progress)
        if progress is not None:
            progress.done(f"rtf {stats['real_time_factor']:.0f}x")
        run = summarize(log)
        run.update(stats)
        run["adaptation_enabled"] = cfg["fcu.adaptation.enabled"]
        result["runs"][name] = run
        if plot_dir is not None:
            from .figures import plot_flight_log
            run["figures"] = plot_flight_log(log, os.path.join(plot_dir, name), title=f"{scenario.name}: {name}")
    return result


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="close the loop in one process for every variant of a scenario",
        description="Run the controller and plant in one process (no network) at fcu.rate_hz for every variant "
                    "of SCENARIO and write a JSON summary. Example: gcs simulate "
                    "configs/scenarios/seed_lissajous.toml --json out.json --plot figs/",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--json", dest="json_out", help="write the summary JSON here (default: print it)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key in every variant (TOML value), repeatable")
    p.add_argument("--plot", dest="plot_dir", help="write PNG figures per variant into this directory")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        result = run_scenario(args.scenario, args.overrides, args.plot_dir, args.quiet)
    except ConfigError as e:
        print(f"gcs simulate: config error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"gcs simulate: {e}", file=sys.stderr)
        return 2
    text = json.dumps(result, indent=2)
    if args.json_out:
        os.makedirs(os.path.dirname(os.path.abspath(args.json_out)), exist_ok=True)
        with open(args.json_out, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    return 0
