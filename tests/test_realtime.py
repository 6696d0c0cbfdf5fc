"""geoadapt/realtime.py: the loop thread's SCHED_FIFO (fcu.realtime / plant.realtime = auto | on | off).

Pure parts run in a thread of their own (the policy is per thread, and pytest's must stay fair-scheduled); the daemons
are started as processes and their threads' policies read from /proc, against what their start-up line says.
Refusal is produced for real: a child process that is not root and has an RLIMIT_RTPRIO of 0 may not use SCHED_FIFO.
"""
import os
import subprocess
import sys
import threading
import time

import pytest

from daemons import ROOT, SEED, Daemons
from geoadapt.config import ConfigError, load_config
from geoadapt.realtime import RealtimeRefused, check_mode, make_loop_realtime

RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="scheduling policies are Linux's")


def in_thread(fn):
    """Run ``fn`` in a new thread and return what it returned (or raise what it raised)."""
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["error"] = exc

    t = threading.Thread(target=run)
    t.start()
    t.join(10)
    if "error" in box:
        raise box["error"]
    return box["value"]


def policy_now() -> int:
    return os.sched_getscheduler(0) & ~RESET


def unprivileged():
    """preexec_fn: no real-time priority for the program this child execs (RLIMIT_RTPRIO 0, and, for root, no
    CAP_SYS_NICE: dropped from the bounding set, which takes effect at the exec)."""
    import ctypes
    import resource
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    if os.geteuid() == 0:
        PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23  # prctl(2), capabilities(7)
        if ctypes.CDLL(None, use_errno=True).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP, CAP_SYS_NICE)")


def thread_policies(pid: int) -> dict[int, int]:
    """tid -> scheduling policy (proc(5) /proc/PID/task/TID/stat field 41) of every thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        out[int(tid)] = int(fields[41 - 3])
    return out


def wait_for_line(d: Daemons, which: str, needle: str, timeout: float = 30.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for line in d.log(which).splitlines():
            if needle in line:
                return line
        if d.procs[which].poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"no {needle!r} in the {which} log:\n{d.log(which)}")


@pytest.mark.parametrize("key", ["fcu.realtime", "plant.realtime"])
def test_config_names_the_key_of_a_bad_mode_or_priority(key):
    cfg = load_config(SEED, [])
    assert cfg[key] == "auto" and cfg[key + "_priority"] == 10
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(SEED, [f"{key}=always"])
    for bad in (0, 99, 1e38):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.") + "_priority"):
            load_config(SEED, [f"{key}_priority={bad}"])
    with pytest.raises(ValueError, match="auto, on, off"):
        check_mode("always", 10, key)
    with pytest.raises(ValueError, match=r"\[1, 98\]"):
        check_mode("on", 99, key)


def test_off_never_asks():
    outcome, policy = in_thread(lambda: (make_loop_realtime("off", 10, "fcu.realtime", free_running=True), policy_now()))
    assert not outcome.applied and policy == os.SCHED_OTHER
    assert outcome.describe("fcu.realtime") == "loop thread fair-scheduled (fcu.realtime=off)"


def test_auto_makes_only_the_calling_thread_fifo():
    def body():
        outcome = make_loop_realtime("auto", 7, "plant.realtime", free_running=True)
        seen = {"self": policy_now(), "prio": os.sched_getparam(0).sched_priority}
        child = threading.Thread(target=lambda: seen.__setitem__("child", policy_now()))
        child.start()
        child.join()
        return outcome, seen

    outcome, seen = in_thread(body)
    assert policy_now() == os.SCHED_OTHER  # this (pytest's) thread is untouched
    if outcome.applied:  # root or CAP_SYS_NICE, as on this project's machines
        assert seen["self"] == os.SCHED_FIFO and seen["prio"] == 7
        assert seen["child"] == os.SCHED_OTHER  # SCHED_RESET_ON_FORK: what the loop starts is fair-scheduled
        assert outcome.describe("plant.realtime") == "loop thread SCHED_FIFO priority 7 (plant.realtime=auto)"
    else:  # refused: the fallback, with the reason
        assert seen["self"] == os.SCHED_OTHER and "refused" in outcome.reason


REFUSED = """
import os, sys
from geoadapt.realtime import RealtimeRefused, make_loop_realtime
auto = make_loop_realtime("auto", 10, "fcu.realtime", free_running=True)
print("auto", auto.applied, os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0), auto.reason)
try:
    make_loop_realtime("on", 10, "fcu.realtime", free_running=False)
    print("on applied")
