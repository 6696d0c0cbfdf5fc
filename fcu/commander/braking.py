"""Braking to a stop like PX4's multicopter Hold: the configured deceleration, reached through the configured
jerk, as a smooth (C⁴) reference. Pure.

PX4 (mc_pos_control, multicopter_autonomous_params.yaml) brakes an auto-mode setpoint with its jerk-limited
trajectory generator: acceleration ramps to MPC_ACC_HOR (horizontal; MPC_ACC_DOWN_MAX to stop a climb and
MPC_ACC_UP_MAX to stop a descent, vertically) at MPC_JERK_AUTO, holds it, and ramps back to zero as the
speed reaches zero. From a speed v with no acceleration this stops in

    d = v²/(2A) + v·A/(2J)                                                     (`stopping_distance`)

(the v²/2A of a constant deceleration A plus the speed lost on the two jerk ramps of A/J each).

Here each ramp is a quintic smooth step S(x) = 10x³ - 15x⁴ + 6x⁵ of the same duration A/J (so the same
speed is lost on it and `stopping_distance` holds exactly; its peak jerk is 15/8 of the mean J), and every
ramp lasts at least RAMP_MIN_S, so a small stop does not snap. S, S' and S'' are continuous and S', S'' are
zero at both ends: acceleration, jerk and snap of the reference are continuous (the geometric controller
takes Ω_d and Ω̇_d from jerk and snap, errata E12).

Per axis (x, y, z NED) from the reference's state (p, v, a, jerk, snap) at the Hold:

1. a short level-2 correction (reference_model's degree-9 blend over `t_corr`) takes out the jerk and snap;
2. acceleration ramps from a to a1 (|a1| <= the limit), holds a1 for T2 >= 0, ramps to 0, and the speed is
   zero exactly then: a1 and T2 solve v + (a + a1)T1/2 + a1 T2 + a1 T3/2 = 0, T1 = |a1 - a|/J, T3 = |a1|/J.

The horizontal axes brake along one direction (that of the speed they must lose), with the limits shared
out along it, so the horizontal deceleration is A in norm and a straight stop is the 1-D stop along it. Yaw stops as the reference model's Hold plans it.
The same computation gives the stopping point alone (`stopping_point`), which the geofence uses to predict.
"""
from __future__ import annotations

import math
from math import comb
from typing import NamedTuple

from .polynomials import blend_coefficients, derivative_tables
from .reference_model import (ACCELERATION, VELOCITY, YAW, AxisCommand, BlendedReference, Limits, _Axis,
                              _choose_durations, _piece_coeffs, _segments, state_of)

RAMP_MIN_S = 0.25  # s: shortest acceleration ramp (caps the snap of small stops)
MIN_SHARE = 0.05  # a horizontal axis across the braking direction still gets this share of the limits
_EPS = 1e-9


class BrakeLimits(NamedTuple):
    """PX4's braking parameters (SI): MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX, MPC_JERK_AUTO."""

    a_xy: float = 3.0
    a_up: float = 4.0
    a_down: float = 3.0
    jerk: float = 4.0


def stopping_distance(v: float, a_max: float, jerk: float) -> float:
    """The stopping distance from speed |v| with no acceleration (m): PX4's v²/2A + vA/2J when the stop
    reaches A (v >= A²/J, and the ramps are longer than RAMP_MIN_S); a slower stop ramps to its peak and back:
    v·sqrt(v/J) (or v·RAMP_MIN_S when the ramps are at their minimum)."""
    return abs(axis_phases(0.0, abs(v), 0.0, a_max, a_max, jerk)[1])


# -- one axis -----------------------------------------------------------------------------------------------

class Phase(NamedTuple):
    """One piece of a stop: on [start, start + T) the acceleration goes a_from → a_to (a smooth step, or
    constant when a_from == a_to), starting at position p and velocity v (local time u = s - start)."""

    start: float
    T: float
    p: float
    v: float
    a_from: float
    a_to: float


def _ramp_time(da: float, jerk: float) -> float:
    return max(abs(da) / jerk, RAMP_MIN_S) if da != 0.0 else 0.0


def _v_gain(v0, a0, a1, jerk) -> float:
    """End speed of ramp a0 → a1, ramp a1 → 0 (no hold)."""
    return v0 + 0.5 * (a0 + a1) * _ramp_time(a1 - a0, jerk) + 0.5 * a1 * _ramp_time(a1, jerk)


