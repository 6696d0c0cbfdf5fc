"""PX4's offboard-loss failsafe and arming checks on the real daemons, timed on the vehicle clock.

A pymavlink client (gcs_tools' OffboardClient, PX4 protocol only) streams position setpoints in OFFBOARD,
then stops. PX4's rule (https://docs.px4.io/main/en/flight_modes/offboard; COM_OF_LOSS_T, COM_OBL_RC_ACT in
PX4 src/modules/commander/commander_params.c; docs/protocol.md "Offboard loss"): no valid setpoint for
COM_OF_LOSS_T → Hold at once, then after COM_FAIL_ACT_T in Hold the COM_OBL_RC_ACT action (here 4, Land). Measured on the vehicle clock:
the mode timeline from the fcu's Zenoh topic fcu/status (one sample per control tick, stamped with vehicle
time), the last setpoint's arrival from the fcu's log line "offboard signal lost at t=…: last setpoint
at t=…", cross-checked against the vehicle time the client saw when it sent that setpoint. The plant
runs at twice real time (speed_factor 2); vehicle-clock timing does not depend on it, but the client's stream
(PX4 style, on its own wall clock) does: as fast as the daemons go, a 0.15 s stall of a starved client on a loaded
machine was 0.6 s of vehicle time, COM_OF_LOSS_T, and the vehicle left OFFBOARD while it was meant to fly.

And arming is refused with a reason (STATUSTEXT, reassembled from its MAVLink 2 chunks) when the fcu has
no vehicle state (started without a plant).
"""
import os

import pytest

from daemons import ROOT, Daemons
from fcu.commander.params import INT32, decode_param_value, encode_param_value
from gcs_tools.flying.offboard_client import CommandError, OffboardClient, offboard_url
from geoadapt.telemetry.publisher import TelemetrySubscriber
from geoadapt.telemetry.session import open_session, tool_config
from geoadapt.telemetry.types import TOPIC_TYPES

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
TICK = 0.002  # s: one control step (plant.rate_hz = 500 in lockstep)
OFFBOARD, HOLD, LAND = 14, 4, 18  # PX4 nav_state values in fcu/status
OFFBOARD_LOST, ACTION_PENDING = 1, 4  # fcu/status failsafe_flags bits


class Client(OffboardClient):
    """OffboardClient that also remembers the vehicle time of each setpoint it sends, reassembles chunked
    STATUSTEXTs (MAVLink 2 id/chunk_seq) and keeps the last HEARTBEAT's system_status."""

    def __init__(self, url):
        super().__init__(url)
        self.sent_at = []  # vehicle time (s) the client had seen when it sent each setpoint
        self.texts = []  # whole STATUSTEXTs
        self.system_status = None
        self._chunks = {}

    def send_setpoint(self, **kw):
        self.sent_at.append(self.vehicle_time_s)
        super().send_setpoint(**kw)

    def _handle(self, m):
        t = m.get_type()
        if t == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else m.text
            text = text.split("\x00", 1)[0]
            if m.id == 0:
                self.texts.append(text)
            else:
                self._chunks.setdefault(m.id, {})[m.chunk_seq] = text
                if len(text) < 50:  # the last chunk
                    parts = self._chunks.pop(m.id)
                    self.texts.append("".join(parts[i] for i in sorted(parts)))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.system_status = m.system_status
        super()._handle(m)


def _timeline(samples):
    """[(t s, nav_state, failsafe, flags, armed)] from fcu/status samples, in vehicle-time order."""
    dec = TOPIC_TYPES["fcu/status"].decode
    out = []
    for _key, payload, _rx in samples:
        m = dec(payload)
        out.append((m["timestamp"] * 1e-6, m["nav_state"], m["failsafe"], m["failsafe_flags"], m["armed"]))
    out.sort()
    return out


def _first(timeline, pred, after=-1.0):
    for row in timeline:
        if row[0] > after and pred(row):
            return row
    raise AssertionError("no such status sample")


