"""Progress display: a redrawn bar on a terminal, a few quiet lines in a pipe."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, label: str, total_s: float, stream=None, width: int = 30):
        self.label = label
        self.total = max(float(total_s), 1e-9)
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.width = width
        self.wall0 = time.perf_counter()
        self._last_line = -1

    def _rtf(self, sim_s: float) -> float:
        wall = time.perf_counter() - self.wall0
        return sim_s / wall if wall > 0 else 0.0

    def update(self, sim_s: float, extra: str = "") -> None:
        frac = min(max(sim_s / self.total, 0.0), 1.0)
        if self.tty:
            n = int(frac * self.width)
            bar = "#" * n + "-" * (self.width - n)
            self.stream.write(f"\r{self.label} [{bar}] {sim_s:6.1f}/{self.total:.0f} s sim  "
                              f"{self._rtf(sim_s):5.1f}x real time {extra}")
            self.stream.flush()
        else:
            tenth = int(frac * 4)  # a line every quarter in a pipe
            if tenth > self._last_line:
                self._last_line = tenth
                self.stream.write(f"{self.label}: {sim_s:.1f}/{self.total:.0f} s sim, "
                                  f"{self._rtf(sim_s):.1f}x real time {extra}\n")
                self.stream.flush()

    def done(self, extra: str = "") -> None:
        wall = time.perf_counter() - self.wall0
        end = "\n" if self.tty else ""
        self.stream.write(f"{end}{self.label}: done in {wall:.1f} s wall {extra}\n")
        self.stream.flush()
