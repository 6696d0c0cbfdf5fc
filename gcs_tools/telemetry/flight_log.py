"""A recording (MCAP of the daemons' telemetry) -> the FlightLog `gcs simulate` keeps, so `gcs run` and `gcs fleet`
compute the same figures of merit (gcs_tools.analysis.metrics) from the plant's truth as the in-process runs do.
Times: vehicle time in µs in the recording, trajectory time t = vehicle time - t0 in the log; world NED."""
from __future__ import annotations

import numpy as np

from gcs_tools.analysis.metrics import FlightLog
from gcs_tools.analysis.resample import sample_at, zero_order_hold

LOG_STEP_US = 10_000  # figures and summaries use one sample per 10 ms of trajectory time, as `gcs simulate`


def _us(topic) -> np.ndarray:
    return np.round(topic["_t"] * 1e6).astype(np.int64)


def flight_log_from_recording(path, instance, t0, duration, ref=None, data=None, lockstep=True) -> FlightLog:
    """The FlightLog `gcs simulate` keeps, from a recording: one sample per 10 ms of trajectory time
    t = vehicle time - t0 in [0, duration] (only as far as the recording goes). x is the plant's true position
    (plant/truth), xd the commanded trajectory ``ref`` at trajectory time (the scenario's reference; default:
    the fcu's reference if no ``ref``), xd_fcu the fcu's own reference (fcu/reference).

    In lockstep the plant's and the fcu's stamps are one clock, and every grid time is a recorded step (a
    missing one is counted in ``extra["truth_samples_missing"]``, also those after a recording's early end;
    ``extra["recorded_until_s"]`` is the last trajectory time sampled). Free-running, the plant stamps its own
    simulated time and the fcu its monotonic time since start: the two agree only to a few milliseconds, and
    the truth is interpolated at the fcu's times."""
    from .mcap_io import load_topics  # mcap only when a file is read

    d = data if data is not None else load_topics(path, instance)
    truth, est, err, inert = d["plant/truth"], d["fcu/estimate"], d["fcu/errors"], d["plant/inertia"]
    fref = d["fcu/reference"]
    t0_us, dur_us = int(round(t0 * 1e6)), int(round(duration * 1e6))
    truth_us = _us(truth)
    last = min(int(truth_us[-1]), int(_us(fref)[-1])) if len(truth_us) and len(fref["_t"]) else t0_us - 1
    n = max(0, min(dur_us, last - t0_us) // LOG_STEP_US + 1)
    rel_us = np.arange(n, dtype=np.int64) * LOG_STEP_US
    t_us = t0_us + rel_us
    t = rel_us * 1e-6
    x = sample_at(t_us, truth_us, truth["position"]) if n else np.zeros((0, 3))
    xd_fcu = sample_at(t_us, _us(fref), fref["position"]) if n else np.zeros((0, 3))
    xd = np.array([ref.sample(tt).x for tt in t], dtype=float).reshape(n, 3) if ref is not None else xd_fcu
    eR = sample_at(t_us, _us(err), err["e_r"]) if n else np.zeros((0, 3))
    est_us = _us(est)
    m_hat = sample_at(t_us, est_us, est["m_hat"]) if n else np.zeros(0)
    J_hat = sample_at(t_us, est_us, est["j_hat"]) if n else np.zeros((0, 6))
    eig = sample_at(t_us, est_us, est["p_hat_eigenvalues"][:, 0]) if n else np.zeros(0)
    tv = t_us * 1e-6
    m_true = zero_order_hold(tv, inert["_t"], inert["mass"])
    J_true = zero_order_hold(tv, inert["_t"], inert["j"])
    # before the plant's first inertia sample the truth is the first sample (it only changes at payload events)
    m_true = np.where(np.isnan(m_true), inert["mass"][0], m_true)
    J_true = np.where(np.isnan(J_true), inert["j"][0], J_true)
    timing = d.get("fcu/timing", {})
    # In lockstep every 10 ms grid time is a plant step; a grid time without its truth sample is a sample the
    # recording lost (the position there is interpolated): counted, so a summary never hides it.
    # A recording that ends before the flight does (its recorder stopped early) misses the grid times after its
    # end too: counted over the whole [0, duration].
    full_us = t0_us + np.arange(dur_us // LOG_STEP_US + 1, dtype=np.int64) * LOG_STEP_US
    missing = int(np.count_nonzero(~np.isin(full_us, truth_us))) if lockstep else None
    return FlightLog(t, x, xd, eR, m_hat, J_hat, m_true, J_true, eig, xd_fcu=xd_fcu,
                     extra={"period_s": timing.get("period_s"), "dropped": timing.get("telemetry_dropped"),
                            "truth_samples_missing": missing,
                            "recorded_until_s": float(t[-1]) if n else None})