except RealtimeRefused as exc:
    print("on refused:", exc)
"""


def test_a_refusal_falls_back_on_auto_and_fails_on_on():
    out = subprocess.run([sys.executable, "-c", REFUSED], capture_output=True, text=True, timeout=60, cwd=ROOT,
                         preexec_fn=unprivileged, env=dict(os.environ, PYTHONPATH=ROOT))
    assert out.returncode == 0, out.stderr
    auto, on = out.stdout.splitlines()
    assert auto.startswith(f"auto False {os.SCHED_OTHER} SCHED_FIFO refused"), auto
    assert on.startswith("on refused: fcu.realtime=on but SCHED_FIFO refused") and "fcu.realtime=auto" in on, on


def test_auto_in_lockstep_stays_fair_and_on_applies_there():
    """auto: a lockstep loop has no deadline, and its partners (client, recorder) are fair-scheduled."""
    assert not make_loop_realtime("auto", 10, "fcu.realtime", free_running=False).applied
    assert make_loop_realtime("auto", 10, "fcu.realtime", free_running=False).describe("fcu.realtime") == \
        "loop thread fair-scheduled (fcu.realtime=auto: lockstep)"
    try:
        outcome, policy = in_thread(lambda: (make_loop_realtime("on", 10, "fcu.realtime", free_running=False),
                                             policy_now()))
    except RealtimeRefused as exc:  # an unprivileged machine: on never falls back
        assert "fcu.realtime=on" in str(exc)
    else:
        assert outcome.applied and policy == os.SCHED_FIFO


@pytest.mark.parametrize("lockstep", [False, True])
def test_daemons_loop_threads_are_scheduled_as_their_start_up_lines_say(lockstep):
    mode = [f"fcu.lockstep={str(lockstep).lower()}", f"plant.lockstep={str(lockstep).lower()}"]
    with Daemons(overrides=mode) as d:
        for which in ("plant", "fcu"):
            line = wait_for_line(d, which, "loop thread")
            pid = d.procs[which].pid
            policies = thread_policies(pid)
            assert len(policies) > 1  # the telemetry and Zenoh threads
            others = [p for tid, p in policies.items() if tid != pid]
            assert set(others) == {os.SCHED_OTHER}, policies  # only the loop's thread changes
            if lockstep:
                assert f"loop thread fair-scheduled ({which}.realtime=auto: lockstep)" in line, line
                assert policies[pid] == os.SCHED_OTHER
            elif f"loop thread SCHED_FIFO priority 10 ({which}.realtime=auto)" in line:
                assert policies[pid] == os.SCHED_FIFO, (line, policies)
            else:
                assert f"loop thread fair-scheduled ({which}.realtime=auto: SCHED_FIFO refused" in line, line
                assert policies[pid] == os.SCHED_OTHER


def test_off_keeps_the_daemons_fair_scheduled():
    with Daemons(overrides=["fcu.realtime=off", "plant.realtime=off"]) as d:
        for which in ("plant", "fcu"):
            line = wait_for_line(d, which, "loop thread")
            assert f"loop thread fair-scheduled ({which}.realtime=off)" in line
            assert set(thread_policies(d.procs[which].pid).values()) == {os.SCHED_OTHER}


@pytest.mark.parametrize("which", ["fcu", "plant"])
def test_on_without_the_privilege_fails_at_start_naming_the_key(which):
    from daemons import free_instance
    out = subprocess.run([sys.executable, "-m", f"{which}.daemon.main", "--config", SEED, "--instance",
                          str(free_instance()), "--no-telemetry", "--set", f"{which}.realtime=on"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT, preexec_fn=unprivileged)
    assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
    assert f"{which}.realtime" in out.stderr and "SCHED_FIFO refused" in out.stderr, out.stderr
