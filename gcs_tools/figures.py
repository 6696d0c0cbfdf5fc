"""Figures of one in-process run (a FlightLog), drawn with the same functions `gcs plot` uses for recordings."""
from __future__ import annotations

import os

from .plot import plot_divergence, plot_errors, plot_estimate, plot_position


def plot_flight_log(log, out_dir: str, title: str = "") -> list[str]:
    """position vs reference, ‖e_x‖ and ‖e_R‖, m̂ and Ĵ against the truth, D(P‖P̂); returns the PNG paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = [
        plot_position(log.t, log.x, log.t, log.xd, os.path.join(out_dir, "position.png"),
                      title=f"{title}: position vs reference (NED)" if title else "Position vs reference"),
        plot_errors(log.t, log.ex, log.eR, os.path.join(out_dir, "errors.png")),
        plot_estimate(log.t, log.m_hat, log.J_hat, os.path.join(out_dir, "estimate.png"),
                      t_true=log.t, m_true=log.m_true, j_true=log.J_true),
        plot_divergence(log.t, log.divergence(), os.path.join(out_dir, "divergence.png")),
    ]
    return [str(p) for p in paths]
