"""The real fcu and plant daemons in lockstep over MAVLink/UDP, flown by `gcs lissajous`'s code path.

Each flight starts both daemons as processes on a free instance, flies through the PX4 offboard client on
the offboard-API link (synchronous offboard, as `gcs lissajous` flies an fcu that offers it), and compares with
the in-process run of the same scenario.
"""
import socket
import subprocess
import sys

import pytest

from daemons import ROOT, SEED, Daemons
from fcu.core.reference import reference_from_config
from gcs_tools.flying.flight import fly_trajectory
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from gcs_tools.simulation.simulate import run_scenario
from geoadapt.config import load_config
from geoadapt.spin import describe as describe_spin
from geoadapt.spin import spin_window_s, usable_cpus

pytestmark = pytest.mark.integration


def fly(variant, overrides=(), duration=None):
    # synchronous offboard, as `gcs lissajous` flies a vehicle that offers it: a PX4-style stream on a loaded
    # machine can starve into a setpoint gap (the flight watch fails it), which is what this test is not about
    overrides = ["fcu.offboard.synchronous=true", *overrides]
    cfg = load_config(SEED, list(overrides), variant=variant)
    with Daemons(variant=variant, overrides=overrides) as d:
        c = OffboardClient(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)
            summary = fly_trajectory(c, reference_from_config(cfg), duration or cfg["scenario.duration_s"])
            c.pump(0.2)
            summary["statustext"] = list(c.statustext)
        finally:
            c.close()
        codes = d.stop()
        summary["exit_codes"] = codes
        summary["fcu_log"], summary["plant_log"] = d.log("fcu"), d.log("plant")
    return summary


@pytest.fixture(scope="module")
def in_process():
    return run_scenario(SEED, quiet=True)["runs"]


@pytest.fixture(scope="module")
def adaptive_flight():
    return fly("adaptive")


@pytest.fixture(scope="module")
def fixed_flight():
    return fly("fixed")


def test_adaptive_flight_matches_in_process_run(adaptive_flight, in_process):
    s = adaptive_flight
    assert s["exit_codes"] == {"plant": 0, "fcu": 0}, s["fcu_log"][-2000:] + s["plant_log"][-2000:]
    assert s["samples"] > 1000  # LOCAL_POSITION_NED at 30 Hz of vehicle time over 60 s
    assert s["final_mass_estimate_kg"] == pytest.approx(4.0, rel=0.01)  # from NAMED_VALUE_FLOAT m_hat
    ref = in_process["adaptive"]
    assert abs(s["rms_position_error_last10s_m"] - ref["rms_position_error_last10s_m"]) < 0.01
    assert s["rms_position_error_last10s_m"] < 0.005


def test_fixed_flight_sags_like_the_in_process_run(fixed_flight, in_process):
    s = fixed_flight
    assert s["exit_codes"] == {"plant": 0, "fcu": 0}
    sag = (4.0 - 3.6) * 9.81 / 2.0
    assert s["mean_position_error_last10s_m"][2] == pytest.approx(sag, rel=0.02)
    assert abs(s["rms_position_error_last10s_m"] - in_process["fixed"]["rms_position_error_last10s_m"]) < 0.01
    assert s["final_mass_estimate_kg"] == pytest.approx(3.6, abs=1e-6)


def test_daemon_logs_report_state_changes(adaptive_flight):
    fcu, plant = adaptive_flight["fcu_log"], adaptive_flight["plant_log"]
    assert "sysid" in fcu and "lockstep" in fcu  # endpoints banner
    # how the lockstep wait waits, as geoadapt/spin.py decides it for this machine (auto by default)
    cpus = usable_cpus()
    for which, log in (("fcu", fcu), ("plant", plant)):
        said = describe_spin("auto", spin_window_s("auto", 0.0003, cpus), cpus)
        assert said in log, (which, said)
    assert "armed at t=" in fcu and "mode OFFBOARD" in fcu
    assert "locked to fcu" in plant and "released launch clamp" in plant


def _takeoff_track(overrides=()):
    """Arm, AUTO.TAKEOFF, and record the plant's ground truth (Zenoh plant/truth, every step) for 8 s of
    vehicle time: {round(t - t_takeoff, 6): (x, y, z)}."""
    from geoadapt.telemetry.publisher import TelemetrySubscriber
    from geoadapt.telemetry.session import open_session, tool_config
    from geoadapt.telemetry.types import TOPIC_TYPES

    with Daemons(variant="adaptive", overrides=["plant.ground.enabled=true", *overrides]) as d:
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        try:
            sub = TelemetrySubscriber(session, f"geoadapt/{d.instance}/plant/truth")
            c = OffboardClient(offboard_url(d.instance))
            try:
                c.wait_vehicle(20)
                c.wait_vehicle_time(1.0)
                c.arm()
                c.takeoff(2.0)
                c.fly_for(8.0)
                c.pump(0.3)
            finally:
                c.close()
            samples = sub.drain()
            sub.close()
        finally:
            session.close()
        log = d.log("fcu")
    # align on the takeoff (the gap between the ARM and TAKEOFF commands varies, the vehicle rests then)
    t_arm = float(log.split("mode AUTO_TAKEOFF at t=")[1].split(" ")[0])
    dec = TOPIC_TYPES["plant/truth"].decode
    out = {}
    for _key, payload, _rx in samples:
        m = dec(payload)
        t = m["timestamp"] * 1e-6 - t_arm
        if 0.0 < t <= 8.0:
            out[round(t, 6)] = tuple(m["position"])
    return out


def test_lockstep_runs_are_deterministic():
    """Same config, same commands: the trajectory after arming is the same to float precision, although
    the commands reach the vehicle at different vehicle times in the two runs (the client is asynchronous),
    and although the second run's daemons busy-poll for each other's answers where the first's may sleep
    (fcu/plant.spin: how they wait is not what they compute)."""
    a = _takeoff_track()
    b = _takeoff_track(["fcu.spin=on", "plant.spin=on"])
    common = sorted(set(a) & set(b))
    assert len(common) > 3000  # every 2 ms step of 8 s, minus what either run missed
    assert min(a[t][2] for t in common) < -1.0  # it really climbed (NED z negative up)
    worst = max(max(abs(p - q) for p, q in zip(a[t], b[t])) for t in common)
    assert worst < 1e-6, worst  # plant/truth positions are float32, as in px4_msgs


def test_bad_config_and_port_in_use_fail_at_start():
    bad = subprocess.run([sys.executable, "-m", "fcu.daemon.main", "--config", SEED, "--set", "fcu.gains.kx=-1"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and "fcu.gains.kx" in bad.stderr
    from daemons import free_instance
    n = free_instance()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 14580 + n))  # the fcu's offboard-link port
    try:
        busy = subprocess.run([sys.executable, "-m", "fcu.daemon.main", "--config", SEED, "--instance", str(n),
                               "--no-telemetry"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    finally:
        s.close()
    assert busy.returncode == 2 and str(14580 + n) in busy.stderr


def test_instance_range_matches_the_sysid_parameter():
    """sysid = 1 + N is also PX4's MAV_SYS_ID (1..250): the highest instance builds its parameter table, the next
    one is refused at start with a clear message instead of crashing later."""
    from fcu.commander import build_param_store
    from geoadapt.config import load_config
    build_param_store(load_config(SEED), sysid=1 + 249)
    for prog in ("fcu", "plant"):
        r = subprocess.run([sys.executable, "-m", f"{prog}.daemon.main", "--config", SEED, "--instance", "250",
                            "--no-telemetry"], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert r.returncode == 2 and "249" in (r.stderr + r.stdout), (prog, r.stderr)
