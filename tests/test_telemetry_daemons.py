"""Zenoh telemetry from the real daemons: completeness at 500 Hz in real time, MCAP content, plots, shutdown."""
import signal
import threading
import time

import numpy as np
import pytest

from daemons import SEED, Daemons
from fcu.core.reference import reference_from_config
from gcs_tools.flying.flight import fly_trajectory
from gcs_tools.telemetry.mcap_io import load_topics, summary
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from gcs_tools.telemetry.plot import plot_mcap
from gcs_tools.telemetry.record import record_to_mcap
from geoadapt.config import load_config
from geoadapt.telemetry.session import tool_config
from geoadapt.telemetry.types import FCU_TOPICS, PLANT_TOPICS

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def real_time_flight(tmp_path_factory):
    """30 s of the seed trajectory at real time (plant.speed_factor = 1), recorded by a separate session (a thread of
    this process). Synchronous offboard: the recorder thread shares this process's GIL with the client, and with
    PX4's rule a loaded machine (load 12) once starved the stream for 0.54 s, an offboard-loss gap."""
    out = tmp_path_factory.mktemp("tel")
    path = out / "flight.mcap"
    cfg = load_config(SEED, variant="adaptive")
    lpn = []
    with Daemons(variant="adaptive", overrides=["plant.speed_factor=1", "fcu.offboard.synchronous=true"]) as d:
        stop = threading.Event()
        res = {}
        rec = threading.Thread(target=lambda: res.setdefault(
            "stats", record_to_mcap(tool_config(d.instance), path, stop, instance=d.instance, connect_timeout=20)))
        rec.start()
        c = OffboardClient(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)  # vehicle time holds at 0 until the flight streams
            fly_trajectory(c, reference_from_config(cfg), 30.0)
            c.pump(0.3)
            lpn = list(c.samples)
        finally:
            c.close()
            stop.set()
            rec.join(15)
    return path, res.get("stats"), lpn, d.instance, out


def test_subscriber_receives_every_fcu_sample_at_500_hz(real_time_flight):
    path, stats, _lpn, inst, _ = real_time_flight
    data = load_topics(path, inst)
    for topic in ("fcu/state", "fcu/estimate", "fcu/control", "fcu/timing"):
        t_us = np.round(data[topic]["_t"] * 1e6).astype(np.int64)
        t_us = t_us[t_us >= t_us.min()]
        expected = (t_us.max() - t_us.min()) // 2000 + 1  # one sample per 2 ms control tick
        got = len(np.unique(t_us))
        assert t_us.max() - t_us.min() > 25e6  # 25+ s of vehicle time recorded
        assert got / expected >= 0.999, (topic, got, expected)


def test_recording_has_every_channel_with_schema_and_matches_mavlink(real_time_flight):
    path, _stats, lpn, inst, _ = real_time_flight
    s = summary(path)
    text = str(s)
    for topic in FCU_TOPICS + PLANT_TOPICS:
        assert f"geoadapt/{inst}/{topic}" in text, topic
    data = load_topics(path, inst)
    # the same state reached us on two independent paths: Zenoh fcu/state and MAVLink LOCAL_POSITION_NED
    st = data["fcu/state"]
    by_ms = {int(round(t * 1000)): p for t, p in zip(st["_t"], st["position"])}
    matched = 0
    for t, x, y, z in lpn:
        p = by_ms.get(int(round(t * 1000)))
        if p is not None:
            assert np.allclose(p, (x, y, z), atol=1e-6), (t, p, (x, y, z))
            matched += 1
    assert matched > 500
    est = data["fcu/estimate"]
    assert est["m_hat"][-1] > 3.9  # converging toward 4 kg
    assert np.all(est["p_hat_eigenvalues"] > 0)


def test_gcs_plot_writes_figures(real_time_flight):
    path, _stats, _lpn, inst, out = real_time_flight
    files = plot_mcap(path, out / "figs", inst, log=lambda *_: None)
    names = {f.name for f in files}
    assert {"position.png", "errors.png", "estimate.png", "divergence.png", "timing.png"} <= names
    assert all(f.stat().st_size > 5000 for f in files)


