"""Shortcuts of the fcu's hot path (issue 14) give the values of the computation they shorten, bit for bit:
the first n blend coefficients, and BlendedReference.sample's memo of the last instant sampled."""
from __future__ import annotations

import math
import random
import struct

from fcu.commander.braking import RAMP_MIN_S, BrakeLimits, correction, plan_brake, stopping_point
from fcu.commander.polynomials import blend_coefficients
from fcu.commander.reference_model import AxisCommand, BlendedReference, Limits, plan


def _bits(xs) -> bytes:
    return struct.pack(f"<{len(xs)}d", *xs)


def test_first_n_blend_coefficients_are_those_of_the_whole_blend():
    rng = random.Random(14)
    for _ in range(1000):
        L = rng.choice((0, 1, 2))
        T = rng.choice((0.5, 1e-3, 1e3, rng.uniform(1e-3, 60.0)))
        d = tuple(rng.choice((0.0, -0.0, rng.uniform(-10, 10) * 10.0 ** rng.randint(-9, 3))) for _ in range(5))
        full = blend_coefficients(L, d, T)
        for n in (0, 1, 2, 5, 9, 10):
            assert _bits(blend_coefficients(L, d, T, n)) == _bits(full[:n])
        start5 = tuple(rng.uniform(-5, 5) for _ in range(5))
        c2, c = correction(start5, T, 2), correction(start5, T)
        assert _bits(c2) == _bits(c[:2])


def _loop_stopping_point(state, brake, t_corr):
    """stopping_point with the whole correction polynomial, as before the shortcut."""
    from fcu.commander import braking as b
    st = [tuple(ax) + (0.0,) * (5 - len(ax)) for ax in state[:3]]
    shares = b._shares([ax[1] for ax in st], [ax[2] for ax in st], brake.jerk)
    out = []
    for i, ax in enumerate(st):
        c = correction(ax, t_corr)
        out.append(b.axis_phases(ax[0] - (c[0] if c else 0.0), ax[1] - (c[1] if c else 0.0), ax[2],
                                 *b._axis_params(i, brake, shares))[1])
    return tuple(out)


def test_stopping_point_is_unchanged():
    rng = random.Random(15)
    brake = BrakeLimits(3.0, 4.0, 3.0, 4.0)
    for _ in range(500):
        state = [tuple(rng.uniform(-8, 8) * rng.random() ** k for k in range(5)) for _ in range(3)]
        assert _bits(stopping_point(state, brake, 0.5)) == _bits(_loop_stopping_point(state, brake, 0.5))


def test_sample_and_state_memos_are_the_fresh_values():
    rng = random.Random(16)
    ref = BlendedReference.rest(0.0, (0.0, 0.0, -1.0), 0.0)
    lim = Limits()
    for k in range(80):
        t = 0.02 * k
        cmds = [AxisCommand(rng.choice((0, 1, 2)), rng.uniform(-9, 9), rng.uniform(-3, 3), rng.uniform(-2, 2))
                for _ in range(4)]
        ref = plan(t, ref, cmds, t, lim) if k % 7 else plan_brake(t, ref, lim, BrakeLimits(3.0, 4.0, 3.0, 4.0))
        for s in (t, t, t + 0.01, t, t + 0.01, t + 0.01, -0.0, 0.0, -0.0):
            twin = BlendedReference(ref.t0, ref.t_anchor, ref.tails, ref._seg_pos, ref._seg_yaw, levels=ref.levels)
            x, y, z, w = twin.state(s)  # computed afresh (a new reference has no memo)
            fresh = ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]), (x[3], y[3], z[3]),
                     (x[4], y[4], z[4]), w[0], w[1], w[2])
            got = tuple(ref.sample(s))
            assert repr(got) == repr(fresh)
            assert repr(ref.state(s)) == repr((x, y, z, w))


def _blend_coefficients_loop(L, d, T):
    """blend_coefficients as first written: every basis coefficient, tested for zero in the loop."""
    from fcu.commander.polynomials import _BASIS, DEGREE, N_DERIV
    out = [0.0] * (DEGREE + 1)
    for k in range(L, N_DERIV):
        dk = d[k]
        if dk == 0.0:
            continue
        B = _BASIS[(L, k)]
        for i in range(DEGREE + 1):
            Bi = B[i]
            if Bi != 0.0:
                out[i] += Bi * dk * T ** (k - i)
    return out