def solve_axis(v0: float, a0: float, a_neg: float, a_pos: float, jerk: float) -> tuple:
    """(a1, T1, T2, T3) of the stop of one axis (module docstring, step 2). a_neg / a_pos: the largest
    deceleration allowed towards -/+ (m/s²); the end speed is a non-decreasing function of a1, so bisect."""
    lo, hi = -a_neg, a_pos
    R = RAMP_MIN_S
    # _v_gain(v0, a0, lo / hi, jerk) with `_ramp_time` written out (max(x, R) is R if R > x else x): the same
    # operations (tests/test_hot_path_identities.py); the geofence solves three axes per predicted stop (issue 14)
    d = lo - a0
    r1 = (R if R > (x := abs(d) / jerk) else x) if d != 0.0 else 0.0
    r3 = (R if R > (x := abs(lo) / jerk) else x) if lo != 0.0 else 0.0
    f_lo = v0 + 0.5 * (a0 + lo) * r1 + 0.5 * lo * r3
    d = hi - a0
    r1 = (R if R > (x := abs(d) / jerk) else x) if d != 0.0 else 0.0
    r3 = (R if R > (x := abs(hi) / jerk) else x) if hi != 0.0 else 0.0
    f_hi = v0 + 0.5 * (a0 + hi) * r1 + 0.5 * hi * r3
    if f_lo >= 0.0:  # even the full limit towards - does not stop it in the ramps: hold it
        a1 = lo
        T2 = f_lo / a_neg if a_neg > 0.0 else 0.0
    elif f_hi <= 0.0:
        a1 = hi
        T2 = -f_hi / a_pos if a_pos > 0.0 else 0.0
    else:
        a1 = _root_closed_form(v0, a0, lo, hi, jerk)
        if a1 is None:  # the sign change is at a jump (a ramp of zero length against one of RAMP_MIN_S)
            a1 = _root_bisect(v0, a0, lo, hi, jerk)
        T2 = 0.0
    return a1, _ramp_time(a1 - a0, jerk), T2, _ramp_time(a1, jerk)


