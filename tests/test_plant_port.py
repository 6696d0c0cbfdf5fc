"""The fcu's plant port on real loopback sockets: newest-state selection, duplicates, reordering and restarts."""
import socket

import pytest

from fcu.daemon.plant_port import REORDER_WINDOW_US, PlantPort
from geoadapt.plant_link import encode_odometry

X, Q, V, W = (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


@pytest.fixture
def link(request):
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    port = PlantPort("127.0.0.1", plant.getsockname()[1], sysid=1, lockstep=request.param)
    port.send_heartbeat()  # the port sends from its own address: learn it like the plant does
    _, fcu_addr = plant.recvfrom(4096)

    def feed(*stamps):
        for k, t in enumerate(stamps):
            plant.sendto(encode_odometry(k & 0xFF, 1, 200, t, X, Q, V, W), fcu_addr)
        import time

        time.sleep(0.05)
        return port.poll()

    yield port, feed
    port.close()
    plant.close()


@pytest.mark.parametrize("link", [False], indirect=True)
def test_free_running_drops_overtaken_states_but_sees_restarts(link):
    port, feed = link
    t0 = 1_000_000
    assert feed(t0).t_usec == t0
    assert feed(t0 + 4_000, t0 + 2_000).t_usec == t0 + 4_000  # t0 + 2 ms came late: stale
    assert port.reordered == 1 and port.restarts == 0
    assert feed(t0 + 3_000) is None and port.reordered == 2  # alone, still older than what the loop already has
    assert feed(t0 + 6_000).t_usec == t0 + 6_000
    far = t0 + 6_000 - REORDER_WINDOW_US - 1
    assert feed(far).t_usec == far  # further back than any jitter: a new plant, taken as the newest state
    assert port.restarts == 1 and port.reordered == 2


@pytest.mark.parametrize("link", [True], indirect=True)
def test_lockstep_takes_any_step_back_as_a_restart(link):
    port, feed = link
    assert feed(100_000).t_usec == 100_000
    assert feed(2_000).t_usec == 2_000  # a plant restarted 98 ms into its run: one state in flight, no reordering
    assert port.restarts == 1 and port.reordered == 0
    assert feed(2_000) is None and port.duplicates == 1