def _blend_coefficients_first_n(L, d, T, n):
    """blend_coefficients(..., n) before its terms were cut at n once (at import): the test of i in the loop."""
    from fcu.commander.polynomials import _NONZERO, N_DERIV
    out = [0.0] * n
    for k in range(L, N_DERIV):
        dk = d[k]
        if dk == 0.0:
            continue
        for i, Bi, e in _NONZERO[(L, k)]:
            if i >= n:
                break
            out[i] += Bi * dk * T ** e
    return out


def test_blend_coefficients_are_those_of_the_plain_loop():
    rng = random.Random(17)
    for _ in range(3000):
        L = rng.choice((0, 1, 2))
        T = rng.choice((0.5, 1e-3, 1e3, 1e-30, rng.uniform(1e-3, 60.0)))
        d = tuple(rng.choice((0.0, -0.0, rng.uniform(-10, 10) * 10.0 ** rng.randint(-9, 3))) for _ in range(5))
        assert _bits(blend_coefficients(L, d, T)) == _bits(_blend_coefficients_loop(L, d, T))
        for n in (-3, 0, 1, 2, 3, 7, 10, 11, 40):
            assert _bits(blend_coefficients(L, d, T, n)) == _bits(_blend_coefficients_first_n(L, d, T, n))


def test_derivative_tables_are_those_of_the_plain_loop():
    from fcu.commander.polynomials import derivative_tables
    rng = random.Random(18)
    for _ in range(2000):
        c = [rng.choice((0.0, -0.0, rng.uniform(-1e3, 1e3) * 10.0 ** rng.randint(-12, 6)))
             for _ in range(rng.choice((10, rng.randint(0, 12))))]  # 10: the unrolled degree-9 case
        want = [list(c)]
        for _ in range(4):
            want.append([i * want[-1][i] for i in range(1, len(want[-1]))])
        assert [_bits(t) for t in derivative_tables(c)] == [_bits(t) for t in want]


def _random_references(rng, n):
    """Plans, brakes and rests from random states and commands (every level, odd durations), chained."""
    lim = Limits()
    brake = BrakeLimits(3.0, 4.0, 3.0, 4.0)
    ref = BlendedReference.rest(0.0, (0.0, 0.0, -1.0), 0.0)
    out = []
    for k in range(n):
        t = rng.choice((0.02 * k, rng.uniform(-5.0, 50.0)))
        cmds = [AxisCommand(rng.choice((0, 1, 2)), rng.uniform(-20, 20), rng.uniform(-5, 5), rng.uniform(-3, 3))
                for _ in range(4)]
        kind = rng.random()
        if kind < 0.6:
            ref = plan(t, ref, cmds, t - rng.choice((0.0, rng.uniform(0.0, 0.5))), lim)
        elif kind < 0.9:
            ref = plan_brake(t, ref, lim, brake)
        else:
            ref = BlendedReference.rest(t, (rng.uniform(-9, 9), 0.0, -2.0), rng.uniform(-3, 3))
        out.append(ref)
    return out


def test_unrolled_state_is_the_loop_bit_for_bit():
    """BlendedReference.state's unrolled evaluation (`_delta5`) gives the general loop's bits (sum() over the
    powers, Python 3.10/3.11's plain left-to-right float sum) at instants inside, at the edges of and outside the
    blends, ±0.0, huge and non-finite times included."""
    rng = random.Random(19)
    for ref in _random_references(rng, 120):
        assert ref._fast
        ends = [ref.t0 + e for e, _, _ in ref._seg_pos + ref._seg_yaw]
        times = [ref.t0, ref.t0 - 1e-9, -0.0, 0.0, 1e300, -1e300, float("inf"), float("nan"),
                 *ends, *(e - 1e-12 for e in ends), *(ref.t0 + rng.uniform(-0.5, 6.0) for _ in range(20))]
        for t in times:
            twin = BlendedReference(ref.t0, ref.t_anchor, ref.tails, ref._seg_pos, ref._seg_yaw, levels=ref.levels)
            assert repr(twin._state_unrolled(t)) == repr(twin._state_loop(t)), (t, ref.kind)
            assert repr(ref.state(t)) == repr(twin._state_loop(t))


def test_state_takes_the_loop_for_tables_of_another_shape():
    short = ([1.0, 2.0], [2.0], [], [], [])  # a table that is not a degree-9 polynomial's
    ref = BlendedReference(0.0, 0.0, ((0.0, 1.0, 0.5),) * 4, ((1.0, (short, None, None), 0.0),))
    assert not ref._fast
    assert ref.state(0.5)[0] == (0.5 + 0.0625 + (1.0 + 2.0 * 0.5), 1.25 + 2.0, 0.5, 0.0, 0.0)  # tail + δ, δ'


