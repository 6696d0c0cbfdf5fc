"""Real-time scheduling of a daemon's loop thread: ``fcu.realtime`` / ``plant.realtime`` = auto | on | off.

Why: free-running at 500 Hz, a loop that sleeps until its deadline must get a core the moment its timer fires. Under
Linux's fair scheduler (CFS/EEVDF) a woken task may wait behind the running one for a scheduler slice (a few ms), so
with more runnable tasks than cores (the partner daemon, the offboard clients, each daemon's ~20 Zenoh threads, other
vehicles) a tick wakes more than a period late, although the cores are far from full. A SCHED_FIFO thread preempts
every fair-scheduled task at once when it wakes. Measured on this project's 2-core VM (docs/benchmarks.md, "Real-time
scheduling of the loops"): four free-running pairs missed 8.9-9.9 % of their deadlines with fair scheduling and
0.02 % with the loop threads SCHED_FIFO, at the same CPU use.

PX4 does the same on Linux: ``px4_task_spawn_cmd`` (PX4-Autopilot ``platforms/posix/src/px4/common/tasks.cpp``)
creates its tasks SCHED_FIFO and, when that is refused for lack of privilege (EPERM), creates them with the default
policy. ``auto`` does the same for a free-running loop; ``on`` also in lockstep, and makes a refusal an error at
start naming the key; ``off`` never asks.

Not in lockstep under ``auto``: there is no deadline to keep, and the loops' partners in a run (the synchronous
offboard client, the recorder) are fair-scheduled tasks a real-time loop takes the CPU from. The seed ``gcs run``
took 79.8 s with its loops SCHED_FIFO against 40.5 s without, and one lockstep pair with its client ran no faster
(6.47x / 5.02x against 6.48x / 5.13x real time).

Only the calling thread (the loop's) is changed, after the telemetry and Zenoh threads exist, so they stay fair-
scheduled; SCHED_RESET_ON_FORK keeps any thread or process the loop starts later from inheriting the policy. The loop
sleeps most of each period; a loop that never slept would still leave 5 % of each second to other tasks (the kernel's
RT throttling, ``/proc/sys/kernel/sched_rt_runtime_us``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

MODES = ("auto", "on", "off")
PRIORITY_RANGE = (1, 98)  # SCHED_FIFO priorities are 1..99; 99 is left to the kernel's own watchdog threads


class RealtimeRefused(RuntimeError):
    """``<daemon>.realtime = on`` and the system refused SCHED_FIFO."""


@dataclass(frozen=True)
class Outcome:
    mode: str
    priority: int
    applied: bool
    reason: str = ""  # why not, when not applied

    def describe(self, key: str) -> str:
        """A start-up line's words, e.g. "loop thread SCHED_FIFO priority 10 (fcu.realtime=auto)"."""
        if self.applied:
            return f"loop thread SCHED_FIFO priority {self.priority} ({key}={self.mode})"
        return f"loop thread fair-scheduled ({key}={self.mode}{': ' + self.reason if self.reason else ''})"


def check_mode(mode: str, priority: int, key: str) -> None:
    if mode not in MODES:
        raise ValueError(f"{key} must be one of {', '.join(MODES)}, not {mode!r}")
    lo, hi = PRIORITY_RANGE
    if not lo <= priority <= hi:
        raise ValueError(f"{key}_priority must be in [{lo}, {hi}], not {priority}")


def make_loop_realtime(mode: str, priority: int, key: str, *, free_running: bool) -> Outcome:
    """Make the calling thread SCHED_FIFO at ``priority`` as ``mode`` says (see the module's docstring): on, or auto
    for a ``free_running`` loop.

    Returns what was done; raises :class:`RealtimeRefused` when ``mode`` is on and the system refuses."""
    check_mode(mode, priority, key)
    if mode == "off":
        return Outcome(mode, priority, False)
    if mode == "auto" and not free_running:
        return Outcome(mode, priority, False, "lockstep")
    fifo = getattr(os, "SCHED_FIFO", None)
    if fifo is None or not hasattr(os, "sched_setscheduler"):
        reason = "SCHED_FIFO not available on this system"
    else:
        try:
            # pid 0 is the calling thread on Linux: scheduling policies are per thread
            os.sched_setscheduler(0, fifo | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(priority))
            return Outcome(mode, priority, True)
        except OSError as exc:  # EPERM without CAP_SYS_NICE / an RLIMIT_RTPRIO below the priority
            reason = f"SCHED_FIFO refused: {exc.strerror or exc}"
    if mode == "on":
        raise RealtimeRefused(f"{key}=on but {reason} (run with CAP_SYS_NICE or an RLIMIT_RTPRIO of at least "
                              f"{priority}, or set {key}=auto to fall back to fair scheduling)")
    return Outcome(mode, priority, False, reason)


def make_loop_fair() -> None:
    """Back to fair scheduling for the calling thread (SCHED_OTHER), e.g. after a loop ends in a test process."""
    other = getattr(os, "SCHED_OTHER", None)
    if other is not None and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, other, os.sched_param(0))
        except OSError:
            pass