def _root_bisect(v0, a0, lo, hi, jerk) -> float:
    """The root of `_v_gain` in (lo, hi) by bisection (60 halvings: to the last bit)."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _v_gain(v0, a0, mid, jerk) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _root_closed_form(v0, a0, lo, hi, jerk):
    """The root of `_v_gain` in (lo, hi) in closed form, or None if it lies at a jump of `_v_gain`: the loop it was
    first written as (kept in tests/test_hot_path_identities.py as `_root_closed_form_loop`, with its derivation)
    with the loop's invariants hoisted and no generator or key function, the same operations in the same order,
    about twice as cheap (issue 14)."""
    R = RAMP_MIN_S
    rj = R * jerk
    pts = {lo, hi}  # the same insertion order as the loop's set display (which of 0.0 / -0.0 stays)
    for b in (a0 - rj, a0, a0 + rj, -rj, 0.0, rj):
        if lo < b < hi:
            pts.add(b)
    cuts = sorted(pts)
    half_R = 0.5 * R
    c0_min = v0 + half_R * a0  # the a0 ramp at its minimum length
    x0 = cuts[0]
    for x1 in cuts[1:]:
        m = 0.5 * (x0 + x1)  # which branch each ramp time takes on this piece
        d = m - a0
        if abs(d) / jerk >= R:
            if d > 0.0:
                c0 = v0 - 0.5 * a0 * a0 / jerk
                c2 = 0.0 + 0.5 / jerk
            else:
                c0 = v0 - -0.5 * a0 * a0 / jerk
                c2 = 0.0 + -0.5 / jerk
            c1 = 0.0
        else:
            c0 = c0_min
            c1 = 0.0 + half_R
            c2 = 0.0
        if abs(m) / jerk >= R:
            c2 += (0.5 if m > 0.0 else -0.5) / jerk
        else:
            c1 += half_R
        f0 = c0 + (c1 + c2 * x0) * x0
        f1 = c0 + (c1 + c2 * x1) * x1
        if not (f0 <= 0.0 < f1):
            x0 = x1
            continue
        if c2 == 0.0:
            r = -c0 / c1
        else:  # the root in [x0, x1] of c2 a² + c1 a + c0 (numerically stable form)
            disc = math.sqrt(max(c1 * c1 - 4.0 * c2 * c0, 0.0))
            q = -0.5 * (c1 + math.copysign(disc, c1))
            r = q / c2
            if q != 0.0:  # min(candidates, key=distance to [x0, x1]): the first of the nearest
                r2 = c0 / q
                k1 = 0.0 if x0 <= r <= x1 else min(abs(r - x0), abs(r - x1))
                k2 = 0.0 if x0 <= r2 <= x1 else min(abs(r2 - x0), abs(r2 - x1))
                if k2 < k1:
                    r = r2
        return min(max(r, x0), x1)
    return None


# Integrals of the smooth step: S1(x) = ∫0^x S, S2(x) = ∫0^x S1 (u-coefficients of x⁰..x⁷)
_S1 = (0.0, 0.0, 0.0, 0.0, 2.5, -3.0, 1.0)
_S2 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.5, -0.5, 1.0 / 7.0)


def phase_position(ph: Phase) -> list:
    """u-coefficients of the position over a phase (degree <= 7)."""
    c = [ph.p, ph.v, 0.5 * ph.a_from, 0.0, 0.0, 0.0, 0.0, 0.0]
    da = ph.a_to - ph.a_from
    if da != 0.0 and ph.T > 0.0:
        for k, s2 in enumerate(_S2):
            if s2:
                c[k] += da * s2 * ph.T ** (2 - k)
    return c


def _end_of(ph: Phase) -> tuple:
    """(p, v) at the end of a phase."""
    T, da = ph.T, ph.a_to - ph.a_from
    v = ph.v + ph.a_from * T + 0.5 * da * T
    p = ph.p + ph.v * T + 0.5 * ph.a_from * T * T + da * T * T * (0.5 - 0.5 + 1.0 / 7.0)
    return p, v


def stop_position(p0, v0, a0, a_neg, a_pos, jerk) -> float:
    """`axis_phases(...)[1]` without building the phases: the same end-of-phase arithmetic (`_end_of`), for
    `stopping_point` (the geofence predicts a stop at every setpoint and every FENCE_CHECK_S; issue 14)."""
    if abs(v0) < _EPS and abs(a0) < _EPS:
        return p0
    a1, T1, T2, T3 = solve_axis(v0, a0, a_neg, a_pos, jerk)
    p, v = p0, v0
    for T, a_from, a_to in ((T1, a0, a1), (T2, a1, a1), (T3, a1, 0.0)):
        if T > 0.0:
            da = a_to - a_from
            p, v = (p + v * T + 0.5 * a_from * T * T + da * T * T * (0.5 - 0.5 + 1.0 / 7.0),
                    v + a_from * T + 0.5 * da * T)
    return p


def axis_phases(p0, v0, a0, a_neg, a_pos, jerk) -> tuple:
    """The phases of one axis's stop from (p0, v0, a0) with zero jerk and snap; → (phases, stop position)."""
    if abs(v0) < _EPS and abs(a0) < _EPS:
        return (), p0
    a1, T1, T2, T3 = solve_axis(v0, a0, a_neg, a_pos, jerk)
    phases = []
    p, v, s = p0, v0, 0.0
    for T, a_from, a_to in ((T1, a0, a1), (T2, a1, a1), (T3, a1, 0.0)):
        if T > 0.0:
            ph = Phase(s, T, p, v, a_from, a_to)
            phases.append(ph)
            p, v = _end_of(ph)
            s += T
    return tuple(phases), p


# -- several axes ------------------------------------------------------------------------------------------

def _shares(v, a, jerk) -> tuple:
    """((acceleration share, jerk share) per horizontal axis): the limits are shared out along the speed each
    axis must lose (v + a|a|/2J), so a straight stop is a 1-D stop at (A, J) along it; an axis also gets at
    least its share of the acceleration to take out as jerk, so a cross acceleration goes quickly."""
    w = [v[i] + a[i] * abs(a[i]) / (2.0 * jerk) for i in range(2)]
    n = math.hypot(w[0], w[1])
    na = math.hypot(a[0], a[1])
    if n < _EPS:  # nothing to lose but the acceleration: share along it
        w, n = a[:2], na
        if n < _EPS:
            return (1.0, 1.0), (1.0, 1.0)
    acc = [max(abs(c) / n, MIN_SHARE) for c in w]
    jerk_share = [min(1.0, max(acc[i], abs(a[i]) / na if na > _EPS else 0.0)) for i in range(2)]
    return tuple(acc), tuple(jerk_share)


