"""The plant daemon's lockstep loop against the long way, bit for bit (issue 14: the hot path's shortcuts change
nothing on the wire or in telemetry).

The real PlantServer runs in this process on a real UDP socket, with real Zenoh telemetry (a client of a router
opened here, as the fcu's router would be); a fake fcu on a thread answers every state. The long way is a plain
``plant.core.Plant`` stepped with the same commands, each state framed by pymavlink (not geoadapt's fast
encoder) and each telemetry sample by the generic CDR encoder (``MsgType.encode``). Every ODOMETRY frame and every
plant/truth, plant/inertia and plant/wind payload must be identical; plant/sim is checked field by field (its
real-time factor is a wall-clock figure). Noise is on (so the once-per-step draw order matters), the launch clamp
holds for the first steps, a payload event fires mid-run, and the fake fcu mixes heartbeats, stale answers, a
garbage datagram and a foreign sender in before its answers, so the counters are exact too.

Frames: NED/FRD, SI, quaternions w-x-y-z (body FRD -> NED).
"""
from __future__ import annotations

import contextlib
import math
import socket
import struct
import threading
import time

import pytest

from daemons import SEED, free_instance
from geoadapt import plant_link as pl
from geoadapt.config import load_config
from geoadapt.mavlink_codec import MavCodec, mavlink2
from geoadapt.telemetry.types import TOPIC_TYPES
from geoadapt.udp import UdpEndpoint
from plant.core.plant import Plant
from plant.daemon.peer import motor_commands
from plant.daemon.server import PlantServer
from plant.daemon.telemetry import SLOW_PERIOD_US, make_telemetry

LO = "127.0.0.1"
N_STEPS = 400
PERIOD_US = 2000
NAN = math.nan
ZERO3 = (0.0, 0.0, 0.0)
HOVER_U = math.sqrt(4.0 * 9.81 / 80.0)  # seed quad: 20 N u^2 per rotor, 4 kg


def command_for(k: int) -> tuple[tuple, bool]:
    """The fake fcu's answer to state k: disarmed for 10 steps (the clamp holds), then a wobbling hover."""
    if k < 10:
        return (0.0, 0.0, 0.0, 0.0), False
    s = math.sin(0.05 * k)
    c = (HOVER_U * (1.0 + 0.02 * s), HOVER_U * (1.0 - 0.02 * s), HOVER_U * (1.0 + 0.01 * s), HOVER_U * (1.0 - 0.01 * s))
    return struct.unpack("<4f", struct.pack("<4f", *c)), True  # float32, as on the wire


class FakeFcu(threading.Thread):
    """Answers each ODOMETRY with command_for(k); before some answers, a PX4 HEARTBEAT, a stale answer (the
    previous state's stamp), garbage, or a datagram from a foreign socket. Records every frame received."""

    def __init__(self, plant_addr: tuple):
        super().__init__(daemon=True)
        self.plant_addr = plant_addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LO, 0))
        self.sock.settimeout(0.2)
        self.addr = self.sock.getsockname()
        self.foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tx = MavCodec(1, 1)
        self.frames: list[bytes] = []
        self.stop = threading.Event()
        self.sent = {"heartbeats": 0, "stale": 0, "garbage": 0, "foreign": 0, "answers": 0}
        self.error: BaseException | None = None

    def _send(self, data: bytes) -> None:
        self.sock.sendto(data, self.plant_addr)

    def run(self) -> None:
        try:
            seq = 0
            while not self.stop.is_set():
                try:
                    data = self.sock.recv(65535)
                except socket.timeout:
                    continue
                self.frames.append(data)
                got = pl.decode_odometry(data)
                if got is None:
                    continue
                t = got[3]
                k = t // PERIOD_US
                if k % 37 == 5:
                    self._send(self.tx.encode(self.tx.mav.heartbeat_encode(
                        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE)))
                    self.sent["heartbeats"] += 1
                if k % 23 == 7 and k > 0:
                    c, armed = command_for(k - 1)
                    self._send(pl.encode_actuators(seq, 1, 1, t - PERIOD_US, c, armed, True))
                    self.sent["stale"] += 1
                if k == 101:
                    self._send(b"\x00garbage\xff" * 3)
                    self.sent["garbage"] += 1
                if k == 150:
                    self.foreign.sendto(pl.encode_actuators(0, 1, 1, t, (1.0,) * 4, True, True), self.plant_addr)
                    self.sent["foreign"] += 1
                c, armed = command_for(k)
                seq = (seq + 1) & 0xFF
                self._send(pl.encode_actuators(seq, 1, 1, t, c, armed, True))
                self.sent["answers"] += 1
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e

    def close(self) -> None:
        self.stop.set()
        self.join(2.0)
        self.sock.close()
        self.foreign.close()