def test_daemons_exit_quickly_on_sigterm_without_subscribers():
    with Daemons() as d:
        c = OffboardClient(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)
            c.wait_vehicle_time(0.5)
        finally:
            c.close()
        for name in ("fcu", "plant"):
            p = d.procs[name]
            t0 = time.monotonic()
            p.send_signal(signal.SIGTERM)
            p.wait(10)
            dt = time.monotonic() - t0
            assert p.returncode == 0, (name, d.log(name)[-1500:])
            assert dt < 1.0, (name, dt)


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_default_config_session_sees_every_key_of_the_real_daemons(mode):
    """A user's session with zenoh's default configuration plus the one endpoint (zenoh's ``z_sub -e``), in
    peer mode (zenoh's default) and in client mode, receives every key of both real daemons."""
    from test_telemetry_session import default_config, keys_seen

    from geoadapt.telemetry.session import telemetry_endpoint

    with Daemons() as d:
        c = OffboardClient(offboard_url(d.instance))
        try:  # armed, so the controller's topics (reference, errors, control, ...) are published too
            c.wait_vehicle(20)
            c.wait_vehicle_time(0.1)  # the plant feeds the fcu (its HEARTBEAT can come first under load)
            c.arm()
        finally:
            c.close()
        want = {f"geoadapt/{d.instance}/{t}" for t in FCU_TOPICS + PLANT_TOPICS}
        seen = keys_seen(default_config(telemetry_endpoint(d.instance), mode), f"geoadapt/{d.instance}/**", want,
                         timeout=20)
        assert want <= seen, (sorted(want - seen), d.log("plant")[-800:])


def test_plant_keys_come_back_after_an_fcu_restart():
    """The plant is a zenoh client of the fcu's router: when the fcu (the router) restarts, the plant's session
    reconnects by itself, and a default-config (peer) tool that stayed open gets the plant's samples and its
    liveliness token again."""
    import zenoh

    from test_telemetry_session import default_config

    from geoadapt.telemetry.session import telemetry_endpoint

    with Daemons() as d:
        n = d.instance
        got: dict[str, int] = {}
        lock = threading.Lock()

        def on_sample(sample):
            with lock:
                got[str(sample.key_expr)] = got.get(str(sample.key_expr), 0) + 1

        def wait_truth(timeout):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                with lock:
                    if got.get(f"geoadapt/{n}/plant/truth", 0) > 100:
                        return True
                time.sleep(0.05)
            return False

        s = zenoh.open(default_config(telemetry_endpoint(n), "peer"))
        try:
            s.declare_subscriber(f"geoadapt/{n}/plant/**", on_sample)
            assert wait_truth(20), got
            d.stop("fcu")
            d.start("fcu")
            with lock:
                got.clear()
            assert wait_truth(30), (got, d.log("plant")[-1500:])
            alive = {str(r.ok.key_expr) for r in s.liveliness().get(f"geoadapt/{n}/alive/*", timeout=2.0) if r.ok}
            assert f"geoadapt/{n}/alive/plant" in alive, alive
        finally:
            s.close()


def test_a_topic_subscribed_mid_flight_gets_every_step_from_then_on():
    """The fcu encodes only the topics someone subscribes to (TelemetryPublisher.wants): a tool subscribed to one
    topic gets it every control step, and one that subscribes to another topic mid-flight gets that topic every
    step from its first sample on."""
    from geoadapt.telemetry.publisher import TelemetrySubscriber
    from geoadapt.telemetry.session import open_session
    from geoadapt.telemetry.types import TOPIC_TYPES

    with Daemons() as d:
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        try:
            est = TelemetrySubscriber(session, f"geoadapt/{d.instance}/fcu/estimate")
            c = OffboardClient(offboard_url(d.instance))
            try:
                c.wait_vehicle(20)
                c.wait_vehicle_time(1.0)
                state = TelemetrySubscriber(session, f"geoadapt/{d.instance}/fcu/state")
                c.wait_vehicle_time(c.vehicle_ms * 1e-3 + 2.0)
                state.close()
                est.close()
            finally:
                c.close()
        finally:
            session.close()
    e_t = [TOPIC_TYPES["fcu/estimate"].decode(p)["timestamp"] for _k, p, _r in est.drain()]
    s_t = [TOPIC_TYPES["fcu/state"].decode(p)["timestamp"] for _k, p, _r in state.drain()]
    assert len(e_t) > 1000 and len(s_t) > 500
    assert np.all(np.diff(e_t) == 2000), "an estimate sample was lost"
    assert np.all(np.diff(s_t) == 2000), "a state sample was lost after the first"
    assert s_t[0] > e_t[0] and set(s_t) <= set(e_t)
