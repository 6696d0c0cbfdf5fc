"""benchmarks/soak.py end to end, shortened to seconds: it starts the daemons free-running behind two fault
proxies, samples them, and writes strict JSON and the three figures. (The 10-minute soak itself is run by
hand: `benchmarks/soak.py --minutes 10`; its verdict is not asserted here, a short run is not a soak.)"""
import json
import os
import signal
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROCS = ("fcu", "plant", "proxy_plant", "proxy_offboard")


def test_soak_script_samples_the_daemons_and_writes_json_and_figures(tmp_path):
    out, figs = tmp_path / "soak", tmp_path / "figs"
    cmd = [sys.executable, os.path.join(ROOT, "benchmarks", "soak.py"), "--minutes", "0.2", "--warmup-s", "4",
           "--sample-s", "2", "--out", str(out), "--figures", str(figs), "--quiet"]
    # own process group: if it hangs, the daemons and proxies it started go with it
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    try:
        text, _ = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    assert p.returncode in (0, 1), text  # 0 pass, 1 fail: both are verdicts; anything else is a crash
    with open(out / "soak.json") as fh:
        r = json.load(fh, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert ("soak: PASS" if r["pass"] else "soak: FAIL") in text

    assert r["exit_codes"] == {"plant": 0, "fcu": 0, "proxy_plant": 0, "proxy_offboard": 0}, text
    assert r["log_events"]["tracebacks"] == 0
    samples = r["samples"]
    assert len(samples) >= 5
    assert [s["t_s"] for s in samples] == sorted(s["t_s"] for s in samples)
    n = r["config"]["instance"]
    for s in samples:
        assert set(s["rss_kib"]) == set(PROCS) and all(v > 1000 for v in s["rss_kib"].values()), s["rss_kib"]
        # the daemons' own sockets, found by inode: offboard and GCS (and the plant link) of the fcu, the plant's
        assert {str(14580 + n), str(18570 + n)} < set(s["udp"]["fcu"]) and str(4560 + n) in s["udp"]["plant"], s["udp"]
        assert s["fcu_timing_samples"] > 0 and 0 < s["fcu_period_us"]["p50"] <= s["fcu_period_us"]["p99"]
    # the faults were really injected, on both links, both directions
    assert all(v > 0 for v in r["summary"]["proxy_drops"].values()), r["summary"]["proxy_drops"]
    assert set(r["checks"]) == {"rss_within_tolerance", "no_failsafe", "queues_not_growing", "clean_exit"}
    assert r["checks"]["clean_exit"] is True
    assert r["pass"] == all(r["checks"].values())
    assert set(r["summary"]["rss"]) == set(PROCS)
    for name in ("soak_rss.png", "soak_loop_period.png", "soak_tracking_error.png"):
        data = (figs / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
