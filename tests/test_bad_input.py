"""Bad input on every socket of running daemons: counted and dropped, nothing dies, the hover holds,
NaN never reaches a motor. (A lighter version of the 100 000-datagram fuzz of the faults issue.)"""
import json
import math
import random
import re
import socket
import struct
import threading

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from daemons import SEED, Daemons
from fcu.core.reference import Hover
from gcs_tools.flight import fly_trajectory
from gcs_tools.offboard_client import OffboardClient, offboard_url

pytestmark = pytest.mark.integration


def bad_datagrams(rng, sysid, n):
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    good = [
        mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav),
        mav.command_long_encode(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.set_position_target_local_ned_encode(0, sysid, 1, 1, 0, *([0.0] * 11)).pack(mav),
        mav.hil_actuator_controls_encode(0, [0.5] * 16, 128, 1).pack(mav),
        mav.odometry_encode(0, 1, 1, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [math.nan] * 21, [math.nan] * 21, 0, 6, 100).pack(mav),
    ]
    for i in range(n):
        kind = i % 7
        if kind == 0:
            yield bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))  # garbage
        elif kind == 1:
            g = bytearray(rng.choice(good))
            g[rng.randrange(len(g))] ^= 1 << rng.randrange(8)  # bit flip: bad CRC or worse
            yield bytes(g)
        elif kind == 2:
            g = rng.choice(good)
            yield g[: rng.randrange(1, len(g))]  # truncated
        elif kind == 3:
            yield rng.choice(good) * 40  # oversized / concatenated
        elif kind == 4:  # valid frames carrying NaN / Inf in float fields
            v = rng.choice([math.nan, math.inf, -math.inf, 1e38])
            yield mav.hil_actuator_controls_encode(0, [v] * 16, 128, 1).pack(mav)
        elif kind == 5:  # wrong target ids: another system
            yield mav.command_long_encode((sysid + 7) % 250 + 1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(mav)
        else:  # setpoint with Inf (PX4 reads NaN as "unused", Inf is invalid) and a disarm-looking junk command
            yield mav.set_position_target_local_ned_encode(0, sysid, 1, 1, 0, math.inf, 0, 0, *([0.0] * 8)).pack(mav)


def test_garbage_on_every_socket_is_dropped_and_the_hover_holds():
    with Daemons(variant="adaptive") as d:
        c = OffboardClient(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)
            c.wait_vehicle_time(1.0)
            fcu_plant_port = int(re.search(r"locked to fcu at 127\.0\.0\.1:(\d+)", d.log("plant")).group(1))
            targets = [("127.0.0.1", 4560 + d.instance), ("127.0.0.1", 14580 + d.instance),
                       ("127.0.0.1", 18570 + d.instance), ("127.0.0.1", fcu_plant_port)]
            stop = threading.Event()
            sent = [0]

            def fire():
                rng = random.Random(7)
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                gen = bad_datagrams(rng, 1 + d.instance, 10 ** 9)
                while not stop.is_set() and sent[0] < 20000:
                    data = next(gen)
                    try:
                        s.sendto(data, targets[sent[0] % len(targets)])
                    except OSError:
                        pass
                    sent[0] += 1
                s.close()

            # hover at the start point (free space) in OFFBOARD while the barrage runs
            hover = Hover((0.0, 0.0, 0.0), 0.0)
            t = threading.Thread(target=fire)
            t.start()
            try:
                summary = fly_trajectory(c, hover, 15.0)
            finally:
                stop.set()
                t.join(10)
        finally:
            c.close()
        codes = d.stop()
        fcu_log, plant_log = d.log("fcu"), d.log("plant")
    assert codes == {"plant": 0, "fcu": 0}, fcu_log[-2000:] + plant_log[-2000:]
    assert sent[0] > 5000
    assert summary["max_position_error_m"] < 0.05  # the hovering vehicle stayed within 5 cm throughout
    stats = json.loads([ln for ln in plant_log.splitlines() if " stats {" in ln][-1].split(" stats ", 1)[1])
    # the plant ignores (and counts) every datagram that is not from the fcu it locked to
    assert stats["foreign_packets"] + sum(stats["rejects"].values()) > 4000, stats
    final = [ln for ln in fcu_log.splitlines() if "exiting" in ln][-1]
    assert "bad_crc" in final and "garbage" in final
    assert "dropped malformed input" in fcu_log  # a log line, rate limited
    assert "Traceback" not in fcu_log and "Traceback" not in plant_log
