"""End to end: synthetic fcu (router) + plant (client) processes at 500 Hz for 5 s -> `gcs record` -> MCAP -> `gcs plot`;
`gcs telemetry` plain output; SIGINT closes a recording cleanly; plot functions on plain arrays."""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gcs_tools.analysis import inertia, resample
from gcs_tools.cli import call
from gcs_tools.telemetry import figures, plot, record
from gcs_tools.telemetry import view as telemetry_view
from gcs_tools.telemetry.mcap_io import TelemetryMcapWriter, iter_messages, load_topics, summary
from geoadapt.telemetry.keys import split_key
from geoadapt.telemetry.synthetic import encoded, free_port_base, read_event, sample, spawn
from geoadapt.telemetry.types import TOPIC_TYPES

RATE = 500
COUNT = 2500  # 5 s


def _parse(module, argv):
    parser = argparse.ArgumentParser(prog="gcs")
    sub = parser.add_subparsers(dest="command")
    module.register(sub)
    return parser.parse_args(argv)


def _cleanup(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.terminate()
    for p in procs:
        if p is None:
            continue
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        if p.stdout:
            p.stdout.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """`gcs record` (in a thread, as a client) of 2500 ticks of every topic from the two synthetic daemons."""
    out = tmp_path_factory.mktemp("rec") / "run.mcap"
    port_base = free_port_base()
    # quiet for 3 s = done: a publisher starved for 0.6 s on a loaded machine (load 11 on 2 cores) once ended the
    # recording 1008 samples early
    args = _parse(record, ["record", str(out), "--port-base", str(port_base), "--until-quiet", "3",
                           "--duration", "40"])
    result = {}
    rec = threading.Thread(target=lambda: result.setdefault("rc", call(args)))
    fcu = plant = None
    try:
        rec.start()  # before the router exists: the recorder retries until it is up
        fcu = spawn("fcu", port_base, "--rate", str(RATE), "--count", str(COUNT), "--wait-match", "15", "--linger", "4")
        plant = spawn("plant", port_base, "--rate", str(RATE), "--count", str(COUNT), "--wait-match", "15")
        events = {}
        for name, p in (("fcu", fcu), ("plant", plant)):
            assert read_event(p)["event"] == "ready"
            events[name] = read_event(p, timeout=20)
            assert events[name] == {"event": "matched", "ok": True}, name
        for name, p in (("fcu", fcu), ("plant", plant)):
            done = read_event(p, timeout=30)
            assert done["event"] == "done" and done["ticks"] == COUNT and done["dropped"] == 0, done
        rec.join(45)
        assert not rec.is_alive()
        assert result["rc"] == 0
    finally:
        _cleanup(fcu, plant)
        rec.join(45)
    return out


def test_every_channel_with_ros2msg_schema_and_cdr(recording):
    s = summary(recording)
    assert set(s) == {f"geoadapt/0/{t}" for t in TOPIC_TYPES}
    for key, ch in s.items():
        mt = TOPIC_TYPES[split_key(key)[1]]
        assert ch["schema"] == mt.schema_name
        assert ch["schema_encoding"] == "ros2msg" and ch["message_encoding"] == "cdr"
    # the schema data is the .msg text itself
    from mcap.reader import make_reader

    with open(recording, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"   # Foxglove's ROS 2 profile
        summ = reader.get_summary()
    from gcs_tools.telemetry.mcap_tf import TF_MSG_TEXT, TF_SCHEMA_NAME

    for sch in summ.schemas.values():
        if sch.name == TF_SCHEMA_NAME:  # the /tf channel the recorder derives from plant/truth
            assert sch.data.decode() == TF_MSG_TEXT
            continue
        assert sch.data.decode() == next(t.msg_text for t in TOPIC_TYPES.values() if t.schema_name == sch.name)
    assert set(summary(recording, derived=True)) - set(s) == {"/tf"}


def test_at_least_99_9_percent_recorded_and_values_exact(recording):
    counts = {}
    last_seq = {}
    for key, schema_name, log_time, publish_time, data in iter_messages(recording):
        topic = split_key(key)[1]
        mt = TOPIC_TYPES[topic]
        decoded = mt.decode(data)
        seq = decoded["timestamp"] * RATE // 1_000_000
        assert publish_time == decoded["timestamp"] * 1000          # vehicle µs -> ns
        assert log_time == publish_time                             # log_time: vehicle time too (the default)
        assert seq > last_seq.get(key, -1)                          # in order, no duplicates
        last_seq[key] = seq
        counts[key] = counts.get(key, 0) + 1
        want = sample(topic, seq, RATE, COUNT / RATE / 2)
        assert data == encoded(topic, seq, RATE, COUNT / RATE / 2)  # byte-exact
        for f in mt.fields:                                         # and value-exact after decoding
            if f.name == "version":
                continue
            w = want[f.name] if f.count else [want[f.name]]
            g = decoded[f.name] if f.count else [decoded[f.name]]
            for a, b in zip(w, g):
                if f.type == "float32":
                    a = float(np.float32(a))
                if isinstance(a, float) and math.isnan(a):
                    assert math.isnan(b)
                else:
                    assert a == b, (key, f.name, seq)
    assert len(counts) == len(TOPIC_TYPES)
    for key, n in counts.items():
        assert n >= 0.999 * COUNT, (key, n)


def test_load_topics_columns(recording):
    data = load_topics(recording)
    assert data["_errors"]["count"][0] == 0
    st = data["fcu/state"]
    assert st["position"].shape[1] == 3 and st["q"].shape[1] == 4
    assert np.all(np.diff(st["_t"]) > 0) and st["_t"][0] == pytest.approx(0.0, abs=0.01)
    assert data["plant/inertia"]["mass"].min() == 4.0 and data["plant/inertia"]["mass"].max() == 4.5


def test_gcs_plot_writes_pngs(recording, tmp_path):
    out = tmp_path / "figs"
    assert call(_parse(plot, ["plot", str(recording), "--out", str(out)])) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == ["divergence.png", "errors.png", "estimate.png", "position.png", "timing.png"]
    for p in out.iterdir():
        blob = p.read_bytes()
        assert blob[:8] == b"\x89PNG\r\n\x1a\n" and len(blob) > 10_000


def test_gcs_plot_bad_input(tmp_path):
    assert call(_parse(plot, ["plot", str(tmp_path / "missing.mcap"), "--out", str(tmp_path)])) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert call(_parse(plot, ["plot", str(junk), "--out", str(tmp_path)])) == 1
    empty = tmp_path / "empty.mcap"
    TelemetryMcapWriter(empty).close()
    assert call(_parse(plot, ["plot", str(empty), "--out", str(tmp_path / "e")])) == 1


def test_writer_keeps_unknown_keys_and_instances_apart(tmp_path):
    path = tmp_path / "mixed.mcap"
    with TelemetryMcapWriter(path) as w:
        w.write("other/thing", b"\x01\x02", 10)
        for seq in range(3):
            w.write("geoadapt/1/fcu/timing", encoded("fcu/timing", seq), 100 + seq)
            w.write("geoadapt/2/fcu/timing", encoded("fcu/timing", seq + 10), 200 + seq)
    s = summary(path)
    assert s["other/thing"]["schema"] is None and s["other/thing"]["messages"] == 1
    assert load_topics(path)["fcu/timing"]["steps"].tolist() == [0, 1, 2]          # lowest instance by default
    assert load_topics(path, 2)["fcu/timing"]["steps"].tolist() == [10, 11, 12]


def test_gcs_telemetry_plain_output():
    port_base = free_port_base()
    fcu = plant = view = None
    try:
        fcu = spawn("fcu", port_base, "--rate", "100")
        plant = spawn("plant", port_base, "--rate", "100")
        assert read_event(fcu)["event"] == "ready" and read_event(plant)["event"] == "ready"
        code = ("import argparse, sys\nfrom gcs_tools.telemetry import view as telemetry_view\n"
                "p = argparse.ArgumentParser(); telemetry_view.register(p.add_subparsers())\n"
                f"a = p.parse_args(['telemetry', '--port-base', '{port_base}', '--duration', '1.2'])\n"
                "sys.exit(a.func(a))\n")
        view = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
        assert view.returncode == 0, view.stderr
        lines = view.stdout.splitlines()
        last = {}
        for line in lines:
            key, rate, hz, *rest = line.split()
            assert hz == "Hz"
            last[key] = (float(rate), " ".join(rest))
        assert set(last) == {f"geoadapt/0/{t}" for t in TOPIC_TYPES}
        for key, (rate, text) in last.items():
            assert 50 < rate < 200, (key, rate)    # published at 100 Hz
        assert "m_hat=" in last["geoadapt/0/fcu/estimate"][1]
        assert "nav_state=14" in last["geoadapt/0/fcu/status"][1]
    finally:
        _cleanup(fcu, plant)


def test_gcs_telemetry_no_router_is_a_clear_error():
    args = _parse(telemetry_view, ["telemetry", "--port-base", str(free_port_base()), "--duration", "0.3"])
    assert call(args) == 1


def test_record_sigint_finishes_the_file(tmp_path):
    port_base = free_port_base()
    out = tmp_path / "sig.mcap"
    fcu = rec = None
    try:
        fcu = spawn("fcu", port_base, "--rate", "200")
        assert read_event(fcu)["event"] == "ready"
        code = ("import argparse, sys\nfrom gcs_tools.telemetry import record\n"
                "p = argparse.ArgumentParser(); record.register(p.add_subparsers())\n"
                f"a = p.parse_args(['record', {str(out)!r}, '--port-base', '{port_base}'])\n"
                "sys.exit(a.func(a))\n")
        rec = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        head = []
        for line in rec.stderr:  # SIGINT once it records, not after a fixed sleep (imports are slow under load)
            head.append(line)
            if "gcs record: subscribed" in line:
                break
        time.sleep(0.5)
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=10)
        err = "".join(head) + err
        assert rec.returncode == 0, err
        assert "stop_event" in err
        s = summary(out)   # a finished file has a summary section
        assert s["geoadapt/0/fcu/state"]["messages"] > 50
    finally:
        _cleanup(fcu, rec)


def test_record_with_no_router_gives_up_and_exits_1(tmp_path):
    """No router: `gcs record` stops after its connect timeout (a finite default) and exits 1 with one line."""
    args = _parse(record, ["record", str(tmp_path / "x.mcap"), "--duration", "1"])
    assert args.connect_timeout == record.CONNECT_TIMEOUT_S and 0 < args.connect_timeout <= 30
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "record", str(tmp_path / "x.mcap"), "--duration", "1",
                        "--port-base", str(free_port_base()), "--connect-timeout", "0.5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    errors = [line for line in r.stderr.splitlines() if "no zenoh router" in line]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr


def test_record_with_nothing_published_exits_1(tmp_path):
    """A router but no publisher: the recording ends at --duration with 0 messages, and that is exit 1."""
    import zenoh

    from geoadapt.telemetry.session import daemon_config

    port_base = free_port_base()
    router = zenoh.open(daemon_config(0, "fcu", port_base))
    try:
        args = _parse(record, ["record", str(tmp_path / "empty.mcap"), "--port-base", str(port_base),
                               "--duration", "0.5", "--connect-timeout", "10"])
        assert call(args) == 1
    finally:
        router.close()
    assert summary(tmp_path / "empty.mcap") == {}  # the file is still finished


# --- plot functions on plain arrays ---------------------------------------------------------------------------------

def test_divergence_matches_closed_form_for_diagonal_inertia():
    m, j = np.array([4.0, 2.0]), np.array([[0.08, 0.08, 0.14, 0, 0, 0], [0.1, 0.2, 0.25, 0, 0, 0]])
    mh, jh = np.array([3.6, 2.0]), np.array([[0.07, 0.07, 0.13, 0, 0, 0], [0.1, 0.2, 0.25, 0, 0, 0]])
    d = inertia.divergence(m, j, mh, jh)

    def closed(m, j, mh, jh):   # P, P_hat diagonal: sum log(b/a) + a/b - 1 over the 4 diagonal entries
        sig = 0.5 * sum(j[:3]) - np.array(j[:3])
        sigh = 0.5 * sum(jh[:3]) - np.array(jh[:3])
        a, b = np.append(sig, m), np.append(sigh, mh)
        return float(np.sum(np.log(b / a) + a / b - 1))

    assert d[0] == pytest.approx(closed(m[0], j[0], mh[0], jh[0]), rel=1e-12)
    assert d[0] > 0 and d[1] == pytest.approx(0.0, abs=1e-12)
    # a full (non-diagonal) inertia: D >= 0, 0 only at equality, invariant to nothing but the truth
    jf = np.array([[0.1, 0.12, 0.15, 0.01, -0.005, 0.002]])
    assert inertia.divergence([3.0], jf, [3.0], jf)[0] == pytest.approx(0.0, abs=1e-12)
    assert inertia.divergence([3.0], jf, [3.3], jf * 1.05)[0] > 0
    # not positive definite (triangle inequality broken) -> NaN, not a number that looks right
    assert np.isnan(inertia.divergence([3.0], [[0.1, 0.1, 0.5, 0, 0, 0]], [3.0], jf)[0])


def test_zero_order_hold():
    out = resample.zero_order_hold([0.0, 1.0, 1.5, 2.0, 9.0], [1.0, 2.0], [10.0, 20.0])
    assert np.isnan(out[0]) and out[1:].tolist() == [10.0, 10.0, 20.0, 20.0]


def test_plot_functions_on_arrays(tmp_path):
    t = np.linspace(0, 2, 50)
    x = np.stack([np.sin(t), np.cos(t), t], axis=1)
    files = [
        figures.plot_position(t, x, t, x + 0.1, tmp_path / "p.png"),
        figures.plot_errors(t, x, x * 0.1, tmp_path / "e.png"),
        figures.plot_estimate(t, 4 + 0 * t, np.tile([0.08, 0.08, 0.14, 0, 0, 0], (50, 1)), tmp_path / "m.png"),
        figures.plot_divergence(t, np.exp(-t), tmp_path / "d.png"),
        figures.plot_timing(0.002 + 1e-5 * np.sin(t), tmp_path / "t.png", compute_s=1e-4 + 0 * t, nominal_s=0.002),
    ]
    for f in files:
        assert f.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match=r"position: expected shape \(n, 3\)"):
        figures.plot_position(t, x[:, :2], t, x, tmp_path / "bad.png")