def _axis_params(i, brake: BrakeLimits, shares) -> tuple:
    """(a_neg, a_pos, jerk) of axis i: horizontal shares, vertical up/down (NED: + is down)."""
    if i < 2:
        k, kj = shares[0][i], shares[1][i]
        return brake.a_xy * k, brake.a_xy * k, brake.jerk * kj
    # decelerating towards - (up) is the upward acceleration limit, towards + (down) the downward one
    return brake.a_up, brake.a_down, brake.jerk


def correction(start5, t_corr: float, n: int = 10) -> tuple:
    """τ-coefficients of the level-2 correction that takes out jerk and snap (zero acceleration change); `n`: only
    the first n (blend_coefficients)."""
    if not (start5[3] or start5[4]):
        return None
    return blend_coefficients(ACCELERATION, (0.0, 0.0, 0.0, start5[3], start5[4]), t_corr, n)


def stopping_point(state, brake: BrakeLimits, t_corr: float = 0.5, axis_limits=None) -> tuple:
    """Where the stop of `plan_brake` ends (NED, m) from a reference state: 3 axes × (p, v, a[, jerk, snap]).
    axis_limits: as for `plan_brake`."""
    st = [tuple(ax) + (0.0,) * (5 - len(ax)) for ax in state[:3]]
    shares = _shares([ax[1] for ax in st], [ax[2] for ax in st], brake.jerk)
    out = []
    for i, ax in enumerate(st):
        c = correction(ax, t_corr, 2)  # where the stop starts needs δ(0), δ'(0) only
        p0 = ax[0] - (c[0] if c else 0.0)
        v0 = ax[1] - (c[1] if c else 0.0)
        lims = axis_limits[i] if axis_limits is not None else _axis_params(i, brake, shares)
        out.append(stop_position(p0, v0, ax[2], *lims))
    return tuple(out)


def line_limits(v, a, brake: BrakeLimits) -> tuple:
    """Per-axis (a_neg, a_pos, jerk) that brake the three axes along one 3-D direction, that of the speed to lose
    (v + a|a|/2J per axis), as `_shares` does for the two horizontal ones: an axis's deceleration is its share of
    the deceleration along the line, the largest that keeps MPC_ACC_HOR horizontally and the up/down limit
    vertically, so a straight stop stays on its line (each axis at its own limit would end off it). Every axis
    gets at least MIN_SHARE of it, and at least its share of the acceleration to take out as jerk. For
    `plan_brake(axis_limits=...)` / `stopping_point(axis_limits=...)`."""
    J = brake.jerk
    w = [v[i] + a[i] * abs(a[i]) / (2.0 * J) for i in range(3)]
    n = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    na = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if n < _EPS:
        w, n = list(a[:3]), na
        if n < _EPS:
            return tuple(_axis_params(i, brake, ((1.0, 1.0), (1.0, 1.0))) for i in range(3))
    u = [c / n for c in w]
    uxy = math.hypot(u[0], u[1])
    a_vert = brake.a_up if w[2] > 0.0 else brake.a_down  # stopping a descent takes upward acceleration
    A = min(brake.a_xy / uxy if uxy > _EPS else math.inf, a_vert / abs(u[2]) if abs(u[2]) > _EPS else math.inf)
    out = []
    for i in range(3):
        k = max(abs(u[i]), MIN_SHARE)
        kj = min(1.0, max(k, abs(a[i]) / na if na > _EPS else 0.0))
        cap = brake.a_xy if i < 2 else min(brake.a_up, brake.a_down)
        lim = min(A * k, cap) if i < 2 else min(A * k, a_vert)
        out.append((max(lim, MIN_SHARE * cap), max(lim, MIN_SHARE * cap), J * kj))
    return tuple(out)


_BINOM = [[comb(m, k) for k in range(10)] for m in range(10)]


def _shift(c: list, d: float) -> list:
    """Coefficients of q(w) = p(w + d) (degree <= 9)."""
    if d == 0.0:
        return list(c)
    n = len(c)
    dp = [1.0] * n
    for i in range(1, n):
        dp[i] = dp[i - 1] * d
    return [sum(c[m] * _BINOM[m][k] * dp[m - k] for m in range(k, n)) for k in range(n)]


