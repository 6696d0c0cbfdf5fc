"""The open-loop safe command for a lost state feed (fcu/core/safe_command.py), on its own.

NED, e3 down: a level vehicle of mass m under collective f accelerates down at a = g - f/m.
"""
import math
import random

import pytest

from fcu.core.mixer import QuadXMixer
from fcu.core.safe_command import ZERO4, descent_fraction, safe_motor_commands, safe_thrust

G = 9.81
MIXER = QuadXMixer(0.25, 20.0, 0.0, 0.016, 1.0)  # the seed quad's rotors (configs/vehicles/seed_quad.toml)


def thrust_of(mixer, u):
    return [mixer.command_to_thrust(c) for c in u]


def test_equal_motors_no_torque_and_hover_thrust_after_the_profile():
    u = safe_motor_commands(4.0, G, MIXER, 10.0, descent_accel_g=0.05, descent_speed=0.5)
    assert len(set(u)) == 1 and 0.0 < u[0] < 1.0
    f, M = MIXER.wrench(thrust_of(MIXER, u))
    assert f == pytest.approx(4.0 * G, rel=1e-9)  # coasting: δ = 0 once at the descent speed
    assert M == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)  # "level": no torque at all


def test_descent_fraction_profile_from_hover_and_from_a_fast_descent():
    a_g, vd = 0.05, 0.5
    t_acc = vd / (a_g * G)  # ≈ 1.02 s to reach 0.5 m/s at 0.05 g
    assert descent_fraction(0.0, G, a_g, vd) == a_g
    assert descent_fraction(t_acc * 0.99, G, a_g, vd) == a_g
    assert descent_fraction(t_acc * 1.01, G, a_g, vd) == 0.0
    # already descending at 2 m/s: brake (more thrust) for (2 - 0.5) / (0.05 g) s, then coast
    t_brake = 1.5 / (a_g * G)
    assert descent_fraction(0.5 * t_brake, G, a_g, vd, vz0=2.0) == -a_g
    assert descent_fraction(1.01 * t_brake, G, a_g, vd, vz0=2.0) == 0.0
    # climbing at 1 m/s: speed up downwards for 1.5 m/s worth
    assert descent_fraction(0.9 * t_brake, G, a_g, vd, vz0=-1.0) == a_g
    assert descent_fraction(1.1 * t_brake, G, a_g, vd, vz0=-1.0) == 0.0
    assert descent_fraction(-1.0, G, a_g, vd) == 0.0  # before the loss: hover
    assert descent_fraction(1.0, G, 0.0, vd) == 0.0  # no descent acceleration configured: hover


def simulate_descent(m_true, m_hat, seconds, dt=0.002, vz0=0.0, a_g=0.05, vd=0.5):
    """Point mass, level, under the safe command: returns (t, vz) samples (NED, +down)."""
    vz, out, t = vz0, [], 0.0
    while t < seconds:
        u = safe_motor_commands(m_hat, G, MIXER, t, descent_accel_g=a_g, descent_speed=vd, vz0=vz0)
        f = sum(thrust_of(MIXER, u))
        vz += (G - f / m_true) * dt
        t += dt
        out.append((t, vz))
    return out


def test_with_the_true_mass_the_vehicle_settles_at_the_descent_speed():
    trace = simulate_descent(4.0, 4.0, 5.0)
    assert max(v for _, v in trace) == pytest.approx(0.5, abs=0.01)  # never faster than v_d
    assert trace[-1][1] == pytest.approx(0.5, abs=0.01)  # coasting at v_d
    t_reach = next(t for t, v in trace if v >= 0.49)
    assert t_reach == pytest.approx(0.49 / (0.05 * G), abs=0.01)  # accelerated at a_d = 0.05 g


def test_from_a_fast_descent_it_brakes_to_the_descent_speed():
    trace = simulate_descent(4.0, 4.0, 5.0, vz0=2.0)
    assert trace[-1][1] == pytest.approx(0.5, abs=0.01)
    assert all(b[1] <= a[1] + 1e-12 for a, b in zip(trace, trace[1:]))  # monotone braking, no overshoot


def test_a_low_mass_estimate_descends_faster_as_documented():
    # m̂ 10 % low: extra downward acceleration g (m - m̂)/m ≈ 0.98 m/s² after the profile
    trace = simulate_descent(4.0, 3.6, 3.0)
    t1, v1 = next((t, v) for t, v in trace if t >= 2.0)
    t2, v2 = trace[-1]
    assert (v2 - v1) / (t2 - t1) == pytest.approx(G * 0.4 / 4.0, rel=0.01)


def test_zero_when_disarmed_or_on_the_ground():
    assert safe_motor_commands(4.0, G, MIXER, 0.1, armed=False) == ZERO4
    assert safe_motor_commands(4.0, G, MIXER, 0.1, on_ground=True) == ZERO4


@pytest.mark.parametrize("m_hat, g", [(math.nan, G), (4.0, math.nan), (math.inf, G), (-1.0, G), (0.0, G),
                                      (4.0, -G), (4.0, math.inf)])
def test_invalid_estimate_or_gravity_gives_zero(m_hat, g):
    assert safe_motor_commands(m_hat, g, MIXER, 0.1) == ZERO4
    assert safe_thrust(m_hat, g, 0.1) == 0.0


def test_always_finite_and_in_range_for_garbage():
    rng = random.Random(7)
    specials = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 1e-308]
    pick = lambda: rng.choice(specials) if rng.random() < 0.3 else rng.uniform(-50, 50)  # noqa: E731
    for _ in range(5000):
        u = safe_motor_commands(pick(), pick(), MIXER, pick(), descent_accel_g=abs(pick()),
                                descent_speed=pick(), vz0=pick())
        assert len(u) == 4 and all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in u)


def test_rotor_range_and_thrust_curve_are_respected():
    heavy = safe_motor_commands(1000.0, G, MIXER, 10.0)
    assert heavy == (1.0, 1.0, 1.0, 1.0)  # more than the rotors can give: full command, not more
    floor = QuadXMixer(0.25, 20.0, 2.0, 0.016, 1.0)  # 2 N per rotor at zero command
    light = safe_motor_commands(0.1, G, floor, 10.0)
    assert thrust_of(floor, light)[0] == pytest.approx(2.0)  # clamped up to T_min
    curved = QuadXMixer(0.25, 20.0, 0.0, 0.016, 0.5)  # PX4 THR_MDL_FAC 0.5: the inverse of the curve is used
    u = safe_motor_commands(4.0, G, curved, 10.0)
    assert sum(thrust_of(curved, u)) == pytest.approx(4.0 * G, rel=1e-9)
