"""`gcs run` end to end: real daemons, recording, summary, figures, report; and its failure paths."""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from daemons import ROOT, SEED, free_block, free_instance
from gcs_tools.simulation.simulate import run_scenario

pytestmark = pytest.mark.integration
# A shortened seed scenario that starts on the reference (x_d(0), v_d(0) of eq 41): the in-process run
# steps onto the trajectory at t = 0 while the fcu's offboard reference blends in from where the vehicle
# is (as PX4 does), so a run that starts off the reference converges along two different transients.
SHORT = ["scenario.duration_s=20", "plant.initial_state.position=[0.0, 1.0, 0.7071067811865476]",
         "plant.initial_state.velocity=[0.1, 0.0, 0.04714045207910317]"]


def gcs(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def no_daemons_left(out_dir):
    """No daemon of the instances this run logged is alive, and no recorder writing into out_dir."""
    import glob
    import re

    instances = set()
    for path in glob.glob(os.path.join(out_dir, "logs", "*.log")):
        with open(path) as fh:
            instances.update(int(n) for n in re.findall(r"(?:fcu|plant)\[(\d+)\]", fh.read()))
    ps = subprocess.run(["ps", "-ww", "-eo", "args"], capture_output=True, text=True).stdout
    return not _daemon_pids(instances) and not any("gcs_tools.cli record" in ln and out_dir in ln
                                                   for ln in ps.splitlines())


def run_args(*sets):
    return sum((["--set", s] for s in sets), [])


@pytest.fixture(scope="module")
def seed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed")
    r = gcs("run", SEED, "--out", str(out), *run_args(*SHORT), "--quiet", "--instance", str(free_block(2)))
    return r, out


def assert_flew_the_scenario(summary, converged=True):
    """Every variant flew (no failsafe, nothing refused), and once converged (the last 10 s; a flight of 10 s or
    less has not converged) the error against the commanded trajectory and the error against the fcu's own
    reference agree within 5 mm: the fcu flew what was commanded. Both come from the plant's truth in the
    recording, none of it lost."""
    assert summary["ok"] is True and "failure" not in summary, summary.get("failure")
    for name, run in summary["runs"].items():
        assert run["ok"] is True and run["synchronous_offboard"] is True, name
        if converged:
            assert abs(run["rms_position_error_last10s_m"] - run["fcu_reference_rms_position_error_last10s_m"]) < 0.005
            assert run["fcu_reference_deviation_max_last10s_m"] < 0.005, name
        assert run["truth_samples_missing"] == 0 and run["dropped_telemetry"] == 0, name
        assert run["fcu_sync_lapses"] == 0, name


def test_summary_matches_gcs_simulate(seed_run):
    """The headline (true position vs commanded trajectory at trajectory time) is the quantity `gcs simulate`
    reports, so the two agree: within 1 cm on the RMS error over the last 10 s and 1 % on m̂. What remains
    different: gcs run's fcu blends its reference in from where the vehicle is at arming (PX4's Offboard entry)
    and builds it from position, velocity and acceleration setpoints (no jerk or snap on the link), while the
    in-process loop flies eq 41 from t = 0 with its analytic derivatives. SHORT starts the vehicle on x_d(0),
    v_d(0), so the blend is small here."""
    r, out = seed_run
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert_flew_the_scenario(summary)
    ref = run_scenario(SEED, SHORT, quiet=True)["runs"]
    for variant in ("adaptive", "fixed"):
        got, want = summary["runs"][variant], ref[variant]
        assert got["final_mass_estimate_kg"] == pytest.approx(want["final_mass_estimate_kg"], rel=0.01)
        assert abs(got["rms_position_error_last10s_m"] - want["rms_position_error_last10s_m"]) < 0.01
        for key in ("lockstep_stalls", "dropped_telemetry", "real_time_factor", "min_eig_P_hat", "steps"):
            assert key in got
        assert got["recorded_samples"] > 1000 and os.path.getsize(got["recording"]) > 10000
    assert "rms error vs commanded trajectory" in r.stdout


SUMMARY_FIGURES = ("rms_position_error_last10s_m", "fcu_reference_rms_position_error_last10s_m",
                   "max_position_error_m", "mean_position_error_last10s_m", "final_mass_estimate_kg",
                   "final_inertia_estimate", "final_divergence", "min_eig_P_hat")


def _burn():
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


REPRO = SHORT + ["scenario.duration_s=6"]  # later --set wins: 6 s of the seed's start, both variants


def test_same_run_under_load_and_one_job_at_a_time_gives_the_same_numbers(tmp_path):
    """Synchronous offboard in lockstep: the run is a function of vehicle time only. A short seed run with --jobs 1
    (the variants one after the other) on a machine as quiet as the suite leaves it, and the same run with both
    variants at once while two CPU-burning processes load the 2 cores: no failsafe in either, and every figure of
    both variants equal to 1e-9 relative."""
    serial = gcs("run", SEED, "--out", str(tmp_path / "serial"), *run_args(*REPRO), "--quiet", "--jobs", "1",
                 "--instance", str(free_block(2)))
    assert serial.returncode == 0, serial.stderr[-3000:]
    first = json.loads((tmp_path / "serial" / "summary.json").read_text())
    assert_flew_the_scenario(first, converged=False)
    assert first["concurrent_jobs"] == 1
    burners = [_burn(), _burn()]
    try:
        loaded = gcs("run", SEED, "--out", str(tmp_path / "loaded"), *run_args(*REPRO), "--quiet",
                     "--instance", str(free_block(2)))
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert loaded.returncode == 0, loaded.stderr[-3000:]
    again = json.loads((tmp_path / "loaded" / "summary.json").read_text())
    assert_flew_the_scenario(again, converged=False)
    assert again["concurrent_jobs"] == min(2, os.cpu_count() or 1)  # both variants at once where the cores allow
    for variant in ("adaptive", "fixed"):
        a, b = first["runs"][variant], again["runs"][variant]
        for key in SUMMARY_FIGURES:
            assert np.allclose(b[key], a[key], rtol=1e-9, atol=0.0), (variant, key, a[key], b[key])
        assert b["t0_vehicle_s"] == a["t0_vehicle_s"]


def test_figures_exist_and_report_names_them(seed_run):
    r, out = seed_run
    assert r.returncode == 0, r.stderr[-3000:]
    report = (out / "report.md").read_text()
    figures = json.loads((out / "summary.json").read_text())["figures"]
    all_figs = [f for names in figures.values() for f in names]
    assert any("compare_position" in f for f in all_figs) and any("compare_error_estimate" in f for f in all_figs)
    assert any("adaptive/estimate" in f for f in all_figs) and any("fixed/position" in f for f in all_figs)
    for f in all_figs:
        path = out / f
        assert path.stat().st_size > 5000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f in report


def test_bad_scenario_key_fails_cleanly(tmp_path):
    r = gcs("run", SEED, "--out", str(tmp_path), "--set", "fcu.gains.kx=oops")
    assert r.returncode == 2 and "fcu.gains.kx" in r.stderr
    assert no_daemons_left(str(tmp_path))


def test_port_taken_fails_cleanly(tmp_path):
    n = free_instance()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 4560 + n))
    try:
        r = gcs("run", SEED, "--out", str(tmp_path), "--instance", str(n))
    finally:
        s.close()
    assert r.returncode == 2 and str(4560 + n) in r.stderr and "in use" in r.stderr