def test_setpoints_stop_in_offboard_hold_then_land_on_the_vehicle_clock():
    loss_t, act_t = 0.6, 3.0  # non-default COM_OF_LOSS_T and COM_FAIL_ACT_T: the parameters are what counts
    with Daemons(config=DEFAULT, overrides=["plant.speed_factor=2"]) as d:
        session = open_session(tool_config(d.instance), timeout=20)
        assert session is not None
        try:
            sub = TelemetrySubscriber(session, f"geoadapt/{d.instance}/fcu/status")
            c = Client(offboard_url(d.instance))
            try:
                c.wait_vehicle(20)
                c.wait_vehicle_time(0.5)
                assert c.set_param("COM_OF_LOSS_T", loss_t) == pytest.approx(loss_t)
                assert c.set_param("COM_FAIL_ACT_T", act_t) == pytest.approx(act_t)
                wire = c.set_param("COM_OBL_RC_ACT", encode_param_value(4, INT32), param_type=INT32)
                assert decode_param_value(wire, INT32) == 4  # PX4 INT32 parameters travel bytewise
                c.start_stream(lambda t: {"position": (0.0, 0.0, -1.5), "yaw": 0.0}, rate_hz=20.0)
                c.wait_vehicle_time(c.vehicle_time_s + 0.5)  # stream first, as PX4 wants
                c.set_mode("OFFBOARD")
                c.arm()
                c.fly_for(4.0)
                assert c.mode == "OFFBOARD" and c.position[2] < -1.0
                c.stop_stream()  # the setpoints stop; nothing else is sent
                last_sent = c.sent_at[-1]
                c.wait_mode("AUTO.LOITER", 10.0)
                c.pump(0.2)
                assert c.system_status == 5  # MAV_STATE_CRITICAL: armed in failsafe
                c.wait_mode("AUTO.LAND", 20.0)
                end = c.vehicle_time_s + 30.0
                while c.armed and c.vehicle_time_s < end:  # touch-down, then COM_DISARM_LAND
                    c.pump(0.05)
                assert not c.armed
                c.pump(0.3)
            finally:
                c.close()
            tl = _timeline(sub.drain())
            sub.close()
        finally:
            session.close()
        d.stop()
        log = d.log("fcu")
    assert tl, "no fcu/status samples"
    assert max(b[0] - a[0] for a, b in zip(tl, tl[1:])) <= TICK + 1e-9  # a sample every tick: nothing missed

    last_offboard = max(row[0] for row in tl if row[1] == OFFBOARD and row[4])
    hold = _first(tl, lambda r: r[1] == HOLD, after=last_offboard)
    land = _first(tl, lambda r: r[1] == LAND, after=hold[0])
    assert hold[0] == pytest.approx(last_offboard + TICK, abs=1e-6)  # Hold follows OFFBOARD directly
    assert hold[2] and hold[3] == OFFBOARD_LOST | ACTION_PENDING and hold[4]  # failsafe, armed

    line = log.split("offboard signal lost at t=")[1].split("\n")[0]
    t_lost, t_sp = float(line.split(" s")[0]), float(line.split("last setpoint at t=")[1].split(" s")[0])
    assert t_lost == pytest.approx(hold[0], abs=1e-6)  # the log and fcu/status agree on the tick
    print(f"last setpoint sent at vehicle t={last_sent:.3f} s, arrived t={t_sp:.3f} s; Hold at t={hold[0]:.3f} s "
          f"(+{hold[0] - t_sp:.3f} s); Land at t={land[0]:.3f} s (+{land[0] - hold[0]:.3f} s in Hold)")
    # The last setpoint reached the fcu after the client sent it, and within a few ms of vehicle time.
    assert last_sent - 1e-6 <= t_sp <= last_sent + 0.1
    # Hold within COM_OF_LOSS_T + one tick of the last setpoint's arrival, not before COM_OF_LOSS_T.
    assert loss_t - 1e-6 <= hold[0] - t_sp <= loss_t + TICK + 1e-6
    # COM_OBL_RC_ACT (Land) COM_FAIL_ACT_T after entering Hold, to the tick.
    assert act_t - 1e-6 <= land[0] - hold[0] <= act_t + TICK + 1e-6
    assert land[3] == OFFBOARD_LOST and land[2]  # the action ran: nothing pending any more
    disarmed = _first(tl, lambda r: not r[4], after=land[0])
    assert not disarmed[2]  # disarming clears the failsafe
    assert "Failsafe: offboard signal lost, holding" in c.texts
    assert "Failsafe: offboard signal lost, landing" in c.texts
    assert "Disarmed by landing" in c.texts


def test_arming_refused_with_a_reason_without_vehicle_state():
    """No plant: heartbeats flow (wall clock) but there is no state feed, so PX4's checks refuse arming."""
    with Daemons(config=DEFAULT, start_plant=False, fcu_args=["--no-telemetry"]) as d:
        c = Client(offboard_url(d.instance))
        try:
            c.wait_vehicle(20)
            c.pump(0.3)
            assert c.system_status == 0  # MAV_STATE_UNINIT: never had a state
            with pytest.raises(CommandError) as err:
                c.arm()
            assert err.value.result == 1  # MAV_RESULT_TEMPORARILY_REJECTED, as PX4 answers a failed check
            c.pump(0.3)
            assert "Arming denied: no vehicle state (position estimate)" in c.texts
            assert not c.armed
            c.set_mode("OFFBOARD")  # mode changes are always allowed while disarmed ...
            c.wait_mode("OFFBOARD")
            with pytest.raises(CommandError):
                c.arm()  # ... but arming still needs a state (and, in OFFBOARD, a setpoint stream)
        finally:
            c.close()
        codes = d.stop()
        log = d.log("fcu")
    assert codes == {"fcu": 0}
    assert "armed at t=" not in log
