"""Smooth references for the commander: a kinematic tail plus a C⁴ blend from the previous reference.

Every reference the commander hands to the controller is a `BlendedReference`: per axis (x, y, z in
NED metres, and yaw ψ in rad about +z down, b1d = (cos ψ, sin ψ, 0)) a *tail*

    tail(t) = p + v (t - t_anchor) + ½ a (t - t_anchor)²          (jerk = snap = 0)

plus a correction δ(t - t0) that vanishes after the blend. δ is chosen (see `polynomials`) so that at
the re-plan instant t0 the reference equals the previous reference in position, velocity,
acceleration, jerk and snap, and after the blend equals the tail. So references are continuous up to
snap across every re-plan, and jerk/snap are defined everywhere, as the geometric controller needs
(errata E12: Ωd and Ω̇d come from the jerk and snap of x_d analytically).

What the tail commands per axis is its *level*: 0 = position (p, v, a given; the blend catches up),
1 = velocity (v, a given; p follows from the blend without catch-up, i.e. the position integrates
the commanded velocity), 2 = acceleration (a given; p and v follow).

δ is normally one degree-9 two-point Hermite polynomial per axis matching all five start derivatives
(from rest: exactly the minimum-snap rest-to-rest move). When no duration keeps the limits that way
— one long polynomial that matches the initial acceleration, jerk and snap carries them for a
fraction of T and swings by metres as T², T³ grow — δ is split into pieces (each C⁴ and zero with
four derivatives at its end): the acceleration/jerk/snap mismatch over a short T_hi (t_min, longer
only if the jump needs a jerk above J_BLEND), and for a reversal the velocity braked separately.

A re-plan whose tail barely changed while the current blend still runs longer than t_min keeps the
current end time (CONTINUE_*): the boundary-value polynomial is unique, so re-sending the same
target reproduces the plan exactly instead of restarting its horizon at every setpoint.

Planning primitives (pure functions of the current reference and the limits):

- goto / takeoff: position level at rest at the target.
- hold: velocity level with v = 0 (a smooth stop without backtracking; it holds where it stops).
- land: horizontal hold, vertical velocity level at +MPC_LAND_SPEED (a constant-speed descent,
  smoothly started; it keeps descending until the commander sees touchdown and disarms).

Durations: T (one for x/y/z, one for yaw) is the first point of a 15 % geometric grid, starting at a
rest-to-rest estimate (never below t_min), at which speed and acceleration stay within `Limits`
(horizontal MPC_XY_CRUISE / MPC_ACC_HOR, vertical MPC_Z_V_AUTO_UP|DN / MPC_ACC_UP_MAX|DOWN_MAX, yaw
MPC_YAWRAUTO_MAX / _ACC). A limit is raised to the speed (acceleration) the reference already has at
t0 or the tail itself commands, since a blend cannot undo those. Each grid point is checked by a
cheap sufficient bound, and (near the guess, then sparsely) by 24 samples (within ~1 %); if no point
satisfies the limits (possible when start and tail disagree by more than the limits allow, e.g.
reversing at full speed) the least violating one is used. Trajectory time is vehicle time (s).
"""
from __future__ import annotations

import math
from operator import mul
from typing import NamedTuple

from fcu.core.reference import RefSample

from .polynomials import (DEGREE, MAX_D1, MAX_D2, N_DERIV, STEP_PEAK_ACC, STEP_PEAK_VEL, blend_coefficients,
                          derivative_tables)

POSITION, VELOCITY, ACCELERATION = 0, 1, 2
YAW = 3  # axis index of ψ
T_GROWTH = 1.15
T_STEPS = 32
SAMPLES = 24
J_BLEND = 10.0  # m/s³ (rad/s³ for yaw): the acceleration part of a blend never jerks harder than this (order)
_TOL = 1.0 + 1e-6
_ZERO3 = (0.0, 0.0, 0.0)


class AxisCommand(NamedTuple):
    """What one axis's tail commands. For level VELOCITY `p` is ignored; for ACCELERATION `p`, `v` are."""

    level: int
    p: float = 0.0
    v: float = 0.0
    a: float = 0.0


class Limits(NamedTuple):
    """Speed/acceleration limits for blends (SI; yaw in rad/s, rad/s²). `t_min`: shortest blend (s)."""

    v_xy: float = 5.0
    v_up: float = 3.0
    v_down: float = 1.5
    a_xy: float = 3.0
    a_up: float = 4.0
    a_down: float = 3.0
    yaw_rate: float = math.radians(60.0)
    yaw_acc: float = math.radians(20.0)
    t_min: float = 0.5


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _powers(s):
    pw = [1.0] * (DEGREE + 1)
    acc = 1.0
    for i in range(1, DEGREE + 1):
        acc *= s
        pw[i] = acc
    return pw


