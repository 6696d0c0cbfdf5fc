"""MAVSDK (the `mavsdk` package, native binding over the bundled C++ library) flies the real fcu + plant.

What a MAVSDK user does against PX4 SITL, unchanged, on the offboard-API link (MAVSDK listens on
udpin://0.0.0.0:14540+N; the fcu sends to it first, as PX4 does): discover the autopilot, wait for
health (global and home position ok, as the canonical examples do), arm, set a setpoint, start offboard,
fly to points, read telemetry, stop offboard (→ Hold), land, disarm; and the offboard-loss failsafe when
the setpoint stream stops (Hold after COM_OF_LOSS_T, then COM_OBL_RC_ACT after COM_FAIL_ACT_T).

The plant runs as fast as the two daemons go (plant.speed_factor = 0, about 2x real time here): MAVSDK's
timers (20 Hz setpoint resend, 0.5 s command timeout, 3 s offboard watchdog) are wall-clock, the fcu's
are vehicle-clock, and every rate involved stays well inside PX4's limits at this speed.
Frames: NED positions (m), yaw in degrees (MAVSDK's unit).
"""
import asyncio
import math
import os

import pytest

from daemons import ROOT, Daemons
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.autopilot import Autopilot
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

pytestmark = pytest.mark.integration

DEFAULT = os.path.join(ROOT, "configs", "scenarios", "default.toml")
FAST = ["plant.speed_factor=0"]
ORIGIN = (47.397742, 8.545594, 488.0)  # fcu.geodetic_origin default (PX4 SITL home)
EARTH_RADIUS_M = 6371000.0


async def poll(getter, pred, timeout_s, what, period_s=0.05):
    """getter() (a MAVSDK telemetry getter: the latest value) until pred holds; that value."""
    end = asyncio.get_running_loop().time() + timeout_s
    while True:
        v = await getter()
        if pred(v):
            return v
        if asyncio.get_running_loop().time() > end:
            shown = vars(v) if hasattr(v, "__dict__") else v
            raise AssertionError(f"{what}: not within {timeout_s} s (last: {shown!r})")
        await asyncio.sleep(period_s)


def _pos(pv):
    p = pv.position
    return (p.north_m, p.east_m, p.down_m)


class Vehicle:
    """One MAVSDK session on instance N's offboard-API link; plugins and the Mavsdk instance are always
    destroyed (close())."""

    def __init__(self, instance):
        self.instance = instance
        self.mavsdk = None
        self.system = None
        self.plugins = []
        self.texts = []  # (StatusTextType, text) in arrival order
        self.modes = []  # flight modes in arrival order, repeats folded
        self._tasks = []

    async def connect(self, timeout_s=20.0):
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.mavsdk = Mavsdk(cfg)
        await self.mavsdk.add_any_connection(f"udpin://0.0.0.0:{14540 + self.instance}")
        self.system = await self.mavsdk.first_autopilot(timeout_s=timeout_s)
        assert self.system is not None, "MAVSDK found no autopilot"
        self.tel, self.act = TelemetryAsync(self.system), ActionAsync(self.system)
        self.off, self.par = OffboardAsync(self.system), ParamAsync(self.system)
        self.plugins = [self.tel, self.act, self.off, self.par]
        self._tasks = [asyncio.create_task(self._collect_texts()), asyncio.create_task(self._collect_modes())]
        return self

    async def _collect_texts(self):
        async for st in self.tel.subscribe_status_text():
            self.texts.append((st.type, st.text))

    async def _collect_modes(self):
        async for fm in self.tel.subscribe_flight_mode():
            if not self.modes or self.modes[-1] != fm:
                self.modes.append(fm)

    async def wait_healthy(self, timeout_s=20.0):
        return await poll(self.tel.health, lambda h: h.is_global_position_ok and h.is_home_position_ok,
                          timeout_s, "health: global and home position ok")

    # Waits poll MAVSDK's getters: a subscription reports changes, so one opened after the change (e.g. after
    # the ACK of the command that caused it) may never see it.
    async def wait_mode(self, mode, timeout_s=10.0):
        return await poll(self.tel.flight_mode, lambda m: m == mode, timeout_s, f"flight mode {mode.name}")

    async def wait_armed(self, armed, timeout_s=10.0):
        return await poll(self.tel.armed, lambda a: a == armed, timeout_s, f"armed == {armed}")

    async def wait_landed(self, timeout_s=30.0):
        return await poll(self.tel.landed_state, lambda s: s == LandedState.ON_GROUND, timeout_s, "landed")

    async def wait_at(self, target, tol_m, timeout_s=60.0):
        return await poll(self.tel.position_velocity_ned, lambda pv: math.dist(_pos(pv), target) < tol_m,
                          timeout_s, f"within {tol_m} m of {target}")

    async def close(self):
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        for p in self.plugins:
            p._plugin.destroy()
        if self.system is not None:
            self.system._system.destroy()
        if self.mavsdk is not None:
            self.mavsdk.destroy()


