"""The child processes of a flight and the instance they use: the `plant` and `fcu` daemons (``Children``: start,
watch, stop, their logs), the `gcs record` recorder process, and the instance's ports (``find_free_instance``,
``check_instance_ports``). A child that dies raises ChildDied naming it, its exit code and its last log lines;
a port in use raises PortTaken. Shared by `gcs run` and `gcs fleet`."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from geoadapt.startup import MAX_INSTANCE, validate_links


# The instance's own ports (+ N). Not the GCS port: every instance sends its GCS link to the one
# link.gcs_remote_port (14550), which a ground station holds.
UDP_BASES = ("link.plant_port_base", "link.offboard_port_base",
             "link.offboard_local_port_base", "link.gcs_local_port_base")


class ChildDied(RuntimeError):
    pass


def stop_process(proc: subprocess.Popen, sig: int, timeout: float) -> int:
    """Send ``sig`` to a child still running, give it ``timeout`` seconds to finish, then kill it; its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def _port_free(kind, port, host="127.0.0.1") -> bool:
    s = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:  # a listener is "taken"; connections of a run that ended (TIME_WAIT) are not
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def find_free_instance(cfg, start: int = 0) -> int:
    """Lowest instance N >= start whose every port is free (N <= 249: the system id 1 + N is a MAV_SYS_ID).
    The daemons' own start-up check runs first (geoadapt/startup.py): ConfigError if a port base + N leaves
    1..65535 or a host does not resolve, exactly as `fcu` and `plant` would refuse it."""
    for n in range(start, MAX_INSTANCE + 1):
        validate_links(cfg, n)
        if all(_port_free(socket.SOCK_DGRAM, cfg[k] + n) for k in UDP_BASES) and \
                _port_free(socket.SOCK_STREAM, cfg["link.zenoh_port_base"] + n):
            return n
    raise RuntimeError("no free instance number (all ports 0..249 taken)")


@contextlib.contextmanager
def stop_requests_deferred():
    """SIGINT and SIGTERM that arrive while the block runs are delivered when it ends (to the handlers in place
    then): a child started in it is always recorded before a stop request's handler runs. (Blocking the signals
    instead would hand the blocked mask on to the child.) Main thread only; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {sig: signal.signal(sig, lambda signum, _frame: pending.append(signum))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in pending:
            signal.raise_signal(sig)


class Children:
    """The two daemons of one variant; logs go to DIR/logs/<variant>-<name>.log."""

    def __init__(self, scenario_path, variant, instance, overrides, log_dir):
        self.procs, self.logs = {}, {}
        os.makedirs(log_dir, exist_ok=True)
        try:
            for name in ("plant", "fcu"):
                cmd = [sys.executable, "-m", f"{name}.daemon.main", "--config", scenario_path, "--variant", variant,
                       "--instance", str(instance)]
                for o in overrides:
                    cmd += ["--set", o]
                path = os.path.join(log_dir, f"{variant}-{name}.log")
                self.logs[name] = path
                with open(path, "w") as fh, stop_requests_deferred():  # a stop request waits until the child is ours
                    self.procs[name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                                        env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                                        start_new_session=True)  # Ctrl-C is ours to forward
        except BaseException:
            # `gcs run` stops a variant's worker (SIGTERM → SystemExit) when another variant failed; arriving while
            # the daemons start, it must not leave the one already started running on its own session
            self.stop(timeout=3.0)
            raise

    def check(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise ChildDied(f"{name} exited with code {p.returncode}:\n{self.tail(name)}")

    def tail(self, name, n=8) -> str:
        try:
            with open(self.logs[name]) as fh:
                return "".join(fh.readlines()[-n:])
        except OSError:
            return ""

    def stop(self, timeout=5.0) -> dict:
        codes = {}
        for name in ("fcu", "plant"):
            p = self.procs.get(name)
            if p is not None:
                codes[name] = stop_process(p, signal.SIGINT, timeout)  # the daemons' clean stop
        return codes

    def fcu_exit_stats(self) -> dict:
        """The counters of the fcu's last line ("... exiting: steps=... sync_waits=..."), numbers only."""
        try:
            with open(self.logs["fcu"]) as fh:
                lines = [ln for ln in fh if " exiting: " in ln]
        except OSError:
            return {}
        out = {}
        for word in (lines[-1].split(" exiting: ", 1)[1].split() if lines else []):
            k, _, v = word.partition("=")
            try:
                out[k] = float(v.rstrip("s")) if "." in v else int(v)
            except ValueError:
                pass
        return out

    def plant_stats(self) -> dict:
        try:
            with open(self.logs["plant"]) as fh:
                lines = [ln for ln in fh if " stats {" in ln]
            return json.loads(lines[-1].split(" stats ", 1)[1]) if lines else {}
        except (OSError, ValueError):
            return {}