def _add(a, b):
    return [x + y for x, y in zip(a, b)]


# The derivative tables of a degree-9 blend: δ, δ', .., δ⁗ have 10, 9, 8, 7, 6 coefficients (derivative_tables).
_TABLE_LENGTHS = (10, 9, 8, 7, 6)


def _degree9_shaped(segs) -> bool:
    """Every axis's tables in `segs` (`_segments`' output) are those of a degree-9 polynomial (or None): what
    `_delta5` unpacks."""
    for _, tables, _ in segs:
        for tabs in tables:
            if tabs is not None and (len(tabs) != 5 or tuple(map(len, tabs)) != _TABLE_LENGTHS):
                return False
    return True


def _delta5(tabs, p1, p2, p3, p4, p5, p6, p7, p8, p9):
    """δ and its first four derivatives of one axis at blend time u from its derivative tables and the powers
    p_k = u^k of `_powers`: the sums `sum(map(mul, tab, pw))` of `BlendedReference._state_loop` unrolled, with the
    same operations in the same order (sum starts at 0 + tab[0]·1.0, then adds each product; the Python 3.10/3.11
    sum of floats is plain additions in order; tests/test_hot_path_identities.py checks it)."""
    a, b, c, d, e = tabs
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    c0, c1, c2, c3, c4, c5, c6, c7 = c
    d0, d1, d2, d3, d4, d5, d6 = d
    e0, e1, e2, e3, e4, e5 = e
    return (0.0 + a0 * 1.0 + a1 * p1 + a2 * p2 + a3 * p3 + a4 * p4 + a5 * p5 + a6 * p6 + a7 * p7 + a8 * p8 + a9 * p9,
            0.0 + b0 * 1.0 + b1 * p1 + b2 * p2 + b3 * p3 + b4 * p4 + b5 * p5 + b6 * p6 + b7 * p7 + b8 * p8,
            0.0 + c0 * 1.0 + c1 * p1 + c2 * p2 + c3 * p3 + c4 * p4 + c5 * p5 + c6 * p6 + c7 * p7,
            0.0 + d0 * 1.0 + d1 * p1 + d2 * p2 + d3 * p3 + d4 * p4 + d5 * p5 + d6 * p6,
            0.0 + e0 * 1.0 + e1 * p1 + e2 * p2 + e3 * p3 + e4 * p4 + e5 * p5)


def _segments(piece_coeffs):
    """Piecewise derivative tables for a group from [(T, [coefficients per axis or None])].

    On [0, smallest T) all pieces are active (summed), then fewer: → ((s_end, tables per axis, origin), ...)
    with origin 0 (the polynomials are in s = t - t0).
    """
    pieces = [(T, cs) for T, cs in piece_coeffs if T > 0.0 and any(c is not None for c in cs)]
    segs = []
    for end in sorted({T for T, _ in pieces}):
        active = [cs for T, cs in pieces if T >= end]
        combined = []
        for i in range(len(active[0])):
            acc = None
            for cs in active:
                if cs[i] is not None:
                    acc = cs[i] if acc is None else _add(acc, cs[i])
            combined.append(derivative_tables(acc) if acc is not None else None)
        segs.append((end, tuple(combined), 0.0))
    return tuple(segs)