def test_recorder_stops_with_its_parent(tmp_path):
    """`gcs record --parent-pid PID` exits by itself when the process that started it dies (a runner killed
    with SIGKILL must not leave a recorder behind), finishing its file."""
    out = tmp_path / "orphan.mcap"
    launcher = (
        "import os, subprocess, sys\n"
        f"p = subprocess.Popen([sys.executable, '-m', 'gcs_tools.cli', 'record', {str(out)!r}, '--port-base', "
        f"'{free_port_base()}', '--connect-timeout', '120', '--parent-pid', str(os.getpid())], start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        "print(p.pid, flush=True)\n"
    )
    parent = subprocess.run([sys.executable, "-c", launcher], capture_output=True, text=True, timeout=30)
    pid = int(parent.stdout.split()[0])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail("the orphaned recorder did not stop")


def test_vehicle_time_target_and_its_control_line():
    """`gcs record --stdin-control`'s stop rule: every key ending in a suffix recorded up to T; a key not seen
    lags; the control line is parsed strictly."""
    target = record.VehicleTimeTarget(timeout_s=5.0)
    assert target.lagging({"geoadapt/3/plant/truth": 1}) == {}  # no target yet: nothing to wait for
    target.set(2.0, ["plant/truth", "fcu/state"])
    newest = {"geoadapt/3/plant/truth": 2_000_000_000, "geoadapt/3/fcu/state": 1_990_000_000}
    assert target.lagging(newest) == {"fcu/state": pytest.approx(1.99)}
    newest["geoadapt/3/fcu/state"] = 2_000_000_000
    assert target.lagging(newest) == {}
    assert target.lagging({"geoadapt/3/plant/truth": 3_000_000_000}) == {"fcu/state": None}
    # a suffix matches whole key segments only: "truth" is not "plant/truth"'s lookalike "xplant/truth"
    assert target.lagging({"geoadapt/3/xplant/truth": 3_000_000_000, "geoadapt/3/fcu/state": 3_000_000_000}) == {
        "plant/truth": None}
    assert record.parse_control_line("until 21.02 plant/truth fcu/status\n") == (21.02, ["plant/truth", "fcu/status"])
    for bad in ("until 3", "stop 3 plant/truth", "until nan plant/truth", "until -1 plant/truth",
                "until inf plant/truth", "until x plant/truth"):
        with pytest.raises(ValueError):
            record.parse_control_line(bad)


