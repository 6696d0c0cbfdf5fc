"""What the shipped scenarios must show (in process; the daemons reproduce gcs simulate, tested elsewhere)."""
import numpy as np
import pytest

from gcs_tools.simulate import simulate_variant
from geoadapt.config import load_config, load_scenario

PAYLOAD = "configs/scenarios/payload_pickup.toml"
EXCITATION = "configs/scenarios/excitation.toml"


def test_payload_pickup_adaptive_recovers_and_tracks_the_new_mass():
    cfg = load_config(PAYLOAD, variant="adaptive")
    log, _ = simulate_variant(cfg)
    t_step = cfg["plant.payload_events"][0]["t_s"]
    m_new = cfg["vehicle.mass"] * cfg["plant.payload_events"][0]["mass_scale"]
    assert log.m_true[-1] == pytest.approx(m_new) and log.m_true[0] == pytest.approx(cfg["vehicle.mass"])
    en = np.linalg.norm(log.ex, axis=1)
    late = log.t >= t_step + 15.0
    assert en[late].max() < 0.02  # back below 2 cm within 15 s of the step (and stays there)
    i = np.searchsorted(log.t, t_step + 15.0)
    assert log.m_hat[i:] == pytest.approx(np.full(len(log.m_hat) - i, m_new), rel=0.01)


def test_payload_pickup_fixed_keeps_a_sag():
    cfg = load_config(PAYLOAD, variant="fixed")
    log, _ = simulate_variant(cfg)
    dm = cfg["vehicle.mass"] * (cfg["plant.payload_events"][0]["mass_scale"] - 1.0)
    sag = dm * cfg["world.gravity"] / cfg["fcu.gains.kx"]
    assert log.ex[-1, 2] == pytest.approx(sag, rel=0.05)  # +z: below the reference


def test_excitation_moves_the_inertia_estimate_toward_the_truth():
    """The seed's trajectory leaves Ĵ where it started; this one moves Jxx and Jyy most of the way. Jzz
    overshoots (ends ~8 % high): the estimate settles where the tracking error vanishes, not at the truth."""
    cfg = load_config(EXCITATION, variant="adaptive")
    log, _ = simulate_variant(cfg)
    J0, J, Jf = log.J_hat[0, :3], log.J_true[-1, :3], log.J_hat[-1, :3]
    err0, errf = np.abs(J0 - J) / J, np.abs(Jf - J) / J
    assert np.all(errf[:2] < 0.05) and errf[2] < 0.10  # Jxx, Jyy within 5 %, Jzz within 10 % (measured ~2 %, 8 %)
    assert np.all(errf[:2] < 0.3 * err0[:2])
    assert log.m_hat[-1] == pytest.approx(4.0, rel=0.005)


def test_every_shipped_scenario_loads():
    import glob
    for path in glob.glob("configs/scenarios/*.toml"):
        sc = load_scenario(path)
        assert sc.variants, path
