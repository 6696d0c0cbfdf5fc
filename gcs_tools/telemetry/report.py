"""DIR/report.md for `gcs run`: the variants' figures and a table of their figures of merit."""
from __future__ import annotations

import json
import os

from .figures import compare_variants

COLUMNS = (
    ("ok", "flew the scenario", "{}"),
    ("rms_position_error_last10s_m", "RMS ‖x − x_d‖ last 10 s [m]", "{:.4g}"),
    ("max_position_error_m", "max ‖x − x_d‖ [m]", "{:.3g}"),
    ("fcu_reference_rms_position_error_last10s_m", "RMS ‖x − x_fcu‖ last 10 s [m]", "{:.4g}"),
    ("final_mass_estimate_kg", "final m̂ [kg]", "{:.4f}"),
    ("true_mass_kg", "true m [kg]", "{:.3f}"),
    ("final_divergence", "final D(P‖P̂)", "{:.4g}"),
    ("divergence_sigma_start", "D_Σ start", "{:.4g}"),
    ("divergence_sigma_end", "D_Σ end", "{:.4g}"),
    ("time_to_1pct_diagonal_s", "Ĵ diagonal within 1 % from [s]", "{:.2f}"),
    ("min_eig_P_hat", "min eig P̂", "{:.3g}"),
    ("lockstep_stalls", "lockstep stalls", "{}"),
    ("dropped_telemetry", "dropped telemetry", "{}"),
    ("real_time_factor", "real-time factor", "{:.1f}"),
)


def cell(run: dict, key: str, fmt: str) -> str:
    """One table cell of a run's summary field (– when absent; a failed flight says so in bold)."""
    v = run.get(key)
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "**NO**"
    return fmt.format(v)