def test_record_until_vehicle_time_from_stdin(tmp_path):
    """The way `gcs run` finishes a recording: told on stdin to record up to vehicle time T, the recorder
    ignores a bad line, keeps recording until the publisher's stamps reach T (here 2 s of a 200 Hz publisher,
    told after 0.3 s), then stops by itself with every sample up to T in the file."""
    port_base = free_port_base()
    out = tmp_path / "until.mcap"
    fcu = rec = None
    try:
        fcu = spawn("fcu", port_base, "--rate", "200", "--wait-match", "30")  # publishes once the recorder is there
        assert read_event(fcu)["event"] == "ready"
        rec = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "record", str(out), "--port-base",
                                str(port_base), "--stdin-control", "--until-timeout", "60"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        head = []
        for line in rec.stderr:
            head.append(line)
            if "gcs record: subscribed" in line:
                break
        time.sleep(0.3)
        rec.stdin.write("until soon fcu/state\nuntil 2.0 fcu/state\n")
        rec.stdin.flush()
        _, err = rec.communicate(timeout=60)
        err = "".join(head) + err
        assert rec.returncode == 0, err
        assert "(vehicle_time)" in err and "not reached" not in err, err
        assert "gcs record: stdin: could not convert string to float: 'soon'" in err  # said, not fatal
        stamps = [log_ns for key, _, log_ns, _, _ in iter_messages(out) if key == "geoadapt/0/fcu/state"]
        assert max(stamps) >= 2_000_000_000
        assert len([s for s in stamps if s <= 2_000_000_000]) == 401  # seq 0..400 at 200 Hz: none lost
    finally:
        _cleanup(fcu, rec)


