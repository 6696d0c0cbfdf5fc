"""gcs run's child processes: a stop request that arrives while the daemons start leaves none behind."""
import subprocess
import sys
import textwrap

import pytest

from gcs_tools.flying import children


def test_a_stop_while_the_daemons_start_stops_the_one_already_started(tmp_path, monkeypatch):
    """The worker of a variant is terminated (SystemExit from its SIGTERM handler) after its plant started and
    before its fcu did: the plant is stopped, not left running in its own session."""
    real_popen = subprocess.Popen
    started = []

    def popen(cmd, **kw):
        if "plant.daemon.main" in cmd:
            p = real_popen([sys.executable, "-c", "import time; time.sleep(60)"], **kw)
            started.append(p)
            return p
        raise SystemExit(143)  # the stop request, while the fcu starts

    monkeypatch.setattr(children.subprocess, "Popen", popen)
    with pytest.raises(SystemExit):
        children.Children("scenario.toml", "adaptive", 7, [], str(tmp_path / "logs"))
    assert len(started) == 1 and started[0].poll() is not None  # stopped and reaped


def test_stop_requests_wait_until_the_block_ends():
    """SIGTERM inside `stop_requests_deferred` runs its handler only once the block has ended."""
    code = textwrap.dedent("""
        import os, signal, sys
        from gcs_tools.flying.children import stop_requests_deferred
        def handler(signum, frame):
            print("handler", flush=True)
            sys.exit(3)
        signal.signal(signal.SIGTERM, handler)
        with stop_requests_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            print("still in the block", flush=True)
        print("not reached", flush=True)
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    assert r.stdout.split() == ["still", "in", "the", "block", "handler"]