def _on_state_as_before(x, v, q, Omega):
    """Commander.on_state's check and conversion as first written: → (accepted, x, v, q) or (False,)."""
    import math

    def finite_seq(values, n):
        try:
            return len(values) == n and all(math.isfinite(float(c)) for c in values)
        except (TypeError, ValueError):
            return False
    if not (finite_seq(x, 3) and finite_seq(v, 3) and finite_seq(q, 4) and finite_seq(Omega, 3)):
        return (False,)
    n = math.sqrt(sum(float(c) * float(c) for c in q))
    if not 0.5 < n < 1.5:
        return (False,)
    return True, tuple(float(c) for c in x), tuple(float(c) for c in v), tuple(float(c) / n for c in q)


def test_on_state_checks_and_converts_as_before():
    import numpy as np

    from fcu.commander import Commander, build_param_store
    from geoadapt.config import default_config
    rng = random.Random(20)
    params = build_param_store(default_config(), sysid=1)

    def entry():
        return rng.choice((rng.uniform(-5, 5), -0.0, 0.0, 3, True, "1.5", "x", None, float("nan"), float("inf"),
                           np.float32(0.25), 1e308 * 10, b"2"))

    def seq(n):
        r = rng.random()
        if r < 0.6:
            return tuple(rng.uniform(-1, 1) for _ in range(n))
        if r < 0.7:
            return [entry() for _ in range(n)]
        if r < 0.8:
            return np.array([rng.uniform(-1, 1) for _ in range(n)])
        if r < 0.9:
            return tuple(rng.uniform(-1, 1) for _ in range(rng.choice((n - 1, n + 1))))
        return rng.choice((None, 1.0, "abc", iter([1.0] * n)))
    for _ in range(4000):
        x, v, Omega = seq(3), seq(3), seq(3)
        q = seq(4) if rng.random() < 0.7 else tuple(c * rng.choice((0.4, 1.0, 1.6)) for c in (0.5, 0.5, 0.5, 0.5))
        want = _on_state_as_before(x, v, q, Omega)
        cmd = Commander(params)
        got = cmd.on_state(0.0, x, v, q, Omega)
        assert got == want[0]
        if got:
            assert (_bits(cmd._x), _bits(cmd._v), _bits(cmd._q)) == tuple(_bits(c) for c in want[1:])
        else:
            assert cmd._x is None


def _root_closed_form_loop(v0, a0, lo, hi, jerk):
    """braking._root_closed_form as first written (the reference its hoisted form is checked against): the root of
    `_v_gain` in (lo, hi) in closed form, or None if it lies at a jump of `_v_gain`.

    Between the breakpoints a0 ± R·J, a0, ±R·J, 0 (R = RAMP_MIN_S) each ramp time is either R or |·|/J, so the
    end speed is a quadratic in a1 there: v0 + ½(a0 + a1)·T1 + ½a1·T3 with ½(a0 + a1)·(a1 − a0)·s/J = ½s(a1² − a0²)/J
    or ½R(a0 + a1), and ½a1·T3 = ½s'a1²/J or ½R·a1. The end speed does not decrease in a1, so the one piece whose
    quadratic changes sign holds the root. About 20 times cheaper than the bisection it replaces (the geofence
    predicts a stop for every setpoint; issue 14)."""
    rj = RAMP_MIN_S * jerk
    cuts = sorted({lo, hi, *(b for b in (a0 - rj, a0, a0 + rj, -rj, 0.0, rj) if lo < b < hi)})
    for x0, x1 in zip(cuts, cuts[1:]):
        m = 0.5 * (x0 + x1)  # which branch each ramp time takes on this piece
        c0, c1, c2 = v0, 0.0, 0.0
        d = m - a0
        if abs(d) / jerk >= RAMP_MIN_S:
            sgn = 1.0 if d > 0.0 else -1.0
            c0 -= 0.5 * sgn * a0 * a0 / jerk
            c2 += 0.5 * sgn / jerk
        else:
            c0 += 0.5 * RAMP_MIN_S * a0
            c1 += 0.5 * RAMP_MIN_S
        if abs(m) / jerk >= RAMP_MIN_S:
            c2 += 0.5 * (1.0 if m > 0.0 else -1.0) / jerk
        else:
            c1 += 0.5 * RAMP_MIN_S
        f0 = c0 + (c1 + c2 * x0) * x0
        f1 = c0 + (c1 + c2 * x1) * x1
        if not (f0 <= 0.0 < f1):
            continue
        if c2 == 0.0:
            r = -c0 / c1
        else:  # the root in [x0, x1] of c2 a² + c1 a + c0 (numerically stable form)
            disc = math.sqrt(max(c1 * c1 - 4.0 * c2 * c0, 0.0))
            q = -0.5 * (c1 + math.copysign(disc, c1))
            cands = [q / c2] + ([c0 / q] if q != 0.0 else [])
            r = min(cands, key=lambda a: 0.0 if x0 <= a <= x1 else min(abs(a - x0), abs(a - x1)))
        return min(max(r, x0), x1)
    return None