def test_flight_log_counts_the_samples_after_a_recording_that_ends_early(tmp_path):
    """A recording cut 0.5 s before the flight's end (what a recorder stopped at a wall-clock moment leaves when
    the daemons' telemetry lags) is not a shorter flight: the 50 grid times after its end count as missing, and
    the log says where the recording ends. The whole flight recorded: nothing missing."""
    from gcs_tools.telemetry.flight_log import flight_log_from_recording

    rate = 500
    for name, last_s, want_missing in (("cut", 1.5, 50), ("whole", 2.2, 0)):
        path = tmp_path / f"{name}.mcap"
        with TelemetryMcapWriter(path) as w:
            for seq in range(int(last_s * rate) + 1):
                for topic in ("plant/truth", "plant/inertia", "fcu/reference", "fcu/estimate", "fcu/errors"):
                    w.write(f"geoadapt/0/{topic}", encoded(topic, seq, rate), seq)
        log = flight_log_from_recording(path, 0, 0.0, 2.0)
        assert log.extra["truth_samples_missing"] == want_missing, name
        assert log.extra["recorded_until_s"] == pytest.approx(min(last_s, 2.0)), name


def test_report_names_an_incomplete_recording():
    from gcs_tools.telemetry.report import incomplete_lines, incomplete_text

    runs = {"adaptive": {"truth_samples_missing": 0}, "fixed": {"truth_samples_missing": 146,
                                                              "recorded_until_s": 18.54, "duration_s": 20.0}}
    assert incomplete_text("adaptive", runs["adaptive"]) is None
    text = incomplete_text("fixed", runs["fixed"])
    assert "146" in text and "18.54 s of 20 s" in text
    assert incomplete_lines(runs)[0] == "## Incomplete recording" and incomplete_lines({"a": {}}) == []