class BlendedReference:
    """tail + δ reference (see module docstring). Immutable once built; `sample(t)` is the hot path.

    kind: "rest" | "goto" | "hold" | "land" | "takeoff" | "offboard" (informational).
    target / target_yaw: for plans that end at rest, where (NED m, rad); else None.
    """

    __slots__ = ("t0", "t_end_pos", "t_end_yaw", "t_anchor", "tails", "levels", "_seg_pos", "_seg_yaw", "kind",
                 "target", "target_yaw", "_rest_sample", "_last_sample", "_last_state", "_tails_h", "_fast")

    def __init__(self, t0, t_anchor, tails, seg_pos=(), seg_yaw=(), kind="plan", target=None, target_yaw=None,
                 levels=(POSITION,) * 4):
        self.t0 = float(t0)
        self.levels = tuple(levels)  # per axis: what the tail commands (POSITION / VELOCITY / ACCELERATION)
        self.t_anchor = float(t_anchor)
        self.tails = tuple(tuple(float(x) for x in tl) for tl in tails)  # 4 × (p, v, a)
        # ((s_end, (tables_x, tables_y, tables_z), origin), ...): on [previous s_end, s_end) of s = t - t0 the
        # correction is the polynomial in (s - origin) of each table (origin 0 for blends, the segment start
        # for the phases of a brake, fcu/commander/braking.py)
        self._seg_pos = seg_pos
        self._seg_yaw = seg_yaw  # ((s_end, (tables_yaw,), origin), ...)
        self.t_end_pos = self.t0 + (seg_pos[-1][0] if seg_pos else 0.0)
        self.t_end_yaw = self.t0 + (seg_yaw[-1][0] if seg_yaw else 0.0)
        self.kind = kind
        self.target = target
        self.target_yaw = target_yaw
        tl = self.tails
        if not seg_pos and not seg_yaw and all(x[1] == 0.0 and x[2] == 0.0 for x in tl):
            # at rest with no blend: a constant, cache its sample
            self._rest_sample = RefSample((tl[0][0], tl[1][0], tl[2][0]), _ZERO3, _ZERO3, _ZERO3, _ZERO3,
                                          tl[3][0], 0.0, 0.0)
        else:
            self._rest_sample = None
        # (t, sample(t)), (t, state(t)): the tick, the fence check and the next setpoint's re-plan (which starts from
        # the state at the vehicle time the tick flew) use the same instant
        self._last_sample = self._last_state = (None, None)
        # once per re-plan, not per sample (issue 14): the tails as (p, v, ½a, a) (½a is what `state` multiplies
        # first); `_delta5` evaluates the tables if they are all degree-9 shaped, else `state` takes the loop
        self._tails_h = tuple((p, v, 0.5 * a, a) for p, v, a in tl)
        self._fast = _degree9_shaped(seg_pos) and _degree9_shaped(seg_yaw)

    @classmethod
    def rest(cls, t, position, yaw, kind="rest"):
        """A reference at rest at `position` (NED, m) with heading `yaw` (rad) from time t on."""
        p = tuple(float(c) for c in position)
        tails = ((p[0], 0.0, 0.0), (p[1], 0.0, 0.0), (p[2], 0.0, 0.0), (float(yaw), 0.0, 0.0))
        return cls(t, t, tails, kind=kind, target=p, target_yaw=float(yaw))

    @property
    def t_end(self) -> float:
        """Time from which the reference equals its tail (blend over)."""
        return max(self.t_end_pos, self.t_end_yaw)

    def tail_at(self, t) -> tuple:
        """Tail values (p, v, a) of the 4 axes at time t."""
        tau = t - self.t_anchor
        return tuple((p + v * tau + 0.5 * a * tau * tau, v + a * tau, a) for p, v, a in self.tails)

    def state(self, t) -> tuple:
        """4 axes × (value, 1st..4th derivative) at vehicle time t (x, y, z NED m; ψ rad)."""
        last_t, last = self._last_state
        if t == last_t and t != 0.0:  # memo as in `sample`
            return last
        if not self._fast:
            return self._state_loop(t)
        out = self._state_unrolled(t)
        self._last_state = (t, out)
        return out

    def _state_unrolled(self, t) -> tuple:
        """`_state_loop` with its loops over coefficients unrolled (`_delta5`): the same operations in the same
        order, so the same bits (tests/test_hot_path_identities.py), several times cheaper (issue 14)."""
        tau = t - self.t_anchor
        (px, vx, hx, ax), (py, vy, hy, ay), (pz, vz, hz, az), (pw, vw, hw, aw) = self._tails_h
        x = [px + vx * tau + hx * tau * tau, vx + ax * tau, ax, 0.0, 0.0]
        y = [py + vy * tau + hy * tau * tau, vy + ay * tau, ay, 0.0, 0.0]
        z = [pz + vz * tau + hz * tau * tau, vz + az * tau, az, 0.0, 0.0]
        w = [pw + vw * tau + hw * tau * tau, vw + aw * tau, aw, 0.0, 0.0]
        s = t - self.t0
        for segs, axes in ((self._seg_pos, (x, y, z)), (self._seg_yaw, (w,))):
            for end, tables, origin in segs:
                if s < end:
                    u = s - origin
                    p1 = 1.0 * u  # `_powers`: 1.0 * u, (1.0 * u) * u, ...
                    p2 = p1 * u
                    p3 = p2 * u
                    p4 = p3 * u
                    p5 = p4 * u
                    p6 = p5 * u
                    p7 = p6 * u
                    p8 = p7 * u
                    p9 = p8 * u
                    for d, tabs in zip(axes, tables):
                        if tabs is not None:
                            d0, d1, d2, d3, d4 = _delta5(tabs, p1, p2, p3, p4, p5, p6, p7, p8, p9)
                            d[0] += d0
                            d[1] += d1
                            d[2] += d2
                            d[3] += d3
                            d[4] += d4
                    break
        return tuple(x), tuple(y), tuple(z), tuple(w)

    def _state_loop(self, t) -> tuple:
        """`state` as first written: the general loop over tables of any length (those not shaped as a degree-9
        polynomial's take it)."""
        tau = t - self.t_anchor
        out = [[p + v * tau + 0.5 * a * tau * tau, v + a * tau, a, 0.0, 0.0] for p, v, a in self.tails]
        s = t - self.t0
        for segs, axes in ((self._seg_pos, (0, 1, 2)), (self._seg_yaw, (YAW,))):
            for end, tables, origin in segs:
                if s < end:
                    pw = _powers(s - origin)
                    for i, tabs in zip(axes, tables):
                        if tabs is not None:
                            d = out[i]
                            for j, tab in enumerate(tabs):
                                d[j] += sum(map(mul, tab, pw))
                    break
        out = tuple(tuple(d) for d in out)
        self._last_state = (t, out)
        return out

    def sample(self, t) -> RefSample:
        """Desired flat outputs at vehicle time t (NED, SI), as the geometric controller consumes them."""
        rs = self._rest_sample
        if rs is not None:
            return rs
        last_t, last = self._last_sample
        if t == last_t and t != 0.0:  # immutable, a pure function of t: the same sample (~15 µs; issue 14). Not at
            return last               # ±0.0, which compare equal but need not give the same bits
        x, y, z, w = self.state(t)
        rs = RefSample((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]), (x[3], y[3], z[3]),
                       (x[4], y[4], z[4]), w[0], w[1], w[2])
        self._last_sample = (t, rs)
        return rs


