"""geoadapt/spin.py: when a lockstep daemon busy-polls for its partner (pure; the daemons' banners are checked in
test_daemons_lockstep.py, and that the wait does not change a flight in its determinism test)."""
import os

import pytest

from geoadapt.config import ConfigError, load_config
from geoadapt.spin import AUTO_MIN_CPUS, describe, spin_window_s, usable_cpus

SEED = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "scenarios",
                    "seed_lissajous.toml")


@pytest.mark.parametrize("cpus", [1, 2, 3])
def test_auto_sleeps_on_a_small_machine(cpus):
    assert spin_window_s("auto", 0.0003, cpus) == 0.0
    assert "sleeps" in describe("auto", 0.0, cpus) and f"{cpus} CPUs" in describe("auto", 0.0, cpus)


@pytest.mark.parametrize("cpus", [AUTO_MIN_CPUS, 8, 64])
def test_auto_spins_the_configured_window_with_cores_to_spare(cpus):
    assert spin_window_s("auto", 0.0003, cpus) == 0.0003
    assert spin_window_s("auto", 0.002, cpus) == 0.002
    assert describe("auto", 0.0003, cpus).startswith("lockstep wait spins 300 us")


@pytest.mark.parametrize("cpus", [1, 2, 16])
def test_on_and_off_ignore_the_machine(cpus):
    assert spin_window_s("on", 0.0003, cpus) == 0.0003
    assert spin_window_s("off", 0.0003, cpus) == 0.0
    assert spin_window_s("on", 0.0, cpus) == 0.0  # a zero window is no spin, whatever the mode


def test_unknown_mode_is_an_error():
    with pytest.raises(ValueError, match="auto, on, off"):
        spin_window_s("sometimes", 0.0003, 4)


def test_usable_cpus_is_the_affinity_mask():
    assert usable_cpus() == len(os.sched_getaffinity(0)) >= 1


@pytest.mark.parametrize("key", ["fcu.spin", "plant.spin"])
def test_config_names_the_key_of_a_bad_mode(key):
    assert load_config(SEED, [])[key] == "auto"
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(SEED, [f"{key}=maybe"])