def pymavlink_odometry(seq: int, sysid: int, t_usec: int, s) -> bytes:
    c = MavCodec(sysid, 200)
    c.mav.seq = seq
    return c.encode(c.mav.odometry_encode(
        t_usec, 1, 1, *s.position, list(s.attitude), *s.velocity, *s.body_rates, [NAN] * 21, [NAN] * 21, 0, 6, 100))


@contextlib.contextmanager
def flight(spin_s: float, topics: tuple | None = ("truth", "inertia", "wind", "sim"), n_steps: int = N_STEPS):
    """One in-process lockstep run of ``n_steps`` steps with a subscriber of plant/<topic> for each of ``topics``
    (None: no subscriber at all). Yields (cfg, instance, fake fcu, telemetry samples, stats)."""
    import zenoh

    from geoadapt.telemetry.publisher import TelemetrySubscriber
    from geoadapt.telemetry.session import daemon_config

    instance = free_instance()
    ep = UdpEndpoint(LO, 0, track_peers=False, rcvbuf=1 << 20)
    fcu = FakeFcu(ep.local_addr)
    cfg = load_config(SEED, [
        f'plant.fcu_address="{fcu.addr[0]}:{fcu.addr[1]}"', "plant.lockstep_timeout_s=5.0",
        "plant.noise.enabled=true", "plant.noise.seed=7", "plant.noise.position_std=0.01",
        "plant.noise.velocity_std=0.02", "plant.noise.attitude_std=0.003", "plant.noise.rate_std=0.01",
        "plant.wind.force=[0.5, -0.25, 0.125]",
        "plant.payload_events=[{t_s = 0.3, mass_scale = 1.25, inertia_scale = 1.5}]",
        f"plant.spin_s={spin_s}", "plant.spin=on",  # spin even on a 2-core machine
    ], variant="adaptive")
    zbase = cfg["link.zenoh_port_base"]
    router = zenoh.open(daemon_config(instance, "fcu", zbase))  # stands in for the fcu's router
    subs: list = []
    telemetry = None
    try:
        for t in topics or ():
            subs.append(TelemetrySubscriber(router, f"geoadapt/{instance}/plant/{t}"))
        telemetry = make_telemetry(True, instance, LO, zbase)
        deadline = time.monotonic() + 20.0
        # open, and the subscribers matched (zenoh's matching status reaches the plant's client session)
        while time.monotonic() < deadline and not (
                telemetry.ready and all(telemetry._pub.wants(t) for t in topics or ())):
            time.sleep(0.02)
        assert telemetry.ready, "the plant's telemetry session did not open"
        plant = Plant.from_config(cfg)
        plant.clamped = True  # as plant/daemon/main.py
        server = PlantServer(cfg, instance, ep, plant, fcu_addr=fcu.addr, telemetry=telemetry, log=lambda s: None)
        fcu.start()
        server.run(lambda: server.steps >= n_steps)
        telemetry.close()  # flushes every queued sample
        telemetry = None
        samples: list = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            for sub in subs:
                samples += sub.drain()
            if topics is None or "truth" not in topics or sum(k.endswith("/truth") for k, _, _ in samples) >= n_steps:
                break
            time.sleep(0.02)
        time.sleep(0.2)
        for sub in subs:
            samples += sub.drain()
        fcu.close()
        assert fcu.error is None, fcu.error
        yield cfg, instance, fcu, samples, server.stats()
    finally:
        fcu.close()
        if telemetry is not None:
            telemetry.close()
        for sub in subs:
            sub.close()
        router.close()
        ep.close()