def state_of(ref, t) -> tuple:
    """Full state (4 × 5) of any reference at t; `RefSample`-only references give yaw jerk/snap = 0."""
    if isinstance(ref, BlendedReference):
        return ref.state(t)
    r = ref.sample(t)
    return tuple((r.x[i], r.v[i], r.a[i], r.j[i], r.s[i]) for i in range(3)) + (
        (r.yaw, r.yaw_rate, r.yaw_acc, 0.0, 0.0),)


# -- planning ------------------------------------------------------------------------------------

class _Axis:
    """Per-axis planning data at t0: level, the mismatch to the tail, tail velocity/acceleration at t0."""

    __slots__ = ("level", "d", "tv", "ta", "start", "cmd")

    def __init__(self, start, cmd, tau_a):
        L = cmd.level
        self.level = L
        self.start = start
        self.cmd = cmd
        self.ta = cmd.a
        self.tv = cmd.v + cmd.a * tau_a
        d0 = start[0] - (cmd.p + cmd.v * tau_a + 0.5 * cmd.a * tau_a * tau_a) if L == POSITION else 0.0
        d1 = start[1] - self.tv if L <= VELOCITY else 0.0
        self.d = (d0, d1, start[2] - self.ta, start[3], start[4])

    def pieces(self, T, T_v, T_hi):
        """The blend as (basis level, given derivatives, duration) pieces; their sum matches at t0.

        T_hi is None: acceleration/jerk/snap blend over T too (a single degree-9 polynomial), else
        over the shorter T_hi. T_v is None: position and velocity mismatch blend together over T (for
        a position-level axis: the minimum-snap polynomial with catch-up). Otherwise (position level only) the
        velocity mismatch brakes without catch-up over T_v and the position piece moves the rest,
        including the braking distance, rest-to-rest over T: no reversal overshoot.
        """
        d0, d1, d2, d3, d4 = self.d
        L = self.level
        if T_hi is None:  # one piece: the full degree-9 boundary-value polynomial over T
            T_hi = T
        out = []
        if L == POSITION and T_v is not None and d1:
            # velocity-level brake piece: δ_v(0) = B_{1,1}(0) d1 T_v = -d1 T_v / 2
            out.append((VELOCITY, (0.0, d1, 0.0, 0.0, 0.0), T_v))
            d0 = d0 + 0.5 * d1 * T_v
            d1 = 0.0
        if d0 or d1:
            out.append((L, (d0, d1, 0.0, 0.0, 0.0), T))
        if d2 or d3 or d4:
            out.append((L, (0.0, 0.0, d2, d3, d4), T_hi))
        return out


