"""UdpEndpoint on loopback: binding, fan-out, peer learning, draining, dead peers, waiting.

Every endpoint binds port 0 (a free port) and is closed by the fixture even when a test fails.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest

from geoadapt import plant_link as pl
from geoadapt.mavlink_codec import MavCodec
from geoadapt.udp import PortInUseError, UdpEndpoint

LO = "127.0.0.1"


@pytest.fixture
def make():
    made: list = []

    def _make(*args, **kw):
        kind = kw.pop("_raw", False)
        if kind:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((LO, 0))
            s.settimeout(2.0)
            made.append(s)
            return s
        ep = UdpEndpoint(*args, **kw)
        made.append(ep)
        return ep

    yield _make
    for x in made:
        x.close()


def dead_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LO, 0))
    port = s.getsockname()[1]
    s.close()
    return port


def drain(ep: UdpEndpoint, want: int, timeout_s: float = 2.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        if ep.wait_readable(0.05):
            got += ep.recv_all()
    return got


def test_port_in_use_fails_loudly(make):
    a = make(LO, 0)
    port = a.local_addr[1]
    assert a.sock.getsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR) == 0
    with pytest.raises(PortInUseError, match=f"{LO}:{port}") as ei:
        UdpEndpoint(LO, port)
    assert isinstance(ei.value, OSError)


def test_send_reaches_every_remote_and_recv_all_drains(make):
    r1, r2 = make(LO, 0), make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, r1.local_addr[1]), ("localhost", r2.local_addr[1])])
    for i in range(20):
        assert tx.send(b"d%02d" % i) == 2
    assert tx.tx_datagrams == 40
    for r in (r1, r2):
        got = drain(r, 20)
        assert [d for d, _ in got] == [b"d%02d" % i for i in range(20)]
        assert all(addr == tx.local_addr for _, addr in got)
        assert r.recv_all() == []  # drained, and no blocking
        assert r.rx_datagrams == 20


def test_recv_all_respects_max_n(make):
    rx = make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, rx.local_addr[1])])
    for i in range(10):
        tx.send(bytes([i]))
    assert rx.wait_readable(2.0)
    time.sleep(0.05)  # let all ten land
    first = rx.recv_all(max_n=4)
    rest = rx.recv_all()
    assert len(first) == 4 and [d for d, _ in first + rest] == [bytes([i]) for i in range(10)]


def test_replies_go_to_learned_peers_bounded_to_most_recent(make):
    server = make(LO, 0, max_peers=8)
    clients = [make(_raw=True) for _ in range(10)]
    for c in clients:
        c.sendto(b"hello", server.local_addr)
        time.sleep(0.002)  # keep arrival order = creation order
    assert len(drain(server, 10)) == 10
    assert server.peers == [c.getsockname() for c in clients[2:]]  # oldest two forgotten
    assert server.send(b"reply") == 8
    for c in clients[2:]:
        assert c.recvfrom(100) == (b"reply", server.local_addr)
    for c in clients[:2]:
        c.settimeout(0.05)
        with pytest.raises(socket.timeout):
            c.recvfrom(100)
    # hearing from an old peer again makes it most recent; a peer that is also a remote gets one copy
    clients[0].sendto(b"again", server.local_addr)
    drain(server, 1)
    assert server.peers[-1] == clients[0].getsockname() and len(server.peers) == 8
    server.remotes.append(clients[0].getsockname())
    assert server.send(b"once") == 8
    clients[0].settimeout(2.0)
    assert clients[0].recvfrom(100)[0] == b"once"
    clients[0].settimeout(0.05)
    with pytest.raises(socket.timeout):
        clients[0].recvfrom(100)


def test_track_peers_off(make):
    server = make(LO, 0, track_peers=False)
    c = make(_raw=True)
    c.sendto(b"x", server.local_addr)
    assert len(drain(server, 1)) == 1 and server.peers == []
    assert server.send(b"y") == 0


def test_send_to_dead_port_never_raises(make):
    live = make(LO, 0)
    for report in (False, True):
        tx = make(LO, 0, remotes=[(LO, dead_port()), (LO, live.local_addr[1])], report_icmp=report)
        for i in range(5):
            tx.send(b"p%d" % i)
            time.sleep(0.01)  # let the ICMP error come back between sends
        # a pending error from the dead remote must not cost the live one its datagram
        assert [d for d, _ in drain(live, 5)] == [b"p%d" % i for i in range(5)]
        assert tx.recv_all() == []
        assert not tx.wait_readable(0.05)  # an error alone is not "readable"
        if report:
            assert tx.errors["refused"] >= 4 and "refused" in tx.last_error
        else:
            assert tx.errors["refused"] == 0  # Linux is silent without IP_RECVERR
        assert tx.send_to(b"direct", (LO, dead_port())) is True


def test_refusal_reported_on_receive_is_swallowed(make):
    # a connected socket gets ICMP errors back even without IP_RECVERR: exercise the receive path
    ep = make(LO, 0)
    ep.sock.connect((LO, dead_port()))
    ep.sock.send(b"x")
    time.sleep(0.02)
    assert ep.recv_all() == []
    ep.sock.send(b"x")
    time.sleep(0.02)
    assert ep.wait_readable(0.02, spin_s=0.01) is False
    assert ep.errors["refused"] == 2


def test_wait_readable_timeout_and_spin(make):
    rx = make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, rx.local_addr[1])])
    t0 = time.monotonic()
    assert rx.wait_readable(0.05) is False
    assert time.monotonic() - t0 >= 0.045
    assert rx.wait_readable(0.0) is False and rx.wait_readable(0.02, spin_s=0.01) is False
    tx.send(b"now")
    assert rx.wait_readable(1.0, spin_s=0.5) is True
    assert rx.recv_all()[0][0] == b"now"
    # data arriving during the spin phase / during the select phase
    for spin in (0.5, 0.0):
        th = threading.Timer(0.02, tx.send, args=(b"later",))
        th.start()
        try:
            assert rx.wait_readable(2.0, spin_s=spin) is True
        finally:
            th.join()
        assert rx.recv_all()[0][0] == b"later"


def test_recv_one_takes_one_datagram_at_a_time_in_order(make):
    rx = make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, rx.local_addr[1])])
    assert rx.recv_one() is None and rx.rx_datagrams == 0
    for i in range(3):
        tx.send(b"d%d" % i)
    assert rx.readable(1.0) is True
    got = [rx.recv_one() for _ in range(4)]
    assert [g[0] for g in got[:3]] == [b"d0", b"d1", b"d2"] and got[3] is None
    assert all(g[1] == tx.local_addr for g in got[:3]) and rx.rx_datagrams == 3
    assert rx.peers == [tx.local_addr]  # learned like recv_all's


def test_readable_times_out_wakes_on_data_and_refuses_a_closed_endpoint(make):
    rx = make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, rx.local_addr[1])])
    t0 = time.monotonic()
    assert rx.readable(0.05) is False and time.monotonic() - t0 >= 0.045
    assert rx.readable(0.0) is False
    th = threading.Timer(0.02, tx.send, args=(b"later",))
    th.start()
    try:
        assert rx.readable(2.0) is True
    finally:
        th.join()
    assert rx.recv_one()[0] == b"later"
    rx.close()
    with pytest.raises(ValueError):
        rx.readable(0.0)


def test_recv_one_swallows_a_refusal_like_recv_all(make):
    ep = make(LO, 0)
    ep.sock.connect((LO, dead_port()))
    ep.sock.send(b"x")
    time.sleep(0.02)
    assert ep.readable(0.0) is True  # the pending error makes the socket readable ...
    assert ep.recv_one() is None and ep.errors["refused"] == 1  # ... and the receive counts it


def test_large_datagram_not_truncated_and_codec_counts_oversized(make):
    rx = make(LO, 0)
    tx = make(LO, 0, remotes=[(LO, rx.local_addr[1])])
    big = bytes(range(256)) * 234  # 59 904 B
    tx.send(big)
    ((data, _),) = drain(rx, 1)
    assert data == big
    codec = MavCodec(1, 1)
    assert codec.decode_datagram(data) == [] and codec.rejects == {"oversized": 1}


def test_context_manager_closes():
    with UdpEndpoint(LO, 0) as ep:
        port = ep.local_addr[1]
        assert not ep.closed
    assert ep.closed
    with UdpEndpoint(LO, port):  # the port is free again
        pass


def test_lockstep_exchange_over_loopback(make):
    """plant sends ODOMETRY for t, fcu answers HIL_ACTUATOR_CONTROLS stamped t: 200 steps, none lost."""
    plant = make(LO, 0)
    fcu = make(LO, 0, remotes=[(LO, plant.local_addr[1])])
    plant.remotes.append(fcu.local_addr)
    slow = MavCodec(1, 1)
    for k in range(200):
        t = k * 2000
        plant.send(pl.encode_odometry(k, 1, 200, t, (0.0, 0.0, -k * 1e-3), (1.0, 0.0, 0.0, 0.0), (0, 0, -0.5), (0, 0, 0)))
        assert fcu.wait_readable(2.0)
        ((buf, _),) = fcu.recv_all()
        odo = pl.decode_odometry(buf)
        assert odo is not None and odo[3] == t
        fcu.send(pl.encode_actuators(k, 1, 1, odo[3], (0.6, 0.6, 0.6, 0.6), True, True))
        assert plant.wait_readable(2.0, spin_s=0.001)
        ((buf, _),) = plant.recv_all()
        reply = pl.decode_actuators(buf)
        assert reply is not None and reply[3] == t and reply[5] and reply[6]
        assert slow.decode_datagram(buf)[0].time_usec == t
    assert fcu.errors == {} and plant.errors == {}
