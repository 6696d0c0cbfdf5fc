"""The composite law in the real daemons (issue 16): it runs in the fcu, its telemetry (law, prediction error,
information) reaches Zenoh and the recording, and its GA_* parameters have ranges and switch it at run time."""
import threading

import numpy as np
import pytest

from daemons import ROOT, Daemons
from fcu.commander.params import INT32, decode_param_value, encode_param_value
from fcu.core.reference import reference_from_config
from gcs_tools.flying.flight import fly_trajectory
from gcs_tools.telemetry.mcap_io import load_topics
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from gcs_tools.telemetry.record import record_to_mcap
from geoadapt.config import load_config
from geoadapt.telemetry.session import tool_config

pytestmark = pytest.mark.integration

EXC = f"{ROOT}/configs/scenarios/excitation.toml"




def test_composite_law_flies_in_the_fcu_and_reports_its_information(tmp_path):
    """20 s of the excitation scenario, heading oscillation included (lockstep, gyro noise), composite variant,
    recorded. The flight tracks its reference; every estimate sample says law 1; all six directions of the
    information rise above the noise floor and the diagonal of Ĵ is identified within 1 % over the last 4 s; the
    prediction error is small. Then the parameters: out-of-range values
    are refused, GA_LAW = 0 switches the running fcu to the natural law."""
    cfg = load_config(EXC, variant="composite")
    path = tmp_path / "flight.mcap"
    # synchronous offboard: the flight is then a function of vehicle time, not of when setpoints arrive (with
    # PX4's rule, a loaded CI machine once left Jyy 1.05 % off at 8 s, 1 % being reached at ~8.3 s)
    with Daemons(config=EXC, variant="composite", overrides=("fcu.offboard.synchronous=true",)) as d:
        stop = threading.Event()
        res = {}
        rec = threading.Thread(target=lambda: res.setdefault(
            "stats", record_to_mcap(tool_config(d.instance), path, stop, instance=d.instance, connect_timeout=20)))
        rec.start()
        c = OffboardClient(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)  # synchronous: vehicle time holds at 0 until the flight streams
            assert decode_param_value(c.get_param("GA_LAW"), INT32) == 1
            assert c.get_param("GA_TAU") == pytest.approx(0.1)
            flight = fly_trajectory(c, reference_from_config(cfg), 20.0)
            # ranges (schema and parameter table agree): refused with the value unchanged
            assert c.set_param("GA_TAU", 1e-5) == pytest.approx(0.1)
            assert c.set_param("GA_GAMMA_PJ", 1e38) == pytest.approx(100.0)
            assert any("GA_TAU" in text for text in c.statustext)
            assert c.set_param("GA_LAMBDA", 0.2) == pytest.approx(0.2)
            t_request = c.vehicle_time_s  # the switch happens after this vehicle time
            assert decode_param_value(c.set_param("GA_LAW", encode_param_value(0, INT32), INT32), INT32) == 0
            c.wait_vehicle_time(c.vehicle_time_s + 1.0)
            c.pump(0.3)
        finally:
            c.close()
            stop.set()
            rec.join(15)
        log = d.log("fcu")
    assert "param GA_LAW = 0" in log
    est = load_topics(path, d.instance)["fcu/estimate"]
    t, law = est["_t"], est["law"]
    before = t < t_request
    assert np.all(law[before] == 1) and np.all(law[-200:] == 0)
    flying = before & est["adaptation_enabled"].astype(bool)
    assert flying.sum() > 4000
    assert flight["rms_position_error_last10s_m"] < 0.01  # it flew the scenario (no tumble, no failsafe)
    in_flight = flying & (t < flight["t0_vehicle_s"] + 20.0)
    assert est["information_directions"][in_flight][-1] == 6
    pe = est["prediction_error"][in_flight]
    assert np.all(np.isfinite(pe)) and np.abs(pe[-500:]).max() < 0.05  # N·m, against moments of ~0.3 N·m
    # the last 4 s of the 20: the diagonal within 1 % (from 12.5 / 12.5 / 7.1 % low; the natural law does not get
    # there), the off-diagonal within 5e-4 kg·m². Through the daemons 1 % comes from 8 s to past 12 s, depending on
    # where the flight starts on the vehicle clock (CI saw 1.58 % at 10 s and 1.03 % at 12 s): 16 s is a margin,
    # not a tuning
    late = (t > flight["t0_vehicle_s"] + 16.0) & (t < flight["t0_vehicle_s"] + 20.0)
    J = est["j_hat"][late]
    assert late.sum() > 1900
    assert np.abs(J[:, :3] / np.array([0.08, 0.08, 0.14]) - 1.0).max() < 0.01 and np.abs(J[:, 3:]).max() < 5e-4
