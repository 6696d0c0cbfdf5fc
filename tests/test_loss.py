"""10 % datagram loss on the plant link and on the GCS link, in lockstep (fault-injecting proxy in between)."""
import json
import socket

import pytest

from daemons import SEED, Daemons, free_instance
from fcu.core.reference import reference_from_config
from gcs_tools.faultproxy import FaultProxy, FaultSpec
from gcs_tools.flying.flight import fly_trajectory
from gcs_tools.flying.offboard_client import OffboardClient
from geoadapt.config import load_config

pytestmark = pytest.mark.integration


def _free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_seed_converges_with_10_percent_loss_on_both_links():
    n = free_instance()
    # A lost state or command costs one re-send after plant.lockstep_timeout_s: keep it short so 10 % loss
    # does not turn into minutes of waiting (the default 0.2 s is for real stalls).
    # Synchronous offboard: the client is outside the lockstep, and with PX4's rule a client starved on a loaded
    # machine leaves a gap in vehicle time (0.52 s seen at load 11) that fails the flight whatever the link loss.
    overrides = ["plant.lockstep_timeout_s=0.005", "scenario.duration_s=20", "fcu.offboard.synchronous=true"]
    cfg = load_config(SEED, overrides, variant="adaptive")
    plant_proxy_port = _free_udp_port()
    client_port = _free_udp_port()
    with Daemons(variant="adaptive", overrides=overrides, instance=n, start_fcu=False) as d, \
            FaultProxy(("127.0.0.1", plant_proxy_port), ("127.0.0.1", 4560 + n),
                       up=FaultSpec(drop=0.1, seed=1), down=FaultSpec(drop=0.1, seed=2)) as plant_proxy, \
            FaultProxy(("127.0.0.1", 14540 + n), ("127.0.0.1", client_port),
                       up=FaultSpec(drop=0.1, seed=3), down=FaultSpec(drop=0.1, seed=4)) as gcs_proxy:
        # the fcu sends its plant link to the proxy instead of the plant
        d.fcu_args = ["--set", f"link.plant_port_base={plant_proxy_port - n}"]
        d.start("fcu")
        c = OffboardClient(f"udpin:127.0.0.1:{client_port}")
        try:
            c.wait_vehicle(30)  # synchronous: vehicle time holds at 0 until the flight streams
            s = fly_trajectory(c, reference_from_config(cfg), 20.0)
        finally:
            c.close()
        d.stop()
        plant_log = d.log("plant")
        counters = plant_proxy.counters, gcs_proxy.counters
    stats = json.loads([ln for ln in plant_log.splitlines() if " stats {" in ln][-1].split(" stats ", 1)[1])
    assert s["final_mass_estimate_kg"] == pytest.approx(4.0, rel=0.01)
    assert s["rms_position_error_last10s_m"] < 0.01
    assert stats["stalls"] > 100  # lost datagrams were noticed and re-sent, never a freeze
    assert stats["sim_time_s"] > 20.0
    for c_ in counters:
        for direction in ("up", "down"):
            assert c_[direction]["dropped"] > 0
