"""Codec cost per message: plant-link fast path (geoadapt.plant_link) vs the MavCodec slow path.

Run: ``.venv/bin/pytest benchmarks/bench_mavlink.py --benchmark-enable -q``
(the project's pytest config disables benchmarks by default; each benchmark still runs once then,
so this file also works as a smoke test). Compare the medians (µs per call).
"""

from __future__ import annotations

import math

import pytest

from geoadapt import plant_link as pl
from geoadapt.mavlink_codec import MavCodec

NAN = math.nan
KEY = bytes(range(1, 33))
POS, Q, VEL, RATES = (1.5, -2.25, -10.0), (0.99, 0.01, -0.02, 0.1), (0.3, -0.2, 0.05), (0.01, -0.02, 0.3)
C4 = (0.55, 0.61, 0.58, 0.6)
ROUNDS = 20_000  # signed decodes need a fresh frame per call


def odo_fast() -> bytes:
    return pl.encode_odometry(7, 1, 200, 123_456_789, POS, Q, VEL, RATES)


def act_fast() -> bytes:
    return pl.encode_actuators(7, 1, 1, 123_456_789, C4, True, True)


def _codec(signed: bool) -> MavCodec:
    c = MavCodec(1, 1)
    if signed:
        c.enable_signing(KEY, link_id=1)
    return c


# ---------------------------------------------------------------- fast path
@pytest.mark.benchmark(group="encode ODOMETRY")
def test_fast_encode_odometry(benchmark):
    out = benchmark(pl.encode_odometry, 7, 1, 200, 123_456_789, POS, Q, VEL, RATES)
    assert out == odo_fast()


@pytest.mark.benchmark(group="decode ODOMETRY")
def test_fast_decode_odometry(benchmark):
    buf = odo_fast()
    assert benchmark(pl.decode_odometry, buf)[3] == 123_456_789


@pytest.mark.benchmark(group="encode HIL_ACTUATOR_CONTROLS")
def test_fast_encode_actuators(benchmark):
    assert benchmark(pl.encode_actuators, 7, 1, 1, 123_456_789, C4, True, True) == act_fast()


@pytest.mark.benchmark(group="decode HIL_ACTUATOR_CONTROLS")
def test_fast_decode_actuators(benchmark):
    buf = act_fast()
    assert benchmark(pl.decode_actuators, buf)[3] == 123_456_789


# ---------------------------------------------------------------- slow path (MavCodec / pymavlink)
@pytest.mark.benchmark(group="encode ODOMETRY")
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_slow_encode_odometry(benchmark, signed):
    c = _codec(signed)
    cov = [NAN] * 21

    def run():
        return c.encode(c.mav.odometry_encode(123_456_789, 1, 1, *POS, list(Q), *VEL, *RATES, cov, cov, 0, 6, 100))

    assert len(benchmark(run)) == 245 + (13 if signed else 0)


@pytest.mark.benchmark(group="decode ODOMETRY")
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_slow_decode_odometry(benchmark, signed):
    tx, rx = _codec(signed), _codec(False)
    buf = odo_fast()
    if signed:
        # a fresh frame each call (replay protection would refuse a repeated one): pre-encode enough
        rx.enable_signing(KEY, link_id=2)
        cov = [NAN] * 21
        frames = iter([
            tx.encode(tx.mav.odometry_encode(1, 1, 1, *POS, list(Q), *VEL, *RATES, cov, cov, 0, 6, 100))
            for _ in range(ROUNDS + 200)
        ])
        (m,) = benchmark.pedantic(lambda: rx.decode_datagram(next(frames)), rounds=ROUNDS, iterations=1, warmup_rounds=100)
    else:
        (m,) = benchmark(rx.decode_datagram, buf)
    assert m.get_type() == "ODOMETRY" and sum(rx.rejects.values()) == 0


@pytest.mark.benchmark(group="encode HIL_ACTUATOR_CONTROLS")
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_slow_encode_actuators(benchmark, signed):
    c = _codec(signed)
    ctl = list(C4) + [0.0] * 12

    def run():
        return c.encode(c.mav.hil_actuator_controls_encode(123_456_789, ctl, 129, 1))

    assert len(benchmark(run)) == 93 + (13 if signed else 0)


@pytest.mark.benchmark(group="decode HIL_ACTUATOR_CONTROLS")
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_slow_decode_actuators(benchmark, signed):
    tx, rx = _codec(signed), _codec(False)
    if signed:
        rx.enable_signing(KEY, link_id=2)
        ctl = list(C4) + [0.0] * 12
        frames = iter([tx.encode(tx.mav.hil_actuator_controls_encode(1, ctl, 129, 1)) for _ in range(ROUNDS + 200)])
        (m,) = benchmark.pedantic(lambda: rx.decode_datagram(next(frames)), rounds=ROUNDS, iterations=1, warmup_rounds=100)
    else:
        (m,) = benchmark(rx.decode_datagram, act_fast())
    assert m.get_type() == "HIL_ACTUATOR_CONTROLS" and sum(rx.rejects.values()) == 0