def write_report(result: dict, logs: dict, out_dir: str, figures: dict | None = None) -> dict:
    """Comparison figures and report.md; ``figures`` maps variant -> its `gcs plot` figures (paths relative to
    out_dir) where they were drawn already (by `gcs run`'s workers), the others are drawn here."""
    from .plot import plot_mcap

    figures = dict(figures or {})
    for name, run in result["runs"].items():
        if name in figures:
            continue
        figures[name] = [os.path.relpath(str(p), out_dir) for p in plot_mcap(run["recording"], os.path.join(out_dir, name),
                                                                            log=lambda *_: None)]
    figures["compare"] = ([os.path.relpath(p, out_dir) for p in compare_variants(logs, out_dir, result["scenario"])]
                          if logs else [])
    lines = [f"# {result['scenario']}", ""] + failure_lines(result["runs"]) + incomplete_lines(result["runs"]) + [
             "Flown by `gcs run`: the real `plant` and `fcu` daemons over MAVLink 2 / UDP, the offboard client "
             + ("(synchronous offboard), " if all(r.get("synchronous_offboard") for r in result["runs"].values())
                else "(PX4's asynchronous offboard), ")
             + "Zenoh telemetry recorded to MCAP. NED frame (+z down), SI units. Per-variant numbers in "
             "`summary.json`. x is the plant's true position, x_d the scenario's commanded trajectory at trajectory "
             "time (the headline, as `gcs simulate` reports it), x_fcu the reference the fcu flew.",
             "", "| variant | " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|---|" + "---|" * len(COLUMNS)]
    for name, run in result["runs"].items():
        cells = [cell(run, key, fmt) for key, _, fmt in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    for name, run in result["runs"].items():
        if "final_inertia_estimate" not in run:
            continue
        ji = run["final_inertia_estimate"]
        jt = run["true_inertia"]
        err = run.get("final_inertia_error", [a - b for a, b in zip(ji, jt)])
        rel = [e / b if b else e for e, b in zip(err[:3], jt[:3])]
        lines.append(f"- **{name}**: final Ĵ = [{', '.join(f'{v:.5f}' for v in ji)}] vs J = "
                     f"[{', '.join(f'{v:.5f}' for v in jt)}] kg·m² (Jxx, Jyy, Jzz, Jxy, Jxz, Jyz): diagonal off by "
                     f"{', '.join(f'{100 * r:+.2f} %' for r in rel)}, off-diagonal by "
                     f"{', '.join(f'{e:+.1e}' for e in err[3:])} kg·m²; mean e_x over the last 10 s = "
                     f"[{', '.join(f'{v:.4f}' for v in run['mean_position_error_last10s_m'])}] m")
    lines += ["", "## Comparison", ""]
    lines += [f"![{os.path.basename(p)}]({p})" for p in figures["compare"]]
    for name in result["runs"]:
        lines += ["", f"## {name}", ""] + [f"![{os.path.basename(p)}]({p})" for p in figures.get(name, [])]
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return figures


def incomplete_text(name: str, run: dict) -> str | None:
    """One sentence when a variant's recording lacks truth samples of its flight (None when it has them all)."""
    missing = run.get("truth_samples_missing")
    if not missing:
        return None
    until = run.get("recorded_until_s")
    where = f"recorded to t = {until:.2f} s of {run.get('duration_s', float('nan')):g} s" if until is not None else "nothing recorded"
    return (f"{name}: the recording lacks {missing} of the flight's 10 ms truth samples ({where}): its figures "
            "cover only what was recorded")


def incomplete_lines(runs: dict) -> list:
    """The report's warning lines for recordings that do not cover their flight."""
    texts = [t for n, r in runs.items() if (t := incomplete_text(n, r)) is not None]
    return ["## Incomplete recording", ""] + [f"- **{t}**" for t in texts] + [""] if texts else []


def failure_lines(runs: dict) -> list:
    """The report's opening lines when a variant did not fly the scenario (empty when every one did)."""
    from gcs_tools.flying.flight_watch import describe

    failed = [(n, r["failure"]) for n, r in runs.items() if not r.get("ok", True)]
    if not failed:
        return []
    out = ["## FAILED: the scenario was not flown", ""]
    for name, f in failed:
        out.append(f"- **{name}**: {describe(f)}")
        for text in f.get("recent_statustext") or []:
            out.append(f"  - STATUSTEXT {text}")
    out += ["", "The numbers below cover the failed variant only up to where it stopped; they are not a result.", ""]
    return out


def write_fleet_report(scenario_name: str, instances: list[int], vehicles: dict, logs: dict, key_space: dict,
                       out_dir: str, mode, spacing_m: float, wall: float) -> dict:
    """DIR/fleet.json, DIR/fleet_tracks.png and DIR/report.md for `gcs fleet`; ``vehicles`` maps name -> its
    `gcs run` summary plus vehicle, variant, instance, sysid, offset and figures, ``logs`` name -> FlightLog
    (None where the flight left none). Returns the fleet.json document."""
    from .figures import plot_fleet_tracks

    overview = plot_fleet_tracks({k: v for k, v in logs.items() if v is not None},
                                 os.path.join(out_dir, "fleet_tracks.png"), scenario_name)
    failed = [(n, r["failure"]) for n, r in vehicles.items() if not r.get("ok", True)]
    doc = {"scenario": scenario_name, "count": len(instances), "ok": not failed,
           **({"failure": dict(failed[0][1], vehicle=failed[0][0])} if failed else {}),
           "mode": mode or "scenario", "spacing_m": spacing_m,
           "wall_time_s": wall, "key_space": key_space, "vehicles": vehicles,
           "figures": {"overview": [os.path.relpath(overview, out_dir)]}}
    with open(os.path.join(out_dir, "fleet.json"), "w") as fh:
        json.dump(doc, fh, indent=2)
    seen = set(key_space["samples_per_instance"])
    lines = [f"# {scenario_name}: fleet of {len(instances)}", ""] + failure_lines(vehicles) + [
             "Flown by `gcs fleet`: one `plant` + `fcu` pair per vehicle on its own instance (ports + N, sysid "
             "1 + N), all at once, each through its own PX4 offboard client, each recorded to "
             "`<vehicle>.mcap`. Vehicle i flies the trajectory moved i × spacing east. NED frame (+z down), "
             f"SI units. Mode: {doc['mode']}. Per-vehicle numbers in `fleet.json`. Errors: the plant's true "
             "position x against the commanded (offset) trajectory x_d, and against the fcu's own reference x_fcu.",
             "",
             f"One key space: a client on `{key_space['endpoint']}` (vehicle 0's router) received "
             f"`{key_space['subscription']}` of instances {', '.join(sorted(seen, key=int)) or 'none'} "
             f"(fleet: {', '.join(str(n) for n in instances)}).", "",
             "| vehicle | variant | instance | sysid | east offset [m] | " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|---|---|---|---|---|" + "---|" * len(COLUMNS)]
    for name, run in vehicles.items():
        cells = [cell(run, key, fmt) for key, _, fmt in COLUMNS]
        lines.append(f"| {name} | {run['variant']} | {run['instance']} | {run['sysid']} | "
                     f"{run['offset_ned_m'][1]:+.2f} | " + " | ".join(cells) + " |")
    lines += ["", "## All vehicles", "", f"![fleet_tracks.png]({doc['figures']['overview'][0]})"]
    for name, run in vehicles.items():
        lines += ["", f"## {name}", ""] + [f"![{os.path.basename(f)}]({f})" for f in run["figures"]]
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return doc