def _bound(level, d, T):
    """Sufficient bounds on |δ'| and |δ''| over [0, T] (triangle inequality on the basis sup norms)."""
    bv = ba = 0.0
    if T <= 0.0:
        return bv, ba
    for k, max_d1, max_d2 in _MAX_D12[level]:
        dk = d[k]
        if dk:
            m = abs(dk)
            bv += m * T ** (k - 1) * max_d1
            ba += m * T ** (k - 2) * max_d2
    return bv, ba


# (k, MAX_D1[(L, k)], MAX_D2[(L, k)]) for k = L..4, per level L: `_bound`'s loop without building its keys
_MAX_D12 = {L: tuple((k, MAX_D1[(L, k)], MAX_D2[(L, k)]) for k in range(L, N_DERIV)) for L in (0, 1, 2)}


def _piece_coeffs(pieces_per_axis):
    """[(duration, τ-coefficients per axis)] for a group, one entry per distinct duration (summed)."""
    by_T = {}
    n = len(pieces_per_axis)
    for i, pieces in enumerate(pieces_per_axis):
        for L, d, T in pieces:
            cs = by_T.setdefault(T, [None] * n)
            c = blend_coefficients(L, d, T)
            cs[i] = c if cs[i] is None else _add(cs[i], c)
    return sorted(by_T.items())


def _piece_tables(pieces_per_axis):
    """Like `_piece_coeffs` with derivative tables (for sampling a candidate plan)."""
    return [(T, [derivative_tables(c) if c is not None else None for c in cs])
            for T, cs in _piece_coeffs(pieces_per_axis)]


def _eval_group(axes, tabled, s):
    """(velocity, acceleration) lists of tail + δ for the group's axes at blend time s."""
    pw = _powers(s)
    vs = [a.tv + a.ta * s for a in axes]
    accs = [a.ta for a in axes]
    for T, tabs in tabled:
        if s < T:
            for i, tb in enumerate(tabs):
                if tb is not None:
                    vs[i] += sum(map(mul, tb[1], pw))
                    accs[i] += sum(map(mul, tb[2], pw))
    return vs, accs