def test_child_that_exits_at_start_is_named(tmp_path):
    # gcs run refuses what the shared start-up check refuses (a bad plant.fcu_address: exit 2, one line); what only
    # the daemon can find out (its signing key file) makes the child exit, and gcs run names it
    r = gcs("run", SEED, "--out", str(tmp_path), "--set", 'plant.fcu_address="not-an-address"', "--quiet")
    assert r.returncode == 2 and r.stderr.startswith("gcs run: config error: plant.fcu_address: "), r.stderr
    r = gcs("run", SEED, "--out", str(tmp_path), "--set", f'fcu.gcs.signing_key_file="{tmp_path}/no-such-key"',
            "--quiet", "--instance", str(free_instance(hi=248)))
    assert r.returncode == 3, r.stderr
    assert "fcu exited with code 2" in r.stderr and "fcu.gcs.signing_key_file" in r.stderr
    assert no_daemons_left(str(tmp_path))


def _daemon_pids(instances):
    """pid -> args of every fcu/plant daemon on one of `instances`."""
    out = {}
    for ln in subprocess.run(["ps", "-ww", "-eo", "pid,args"], capture_output=True, text=True).stdout.splitlines()[1:]:
        pid, _, args = ln.strip().partition(" ")
        parts = args.split()
        if ("fcu.daemon.main" in args or "plant.daemon.main" in args) and "--instance" in parts:
            if int(parts[parts.index("--instance") + 1]) in instances:
                out[int(pid)] = args
    return out


