"""Synchronous offboard on the real daemons (fcu.offboard.synchronous; docs/protocol.md, fcu/daemon/offboard_sync.py).

A pymavlink client (gcs_tools' OffboardClient) streams time-stamped setpoints on a 20 ms grid of vehicle time, with
the mode change and the arming placed in the stream. What must hold:
- the fcu announces it (GA_OFB_SYNC = 1, a STATUSTEXT at boot) and holds vehicle time at 0 until a client streams;
- the mode change and the arming happen at exactly the vehicle times the client chose;
- a client that goes silent makes the fcu wait (the vehicle clock stands still) only for the bounded wall-clock
  time fcu.offboard.sync_timeout_s, and then PX4's offboard-loss failsafe trips exactly COM_OF_LOSS_T of vehicle
  time after the last setpoint's stamp: a dead client still trips the failsafe;
- a stamp that is not vehicle time (MAVSDK stamps its own uptime) is refused with a reason.
"""
import re
import time

import pytest

from daemons import SEED, Daemons
from fcu.commander import build_param_store
from fcu.commander.params import INT32, decode_param_value
from gcs_tools.flying.flight import vehicle_param
from gcs_tools.flying.flight_watch import FlightWatch
from gcs_tools.flying.offboard_client import OffboardClient, offboard_url
from geoadapt.config import load_config
from pymavlink.dialects.v20 import common as mav

pytestmark = pytest.mark.integration
SYNC = ["fcu.offboard.synchronous=true", "fcu.offboard.sync_timeout_s=1.0"]
P = 20_000  # µs: the client's grid


def log_time(log, pattern):
    m = re.search(pattern, log)
    return float(m.group(1)) if m else None


def hover_at_origin(_s_us):
    return {"position": (0.0, 0.0, 0.0), "velocity": (0.0, 0.0, 0.0), "acceleration": (0.0, 0.0, 0.0),
            "yaw": 0.0, "yaw_rate": 0.0}


@pytest.mark.parametrize("sync,lockstep,expected", [(True, True, 1), (False, True, 0), (True, False, 0)])
def test_ga_ofb_sync_says_whether_synchronous_offboard_is_in_effect(sync, lockstep, expected):
    cfg = load_config(SEED, [f"fcu.offboard.synchronous={str(sync).lower()}", f"fcu.lockstep={str(lockstep).lower()}",
                             f"plant.lockstep={str(lockstep).lower()}"])
    store = build_param_store(cfg)
    pv = store.value_message("GA_OFB_SYNC")
    assert decode_param_value(pv.param_value, INT32) == expected and store.spec("GA_OFB_SYNC").readonly