def _limits_ratio(axes, durations, kind, limits, sampled):
    """Worst ratio value/limit of speed and acceleration of tail + δ for a group.

    kind "pos": axes x, y, z (horizontal norm, vertical up/down separately); "yaw": the ψ axis.
    sampled=False: a cheap sufficient bound (≤ 1 guarantees the limits); True: 24 samples of the plan.
    """
    pieces = [a.pieces(*durations) for a in axes]
    span = max([T for ps in pieces for _, _, T in ps] or [0.0])
    bounds = []
    if not sampled:
        for a, ps in zip(axes, pieces):
            bv = ba = 0.0
            for L, d, T in ps:
                v, acc = _bound(L, d, T)
                bv += v
                ba += acc
            bounds.append((bv, ba))
    if kind == "pos":
        ax, ay, az = axes
        # tail velocity over the window is linear in time: extremes at the ends; acceleration constant
        tvx1, tvy1, tvz1 = ax.tv + ax.ta * span, ay.tv + ay.ta * span, az.tv + az.ta * span
        tail_vxy = max(math.hypot(ax.tv, ay.tv), math.hypot(tvx1, tvy1))
        tail_vz_min, tail_vz_max = min(az.tv, tvz1), max(az.tv, tvz1)
        sv = (ax.start[1], ay.start[1], az.start[1])
        sa = (ax.start[2], ay.start[2], az.start[2])
        lim_vxy = max(limits.v_xy, math.hypot(sv[0], sv[1]), tail_vxy) * _TOL
        lim_up = max(limits.v_up, -sv[2], -tail_vz_min) * _TOL
        lim_dn = max(limits.v_down, sv[2], tail_vz_max) * _TOL
        tail_axy = math.hypot(ax.ta, ay.ta)
        lim_axy = max(limits.a_xy, math.hypot(sa[0], sa[1]), tail_axy) * _TOL
        lim_aup = max(limits.a_up, -sa[2], -az.ta) * _TOL
        lim_adn = max(limits.a_down, sa[2], az.ta) * _TOL
        if not sampled:
            (bvx, bax), (bvy, bay), (bvz, baz) = bounds
            up = dn = bvz
            for L, d, T in pieces[2]:
                if L == POSITION and d[0] and not d[1]:
                    # a vertical rest-to-rest position piece is monotone: it only moves one way
                    one_way = abs(d[0]) * MAX_D1[(0, 0)] / T
                    if d[0] > 0:  # start below the target (NED z larger): climbing
                        dn -= one_way
                    else:
                        up -= one_way
            return max((tail_vxy + math.hypot(bvx, bvy)) / lim_vxy, (-tail_vz_min + up) / lim_up,
                       (tail_vz_max + dn) / lim_dn, (tail_axy + math.hypot(bax, bay)) / lim_axy,
                       (-az.ta + baz) / lim_aup, (az.ta + baz) / lim_adn)
        tabled = _piece_tables(pieces)
        worst = 0.0
        for n in range(1, SAMPLES + 1):
            v, acc = _eval_group(axes, tabled, span * n / SAMPLES)
            worst = max(worst, math.hypot(v[0], v[1]) / lim_vxy, -v[2] / lim_up, v[2] / lim_dn,
                        math.hypot(acc[0], acc[1]) / lim_axy, -acc[2] / lim_aup, acc[2] / lim_adn)
        return worst
    (aw,) = axes
    tr1 = aw.tv + aw.ta * span
    lim_r = max(limits.yaw_rate, abs(aw.start[1]), abs(aw.tv), abs(tr1)) * _TOL
    lim_ra = max(limits.yaw_acc, abs(aw.start[2]), abs(aw.ta)) * _TOL
    if not sampled:
        ((bv, ba),) = bounds
        return max((max(abs(aw.tv), abs(tr1)) + bv) / lim_r, (abs(aw.ta) + ba) / lim_ra)
    tabled = _piece_tables(pieces)
    worst = 0.0
    for n in range(1, SAMPLES + 1):
        v, acc = _eval_group(axes, tabled, span * n / SAMPLES)
        worst = max(worst, abs(v[0]) / lim_r, abs(acc[0]) / lim_ra)
    return worst


def _initial_T(axes, kind, limits, T_v=None):
    """A first guess from the dominant terms (rest-to-rest step constants), never below t_min."""
    T = max(limits.t_min, 1e-3)
    if kind == "pos":
        ax, ay, az = axes
        brake = 0.5 * T_v if T_v is not None else 0.0
        d0 = [a.d[0] + (brake * a.d[1] if a.level == POSITION else 0.0) for a in axes]
        dxy = math.hypot(d0[0], d0[1])
        dz = d0[2]  # start - target: > 0 means the target is above (NED z smaller) → climbing
        vz_lim = limits.v_up if dz > 0 else limits.v_down
        az_lim = limits.a_up if dz > 0 else limits.a_down
        dv_xy = math.hypot(ax.d[1], ay.d[1])
        return max(T, STEP_PEAK_VEL * dxy / limits.v_xy, STEP_PEAK_VEL * abs(dz) / vz_lim,
                   math.sqrt(STEP_PEAK_ACC * dxy / limits.a_xy), math.sqrt(STEP_PEAK_ACC * abs(dz) / az_lim),
                   MAX_D2[(1, 1)] * dv_xy / limits.a_xy,
                   MAX_D2[(1, 1)] * abs(az.d[1]) / min(limits.a_up, limits.a_down))
    (aw,) = axes
    brake = 0.5 * T_v * aw.d[1] if (T_v is not None and aw.level == POSITION) else 0.0
    return max(T, STEP_PEAK_VEL * abs(aw.d[0] + brake) / limits.yaw_rate,
               math.sqrt(STEP_PEAK_ACC * abs(aw.d[0] + brake) / limits.yaw_acc),
               MAX_D2[(1, 1)] * abs(aw.d[1]) / limits.yaw_acc)


def _search(axes, kind, limits, T_v, T_hi, steps):
    """First grid point within the limits → (T, None); else (None, (least ratio, its T))."""
    T0 = _initial_T(axes, kind, limits, T_v)
    best = (math.inf, T0)
    for i in range(steps):
        T = T0 * T_GROWTH ** i
        dur = (T, T_v, T_hi)
        if _limits_ratio(axes, dur, kind, limits, sampled=False) <= 1.0:
            return T, None
        if i < 8 or i % 3 == 0:  # sampling is ~20x dearer: dense near the guess, sparse beyond
            r = _limits_ratio(axes, dur, kind, limits, sampled=True)
            if r <= 1.0:
                return T, None
            if r < best[0] * 0.98:  # prefer the shorter T unless a longer one is clearly better
                best = (r, T)
    return None, best