def run_with(daemons, scenario, timeout_s=90.0):
    """Run `scenario(vehicle)` against the daemons, always tearing MAVSDK down; the fcu log on failure."""
    async def main():
        v = Vehicle(daemons.instance)
        try:
            await v.connect()
            return await scenario(v)
        finally:
            await v.close()

    try:
        return asyncio.run(asyncio.wait_for(main(), timeout_s))
    except BaseException:
        print(daemons.log("fcu")[-4000:])
        raise


def test_mavsdk_discovers_arms_flies_offboard_reads_telemetry_lands_and_disarms():
    async def scenario(v):
        s = v.system
        assert await s.get_system_id() == 1 + v.instance
        assert await s.autopilot_type() == Autopilot.PX4
        health = await v.wait_healthy()
        assert health.is_local_position_ok and health.is_armable
        assert await v.tel.flight_mode() == FlightMode.HOLD
        assert await v.tel.armed() is False
        assert await v.tel.landed_state() == LandedState.ON_GROUND
        home = await v.tel.home()
        assert home.latitude_deg == pytest.approx(ORIGIN[0], abs=1e-6)
        assert home.absolute_altitude_m == pytest.approx(ORIGIN[2], abs=0.01)
        # Disarming after landing is the user's job here (PX4 would auto-disarm after COM_DISARM_LAND).
        await v.par.set_param_float("COM_DISARM_LAND", -1.0)
        assert await v.par.get_param_float("COM_DISARM_LAND") == -1.0

        # The canonical offboard example: arm, an initial setpoint, start, then new setpoints.
        with pytest.raises(OffboardError):
            await v.off.start()  # no setpoint yet: MAVSDK refuses locally (NoSetpointSet)
        await v.act.arm()
        await v.wait_armed(True)
        await v.off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await v.off.start()
        await v.wait_mode(FlightMode.OFFBOARD)
        assert await v.off.is_active()

        await v.off.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
        await v.wait_at((0.0, 0.0, -2.0), 0.10)
        assert await v.tel.in_air() is True

        target = (1.5, -1.0, -3.0)
        await v.off.set_position_ned(PositionNedYaw(*target, 90.0))
        pv = await v.wait_at(target, 0.10)
        await poll(v.tel.heading, lambda h: abs(h.heading_deg - 90.0) < 2.0, 20.0, "heading 90°")

        # Telemetry, as MAVSDK decodes it: position (GLOBAL_POSITION_INT about the geodetic origin),
        # attitude (ATTITUDE_QUATERNION, body FRD -> NED), flight mode and armed state (HEARTBEAT).
        assert math.dist(_pos(pv), target) < 0.10
        pos = await v.tel.position()
        north = math.radians(pos.latitude_deg - ORIGIN[0]) * EARTH_RADIUS_M
        east = math.radians(pos.longitude_deg - ORIGIN[1]) * EARTH_RADIUS_M * math.cos(math.radians(ORIGIN[0]))
        assert (north, east) == (pytest.approx(target[0], abs=0.15), pytest.approx(target[1], abs=0.15))
        assert pos.relative_altitude_m == pytest.approx(-target[2], abs=0.15)
        assert pos.absolute_altitude_m == pytest.approx(ORIGIN[2] - target[2], abs=0.15)
        q = await v.tel.attitude_quaternion()
        assert math.hypot(q.w, q.x, q.y, q.z) == pytest.approx(1.0, abs=1e-4)
        yaw = math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        assert yaw == pytest.approx(90.0, abs=2.0)
        assert abs(q.x) < 0.05 and abs(q.y) < 0.05  # hovering: nearly level
        euler = await v.tel.attitude_euler()
        assert euler.yaw_deg == pytest.approx(90.0, abs=2.0)
        assert await v.tel.flight_mode() == FlightMode.OFFBOARD
        assert await v.tel.armed() is True

        # offboard.stop(): MAVSDK stops streaming and asks for Hold; PX4 holds where it is.
        await v.off.stop()
        await v.wait_mode(FlightMode.HOLD)
        assert await v.off.is_active() is False
        await asyncio.sleep(1.0)
        held = _pos(await v.tel.position_velocity_ned())
        assert math.dist(held, target) < 0.15
        assert await v.tel.flight_mode() == FlightMode.HOLD  # no failsafe: Hold needs no setpoints

        await v.act.land()
        await v.wait_mode(FlightMode.LAND)
        await v.wait_landed()
        assert await v.tel.armed() is True  # COM_DISARM_LAND < 0: still armed on the ground
        await v.act.disarm()
        await v.wait_armed(False)
        z = _pos(await v.tel.position_velocity_ned())[2]
        assert abs(z) < 0.05  # on the ground plane (z = 0)
        assert FlightMode.OFFBOARD in v.modes and FlightMode.LAND in v.modes
        texts = [t for _, t in v.texts]
        assert "Armed by external command" in texts and "Landing at current position" in texts
        return True

    with Daemons(config=DEFAULT, overrides=FAST) as d:
        assert run_with(d, scenario)
        codes = d.stop()
        log = d.log("fcu")
    assert codes == {"plant": 0, "fcu": 0}
    assert "rejects={}" in log  # MAVSDK sent nothing the fcu had to drop


