"""Whether a daemon busy-polls instead of sleeping: ``fcu.spin`` / ``plant.spin`` = auto | on | off (pure).

Two waits spin when allowed, for ``*.spin_s``: in lockstep the wait for the partner's answer (one daemon computes
while the other waits), free-running the last stretch before each deadline. Spinning saves a wake-up: a loopback
datagram to a task asleep on another core costs ~50 µs of cross-core wake-up on this project's VM, and a sleep
can end late. But only while a core is free for it: a spinning daemon is a running task, and on a machine with
fewer cores than running tasks it takes the CPU from its partner, the offboard client, the Zenoh threads, the
recorder and the other vehicles, and everything gets slower.

Measured on a 2-core VM (docs/benchmarks.md "The lockstep wait"): one lockstep pair without telemetry ran faster
spinning (6.1x against 5.1x real time), but with its telemetry on slower (3.2x against 3.8x), and the full seed
``gcs run`` (two pairs, their clients and recorder) took 58-84 s spinning against 44-50 s sleeping. Free-running at
500 Hz, four pairs missed 2.2 % of their deadlines spinning and 0.02 % sleeping (the sleep's own lateness, with a
1 ns timer slack, stayed well inside the period). ``auto`` spins when the process may run on at least
:data:`AUTO_MIN_CPUS` CPUs: one each for the two spinning daemons and two for what runs beside them (the client,
the telemetry threads, a recorder). Fewer than that, it sleeps.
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


def spin_window_s(mode: str, spin_s: float, cpus: int) -> float:
    """The busy-poll window (s): ``spin_s`` when ``mode`` is on, or auto with at least AUTO_MIN_CPUS ``cpus``;
    else 0 (sleep all the way)."""
    if mode not in MODES:
        raise ValueError(f"spin mode must be one of {', '.join(MODES)}, not {mode!r}")
    if mode == "on" or (mode == "auto" and cpus >= AUTO_MIN_CPUS):
        return spin_s
    return 0.0


def describe(mode: str, window_s: float, cpus: int, what: str = "lockstep wait") -> str:
    """A start-up line's words for the choice, e.g. "lockstep wait sleeps (auto: 2 CPUs, spins from 4)"."""
    how = f"spins {window_s * 1e6:.0f} us" if window_s > 0 else "sleeps"
    if mode == "auto":
        return f"{what} {how} (auto: {cpus} CPUs, spins from {AUTO_MIN_CPUS})"
    return f"{what} {how} ({mode})"