def _brake_T(axes, kind, limits):
    if kind == "pos":
        dv_xy = math.hypot(axes[0].d[1], axes[1].d[1])
        return max(limits.t_min, 1e-3, MAX_D2[(1, 1)] * dv_xy / limits.a_xy,
                   MAX_D2[(1, 1)] * abs(axes[2].d[1]) / min(limits.a_up, limits.a_down))
    return max(limits.t_min, 1e-3, MAX_D2[(1, 1)] * abs(axes[0].d[1]) / limits.yaw_acc)


def _choose_durations(axes, kind, limits):
    """(T, T_v, T_hi) for a fresh plan of a group (None entries: see `_Axis.pieces`).

    Tried in order, each on a 15 % grid of T from a rest-to-rest guess: (1) one degree-9 polynomial
    over T (from rest this is the minimum-snap move); (2) the acceleration/jerk/snap mismatch over a
    short T_hi (t_min, longer only if the acceleration jump needs more than J_BLEND); (3) additionally
    the velocity braked separately (a reversal: moving away from the new target). The violation is
    not monotone in T, so grid points are tried in order; if none satisfies the limits, the least
    violating candidate is used.
    """
    need_hi = any(a.d[2] or a.d[3] or a.d[4] for a in axes)
    T_hi = max(limits.t_min, 1e-3, 2.0 * max(abs(a.d[2]) for a in axes) / J_BLEND) if need_hi else 0.0
    if not any(a.d[0] or a.d[1] for a in axes):
        return 0.0, None, T_hi
    T, best = _search(axes, kind, limits, None, None, 12)
    if T is not None:
        return T, None, None
    candidates = [(best[0], (best[1], None, None))]
    if need_hi:
        T, best = _search(axes, kind, limits, None, T_hi, T_STEPS)
        if T is not None:
            return T, None, T_hi
        candidates.append((best[0], (best[1], None, T_hi)))
    if any(a.level == POSITION and a.d[1] for a in axes):
        T_v = _brake_T(axes, kind, limits)
        T, best = _search(axes, kind, limits, T_v, T_hi if need_hi else None, T_STEPS)
        if T is not None:
            return T, T_v, (T_hi if need_hi else None)
        candidates.append((best[0], (best[1], T_v, T_hi if need_hi else None)))
    return min(candidates, key=lambda c: c[0])[1]


# A re-plan whose tail differs from the current tail by less than this (per axis, at t0) while the
# current blend still has more than t_min to run keeps the current end time: with an unchanged tail
# that reproduces the current plan exactly (the boundary-value polynomial is unique) instead of
# restarting a long horizon at every setpoint of a stream; the catch-up finishes on time. Short
# blends (≤ t_min) are re-planned fresh at every setpoint: that acts as a smooth low-pass that follows
# a stream closely (a fixed end time there would make the acceleration saw-tooth).
CONTINUE_DP = 0.5  # m (rad for yaw)
CONTINUE_DV = 0.5  # m/s (rad/s)
CONTINUE_DA = 1.0  # m/s² (rad/s²)


def _continuation_T(current, axes, idx, now, limits):
    if not isinstance(current, BlendedReference):
        return None
    t_end = current.t_end_yaw if idx == (YAW,) else current.t_end_pos
    remaining = t_end - now
    if remaining <= limits.t_min:
        return None
    old = current.tail_at(now)
    for i, a in zip(idx, axes):
        if current.levels[i] != a.level:
            return None
        op, ov, oa = old[i]
        if abs(oa - a.ta) > CONTINUE_DA:
            return None
        if a.level <= VELOCITY and abs(ov - a.tv) > CONTINUE_DV:
            return None
        if a.level == POSITION and abs(op - (a.start[0] - a.d[0])) > CONTINUE_DP:
            return None
    return remaining


