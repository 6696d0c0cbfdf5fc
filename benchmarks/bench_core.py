"""Controller step cost (geometric control + Ωd chain + adaptive update + mixer) and the in-process
seed scenario (60 s at 500 Hz, one variant).

Run: .venv/bin/pytest benchmarks/bench_core.py --benchmark-enable -q
"""
from __future__ import annotations

from fcu.core.controller import AdaptiveGeometricController
from fcu.core.reference import reference_from_config
from gcs_tools.simulate import simulate_variant
from geoadapt.config import load_config

SEED = "configs/scenarios/seed_lissajous.toml"


def _setup(variant):
    cfg = load_config(SEED, variant=variant)
    return cfg, AdaptiveGeometricController.from_config(cfg), reference_from_config(cfg)


def test_controller_step_adaptive(benchmark):
    cfg, ctrl, ref = _setup("adaptive")
    r = ref.sample(12.3)
    state = ((0.2, 0.9, 0.5), (0.05, -0.02, 0.01), (0.999, 0.01, -0.02, 0.03), (0.02, -0.01, 0.05))
    benchmark(ctrl.step, *state, r, 0.002)


def test_controller_step_fixed(benchmark):
    cfg, ctrl, ref = _setup("fixed")
    r = ref.sample(12.3)
    state = ((0.2, 0.9, 0.5), (0.05, -0.02, 0.01), (0.999, 0.01, -0.02, 0.03), (0.02, -0.01, 0.05))
    benchmark(ctrl.step, *state, r, 0.002)


def test_reference_sample(benchmark):
    _, _, ref = _setup("adaptive")
    benchmark(ref.sample, 12.3)


def test_seed_scenario_in_process(benchmark):
    cfg = load_config(SEED, variant="adaptive")
    log, stats = benchmark.pedantic(simulate_variant, args=(cfg,), rounds=3, iterations=1)
    assert stats["steps"] == 30000
