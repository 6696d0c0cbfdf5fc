"""Plant step cost at the 500 Hz control rate (dt = 2 ms): rotor model + allocation + one RK4 step.

Run: .venv/bin/pytest benchmarks/bench_plant.py --benchmark-enable -q
"""

from __future__ import annotations

import math

from plant.core import Plant, RigidBodyState, StateNoise
from plant.core.quaternion import quat_from_euler

J = ((0.082, 0.0041, -0.0032), (0.0041, 0.105, 0.0023), (-0.0032, 0.0023, 0.141))


def _plant(**kw) -> Plant:
    args = dict(
        mass=1.5, inertia=J, gravity=9.81, arm_length=0.25, max_thrust=8.0, min_thrust=0.0,
        moment_coefficient=0.016, thrust_model_factor=0.3, rotor_time_constant=0.0,
        initial_state=RigidBodyState(attitude=quat_from_euler(0.1, -0.05, 0.3), body_rates=(0.2, -0.1, 0.05)),
    )
    args.update(kw)
    return Plant(**args)


def _cmds(p: Plant):
    u = p.thrust_model.command(p.mass * p.gravity / 4)
    return [u * 1.01, u * 0.99, u * 1.005, u * 0.995]


def test_plant_step_500hz_ideal_rotors(benchmark):
    p = _plant()
    c = _cmds(p)
    benchmark(p.step, c, 0.002)
    assert all(math.isfinite(x) for part in p.state for x in part)


def test_plant_step_500hz_lagged_rotors_ground(benchmark):
    p = _plant(rotor_time_constant=0.03, ground=0.0)
    c = _cmds(p)
    benchmark(p.step, c, 0.002)


def test_plant_step_500hz_4_substeps(benchmark):
    p = _plant(substeps=4)
    c = _cmds(p)
    benchmark(p.step, c, 0.002)


def test_measured_state_with_noise(benchmark):
    p = _plant(noise=StateNoise(1, 0.01, 0.01, 0.002, 0.01))
    benchmark(p.measured_state)


def test_plant_step_seed_vehicle_hover(benchmark):
    """The seed scenario's plant (configs/scenarios/seed_lissajous.toml: 4 kg, ideal rotors) near hover."""
    from geoadapt.config import load_config

    p = Plant.from_config(load_config("configs/scenarios/seed_lissajous.toml", variant="adaptive"))
    p.release()
    c = _cmds(p)
    benchmark(p.step, c, 0.002)
    assert all(math.isfinite(x) for part in p.state for x in part)
