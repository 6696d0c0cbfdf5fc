"""Mixer allocation and saturation policy; reference trajectory derivatives."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcu.core.mixer import QuadXMixer
from fcu.core.reference import Hover, Lissajous


def mixer(**kw):
    args = dict(arm_length=0.25, max_thrust=20.0, min_thrust=0.5, moment_coefficient=0.016, thrust_model_factor=0.6)
    args.update(kw)
    return QuadXMixer(**args)


@settings(max_examples=300, deadline=None)
@given(st.floats(8, 60), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-0.1, 0.1))
def test_mixer_inverts_its_allocation_within_limits(f, mx, my, mz):
    m = mixer()
    T = m.allocate(f, (mx, my, mz))
    out = m.mix(f, (mx, my, mz))
    if all(0.5 <= t <= 20.0 for t in T):
        assert not out.saturated and not out.yaw_limited
        f2, M2 = m.wrench(out.thrusts)
        assert f2 == pytest.approx(f, abs=1e-9)
        assert M2 == pytest.approx((mx, my, mz), abs=1e-9)
        # commands map back to the same thrusts through the thrust model
        assert [m.command_to_thrust(u) for u in out.commands] == pytest.approx(list(out.thrusts), abs=1e-9)
    assert all(0.0 <= u <= 1.0 for u in out.commands)
    assert all(0.5 - 1e-12 <= t <= 20.0 + 1e-12 for t in out.thrusts)


def test_motor_order_and_signs_follow_px4_quad_x():
    m = mixer(min_thrust=0.0)
    f, M = m.wrench((1.0, 0.0, 0.0, 0.0))  # motor 1 front-right, CCW
    assert f == 1.0 and M[0] < 0 and M[1] > 0 and M[2] > 0
    f, M = m.wrench((0.0, 0.0, 1.0, 0.0))  # motor 3 front-left, CW
    assert M[0] > 0 and M[1] > 0 and M[2] < 0


def test_yaw_gives_way_before_roll_pitch_and_thrust():
    m = mixer()
    f, M = 40.0, (0.5, -0.3, 2.0)  # huge yaw demand
    out = m.mix(f, M)
    f2, M2 = m.wrench(out.thrusts)
    assert out.yaw_limited and not out.saturated
    assert f2 == pytest.approx(f) and M2[0] == pytest.approx(M[0]) and M2[1] == pytest.approx(M[1])
    assert abs(M2[2]) < abs(M[2]) and M2[2] * M[2] >= 0


def test_roll_pitch_kept_ahead_of_thrust_at_the_top():
    m = mixer()
    out = m.mix(78.0, (1.0, 0.0, 0.0))  # near max collective plus roll
    f2, M2 = m.wrench(out.thrusts)
    assert out.saturated
    assert M2[0] == pytest.approx(1.0)  # roll kept
    assert f2 < 78.0  # thrust gave way


def test_non_finite_demand_gives_zero_commands():
    m = mixer()
    for bad in ((math.nan, (0, 0, 0)), (10.0, (math.inf, 0, 0)), (10.0, (0, 0, -math.inf))):
        out = m.mix(*bad)
        assert out.commands == (0.0, 0.0, 0.0, 0.0)


def test_thrust_model_inverse():
    for k in (0.0, 0.3, 1.0):
        m = mixer(thrust_model_factor=k)
        for u in np.linspace(0, 1, 11):
            assert m.thrust_to_command(m.command_to_thrust(u)) == pytest.approx(u, abs=1e-12)


def test_lissajous_derivatives_are_consistent():
    ref = Lissajous(center=(1, -2, 0.5), amplitude=(2, 1, 0.5), frequency=(0.4, 0.3, 0.7), phase=(0.1, 0.2, 0.3),
                    yaw0=0.3, yaw_rate=-0.2)
    h = 1e-5
    for t in (0.0, 1.3, 7.7):
        s, sp, sm = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
        for lo, hi in (("x", "v"), ("v", "a"), ("a", "j"), ("j", "s")):
            fd = (np.array(getattr(sp, lo)) - np.array(getattr(sm, lo))) / (2 * h)
            np.testing.assert_allclose(fd, getattr(s, hi), atol=1e-8)
        assert (sp.yaw - sm.yaw) / (2 * h) == pytest.approx(s.yaw_rate)
        b1, b1d, b1dd = s.b1d()
        b1p, b1m = np.array(sp.b1d()[0]), np.array(sm.b1d()[0])
        np.testing.assert_allclose((b1p - b1m) / (2 * h), b1d, atol=1e-8)


def test_seed_trajectory_is_eq_41():
    ref = Lissajous()
    t = 12.34
    s = ref.sample(t)
    assert s.x == pytest.approx((math.sin(t / 10), math.cos(t / 10), math.sin(t / 15 + math.pi / 4)))
    assert s.yaw == pytest.approx(-t / 10)


def test_hover_reference_is_still():
    s = Hover((1, 2, -3), 0.5).sample(100.0)
    assert s.x == (1, 2, -3) and s.v == s.a == s.j == s.s == (0.0, 0.0, 0.0) and s.yaw == 0.5