RECORDER_QUIET_S = 15.0  # a recorder whose daemons are gone stops by itself, even if nobody is left to stop it
RECORDER_CATCH_UP_S = 20.0  # wall time a recorder gets to receive a flight's last vehicle time (finish_recorder)


def launch_recorder(mcap_path, instance, port_base, log_path, timeout=30.0) -> subprocess.Popen:
    """`gcs record` as its own process (its own GIL: the offboard client in this process must never wait
    behind the recorder's ~20 000 samples/s). It connects once the fcu's router is up: launch it first, so its
    start-up overlaps the daemons' instead of running while the plant already steps the clamped vehicle."""
    fh = open(log_path, "w")  # noqa: SIM115 - handed to the child
    try:
        return subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "record", mcap_path, "--instance",
                                 str(instance), "--port-base", str(port_base), "--connect-timeout", str(timeout),
                                 "--until-quiet", str(RECORDER_QUIET_S), "--parent-pid", str(os.getpid()),
                                 "--stdin-control", "--until-timeout", str(RECORDER_CATCH_UP_S)],
                                stdin=subprocess.PIPE, stdout=fh, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                start_new_session=True)
    finally:
        fh.close()


def wait_recorder(proc, log_path, timeout=30.0, check=None) -> None:
    """Until the recorder says it is subscribed (from then on nothing published is missed)."""
    end = time.monotonic() + timeout
    while True:
        with open(log_path) as f:
            if "gcs record: subscribed" in f.read():
                return
        if proc.poll() is not None or time.monotonic() > end:
            with open(log_path) as f:
                raise ChildDied(f"recorder exited with code {proc.returncode}:\n{f.read()[-2000:]}")
        if check is not None:
            check()
        time.sleep(0.05)


def finish_recorder(proc, t_end_s: float, suffixes, timeout=RECORDER_CATCH_UP_S) -> int:
    """Let the recorder record every key ending in one of ``suffixes`` up to vehicle time ``t_end_s``, then
    finish: under load the daemons' telemetry reaches it seconds after the flight (a SIGTERM at the flight's
    end cut a recording 1.5 s of vehicle time short, and its "last 10 s" with it). It gives up after
    ``timeout`` s (its log says which key lagged); SIGTERM after that."""
    if proc.poll() is None and proc.stdin is not None:
        try:
            proc.stdin.write(f"until {t_end_s!r} {' '.join(suffixes)}\n".encode())
            proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            return proc.wait(timeout + 5.0)
        except subprocess.TimeoutExpired:
            pass
    return stop_recorder(proc)


def stop_recorder(proc, timeout=20.0) -> int:
    """SIGTERM: the recorder drains what arrived, finishes the MCAP file and closes its session (one still
    importing, before its handler is in place, just ends: it had recorded nothing)."""
    code = stop_process(proc, signal.SIGTERM, timeout)
    if proc.stdin is not None and not proc.stdin.closed:
        proc.stdin.close()
    return code


class PortTaken(RuntimeError):
    pass


def check_instance_ports(cfg, n) -> None:
    for k in UDP_BASES:
        if not _port_free(socket.SOCK_DGRAM, cfg[k] + n):
            raise PortTaken(f"instance {n}: UDP port 127.0.0.1:{cfg[k] + n} ({k} + {n}) is already in use")
    if not _port_free(socket.SOCK_STREAM, cfg["link.zenoh_port_base"] + n):
        raise PortTaken(f"instance {n}: TCP port 127.0.0.1:{cfg['link.zenoh_port_base'] + n} (zenoh) is already in use")