def test_commands_apply_at_their_stamps_and_a_silent_client_still_trips_the_failsafe():
    d = Daemons(SEED, "adaptive", SYNC, start_fcu=False, start_plant=False)
    c = OffboardClient(offboard_url(d.instance))  # listening before the fcu starts: it hears the boot STATUSTEXT
    watch = FlightWatch(c)  # reassembles chunked STATUSTEXTs; judges the flight once started

    def texts():
        return [t for _, _, t in watch.texts]

    try:
        d.start("plant")
        d.start("fcu")
        end = time.monotonic() + 30
        while c.target_system is None or not any("Synchronous offboard on" in t for t in c.statustext):
            assert time.monotonic() < end, c.statustext
            c.pump(0.05)
        assert vehicle_param(c, "GA_OFB_SYNC", 10.0) == 1
        while "locked to fcu" not in d.log("plant"):
            assert time.monotonic() < end
            c.pump(0.05)
        c.pump(1.0)
        assert c.vehicle_ms == 0  # the plant is up, but vehicle time holds at 0 until a client streams
        assert "lockstep stall at t=0.000 s" in d.log("plant")

        # a stamp 100 s ahead is not vehicle time: refused, says why, engages nothing
        c.send_setpoint(**hover_at_origin(0), time_boot_ms=100_000)
        c.pump(0.3)
        assert any("setpoint refused, stamped 100.0 s ahead" in t for t in texts()), texts()
        assert c.vehicle_ms == 0

        t_mode, t_arm, t_end = 500_000, 520_000, 1_520_000  # OFFBOARD at 0.5 s, armed at 0.52 s, last stamp 1.52 s
        watch.start(1.0)
        custom = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        c.start_sync_stream(hover_at_origin, P, lead_s=0.3, start_us=0, end_us=t_end, commands=[
            (t_mode, mav.MAV_CMD_DO_SET_MODE, custom, 6, 0), (t_arm, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)])
        c.wait_command(mav.MAV_CMD_DO_SET_MODE, t_mode, on_tick=watch.check)
        c.wait_command(mav.MAV_CMD_COMPONENT_ARM_DISARM, t_arm, on_tick=watch.check)
        # ... then the stream ends at t_end (the client is "dead"): the fcu holds vehicle time there for
        # sync_timeout_s of wall time, then runs on, and the offboard-loss failsafe trips COM_OF_LOSS_T later
        while not any("offboard signal lost, holding" in t for t in texts()):
            c.pump(0.01)
            watch.poll()
            assert time.monotonic() < end + 30, texts()
        lapse = next(t for t in texts() if t.startswith("Synchronous offboard: no setpoint"))
        assert "no setpoint after t=1.520 s" in lapse, lapse
        waited = float(re.search(r"for ([0-9.]+) s", lapse).group(1))
        assert waited >= 1.0  # the bound, on the wall clock
        assert watch.failure is not None and "Synchronous offboard" in watch.failure["statustext"]
    finally:
        c.close()
        codes = d.stop()
    fcu = d.log("fcu")
    assert log_time(fcu, r"mode OFFBOARD at t=([0-9.]+) s") == pytest.approx(0.5, abs=1e-9)
    assert log_time(fcu, r"armed at t=([0-9.]+) s") == pytest.approx(0.52, abs=1e-9)
    lost = re.search(r"offboard signal lost at t=([0-9.]+) s: last setpoint at t=([0-9.]+) s", fcu)
    assert lost, fcu[-2000:]
    t_lost, t_last = float(lost.group(1)), float(lost.group(2))
    assert t_last == pytest.approx(1.52, abs=1e-9)  # the last stamp, not when it happened to arrive
    assert t_lost - t_last == pytest.approx(1.0, abs=0.0021)  # COM_OF_LOSS_T on the vehicle clock (+ one tick)
    assert "sync_lapses=1" in fcu and codes == {"plant": 0, "fcu": 0}


class _Mav:
    def __init__(self):
        self.commands = []

    def command_long_send(self, target_system, target_component, command, confirmation, *params):
        self.commands.append((command, confirmation))


def test_a_lost_final_command_is_re_sent_although_the_newest_vehicle_times_are_lost_too():
    """The synchronous client's re-send rule, against an fcu that computes a step only once it has a setpoint
    stamped later (the synchronous rule) and a link that loses the messages showing the vehicle clock's last 40 ms:
    a final command that is never answered is sent 1 + SYNC_RESENDS times, each re-send only once the clock seen
    has passed its time; the stream ends once the re-sends are spent."""
    from types import SimpleNamespace

    from gcs_tools.flying.offboard_client import SYNC_RESENDS, OffboardClient

    c = object.__new__(OffboardClient)  # the stream logic alone: no socket
    mav = _Mav()
    c.conn = SimpleNamespace(mav=mav)
    c.target_system, c._acks, c.stream_late = 1, {}, (0.0, 0.0)
    stamps = []
    c.send_setpoint = lambda time_boot_ms, **_: stamps.append(time_boot_ms * 1000)
    c.vehicle_ms = 0
    end_us, hold = 1_000_000, 176
    c.start_sync_stream(lambda s: {}, 20_000, 0.5, start_us=0, end_us=end_us, commands=[(end_us, hold, 1, 4, 3)])
    for _ in range(2000):
        fcu_us = max(stamps) - 2_000  # the last step the fcu can compute
        c.vehicle_ms = max(0, fcu_us - 40_000) // 1000  # what reaches us
        before = (len(stamps), len(mav.commands))
        c._service_sync()
        if (len(stamps), len(mav.commands)) == before:
            break  # nothing sent: the fcu has nothing more to compute, and we nothing to answer
    assert [m for m in mav.commands if m[0] == hold] == [(hold, k) for k in range(1 + SYNC_RESENDS)]
    assert c._sync.resent == SYNC_RESENDS and max(stamps) > end_us