@pytest.fixture(scope="module", params=[0.0003, 0.0], ids=["spin", "select"])
def run(request):
    """The full run, answered in the spin (a poll takes the answer) and through a select() wake-up."""
    with flight(request.param) as got:
        yield got


def long_way(cfg):
    """The plant stepped by hand with the fake fcu's commands: per step k, (measured state k, truth after it)."""
    plant = Plant.from_config(cfg)
    plant.clamped = True
    out = []
    for k in range(N_STEPS):
        measured = plant.measured_state()
        controls, armed = command_for(k)
        if armed and plant.clamped:
            plant.release()
        plant.step(motor_commands(controls, armed), PERIOD_US * 1e-6)
        out.append((measured, plant.state, plant.mass, plant.inertia, plant.wind_force))
    return out


def test_every_state_on_the_wire_is_the_long_ways_frame(run):
    cfg, instance, fcu, _, stats = run
    ref = long_way(cfg)
    odometry = [f for f in fcu.frames if f[7:10] == b"\x4b\x01\x00"]
    heartbeats = [f for f in fcu.frames if f[7:10] == b"\x00\x00\x00"]
    assert len(odometry) + len(heartbeats) == len(fcu.frames)  # nothing else goes to the fcu
    assert len(heartbeats) >= 1  # the first housekeeping sends one, then 1 Hz wall
    # one sequence counter for both messages, +1 per frame, from 0
    assert [f[4] for f in fcu.frames] == [i & 0xFF for i in range(len(fcu.frames))]
    # state k for k = 0 .. N_STEPS - 1, each exactly once (the loop stops before sending the next one)
    assert len(odometry) == N_STEPS
    for k, frame in enumerate(odometry):
        assert frame == pymavlink_odometry(frame[4], 1 + instance, k * PERIOD_US, ref[k][0]), f"state {k}"
    assert stats["steps"] == N_STEPS and stats["states_sent"] == N_STEPS and stats["stalls"] == 0


def test_counters_are_exact(run):
    _, _, fcu, _, stats = run
    sent = fcu.sent
    assert stats["heartbeats_rx"] == sent["heartbeats"] > 0
    assert stats["stale_commands"] == sent["stale"] > 0
    assert stats["commands"] == N_STEPS + sent["stale"] and sent["answers"] == N_STEPS
    assert stats["foreign_packets"] == sent["foreign"] == 1
    assert stats["rejects"] == {"garbage": sent["garbage"]} and sent["garbage"] == 1
    assert stats["released_at_s"] == 0.02 and not stats["clamped"]  # the first armed command answered state 10
    assert stats["internal_errors"] == 0 and stats["encode_errors"] == 0 and stats["telemetry_errors"] == 0