def test_root_closed_form_is_the_loop_bit_for_bit():
    """braking._root_closed_form (invariants hoisted, no key function) against the loop it replaces, on the brackets
    solve_axis gives it and on breakpoints, zeros of either sign and ties."""
    from fcu.commander import braking as b
    rng = random.Random(21)
    checked = 0
    for _ in range(20000):
        jerk = rng.choice((4.0, 1.0, 40.0, rng.uniform(0.05, 100.0)))
        rj = b.RAMP_MIN_S * jerk
        a_neg, a_pos = rng.choice(((3.0, 3.0), (4.0, 3.0), (rng.uniform(0.01, 10), rng.uniform(0.01, 10))))
        a0 = rng.choice((0.0, -0.0, rj, -rj, 2 * rj, rng.uniform(-12, 12), rng.uniform(-1e-9, 1e-9)))
        v0 = rng.choice((0.0, -0.0, rng.uniform(-15, 15), rng.uniform(-1e-6, 1e-6)))
        lo, hi = -a_neg, a_pos
        fast, loop = b._root_closed_form(v0, a0, lo, hi, jerk), _root_closed_form_loop(v0, a0, lo, hi, jerk)
        assert (fast is None) == (loop is None)
        if fast is not None:
            assert _bits((fast,)) == _bits((loop,)), (v0, a0, lo, hi, jerk)
            checked += 1
        p0 = rng.uniform(-20, 20)
        assert _bits((b.stop_position(p0, v0, a0, a_neg, a_pos, jerk),)) == _bits(
            (b.axis_phases(p0, v0, a0, a_neg, a_pos, jerk)[1],))
    assert checked > 5000


def test_offboard_limits_and_the_stream_state_copy_are_the_library_ones():
    import copy
    import math

    from fcu.commander.setpoint import TrajectorySetpoint
    from fcu.commander.setpoint_reference import MC_YAWRATE_MAX, SetpointReference, offboard_limits
    rng = random.Random(23)
    for _ in range(2000):
        lim = Limits(*(rng.choice((rng.uniform(0, 10), 0.0, -0.0, math.nan, math.inf, 1e38)) for _ in range(9)))
        want = lim._replace(yaw_rate=max(lim.yaw_rate, MC_YAWRATE_MAX), yaw_acc=math.inf)
        got = offboard_limits(lim)
        assert type(got) is Limits and _bits(got) == _bits(want)
    spref = SetpointReference(7.0, 1.5)
    sp = TrajectorySetpoint((1.0, 2.0, math.nan), (0.0,) * 3, (math.nan,) * 3, 0.0, math.nan)
    spref.update(0.0, BlendedReference.rest(0.0, (0.0, 0.0, -1.0), 0.0), sp, Limits())
    twin, lib = spref.copy(), copy.copy(spref)
    assert type(twin) is SetpointReference and twin is not spref and vars(twin) == vars(lib)
    twin.update(0.1, BlendedReference.rest(0.0, (0.0, 0.0, -1.0), 0.0), sp._replace(yaw=1.0), Limits())
    assert vars(spref) == vars(lib)  # planning on the copy leaves the original as it was


def test_bound_is_the_loop_over_its_keys():
    from fcu.commander import reference_model as rm
    from fcu.commander.polynomials import MAX_D1, MAX_D2, N_DERIV

    def bound_as_before(level, d, T):
        bv = ba = 0.0
        if T <= 0.0:
            return bv, ba
        for k in range(level, N_DERIV):
            dk = d[k]
            if dk:
                m = abs(dk)
                bv += m * T ** (k - 1) * MAX_D1[(level, k)]
                ba += m * T ** (k - 2) * MAX_D2[(level, k)]
        return bv, ba
    rng = random.Random(24)
    for _ in range(5000):
        L = rng.choice((0, 1, 2))
        T = rng.choice((0.5, 0.0, -1.0, 1e-3, 1e3, rng.uniform(1e-3, 60.0)))
        d = tuple(rng.choice((0.0, -0.0, rng.uniform(-10, 10) * 10.0 ** rng.randint(-9, 3))) for _ in range(5))
        assert _bits(rm._bound(L, d, T)) == _bits(bound_as_before(L, d, T))


