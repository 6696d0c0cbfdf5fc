"""`gcs run` end to end: real daemons, recording, summary, figures, report; and its failure paths."""
import json
import os
import socket
import subprocess
import sys

import pytest

from daemons import ROOT, SEED, free_instance
from gcs_tools.simulate import run_scenario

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
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    return not any(("fcu.daemon.main" in ln or "plant.daemon.main" in ln) and out_dir in ln for ln in ps.splitlines())


@pytest.fixture(scope="module")
def seed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed")
    r = gcs("run", SEED, "--out", str(out), *sum((["--set", s] for s in SHORT), []), "--quiet")
    return r, out


def test_summary_matches_gcs_simulate(seed_run):
    r, out = seed_run
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    ref = run_scenario(SEED, SHORT, quiet=True)["runs"]
    for variant in ("adaptive", "fixed"):
        got, want = summary["runs"][variant], ref[variant]
        assert got["final_mass_estimate_kg"] == pytest.approx(want["final_mass_estimate_kg"], rel=0.01)
        assert abs(got["rms_position_error_last10s_m"] - want["rms_position_error_last10s_m"]) < 0.01
        for key in ("lockstep_stalls", "dropped_telemetry", "real_time_factor", "min_eig_P_hat", "steps"):
            assert key in got
        assert got["recorded_samples"] > 1000 and os.path.getsize(got["recording"]) > 10000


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
    r = gcs("run", SEED, "--out", str(tmp_path), "--set", 'plant.fcu_address="not-an-address"', "--quiet")
    assert r.returncode == 3, r.stderr
    assert "plant exited with code 2" in r.stderr and "plant.fcu_address" in r.stderr
    assert no_daemons_left(str(tmp_path))
