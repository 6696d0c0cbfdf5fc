"""Whether a lockstep daemon busy-polls for its partner's answer: ``*.lockstep_spin`` = auto | on | off (pure).

In lockstep the fcu and the plant answer each other: one computes while the other waits. Waiting by busy-polling
(spinning) saves the wake-up of a sleeping receiver (a loopback datagram to a task asleep on another core costs
~50 µs of cross-core wake-up on this project's VM, docs/benchmarks.md), but only while a core is free for it: a
spinning daemon is a running task, and on a machine with fewer cores than running tasks it takes the CPU from its
partner, the offboard client, the Zenoh threads and the recorder, and the whole loop gets slower.

Measured on a 2-core VM (docs/benchmarks.md "The lockstep wait"): one pair without telemetry ran faster spinning
(6.1x against 5.1x real time), but one pair with its telemetry on ran slower (3.2x against 3.8x), and the full seed
``gcs run`` (two pairs, their clients and recorder) took 58-84 s spinning against 44-50 s sleeping. ``auto`` spins
when the process may run on at least :data:`AUTO_MIN_CPUS` CPUs: one each for the two spinning daemons and two for
what runs beside them (the client, the telemetry threads, a recorder). Fewer than that, it sleeps in select().
"""
from __future__ import annotations

import os

MODES = ("auto", "on", "off")
AUTO_MIN_CPUS = 4


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask, as taskset or a container's cpuset sets it)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def lockstep_spin_s(mode: str, spin_s: float, cpus: int) -> float:
    """The busy-poll window (s) for a lockstep wait: ``spin_s`` when ``mode`` is on, or auto with at least
    AUTO_MIN_CPUS ``cpus``; else 0 (sleep at once)."""
    if mode not in MODES:
        raise ValueError(f"lockstep spin mode must be one of {', '.join(MODES)}, not {mode!r}")
    if mode == "on" or (mode == "auto" and cpus >= AUTO_MIN_CPUS):
        return spin_s
    return 0.0


def describe(mode: str, window_s: float, cpus: int) -> str:
    """A start-up line's words for the choice, e.g. "lockstep wait sleeps (auto: 2 CPUs, spins from 4)"."""
    how = f"spins {window_s * 1e6:.0f} us" if window_s > 0 else "sleeps"
    if mode == "auto":
        return f"lockstep wait {how} (auto: {cpus} CPUs, spins from {AUTO_MIN_CPUS})"
    return f"lockstep wait {how} ({mode})"