def test_daemon_killed_mid_flight_is_named_and_everything_stops(tmp_path):
    """SIGKILL one variant's fcu while it flies: gcs run names it (exit 3) and leaves no daemon or recorder."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", SEED, "--out", str(tmp_path), "--quiet",
                             "--set", "scenario.duration_s=60"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    instances = set()
    try:
        logs = {v: tmp_path / "logs" / f"{v}-fcu.log" for v in ("adaptive", "fixed")}
        end = time.monotonic() + 120
        while not all(p.exists() and "armed at" in p.read_text() for p in logs.values()):
            assert proc.poll() is None and time.monotonic() < end, "the variants never armed"
            time.sleep(0.1)
        for v, p in logs.items():
            instances.add(int(p.read_text().split("fcu instance ")[1].split(":")[0]))
        fixed = int(logs["fixed"].read_text().split("fcu instance ")[1].split(":")[0])
        pid = next(pid for pid, args in _daemon_pids({fixed}).items() if "fcu.daemon.main" in args)
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 3, err
    assert "fcu exited with code -9" in err, err
    time.sleep(0.5)
    assert instances and not _daemon_pids(instances)
    assert no_daemons_left(str(tmp_path))


def _failed_run_says_so(r, out, variant, *words):
    """Exit 3, a one-line message naming the variant, "ok": false with the reason in summary.json, the failure at the
    top of report.md."""
    assert r.returncode == 3, (r.returncode, r.stderr[-3000:])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is False and summary["runs"][variant]["ok"] is False
    failure = summary["runs"][variant]["failure"]
    assert failure["vehicle_time_s"] is not None and failure["what"]
    text = " ".join(str(failure.get(k)) for k in ("what", "statustext"))
    assert all(w in text for w in words), failure
    lines = [ln for ln in r.stderr.splitlines() if f"{variant} FAILED" in ln]
    assert len(lines) == 1 and all(w in lines[0] for w in words), r.stderr
    report = (out / "report.md").read_text()
    head = report.split("| variant |")[0]
    assert "FAILED" in head and variant in head and all(w in head for w in words), head
    return summary


def test_a_stopped_client_and_a_refused_setpoint_fail_the_run(tmp_path):
    """Two ways not to fly the scenario, one per variant of one run (a scenario that is the seed with a geofence
    on the fixed variant that its trajectory leaves 4 s in: north <= 0.5 m with a 0.1 m margin, x_d = sin(t/10); the
    default 1 m margin would put the start itself inside the margin and trip at the first northward motion):
    - adaptive: its offboard client (the worker process) is SIGSTOPped mid-flight for 7 s. The fcu waits for it
      sync_timeout_s (2 s), then runs on and the offboard-loss failsafe takes over; when the client runs again
      it reads what happened;
    - fixed: the geofence stops it (a refused setpoint or the breach-predicted Hold, whichever the fcu sees first;
      STATUSTEXT), and the run fails there.
    Both: exit 3, "ok": false with the reason, one line on the terminal, the failure at the top of report.md."""
    import signal
    import time

    scenario = tmp_path / "fenced.toml"
    scenario.write_text(f'include = ["{SEED}"]\n[variants.fixed]\nfcu.geofence.box_max = [0.5, 10.0, 10.0]\n'
                        'fcu.geofence.margin = 0.1\n')
    out = tmp_path / "out"
    n = free_block(2)
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", str(scenario), "--out", str(out), "--quiet",
                             "--instance", str(n), *run_args("scenario.duration_s=20")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stopped = None
    try:
        log = out / "logs" / "adaptive-fcu.log"
        end = time.monotonic() + 120
        while not (log.exists() and "armed at" in log.read_text()):
            assert proc.poll() is None and time.monotonic() < end, "the adaptive variant never armed"
            time.sleep(0.05)
        fcu = next(pid for pid, args in _daemon_pids({n}).items() if "fcu.daemon.main" in args)
        worker = int(open(f"/proc/{fcu}/stat").read().rsplit(")", 1)[1].split()[1])  # the fcu's parent
        os.kill(worker, signal.SIGSTOP)
        stopped = worker
        time.sleep(7.0)  # its 2 s of setpoints ahead, the 2 s wait, COM_OF_LOSS_T: all done at >= 1x real time
        os.kill(worker, signal.SIGCONT)
        stopped = None
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if stopped is not None:
            os.kill(stopped, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    r = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    _failed_run_says_so(r, out, "adaptive", "Synchronous offboard: no setpoint")
    fcu_log = (out / "logs" / "adaptive-fcu.log").read_text()
    assert "running on without it" in fcu_log and "sync_lapses=1" in fcu_log  # it ran on without the client
    # (whether the offboard-loss failsafe came before the client woke depends on the load; its timing on the
    # vehicle clock is tests/test_sync_offboard.py's)
    summary = _failed_run_says_so(r, out, "fixed", "Geofence")
    assert any(w in summary["runs"]["fixed"]["failure"]["statustext"] for w in ("refused", "breach predicted"))
    # before x_d crosses 0.5 m (5.2 s), not before a 1 s coast (COM_OF_LOSS_T) plus the brake could reach 0.4 m
    assert 2.0 < summary["runs"]["fixed"]["failure"]["trajectory_time_s"] < 5.3
    assert no_daemons_left(str(out))