def plan(now, current, commands, t_anchor, limits: Limits, kind="plan", target=None, target_yaw=None,
         continuation=True):
    """Re-plan from `current` (any reference with `sample`, ideally a BlendedReference) at time `now`.

    commands: 4 AxisCommand (x, y, z NED; yaw) whose tails are anchored at `t_anchor` (the tail is
    p + v τ + ½ a τ², τ = t - t_anchor). Position-level yaw commands are unwrapped to the branch
    nearest the current yaw. target="tail" records where a hold ends. With `continuation`, a group
    whose tail barely changed keeps the current blend's end time (see CONTINUE_DP). Returns a new
    BlendedReference equal to `current` up to snap at `now`.
    """
    start = state_of(current, now)
    tau_a = now - t_anchor
    cmds = list(commands)
    c3 = cmds[YAW]
    if c3.level == POSITION:
        ty = c3.p + c3.v * tau_a + 0.5 * c3.a * tau_a * tau_a
        shift = (start[YAW][0] + wrap_pi(ty - start[YAW][0])) - ty
        cmds[YAW] = c3._replace(p=c3.p + shift)
        if target_yaw is not None:
            target_yaw = target_yaw + shift
    axes = [_Axis(start[i], cmds[i], tau_a) for i in range(4)]
    groups = []
    for idx, group_kind in (((0, 1, 2), "pos"), ((YAW,), "yaw")):
        grp = [axes[i] for i in idx]
        T_cont = _continuation_T(current, grp, idx, now, limits) if continuation else None
        dur = (T_cont, None, None) if T_cont is not None else _choose_durations(grp, group_kind, limits)
        groups.append(_piece_coeffs([a.pieces(*dur) for a in grp]))
    tails = []
    for i, ax in enumerate(axes):
        cmd = ax.cmd
        p_a, v_a = cmd.p, cmd.v
        if ax.level >= VELOCITY:
            # Free lower derivatives: the blend's own δ(0) (and δ'(0)) fix where the tail sits so that
            # the reference meets it without catch-up: tail(now) = start - δ(now).
            grp, j = (groups[1], 0) if i == YAW else (groups[0], i)
            d0 = sum(cs[j][0] for _, cs in grp if cs[j] is not None)
            p_now = ax.start[0] - d0
            if ax.level == ACCELERATION:
                d1 = sum(cs[j][1] for _, cs in grp if cs[j] is not None)
                v_now = ax.start[1] - d1
                v_a = v_now - cmd.a * tau_a
            else:
                v_now = cmd.v + cmd.a * tau_a
            p_a = p_now - v_now * tau_a + 0.5 * cmd.a * tau_a * tau_a
        tails.append((p_a, v_a, cmd.a))
    if isinstance(target, str) and target == "tail":  # a hold: where the tail stops
        target = tuple(tl[0] for tl in tails[:3])
        target_yaw = tails[YAW][0]
    seg_pos = _segments(groups[0])
    seg_yaw = _segments(groups[1])
    return BlendedReference(now, t_anchor, tails, seg_pos, seg_yaw, kind=kind, target=target, target_yaw=target_yaw,
                            levels=tuple(c.level for c in cmds))


def _hold_axis():
    return AxisCommand(VELOCITY, 0.0, 0.0, 0.0)


def plan_hold(now, current, limits: Limits):
    """Brake smoothly to a stop (no backtracking) and hold there, heading too (Hold / Position mode)."""
    return plan(now, current, [_hold_axis()] * 4, now, limits, kind="hold", target="tail")


def plan_goto(now, current, target, yaw=None, limits: Limits = Limits(), kind="goto"):
    """Go to `target` (NED, m; NaN axes hold) and stop there; heading `yaw` (rad) or keep (None/NaN)."""
    cmds = [AxisCommand(POSITION, float(p)) if math.isfinite(p) else _hold_axis() for p in target]
    yaw_ok = yaw is not None and math.isfinite(yaw)
    cmds.append(AxisCommand(POSITION, float(yaw)) if yaw_ok else _hold_axis())
    tgt = tuple(float(p) for p in target) if all(math.isfinite(p) for p in target) else None
    return plan(now, current, cmds, now, limits, kind=kind, target=tgt, target_yaw=float(yaw) if yaw_ok else None)


def plan_takeoff(now, current, z_top, limits: Limits, yaw=None):
    """Climb vertically to NED z = z_top and stop there (horizontal: hold where it is)."""
    return plan_goto(now, current, (math.nan, math.nan, float(z_top)), yaw, limits, kind="takeoff")


def plan_land(now, current, land_speed, limits: Limits):
    """Stop horizontally and descend at constant `land_speed` (m/s, down), smoothly started."""
    cmds = [_hold_axis(), _hold_axis(), AxisCommand(VELOCITY, 0.0, float(land_speed), 0.0), _hold_axis()]
    return plan(now, current, cmds, now, limits, kind="land")
