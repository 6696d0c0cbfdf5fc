"""`gcs fleet`: K real fcu+plant pairs at once, each on its own offset trajectory, under one Zenoh key space.

The flight test runs `gcs fleet` as a process (2 vehicles, lockstep, a few seconds of sim time) while this
test holds ONE zenoh client on vehicle 0's router subscribed to ``geoadapt/*/**``; it must receive both
daemons' keys of every vehicle. Every process is stopped and the session closed, also when a test fails.
"""
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from daemons import ROOT, SEED, free_block
from fcu.core.reference import reference_from_config
from gcs_tools.flying.fleet_plan import offset_overrides, plan_fleet
from geoadapt.config import ConfigError, load_scenario
from geoadapt.telemetry.session import daemon_config_dict, parse_endpoints

pytestmark = pytest.mark.integration
SPACING = 12.0  # vehicle 1 flies at 12-13 m east: outside the default geofence (±10 m) unless it moves along
# Start on the reference (x_d(0), v_d(0) of eq 41) with the true mass as the initial estimate, so a few
# seconds are enough to tell "tracks its own offset trajectory" (mm) from "flies someone else's" (metres).
SHORT = ["scenario.duration_s=4", "plant.speed_factor=1.0", "fcu.initial_estimate.mass=4.0",
         "plant.initial_state.position=[0.0, 1.0, 0.7071067811865476]",
         "plant.initial_state.velocity=[0.1, 0.0, 0.04714045207910317]"]
UDP_BASES, TCP_BASES = (4560, 14540, 14580, 18570), (7447,)  # + N (the GCS port 14550 has no + N)
SUMMARY_KEYS = ("rms_position_error_last10s_m", "mean_position_error_last10s_m", "max_position_error_m",
                "final_mass_estimate_kg", "final_inertia_estimate", "true_mass_kg", "true_inertia", "min_eig_P_hat",
                "final_divergence", "sim_time_s", "wall_time_s", "steps", "lockstep_stalls", "dropped_telemetry",
                "real_time_factor", "adaptation_enabled", "recording", "recorded_samples",
                "client_rms_position_error_last10s_m")