def test_mavsdk_setpoint_stream_loss_holds_then_lands_as_px4():
    """The stream stops (the offboard plugin is destroyed, so MAVSDK's 20 Hz resend ends): Hold after
    COM_OF_LOSS_T, then COM_OBL_RC_ACT = 4 (Land) after COM_FAIL_ACT_T, then auto-disarm on the ground."""
    async def scenario(v):
        await v.wait_healthy()
        await v.par.set_param_int("COM_OBL_RC_ACT", 4)
        await v.par.set_param_float("COM_FAIL_ACT_T", 2.0)
        assert await v.par.get_param_int("COM_OBL_RC_ACT") == 4
        assert await v.par.get_param_float("COM_OF_LOSS_T") == 1.0
        await v.act.arm()
        await v.off.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
        await v.off.start()
        await v.wait_mode(FlightMode.OFFBOARD)
        await v.wait_at((0.0, 0.0, -2.0), 0.3)
        v.off._plugin.destroy()  # the setpoint stream stops; no mode command is sent
        await v.wait_mode(FlightMode.HOLD, 10.0)
        await v.wait_mode(FlightMode.LAND, 10.0)
        await v.wait_armed(False, 30.0)  # touchdown, then COM_DISARM_LAND = 2 s
        assert v.modes[-4:-1] == [FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.LAND] or \
            v.modes[-3:] == [FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.LAND]
        await asyncio.sleep(0.5)
        texts = [t for _, t in v.texts]
        assert "Failsafe: offboard signal lost, holding" in texts
        assert "Failsafe: offboard signal lost, landing" in texts
        return True

    with Daemons(config=DEFAULT, overrides=FAST) as d:
        assert run_with(d, scenario)
        d.stop()
        log = d.log("fcu")
    # vehicle clock: Hold exactly COM_OF_LOSS_T after the last setpoint, Land COM_FAIL_ACT_T later
    lost = log.split("offboard signal lost at t=")[1]
    t_lost, t_last = float(lost.split(" s")[0]), float(lost.split("last setpoint at t=")[1].split(" s")[0])
    assert t_lost - t_last == pytest.approx(1.0, abs=0.0021)
    t_land = float(log.split("mode AUTO_LAND at t=")[1].split(" s")[0])
    assert t_land - t_lost == pytest.approx(2.0, abs=0.0021)