def test_parameter_derived_limits_follow_every_store():
    """Commander._limits / _brake_limits are kept between parameter stores (ParamStore.generation): after any store
    (PARAM_SET or set_value, the same value, -0.0 for 0.0, another table) they are what the parameters give now."""
    from fcu.commander import Commander, build_param_store
    from fcu.commander.commander import BLEND_T_MIN
    from fcu.commander.braking import BrakeLimits as BL
    from geoadapt.config import default_config
    import math

    def fresh(cmd, takeoff=False):
        P = cmd.params.get
        v_up = min(P("MPC_Z_V_AUTO_UP"), P("MPC_TKO_SPEED")) if takeoff else P("MPC_Z_V_AUTO_UP")
        return (Limits(P("MPC_XY_CRUISE"), v_up, P("MPC_Z_V_AUTO_DN"), P("MPC_ACC_HOR"), P("MPC_ACC_UP_MAX"),
                       P("MPC_ACC_DOWN_MAX"), math.radians(P("MPC_YAWRAUTO_MAX")),
                       math.radians(P("MPC_YAWRAUTO_ACC")), BLEND_T_MIN),
                BL(P("MPC_ACC_HOR"), P("MPC_ACC_UP_MAX"), P("MPC_ACC_DOWN_MAX"), P("MPC_JERK_AUTO")))
    rng = random.Random(25)
    cmd = Commander(build_param_store(default_config(), sysid=1))
    names = ("MPC_XY_CRUISE", "MPC_Z_V_AUTO_UP", "MPC_TKO_SPEED", "MPC_ACC_HOR", "MPC_JERK_AUTO", "MPC_YAWRAUTO_MAX",
             "MPC_ACC_DOWN_MAX", "COM_OF_LOSS_T")
    for i in range(300):
        if rng.random() < 0.5:
            name = rng.choice(names)
            cmd.params.set_value(name, rng.choice((cmd.params.get(name), rng.uniform(0.5, 9.0), 1.0)))
        if i == 150:
            cmd.params = build_param_store(default_config(), sysid=1)  # another table, its generation 0 again
        takeoff = rng.random() < 0.3
        lim, brake = fresh(cmd, takeoff)
        assert _bits(cmd._limits(takeoff)) == _bits(lim) and _bits(cmd._brake_limits()) == _bits(brake)


def test_solve_axis_is_the_composition_of_its_helpers():
    """braking.solve_axis with _v_gain / _ramp_time written out gives what the composition gave."""
    from fcu.commander import braking as b

    def solve_as_before(v0, a0, a_neg, a_pos, jerk):
        lo, hi = -a_neg, a_pos
        f_lo, f_hi = b._v_gain(v0, a0, lo, jerk), b._v_gain(v0, a0, hi, jerk)
        if f_lo >= 0.0:
            a1 = lo
            T2 = f_lo / a_neg if a_neg > 0.0 else 0.0
        elif f_hi <= 0.0:
            a1 = hi
            T2 = -f_hi / a_pos if a_pos > 0.0 else 0.0
        else:
            a1 = _root_closed_form_loop(v0, a0, lo, hi, jerk)
            if a1 is None:
                a1 = b._root_bisect(v0, a0, lo, hi, jerk)
            T2 = 0.0
        return a1, b._ramp_time(a1 - a0, jerk), T2, b._ramp_time(a1, jerk)
    rng = random.Random(26)
    for _ in range(20000):
        jerk = rng.choice((4.0, 1.0, 40.0, rng.uniform(0.05, 100.0)))
        rj = b.RAMP_MIN_S * jerk
        a_neg, a_pos = rng.choice(((3.0, 3.0), (4.0, 3.0), (0.0, 3.0), (rng.uniform(0.01, 10), rng.uniform(0.01, 10))))
        a0 = rng.choice((0.0, -0.0, rj, -rj, a_pos, -a_neg, rng.uniform(-12, 12), rng.uniform(-1e-9, 1e-9)))
        v0 = rng.choice((0.0, -0.0, rng.uniform(-15, 15), rng.uniform(-1e-6, 1e-6)))
        assert _bits(b.solve_axis(v0, a0, a_neg, a_pos, jerk)) == _bits(solve_as_before(v0, a0, a_neg, a_pos, jerk))