def _sigint_default():
    """preexec_fn: SIGINT as a terminal's foreground job has it. A test run started in the background of a
    script without job control (`(cmd &)`) ignores SIGINT and its children inherit that: the fleet then ignored
    the test's Ctrl-C and flew on (seen in such a run: SigIgn of pytest and gcs fleet 0x01001007)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def gcs_fleet(*args):
    return subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "fleet", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_sigint_default)


def daemons_of(instances):
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    left = []
    for ln in ps.splitlines():
        m = re.search(r"\b(fcu|plant)\.daemon\.main .*--instance (\d+)(\s|$)", ln)
        if m and int(m.group(2)) in instances:
            left.append(ln)
    return left


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(40)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


class KeySpace:
    """One client session on a router, subscribed to an expression; counts samples per (instance, daemon)."""

    def __init__(self, instance, key="geoadapt/*/**"):
        from geoadapt.telemetry.session import open_session, tool_config

        self.seen = {}
        self.stop = threading.Event()
        self.session = None
        self._opened = threading.Event()

        def on_sample(s):
            parts = str(s.key_expr).split("/")
            k = (int(parts[1]), parts[2])
            self.seen[k] = self.seen.get(k, 0) + 1

        def opener():
            try:
                self.session = open_session(tool_config(instance), timeout=60, stop_event=self.stop)
                if self.session is not None:
                    self.sub = self.session.declare_subscriber(key, on_sample)
            finally:
                self._opened.set()

        self.thread = threading.Thread(target=opener, daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self._opened.wait(65)
        if self.session is not None:
            self.session.close()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    out = tmp_path_factory.mktemp("fleet")
    n0 = free_block(2)
    ks = KeySpace(n0)
    p = gcs_fleet(SEED, "--count", "2", "--out", str(out), "--spacing", str(SPACING), "--lockstep",
                  "--instance-base", str(n0), *sum((["--set", s] for s in SHORT), []))
    try:
        stdout, stderr = p.communicate(timeout=120)
    finally:
        stop(p)
        ks.close()
    left = daemons_of({n0, n0 + 1})
    return {"rc": p.returncode, "stdout": stdout, "stderr": stderr, "out": out, "n0": n0, "seen": ks.seen,
            "left": left}


def test_fleet_flies_and_cleans_up(fleet):
    assert fleet["rc"] == 0, fleet["stderr"][-3000:]
    assert fleet["left"] == []
    assert "vehicle0 (instance" in fleet["stdout"] and "vehicle1 (instance" in fleet["stdout"]


def test_one_key_space_one_subscriber_sees_every_vehicle(fleet):
    assert fleet["rc"] == 0, fleet["stderr"][-3000:]
    n0 = fleet["n0"]
    for n in (n0, n0 + 1):
        for daemon in ("fcu", "plant"):
            assert fleet["seen"].get((n, daemon), 0) > 100, (n, daemon, fleet["seen"])
    doc = json.loads((fleet["out"] / "fleet.json").read_text())
    assert doc["key_space"]["endpoint"].endswith(f":{7447 + n0}")
    assert set(doc["key_space"]["samples_per_instance"]) == {str(n0), str(n0 + 1)}
    assert {f"geoadapt/{n}/alive/{r}" for n in (n0, n0 + 1) for r in ("fcu", "plant")} <= set(doc["key_space"]["alive"])


def test_fleet_json_fields(fleet):
    assert fleet["rc"] == 0, fleet["stderr"][-3000:]
    doc = json.loads((fleet["out"] / "fleet.json").read_text())
    assert doc["count"] == 2 and doc["mode"] == "lockstep" and doc["spacing_m"] == SPACING
    assert list(doc["vehicles"]) == ["vehicle0", "vehicle1"]
    for i, (name, v) in enumerate(doc["vehicles"].items()):
        for key in SUMMARY_KEYS:
            assert key in v, (name, key)
        assert v["vehicle"] == i and v["variant"] == "adaptive"
        assert v["instance"] == fleet["n0"] + i and v["sysid"] == 1 + v["instance"]
        assert v["offset_ned_m"] == [0.0, i * SPACING, 0.0]
        assert v["recording"] == str(fleet["out"] / f"{name}.mcap")
        assert v["recorded_samples"] > 1000 and v["sim_time_s"] > 3.5


def _recording(path, instance):
    from mcap.reader import make_reader

    from gcs_tools.telemetry.mcap_io import key_for_topic, load_topics

    with open(path, "rb") as fh:  # channel topics are ROS 2 names (/geoadapt_<N>/...): back to zenoh keys
        topics = {key_for_topic(ch.topic) for ch in make_reader(fh).get_summary().channels.values()
                  if "derived_from" not in ch.metadata}  # not the /tf the recorder derives
    return topics, load_topics(path, instance)


def test_each_vehicle_tracked_its_own_offset_trajectory(fleet):
    assert fleet["rc"] == 0, fleet["stderr"][-3000:]
    doc = json.loads((fleet["out"] / "fleet.json").read_text())
    east = []
    for i, (name, v) in enumerate(doc["vehicles"].items()):
        n = v["instance"]
        topics, d = _recording(v["recording"], n)
        # only this vehicle's keys, and both daemons' of them
        assert topics and all(t.startswith(f"geoadapt/{n}/") for t in topics), topics
        assert f"geoadapt/{n}/fcu/state" in topics and f"geoadapt/{n}/plant/truth" in topics
        ref, truth = d["fcu/reference"], d["plant/truth"]
        x = np.column_stack([np.interp(ref["_t"], truth["_t"], truth["position"][:, k]) for k in range(3)])
        err = np.linalg.norm(x - ref["position"], axis=1)
        assert np.sqrt(np.mean(err ** 2)) < 0.1, (name, float(np.sqrt(np.mean(err ** 2))))
        # the reference is eq 41 moved i*spacing east: east = 1 + i*s + sin(t/10 + pi/2) - 1 in [0.9, 1] + i*s
        e_ref = ref["position"][:, 1] - i * SPACING
        assert e_ref.min() > 0.9 and e_ref.max() < 1.0 + 1e-6
        assert v["client_rms_position_error_last10s_m"] < 0.1  # the client's own offset reference, from the config
        assert v["rms_position_error_last10s_m"] < 0.1
        east.append(float(np.mean(x[:, 1])))
    assert east[1] - east[0] == pytest.approx(SPACING, abs=0.05)


def test_figures_and_report(fleet):
    assert fleet["rc"] == 0, fleet["stderr"][-3000:]
    out = fleet["out"]
    doc = json.loads((out / "fleet.json").read_text())
    report = (out / "report.md").read_text()
    figs = doc["figures"]["overview"] + [f for v in doc["vehicles"].values() for f in v["figures"]]
    assert "fleet_tracks.png" in figs
    for name, v in doc["vehicles"].items():
        assert any(f == f"{name}/position.png" for f in v["figures"]) and any("estimate" in f for f in v["figures"])
    for f in figs:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, f
        assert f in report


# ---- failure paths (no flight) and the pure parts ----------------------------------------------------------

def test_plan_offsets_instances_and_mesh():
    n0 = free_block(3)
    scenario, plans, cfgs = plan_fleet(SEED, 3, spacing_m=2.5, overrides=["scenario.trajectory.center=[1, 2, -3]"],
                                       mode="free-running", instance_base=n0)
    assert [p.instance for p in plans] == [n0, n0 + 1, n0 + 2] and [p.sysid for p in plans] == [n0 + 1, n0 + 2, n0 + 3]
    for p in plans:
        cfg = cfgs[p.name]
        assert cfg["scenario.trajectory.center"] == (1.0, 2.0 + 2.5 * p.index, -3.0)
        assert cfg["plant.initial_state.position"] == (0.0, 2.5 * p.index, 0.0)
        assert cfg["fcu.lockstep"] is False and cfg["plant.lockstep"] is False
        if "fcu.geofence.box_min" in cfg:  # the fence moves with the vehicle
            base_cfg = load_scenario(SEED).variants[p.variant]
            for key in ("fcu.geofence.box_min", "fcu.geofence.box_max"):
                assert np.allclose(np.array(cfg[key]) - base_cfg[key], [0, 2.5 * p.index, 0])
        # the reference the client streams is the base one moved east
        base = reference_from_config(load_scenario(SEED, ["scenario.trajectory.center=[1, 2, -3]"]).variants[p.variant])
        moved = np.array(reference_from_config(cfg).sample(3.0).x) - base.sample(3.0).x
        assert np.allclose(moved, [0, 2.5 * p.index, 0])
        connect = cfg.get("fcu.telemetry.connect")
        assert (connect is None) if p.index == 0 else (parse_endpoints(connect) == [f"tcp/127.0.0.1:{7447 + n0}"])
    _, pv, _ = plan_fleet(SEED, per_variant=True)
    assert [p.variant for p in pv] == list(load_scenario(SEED).variants) and len({p.instance for p in pv}) == 2
    assert offset_overrides(cfgs["vehicle0"], (0.0, 1.0, 0.0))[1] == "plant.initial_state.position=[0.0, 1.0, 0.0]"
    with pytest.raises(ConfigError, match="count"):
        plan_fleet(SEED, 0)
    with pytest.raises(ConfigError, match="per-variant"):
        plan_fleet(SEED, 3, per_variant=True)
    with pytest.raises(ConfigError, match="no variant"):
        plan_fleet(SEED, 2, variant="nope")


def test_router_connect_config():
    assert parse_endpoints(None) == [] and parse_endpoints(" tcp/127.0.0.1:7447, tcp/[::1]:7448 ") == \
        ["tcp/127.0.0.1:7447", "tcp/[::1]:7448"]
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "tcp/a b:1"):
        with pytest.raises(ValueError, match="endpoint"):
            parse_endpoints(bad)
    cfg = daemon_config_dict(1, "fcu", 7447, connect=["tcp/127.0.0.1:7447"])
    assert cfg["mode"] == "router" and cfg["listen"]["endpoints"] == ["tcp/127.0.0.1:7448"]
    assert cfg["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"] and "retry" in cfg["connect"]
    with pytest.raises(ValueError, match="own endpoint"):
        daemon_config_dict(0, "fcu", 7447, connect=["tcp/127.0.0.1:7447"])
    with pytest.raises(ValueError):
        daemon_config_dict(0, "plant", 7447, connect=["tcp/127.0.0.1:7448"])
    assert daemon_config_dict(0, "fcu", 7447)["connect"] == {"endpoints": []}  # unchanged without connect


def test_bad_key_and_taken_port_fail_cleanly(tmp_path):
    p = gcs_fleet(SEED, "--count", "2", "--out", str(tmp_path), "--set", "fcu.gains.kx=oops")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "fcu.gains.kx" in err
    n0 = free_block(2)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 4560 + n0 + 1))  # vehicle 1's plant port
    try:
        p = gcs_fleet(SEED, "--count", "2", "--out", str(tmp_path), "--instance-base", str(n0))
        _, err = p.communicate(timeout=60)
    finally:
        s.close()
    assert p.returncode == 2 and str(4560 + n0 + 1) in err and "in use" in err
    assert daemons_of({n0, n0 + 1}) == []


def test_dead_children_stop_the_fleet(tmp_path):
    n0 = free_block(2)
    # what the daemons' shared start-up check refuses, the fleet refuses before it starts any (exit 2, one line)
    p = gcs_fleet(SEED, "--count", "2", "--out", str(tmp_path), "--instance-base", str(n0), "--quiet",
                  "--set", 'plant.fcu_address="not-an-address"')
    try:
        _, err = p.communicate(timeout=90)
    finally:
        stop(p)
    assert p.returncode == 2 and "config error: plant.fcu_address" in err, err
    # what only a daemon finds out (its signing key file) makes a child exit: the fleet names it and stops all
    p = gcs_fleet(SEED, "--count", "2", "--out", str(tmp_path), "--instance-base", str(n0), "--quiet",
                  "--set", f'fcu.gcs.signing_key_file="{tmp_path}/no-such-key"')
    try:
        _, err = p.communicate(timeout=90)
    finally:
        stop(p)
    assert p.returncode == 3, err
    assert "fcu exited with code 2" in err and "fcu.gcs.signing_key_file" in err and "vehicle" in err
    assert daemons_of({n0, n0 + 1}) == []


def test_ctrl_c_stops_every_vehicle(tmp_path):
    n0 = free_block(2)
    ks = KeySpace(n0, key="geoadapt/*/plant/sim")
    p = gcs_fleet(SEED, "--count", "2", "--out", str(tmp_path), "--instance-base", str(n0), "--quiet",
                  "--set", "scenario.duration_s=120", "--set", "plant.speed_factor=1.0")
    try:
        end = time.monotonic() + 60
        while not all(ks.seen.get((n, "plant"), 0) > 5 for n in (n0, n0 + 1)):  # both vehicles up
            assert p.poll() is None and time.monotonic() < end, p.stderr.read() if p.poll() is not None else ks.seen
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)  # a hang fails here (the fleet's own grace is 40 s)
    finally:
        stop(p)
        ks.close()
    assert p.returncode == 130, err
    assert "interrupted" in err
    assert daemons_of({n0, n0 + 1}) == []


def test_bad_router_link_fails_at_start():
    """A typo in fcu.telemetry.connect is a config error at start (exit 2, naming the key), not a silent
    flight without telemetry."""
    r = subprocess.run([sys.executable, "-m", "fcu.daemon.main", "--config", SEED, "--instance", "0",
                        "--set", 'fcu.telemetry.connect="tcp/127.0.0.1"'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "fcu.telemetry.connect" in r.stderr


def test_three_vehicles_in_lockstep_fly_the_seed(tmp_path):
    """`gcs fleet` on the seed with three vehicles in lockstep, on 2 cores: with synchronous offboard nobody's
    client starves into a failsafe, and every vehicle tracks its commanded (offset) trajectory to < 1 cm over the
    last 10 s (the plant's truth against the commanded trajectory), as the fcu's own reference says too."""
    n0 = free_block(3)
    # 15 s: the blend puts the vehicle within 4 mm of the trajectory 1.5 s after arming, so the last 10 s (5-15 s)
    # are the converged part (docs/figures/seed_compare_error_estimate.png)
    p = gcs_fleet(SEED, "--count", "3", "--lockstep", "--out", str(tmp_path), "--instance-base", str(n0), "--quiet",
                  "--set", "scenario.duration_s=15")
    try:
        _, err = p.communicate(timeout=240)
    finally:
        stop(p)
    assert p.returncode == 0, err[-3000:]
    doc = json.loads((tmp_path / "fleet.json").read_text())
    assert doc["ok"] is True and "failure" not in doc
    for name, v in doc["vehicles"].items():
        assert v["ok"] is True and v["synchronous_offboard"] is True, (name, v.get("failure"))
        assert v["rms_position_error_last10s_m"] < 0.01, (name, v["rms_position_error_last10s_m"])
        assert v["fcu_reference_deviation_max_last10s_m"] < 0.005, name
        assert v["truth_samples_missing"] == 0 and v["fcu_sync_lapses"] == 0, name
    assert daemons_of({n0, n0 + 1, n0 + 2}) == []