def test_every_telemetry_sample_is_the_long_ways_payload(run):
    _, instance, _, samples, stats = run
    cfg = run[0]
    ref = long_way(cfg)
    by_topic: dict[str, list] = {}
    for key, payload, _ in samples:
        by_topic.setdefault(key.split(f"geoadapt/{instance}/plant/", 1)[1], []).append(payload)
    truth = TOPIC_TYPES["plant/truth"]
    expected = [truth.encode(t, t, 1, s.position, s.attitude, 1, s.velocity, s.body_rates, ZERO3, ZERO3, ZERO3, 0, 0)
                for t, s in (((k + 1) * PERIOD_US, ref[k][1]) for k in range(N_STEPS))]
    assert by_topic["truth"] == expected
    # slow topics: at the first step, every SLOW_PERIOD_US of simulated time and at once on a payload event
    slow_t, next_slow, last = [], 0, None
    for k in range(N_STEPS):
        t, (_, _, m, J, _) = (k + 1) * PERIOD_US, ref[k]
        if (m, J) != last or t >= next_slow:
            slow_t.append(t)
            next_slow, last = t + SLOW_PERIOD_US, (m, J)
    assert len(slow_t) >= 5  # 0.8 s of simulated time: 8 periods, one moved by the event
    inertia = [TOPIC_TYPES["plant/inertia"].encode(t, ref[t // PERIOD_US - 1][2], (
        J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2])) for t in slow_t for J in (ref[t // PERIOD_US - 1][3],)]
    assert by_topic["inertia"] == inertia
    assert {TOPIC_TYPES["plant/inertia"].decode(p)["mass"] for p in inertia} == {4.0, 5.0}  # the event fired
    assert by_topic["wind"] == [TOPIC_TYPES["plant/wind"].encode(t, (0.5, -0.25, 0.125)) for t in slow_t]
    sims = [TOPIC_TYPES["plant/sim"].decode(p) for p in by_topic["sim"]]
    assert [(s["timestamp"], s["steps"], s["lockstep_stalls"], s["telemetry_dropped"]) for s in sims] == [
        (t, t // PERIOD_US, 0, 0) for t in slow_t]
    assert all(s["real_time_factor"] >= 0.0 and math.isfinite(s["real_time_factor"]) for s in sims)
    assert stats["telemetry_dropped"] == 0 and stats["telemetry_published"] == len(samples)



F32_EDGES = (0.0, -0.0, 1e-45, -1.5, 3.4028234e38, 1e-300, NAN, math.inf, -math.inf)


@pytest.mark.parametrize("value", [*F32_EDGES, 3.5e38, 1e300])
def test_truth_encoder_is_the_generic_encoder_byte_for_byte(value):
    """The precompiled plant/truth packer against MsgType.encode: the same bytes for ordinary, extreme and
    non-finite values (NaN, inf pack as float32 NaN, inf in both), the same exception beyond float32's range."""
    import random

    from plant.core.rigid_body import RigidBodyState
    from plant.daemon.telemetry import truth_encoder

    mt = TOPIC_TYPES["plant/truth"]
    fast = truth_encoder(mt)
    assert fast.__name__ == "encode"  # the shortcut, not the fallback: the .msg layout is the expected one
    rng = random.Random(14)
    for i in range(200):
        vals = [rng.uniform(-1e3, 1e3) for _ in range(13)]
        vals[i % 13] = value
        s = RigidBodyState(tuple(vals[0:3]), tuple(vals[3:6]), tuple(vals[6:10]), tuple(vals[10:13]))
        t = rng.randrange(2**64) if i % 2 else i * PERIOD_US
        try:
            want = mt.encoder(t, t, 1, s.position, s.attitude, 1, s.velocity, s.body_rates, ZERO3, ZERO3, ZERO3, 0, 0)
        except Exception as e:  # noqa: BLE001 - the shortcut must fail the same way
            with pytest.raises(type(e)):
                fast(t, s)
            continue
        assert fast(t, s) == want
        assert mt.decode(want)["timestamp_sample"] == t


def test_truth_encoder_falls_back_to_the_generic_encoder_for_another_layout():
    from plant.daemon.telemetry import truth_encoder

    other = TOPIC_TYPES["plant/wind"]  # not VehicleOdometry's layout
    assert truth_encoder(other).__name__ == "encode_generic"


def test_only_what_a_subscriber_matches_is_published():
    """No subscriber: nothing is encoded or queued (zenoh would drop it at the publisher); a subscriber of
    plant/sim alone gets every sim sample, at the instants of a full run, with the drop count of a full run."""
    with flight(0.0, topics=None, n_steps=120) as (_, _, _, samples, stats):
        assert samples == [] and stats["telemetry_published"] == 0 and stats["steps"] == 120
    with flight(0.0, topics=("sim",), n_steps=250) as (cfg, instance, _, samples, stats):
        keys = {k for k, _, _ in samples}
        assert keys == {f"geoadapt/{instance}/plant/sim"}
        sims = [TOPIC_TYPES["plant/sim"].decode(p) for _, p, _ in samples]
        ref = long_way(cfg)
        want, next_slow, last = [], 0, None
        for k in range(250):
            t, m, J = (k + 1) * PERIOD_US, ref[k][2], ref[k][3]
            if (m, J) != last or t >= next_slow:
                want.append(t)
                next_slow, last = t + SLOW_PERIOD_US, (m, J)
        assert [s["timestamp"] for s in sims] == want and len(want) >= 3
        assert [s["steps"] for s in sims] == [t // PERIOD_US for t in want]
        assert all(s["telemetry_dropped"] == 0 for s in sims) and stats["telemetry_published"] == len(sims)