def _yaw_hold(now: float, current, limits: Limits, start) -> tuple:
    """The yaw group of the reference model's Hold (`plan_hold`, which also plans x, y, z: not needed here):
    → (yaw tail (p, v, a) anchored at now, yaw segments, target yaw)."""
    ax = _Axis(start[YAW], AxisCommand(VELOCITY, 0.0, 0.0, 0.0), 0.0)
    dur = _choose_durations([ax], "yaw", limits)
    group = _piece_coeffs([ax.pieces(*dur)])
    d0 = sum(cs[0][0] for _, cs in group if cs[0] is not None)
    p = start[YAW][0] - d0
    return (p, 0.0, 0.0), _segments(group), p


def plan_brake(now: float, current, limits: Limits, brake: BrakeLimits, t_corr: float | None = None,
               kind: str = "hold", axis_limits=None) -> BlendedReference:
    """Hold: stop from the current reference at the braking limits and rest where it stops (module docstring).

    Yaw stops as the reference model's Hold (`plan_hold`) plans it. The result is a BlendedReference of `kind` ("hold"; "land_brake" for
    Land's stop before it descends) whose target is the stop point, equal to `current` up to snap at `now`.
    axis_limits: per axis (a_neg, a_pos, jerk) in place of the Hold's (e.g. `line_limits`: a stop on the line)."""
    t_corr = limits.t_min if t_corr is None else t_corr
    start = state_of(current, now)
    yaw_tail, yaw_segs, yaw_target = _yaw_hold(now, current, limits, start)
    shares = _shares([start[i][1] for i in range(3)], [start[i][2] for i in range(3)], brake.jerk)
    per_axis, stops, corr = [], [], []
    for i in range(3):
        c = correction(start[i], t_corr)
        p0 = start[i][0] - (c[0] if c else 0.0)
        v0 = start[i][1] - (c[1] if c else 0.0)
        lims = axis_limits[i] if axis_limits is not None else _axis_params(i, brake, shares)
        phases, stop = axis_phases(p0, v0, start[i][2], *lims)
        per_axis.append(phases)
        stops.append(stop)
        corr.append(c)
    # breakpoints of the group: every phase boundary of every axis, and the end of the correction
    cuts = {0.0}
    for phases in per_axis:
        for ph in phases:
            cuts.update((ph.start, ph.start + ph.T))
    if any(c is not None for c in corr):
        cuts.add(t_corr)
    cuts = sorted(cuts)
    segs = []
    for a, b in zip(cuts, cuts[1:]):
        if b - a <= _EPS:
            continue
        tables = []
        for i in range(3):
            poly = [0.0] * 10
            ph = next((ph for ph in per_axis[i] if ph.start <= a + _EPS and a < ph.start + ph.T - _EPS), None)
            if ph is not None:  # δ = phase position - stop (re-expanded about the segment start a)
                q = _shift(phase_position(ph), a - ph.start)
                q[0] -= stops[i]
                for k, x in enumerate(q):
                    poly[k] += x
            if corr[i] is not None and a < t_corr - _EPS:
                for k, x in enumerate(_shift(list(corr[i]), a)):
                    poly[k] += x
            tables.append(derivative_tables(poly) if any(poly) else None)
        segs.append((b, tuple(tables), a))
    tails = tuple((stops[i], 0.0, 0.0) for i in range(3)) + (yaw_tail,)
    return BlendedReference(now, now, tails, tuple(segs), yaw_segs, kind=kind, target=tuple(stops),
                            target_yaw=yaw_target, levels=(VELOCITY,) * 4)


def hold_plan(now: float, current, limits: Limits, brake: BrakeLimits) -> BlendedReference:
    """The Hold the commander flies: `plan_brake`, except that a reference already on its way to rest at a
    target (a goto, a takeoff, an earlier Hold) that stops sooner than the brake would is kept: a Hold never
    carries the vehicle past a target it was about to stop at (a goto may decelerate harder than the brake)."""
    stop = plan_brake(now, current, limits, brake)
    tgt = getattr(current, "target", None)
    if tgt is None or not all(math.isfinite(c) for c in tgt):
        return stop
    here = current.sample(now).x
    d_goal = sum((tgt[i] - here[i]) ** 2 for i in range(3))
    d_stop = sum((stop.target[i] - here[i]) ** 2 for i in range(3))
    return current if d_goal <= d_stop else stop
