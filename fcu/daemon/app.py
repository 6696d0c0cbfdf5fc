"""The fcu process: plant link -> commander -> control core -> plant link, GCS links, Zenoh telemetry.

Lockstep (`fcu.lockstep = true`): one control step per state received from the plant, Δt from the
stamps, so the loop is fixed-rate in simulated time and runs are deterministic. Free-running: a
monotonic-clock loop at `fcu.rate_hz` (sleep, then a short spin) that uses the newest state and measures
its period, compute time and overruns. Vehicle time (``time_boot_ms`` on the GCS links, trajectory time
of setpoints) is the plant's sim time in lockstep and the monotonic clock since start when free-running.
HEARTBEATs go out on the wall clock (1 Hz) so clients see the vehicle even while the plant is paused.

Failsafes (issue 7; the decisions are the commander's, fcu/commander/commander.py):
- State feed lost (no new ODOMETRY for fcu.state_timeout_s, wall clock): the controller stops (it is never
  stepped on a stale state), and every SAFE_RESEND_S of wall time the open-loop safe command
  (fcu/core/safe_command.py: equal motors, m̂ g (1 − δ) descending slowly; zero on the ground or disarmed)
  goes to the plant, stamped with the last state's time_usec, together with fcu/status and
  fcu/actuator_motors on Zenoh. Free-running, the plant applies it (it holds the newest command). In
  lockstep the plant only advances on the answer to the state it is waiting for, so the safe command only
  matters there if the fcu did see that state (its answer was lost); otherwise the plant counts it as
  stale and its clock, hence the vehicle, stands still (plant/daemon/server.py). Position streams stop
  while there is no state; HEARTBEAT (system_status CRITICAL when armed) and STATUSTEXT go on.
- A plant that restarted (its clock went back) is taken as a new feed: vehicle time goes on from where it
  was (+ one period), so time_boot_ms and the commander's clock never run backwards; the plant link keeps
  echoing the plant's own stamps.
- GCS heartbeats (type MAV_TYPE_GCS, either link) feed the commander's COM_DL_LOSS_T / NAV_DLL_ACT check.
  Free-running it runs on the wall clock (seconds since the fcu started). In lockstep the loss needs more than
  COM_DL_LOSS_T of both wall and vehicle time since the last GCS heartbeat (`_datalink_clock`): a GCS is paced
  by the wall clock, so a run at 10x real time
  must not see 10 s of vehicle time between two 1 Hz heartbeats, and a machine too loaded to run the vehicle
  at real time must not see a GCS heartbeat "late" by wall time the vehicle never flew; a dead GCS still
  trips it (both clocks run on). docs/reliability.md has the table of every timeout's clock.

Synchronous offboard (`fcu.offboard.synchronous`, lockstep only; fcu/daemon/offboard_sync.py): a state is
held (`_pending`) until the synchronous client has sent what its control step needs; messages the client sent
for a vehicle time not flown yet are handled in `_step` at that time, after the state and before the
commander's tick. While a state is held for the client, the state-feed timeout does not run (the plant is
waiting for us, not silent).
"""
from __future__ import annotations

import math
import select
import time

from pymavlink.dialects.v20 import common as mav

from fcu.commander import Commander, LandDetector, build_param_store
from fcu.commander.geofence import Geofence
from fcu.commander.health import HealthConfig, HealthMonitor
from fcu.commander.modes import NavState
from fcu.commander.params import ADAPTIVE_PARAMS, COMPOSITE_PARAMS, DLL_ACTIONS, GAIN_PARAMS, LAWS
from fcu.commander.topics import SEV_CRITICAL, SEV_INFO, SEV_WARNING
from fcu.core.attitude_control import AttitudeTrackingController
from fcu.core.controller import AdaptiveGeometricController, composite_gains_from_config
from fcu.core.safe_command import safe_motor_commands
from geoadapt.config import ConfigError
from geoadapt.spin import describe as describe_spin
from geoadapt.spin import spin_window_s, usable_cpus
from geoadapt.realtime import make_loop_realtime

from .gcs_port import GcsPort
from .mission_manager import MissionManager
from .offboard_sync import SyncOffboard
from .plant_port import ZERO4, PlantPort
from .receiver import Receiver
from .streams import Streams, link_rates
from .telemetry import make_telemetry

SAFE_RESEND_S = 0.02  # state feed lost: the safe command goes to the plant this often (wall clock)
SELF_STALL_S = 0.25  # the loop did not run for this long: it was us that stalled (see _wall_duties)
WAITING_LOG_S = 5.0  # no state from the plant yet: one "waiting for the plant" line this often (wall clock)
PARAM_LINES_PER_S = 10  # "param X = v" lines a second at most; more changes are summed up in one line
REJECTS_CHECK_S = 0.1  # how often the reject counters are looked at for the once-a-second log line (wall clock)
SYNC_POLL_S = 0.01  # a state held for the synchronous client: how often the wait's bound is checked (wall)


class LoopStats:
    def __init__(self):
        self.steps = 0
        self.overruns = 0
        self.period_s = 0.0
        self.compute_s = 0.0
        self.max_compute_s = 0.0
        self.max_compute_cpu_s = 0.0  # CPU time of the step that took max_compute_s (wall): far less = preempted
        self.sum_compute_s = 0.0
        self._last_wall = None
        self._cpu0 = 0.0
        self.first_cpu = None  # (loop thread, whole process) CPU time at the first step

    def start(self) -> None:
        """Mark the start of a step's computation (thread CPU time)."""
        self._cpu0 = time.thread_time()
        if self.first_cpu is None:
            self.first_cpu = (self._cpu0, time.process_time())

    def cpu_per_step_us(self) -> tuple[float, float]:
        """CPU µs per step since the first step: the loop's thread (waits, GCS links, steps, queueing telemetry)
        and the whole process (with the telemetry drain thread and zenoh's threads). Call on the loop's thread."""
        if self.first_cpu is None or self.steps < 2:
            return math.nan, math.nan
        n = self.steps - 1  # the first step's own CPU is not counted (it starts the clocks)
        return (1e6 * (time.thread_time() - self.first_cpu[0]) / n, 1e6 * (time.process_time() - self.first_cpu[1]) / n)

    def tick(self, wall_start: float, wall_end: float, budget_s: float) -> None:
        if self._last_wall is not None:
            self.period_s = wall_start - self._last_wall
        self._last_wall = wall_start
        self.compute_s = wall_end - wall_start
        if self.compute_s > self.max_compute_s:
            self.max_compute_s = self.compute_s
            self.max_compute_cpu_s = time.thread_time() - self._cpu0
        self.sum_compute_s += self.compute_s
        if budget_s and self.compute_s > budget_s:
            self.overruns += 1
        self.steps += 1


class FcuApp:
    def __init__(self, cfg, instance: int = 0, log=print, telemetry: bool = True):
        self.cfg = cfg
        self.instance = instance
        self.log = log
        self.sysid = 1 + instance
        host = cfg["link.host"]
        self.lockstep = cfg["fcu.lockstep"]
        self.rate_hz = cfg["fcu.rate_hz"]
        self.ctrl = AdaptiveGeometricController.from_config(cfg)
        self.attitude_ctrl = AttitudeTrackingController(self.ctrl)  # Lee's attitude mode (SET_ATTITUDE_TARGET)
        self.composite_gains = composite_gains_from_config(cfg)  # applied when GA_LAW switches to composite
        # Checks across elements the schema cannot express, before anything is bound.
        if cfg["fcu.datalink.loss_action"] not in DLL_ACTIONS:
            raise ConfigError("fcu.datalink.loss_action", "must be one of " + ", ".join(
                f"{k} ({v})" for k, v in DLL_ACTIONS.items()) + f" (got {cfg['fcu.datalink.loss_action']})")
        try:
            geofence = Geofence.from_config(cfg)
        except ValueError as e:
            key, _, msg = str(e).partition(": ")
            raise ConfigError(key, msg) from None
        self.params = build_param_store(cfg, sysid=self.sysid)
        self.params.subscribe(self._on_param)
        self.origin = tuple(cfg["fcu.geodetic_origin"])
        # Site knowledge from the scenario: with no ground (the seed's free space) the land detector must
        # not wait for a liftoff before it lets the adaptive law run.
        self.commander = Commander(self.params, sysid=self.sysid, compid=1, origin_alt_m=self.origin[2],
                                   land_detector=LandDetector(free_space=not cfg["plant.ground.enabled"]),
                                   geofence=geofence)
        self.commander.attitude_offboard.gravity = cfg["world.gravity"]
        self.health = HealthMonitor(HealthConfig.from_config(cfg))  # estimator health (issue 15)
        self.state_timeout_s = cfg["fcu.state_timeout_s"]
        self.state_timeout_lockstep_s = cfg["fcu.state_timeout_lockstep_s"]
        self.descent_accel_g = cfg["fcu.state_lost.descent_accel_g"]
        self.descent_speed = cfg["fcu.state_lost.descent_speed"]
        self.allowed_sysids = frozenset(int(round(x)) for x in cfg["fcu.gcs.allowed_sysids"])
        self.spin_s = cfg["fcu.spin_s"]
        self.spin_mode, self.cpus = cfg["fcu.spin"], usable_cpus()
        self.spin_window_s = spin_window_s(self.spin_mode, self.spin_s, self.cpus)  # geoadapt/spin.py
        self.realtime_mode, self.realtime_priority = cfg["fcu.realtime"], cfg["fcu.realtime_priority"]
        self.realtime = None  # geoadapt.realtime.Outcome, once run() has applied the policy
        self.sync = (SyncOffboard(cfg["fcu.offboard.sync_timeout_s"], cfg["fcu.offboard.sync_start_timeout_s"])
                     if cfg["fcu.offboard.synchronous"] and self.lockstep else None)
        self._sync_ignored = cfg["fcu.offboard.synchronous"] and not self.lockstep
        self._pending = None  # a state held until the synchronous client has sent what its step needs
        self._was_offboard = False
        self.plant = PlantPort(host, cfg["link.plant_port_base"] + instance, self.sysid, lockstep=self.lockstep)
        self.links = []
        try:
            off_rates, gcs_rates = link_rates(cfg)
            self.links.append(GcsPort("offboard", host, cfg["link.offboard_local_port_base"] + instance,
                                      [(host, cfg["link.offboard_port_base"] + instance)], self.sysid, 1, off_rates))
            self.links.append(GcsPort("gcs", host, cfg["link.gcs_local_port_base"] + instance,
                                      [(host, cfg["link.gcs_remote_port"])], self.sysid, 1, gcs_rates,
                                      signing_key_file=cfg.get("fcu.gcs.signing_key_file"), link_id=1))
        except Exception:
            self.close()
            raise
        # The seam (PX4's mavlink_receiver / mavlink streams): typed inputs in, typed state out.
        self.streams = Streams(self.links, self.sysid, self.origin, self.commander, self.ctrl, self.health,
                               feed_ok=lambda: not self.state_lost, log=log)
        # The mission protocol (mission_manager.py): one transfer per link, one plan store; its timers on the wall
        # clock (the partner retries on its own); an uploaded fence becomes part of the commander's geofence.
        self.missions = MissionManager(self.links, self.sysid, 1, self.streams,
                                       clock=lambda: time.monotonic() - self.boot_wall, on_fence=self._on_fence_plan)
        self.commander.attach_missions(self.missions.store, self.origin)  # AUTO.MISSION flies the stored mission
        self.receiver = Receiver(self.sysid, 1, self.allowed_sysids, self.commander, self.params, self.streams,
                                 now=lambda: self.vehicle_t, datalink_clock=self._receiver_datalink_clock,
                                 timesync_ns=self._timesync_ns, snapshot=lambda: (self.state, self.last_ref), log=log,
                                 missions=self.missions)
        self.telemetry = make_telemetry(cfg, instance, log) if telemetry and cfg["fcu.telemetry.enabled"] else None
        self.stats = LoopStats()
        self.boot_wall = time.monotonic()
        self.vehicle_t = 0.0  # s
        self.state = None  # newest PlantState
        self.last_state_wall = None
        self._answered_wall = 0.0  # wall time the last control step's command went out
        self._probe = False  # lockstep, plant silent: the probe HEARTBEAT went out (PlantPort.probe)
        self._duties_wall = 0.0  # wall time of the previous _wall_duties
        self._waiting_logged = self.boot_wall  # the first "waiting for the plant" line after WAITING_LOG_S
        self.state_lost = False
        self.lost_wall = None  # wall time the state feed was declared lost
        self._next_safe = 0.0
        self.safe_sends = 0
        self._t_offset_us = 0  # vehicle time = plant stamp + offset (grows when the plant restarts)
        self.prev_t_usec = None
        self.last_out = None
        self.last_ref = None
        self.last_tick = None
        self.last_motors = ZERO4
        self.last_armed = False
        self._hb_wall = 0.0
        self._rejects_seen = {}
        self._params_logged_at = 0.0  # wall time the current one-second window of parameter-change lines began
        self._params_lines = 0  # parameter-change lines in that window
        self._params_pending = {}  # name -> (changes, last value) not logged yet
        self._rejects_logged_at = 0.0
        self._rejects_checked_at = 0.0  # the reject counters are summed at most every REJECTS_CHECK_S (wall)
        self._last_nav = None
        self._custom_mode = 0
        self._last_offboard_lost = False
        self._dl_clock = 0.0  # lockstep datalink clock (s) at the last GCS heartbeat, see _datalink_clock
        self._dl_wall = self.boot_wall
        self._dl_vehicle = 0.0
        self.running = True

    # ---- parameters ----------------------------------------------------------------------------------
    def _on_param(self, name, value):
        """Apply a parameter change at the next control step (the controller reads these every step)."""
        c = self.ctrl
        if name in GAIN_PARAMS:  # the GA_* <-> gain mapping lives in fcu/commander/params.py
            c.gains = c.gains._replace(**{GAIN_PARAMS[name]: float(value)})
        elif name in ADAPTIVE_PARAMS:
            field = ADAPTIVE_PARAMS[name]
            c.law.gains = c.law.gains._replace(**{field: bool(int(value)) if field == "enabled" else float(value)})
        elif name == "GA_LAW":
            if LAWS[int(value)] == "composite":
                c.use_composite(self.composite_gains, 1.0 / self.rate_hz)
            else:
                c.use_natural()
        elif name in COMPOSITE_PARAMS:
            self.composite_gains = self.composite_gains._replace(**{COMPOSITE_PARAMS[name]: float(value)})
            if c.law.composite:
                c.law.set_composite_gains(self.composite_gains)
        elif name == "GA_EST_RATE":
            self.streams.set_estimate_rate(value, self.vehicle_t)
        # One line per change, but at most PARAM_LINES_PER_S a second, the rest summed up once a second: a
        # PARAM_SET barrage must not turn into a log flood (issue 15; the log is written by a thread, so a
        # slow reader no longer blocks the loop, but a flood would still be dropped there).
        wall = time.monotonic()
        if wall - self._params_logged_at >= 1.0:
            self._params_logged_at, self._params_lines = wall, 0
        if self._params_lines < PARAM_LINES_PER_S:
            self._params_lines += 1
            self.log(f"param {name} = {value}")
        else:
            n, _ = self._params_pending.get(name, (0, None))
            self._params_pending[name] = (n + 1, value)

    # ---- main loop -----------------------------------------------------------------------------------
    def run(self) -> None:
        # on the loop's own thread, after the telemetry and Zenoh threads exist (they stay fair-scheduled)
        self.realtime = make_loop_realtime(self.realtime_mode, self.realtime_priority, "fcu.realtime",
                                           free_running=not self.lockstep)
        self.log(self.banner())
        self._announce_sync()
        try:
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_free()
        finally:
            self.log(self.final_line())

    def banner(self) -> str:
        eps = ", ".join(f"{l.name} {l.ep.local_addr[0]}:{l.ep.local_addr[1]} -> "
                        + ",".join(f"{h}:{p}" for h, p in l.ep.remotes)
                        + (" (MAVLink 2 signing)" if l.codec.signing_enabled else "") for l in self.links)
        mode = ("lockstep, " + describe_spin(self.spin_mode, self.spin_window_s, self.cpus) if self.lockstep
                else f"free-running at {self.rate_hz} Hz, "
                + describe_spin(self.spin_mode, self.spin_window_s, self.cpus, what="deadline wait"))
        if self.realtime is not None:
            mode += ", " + self.realtime.describe("fcu.realtime")
        if self.sync is not None:
            mode += ", synchronous offboard"
        tel = self.telemetry.endpoint if self.telemetry else "off"
        return (f"fcu instance {self.instance}: sysid {self.sysid}, {mode}; plant link -> "
                f"{self.plant.plant_addr[0]}:{self.plant.plant_addr[1]}; {eps}; zenoh {tel}")

    def _fds(self):
        return [self.plant.fileno()] + [l.fileno() for l in self.links]

    def _wall_duties(self, wall: float) -> None:
        if wall - self._hb_wall >= 1.0:
            self._hb_wall = wall
            self.plant.send_heartbeat()
            self.streams.heartbeats()
        self.missions.tick()
        cmdr = self.commander
        if cmdr.check_datalink(self.vehicle_t, self._datalink_clock(wall)):
            since = (f"; the last one at t={self._dl_vehicle:.6f} s, {wall - self._dl_wall:.6f} s of wall time ago"
                     if self.lockstep else "")
            self.log(f"GCS connection lost at t={self.vehicle_t:.3f} s (no GCS HEARTBEAT for "
                     f"{self.params.get('COM_DL_LOSS_T'):g} s{since}), mode {cmdr.nav_state.name}")
            self.streams.flush_texts()
            self.streams.heartbeats()
        # A stall of our own is not the plant's silence: in lockstep the plant cannot send the next state
        # before our answer, so the wait starts at whichever came last; and right after this loop itself was
        # held up (GC, scheduling: no duties for SELF_STALL_S) the socket is read once more before judging.
        prev, self._duties_wall = self._duties_wall, wall
        seen = self.last_state_wall
        if self.lockstep and seen is not None and self._answered_wall > seen:
            seen = self._answered_wall
        if seen is not None and not self.state_lost and wall - seen > self.state_timeout_s \
                and wall - prev < SELF_STALL_S and self._pending is None and self._plant_gone(wall - seen):
            self.state_lost = True
            self.lost_wall = self._next_safe = wall
            cmdr.state_lost(self.vehicle_t)
            self.streams.flush_texts()
            what = "level open-loop descent" if cmdr.airborne else "motors off"
            self.log(f"state feed lost at t={self.vehicle_t:.3f} s (no ODOMETRY for {self.state_timeout_s} s): "
                     f"{what}")
        if self.state_lost and wall >= self._next_safe:
            self._next_safe = wall + SAFE_RESEND_S
            self._send_safe_command(wall)
        # no plant yet: say so, not flooding (a state held for the synchronous client is the plant answering)
        if seen is None and self._pending is None and wall - self._waiting_logged >= WAITING_LOG_S:
            self._waiting_logged = wall
            self.log(f"waiting for the plant: no state from {self.plant.plant_addr[0]}:{self.plant.plant_addr[1]} "
                     f"after {wall - self.boot_wall:.0f} s (is `plant --instance {self.instance}` running?)")

    def _plant_gone(self, silent_s: float) -> bool:
        """Silent for fcu.state_timeout_s: lost? Free-running, yes (time runs on without it). In lockstep the plant
        is the clock, so a silent one with its port open (hung, or starved of CPU on a loaded machine) stops the
        world rather than endangering it: it is lost only after fcu.state_timeout_lockstep_s. One whose port is
        closed (killed) is lost now: a HEARTBEAT probe gets ICMP port unreachable back within the loop."""
        if not self.lockstep or silent_s > self.state_timeout_lockstep_s:
            return True
        if not self._probe:
            self._probe = True
            self.plant.probe()  # the answer (an ICMP error, if any) is read at the next check
            return False
        return self.plant.probe_refused()

    def _send_safe_command(self, wall: float) -> None:
        """The open-loop safe command (module docstring), to the plant and to Zenoh."""
        cmdr, st, law = self.commander, self.state, self.ctrl.law
        motors = safe_motor_commands(law.m_hat, self.ctrl.g, self.ctrl.mixer, wall - self.lost_wall,
                                     armed=cmdr.armed, on_ground=not cmdr.airborne,
                                     descent_accel_g=self.descent_accel_g, descent_speed=self.descent_speed,
                                     vz0=st.v[2] if st is not None else 0.0)
        t_usec = st.t_usec if st is not None else 0
        self.plant.send_actuators(t_usec, motors, cmdr.armed)
        self.last_motors = motors
        self.safe_sends += 1
        if self.telemetry is not None:
            self.telemetry.publish_failsafe(self.vehicle_t, t_usec, motors, cmdr.armed, cmdr.nav_state,
                                            cmdr.heartbeat()[1], cmdr.failsafe, cmdr.landed_state)

    def _run_lockstep(self) -> None:
        fds = self._fds()
        plant_fd = self.plant.fileno()
        while self.running:
            wall = time.monotonic()
            self._wall_duties(wall)
            if self._pending is not None and self._step_pending(wall):
                continue
            # Busy-poll the sockets briefly where a core is free for it (fcu.spin, geoadapt/spin.py),
            # then sleep; a state held for the synchronous client waits on the GCS links instead.
            r = self._spin(fds, self.spin_window_s) if self._pending is None else None
            if not r:
                timeout = SAFE_RESEND_S if self.state_lost else SYNC_POLL_S if self._pending is not None else 0.05
                try:  # wake up often enough for the safe command while the feed is lost
                    r, _, _ = select.select(fds, [], [], timeout)
                except InterruptedError:
                    continue
            if not r:
                continue
            self._service_gcs(r)  # only the links select() found readable: an empty read is a syscall too
            st = self.plant.poll() if plant_fd in r else None
            if st is not None:
                if self.sync is None:
                    self._on_state(st, budget_s=0.0)
                    continue
                self._pending = st  # a restarted plant's first state replaces a held one
            if self._pending is not None:
                self._step_pending(time.monotonic())

    def _vehicle_us(self, st) -> int:
        """Vehicle time (µs) the control step of state ``st`` will have (as `_on_state` computes it)."""
        prev = self.prev_t_usec
        if prev is None or st.t_usec > prev:
            return st.t_usec + self._t_offset_us
        return prev + int(round(1e6 / self.rate_hz)) + self._t_offset_us  # a restarted plant: time goes on

    def _step_pending(self, wall: float) -> bool:
        """Step the held state if the synchronous client has sent what it needs (or the wait lapsed)."""
        go = self.sync.wait(self._vehicle_us(self._pending), wall)
        self._flush_sync_events()
        if go:
            st, self._pending = self._pending, None
            self._on_state(st, budget_s=0.0)
        return go

    def _run_free(self) -> None:
        import ctypes
        try:  # timer slack 1 ns: sleep wakes up to 50 µs earlier (the default slack, prctl(2) PR_SET_TIMERSLACK)
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)
        except Exception:
            pass
        period = 1.0 / self.rate_hz
        # The sleep waits on the GCS links only: the plant's state is read at the tick (the newest one), and a
        # state arriving mid-period left the plant's socket readable, so select() returned at once until the
        # deadline: the loop spun ~half of every period (83 % of a core for one vehicle, docs/benchmarks.md).
        fds = [link.fileno() for link in self.links]
        next_t = time.monotonic()
        last_wall = None
        while self.running:
            # sleep until just before the deadline, serving the GCS links meanwhile, then spin
            while True:
                now = time.monotonic()
                remaining = next_t - now - self.spin_window_s  # the last stretch is spun out, if fcu.spin lets it
                if remaining <= 0:
                    break
                try:
                    r, _, _ = select.select(fds, [], [], remaining)
                except InterruptedError:
                    r = []
                if r:
                    self._service_gcs(r)
            while time.monotonic() < next_t:
                pass
            wall = time.monotonic()
            if wall - next_t > period:
                self.stats.overruns += 1
                next_t = wall  # fell behind: do not try to catch up with a burst
            next_t += period
            self._wall_duties(wall)
            self._service_gcs()
            st = self.plant.poll()
            if st is not None:
                self.state = st
                self.last_state_wall = wall
                if self.state_lost:
                    self._state_back()
            self.vehicle_t = wall - self.boot_wall
            # Δt is the measured period, bounded so one host stall cannot kick the adaptive law.
            dt = period if last_wall is None else min(max(wall - last_wall, 0.2 * period), 5.0 * period)
            last_wall = wall
            if self.state is not None and not self.state_lost:  # lost: _wall_duties sends the safe command
                self._step(self.state, self.vehicle_t, dt, wall, budget_s=period)

    @staticmethod
    def _spin(fds, spin_s) -> list:
        """Busy-poll ``fds`` for up to ``spin_s``: the readable ones, or [] (at once when ``spin_s`` is 0)."""
        if spin_s <= 0:
            return []
        end = time.perf_counter() + spin_s
        while time.perf_counter() < end:
            r, _, _ = select.select(fds, [], [], 0)
            if r:
                return r
        return []

    def _state_back(self):
        self.state_lost = False
        if self.ctrl.law.composite:  # the filters assume continuous samples: restart them after the gap
            self.ctrl.law.reset_prediction()
        self.commander.state_restored(self.vehicle_t)
        self.streams.flush_texts()
        lost_for = time.monotonic() - self.lost_wall
        self.log(f"state feed restored (last state t={self.vehicle_t:.3f} s) after {lost_for:.3f} s without it "
                 f"(safe commands sent so far: {self.safe_sends})")

    def _on_state(self, st, budget_s: float) -> None:
        wall = time.monotonic()
        self.last_state_wall = wall
        if self._probe:
            self._probe = False
            self.plant.end_probe()
        if self.state_lost:
            self._state_back()
        prev = self.prev_t_usec
        if prev is None or st.t_usec <= prev:
            dt = 1.0 / self.rate_hz  # first state, or the plant restarted
            if prev is not None:  # its clock began again: vehicle time goes on from where it was
                self._t_offset_us += prev + int(round(1e6 / self.rate_hz)) - st.t_usec
                if self.ctrl.law.composite:  # a new plant: the filtered history is not its history
                    self.ctrl.law.reset_prediction()
                self.log(f"plant restarted (its clock went back from {prev * 1e-6:.3f} s to "
                         f"{st.t_usec * 1e-6:.3f} s): vehicle time goes on at "
                         f"t={(st.t_usec + self._t_offset_us) * 1e-6:.3f} s")
        else:
            dt = (st.t_usec - prev) * 1e-6
        t = (st.t_usec + self._t_offset_us) * 1e-6
        self.prev_t_usec = st.t_usec
        self.state = st
        self.vehicle_t = t
        self._step(st, t, dt, wall, budget_s)

    def _step(self, st, t: float, dt: float, wall0: float, budget_s: float) -> None:
        self.stats.start()
        cmdr = self.commander
        cmdr.on_state(t, st.x, st.v, st.q, st.w)
        if self.sync is not None:
            self._release_sync(st.t_usec + self._t_offset_us)
        last_f = self.last_out.tracking.f if self.last_out is not None else None
        tick = cmdr.tick(t, thrust=last_f, hover_thrust=self.ctrl.law.m_hat * self.ctrl.g)
        self.last_tick = tick
        out = None
        ref = None
        if tick.armed:
            ref = tick.sample
            adapt = tick.adapt_allowed and not self.health.tripped
            if tick.attitude is not None:  # attitude offboard (fcu/commander/attitude_offboard.py)
                out = self.attitude_ctrl.step(st.q, st.w, tick.attitude, dt, adapt=adapt)
            else:
                out = self.ctrl.step(st.x, st.v, st.q, st.w, ref, dt, adapt=adapt)
            motors = out.mix.commands
            if not out.finite:
                self.streams.statustext(SEV_CRITICAL, "Failsafe: non-finite control, motors cut, estimate frozen")
            else:
                self._check_estimator(t, adapt, out)
        else:
            motors = ZERO4
            if self.health.tripped:  # disarmed: the estimator failsafe clears (a new flight, a new check)
                self.health.reset()
                cmdr.set_estimator_fault(False)
        self.plant.send_actuators(st.t_usec, motors, tick.armed)
        self.last_motors, self.last_out, self.last_ref = motors, out, ref
        if tick.armed != self.last_armed:
            self.last_armed = tick.armed
            self.log(f"{'armed' if tick.armed else 'disarmed'} at t={t:.3f} s")
        if tick.failsafe.offboard_lost != self._last_offboard_lost:
            self._last_offboard_lost = tick.failsafe.offboard_lost
            if tick.failsafe.offboard_lost:  # the offboard gate fired at this tick
                sp_t = cmdr.last_setpoint_time
                self.log(f"offboard signal lost at t={t:.3f} s: last setpoint at t="
                         + (f"{sp_t:.3f} s" if sp_t is not None else "never"))
        if tick.nav_state != self._last_nav:
            self._last_nav = tick.nav_state
            offboard = tick.nav_state == NavState.OFFBOARD
            if self.sync is not None and self._was_offboard and not offboard:
                self.sync.end()
                self._flush_sync_events()
            self._was_offboard = offboard
            self._custom_mode = cmdr.heartbeat()[1]  # depends on the nav state only: not recomputed per tick
            self.log(f"mode {tick.nav_state.name} at t={t:.3f} s")
            self.streams.heartbeats()
        for sev, text in tick.statustexts:
            self.streams.statustext(sev, text)
        self.streams.service(t, st, ref)
        wall1 = self._answered_wall = time.monotonic()
        self.stats.tick(wall0, wall1, budget_s)
        if self.telemetry is not None:
            self.telemetry.publish_tick(t, st, ref, out, tick, self.ctrl, self.stats, dt,
                                        custom_mode=self._custom_mode)

    def _check_estimator(self, t: float, adapt: bool, out) -> None:
        """The estimator health monitor (fcu/commander/health.py) after a control step; on a trip: stop the
        adaptation, revert (or freeze) the estimate, raise the commander's estimator failsafe, say why."""
        law = self.ctrl.law
        e = out.tracking.e_x
        why = self.health.update(t, adapt and law.gains.enabled, law.m_hat, law.gains.mass_bounds,
                                 law.bounded_steps, math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]), law.J_hat)
        if why is None:
            return
        done = None
        if self.health.config.action != "freeze":
            back = self.health.revert_to()
            if back is None:
                law.reset()
                done = "estimate back to the initial one"
            else:
                law.reset(back[0], back[1])
                done = f"estimate back to the one of {back[2]:.1f} s ago"
        self.commander.set_estimator_fault(True)
        self.streams.statustext(SEV_CRITICAL, self.health.statustext(done))
        self.log(f"estimator health monitor tripped at t={t:.3f} s: {why}; m_hat now {law.m_hat:.4g} kg", 30)
        self.streams.heartbeats()

    # ---- GCS side (receiver.py in, streams.py out) ---------------------------------------------------
    def _service_gcs(self, readable=None) -> None:
        """Read and handle what the GCS links received: every link, or those whose fd is in ``readable``."""
        for link in self.links:
            if readable is not None and link.fileno() not in readable:
                continue
            try:
                received = link.receive()
            except Exception as e:  # a daemon never dies of its input
                link.codec.rejects["receive_error"] += 1
                self.log(f"{link.name}: receive failed: {e!r}")
                continue
            for msg, addr in received:
                if self.sync is not None and self._offer_sync(link, msg, addr):
                    continue
                self._handle_gcs_safely(link, msg, addr)
        if self.sync is not None:
            self._flush_sync_events()
        self._log_rejects()

    def _handle_gcs_safely(self, link, msg, addr) -> None:
        try:
            self.receiver.handle(link, msg, addr)
        except Exception as e:
            link.codec.rejects["handler_error"] += 1
            self.log(f"{link.name}: dropped {msg.get_type()} from {addr[0]}:{addr[1]}: {e!r}")

    # ---- synchronous offboard (fcu/daemon/offboard_sync.py) -------------------------------------------
    def _offer_sync(self, link, msg, addr) -> bool:
        """True if the synchronous-offboard queue took the message (or refused it); False: handle it now."""
        if not self.receiver.accepts_source(msg.get_srcSystem(), msg.get_srcComponent()):
            return False  # our own echo, or a sender we do not listen to: the receiver drops it (and counts it)
        mid = msg.get_msgId()
        try:
            stamp = int(msg.time_boot_ms) if mid == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED else None
        except (AttributeError, TypeError, ValueError):
            stamp = None
        if stamp is not None and msg.target_system not in (0, self.sysid):
            stamp = None  # not ours: the commander ignores it, it must not engage anything either
        verdict = self.sync.offer((link.name, addr), mid, stamp, (link, msg, addr))
        return verdict != "now"

    def _release_sync(self, t_us: int) -> None:
        """Handle what the synchronous client sent for this step (after on_state, before the tick)."""
        for _key, (link, msg, addr) in self.sync.release(t_us):
            self._handle_gcs_safely(link, msg, addr)

    def _announce_sync(self) -> None:
        if self.sync is not None:
            wait = self.sync.start_timeout_s
            self.streams.statustext(SEV_INFO, "Synchronous offboard on: setpoints apply at their time_boot_ms; "
                             + (f"vehicle time holds at 0 until a client streams (up to {wait:g} s)" if wait > 0
                                else "vehicle time runs until a client streams"))
        elif self._sync_ignored:
            self.log("fcu.offboard.synchronous ignored: free-running (the fcu cannot hold the vehicle clock)")

    def _flush_sync_events(self) -> None:
        for ev in self.sync.drain_events():
            t = max(ev.t_us, 0) * 1e-6
            who = f"{ev.key[1][0]}:{ev.key[1][1]} on {ev.key[0]}" if ev.key is not None else ""
            if ev.kind == "engaged":
                self.log(f"synchronous offboard: {who} engaged at t={t:.3f} s (first stamp "
                         f"{ev.stamp_us * 1e-6:.3f} s)")
            elif ev.kind == "lapsed":
                text = (f"Synchronous offboard: no setpoint after t={ev.stamp_us * 1e-6:.3f} s for "
                        f"{ev.waited_s:.1f} s: running on without it")
                self.log(f"{text} (client {who}; offboard-loss rules apply)")
                self.streams.statustext(SEV_WARNING, text)
            elif ev.kind == "start_lapsed":
                self.log(f"synchronous offboard: no client after {ev.waited_s:.1f} s: vehicle time runs")
                self.streams.statustext(SEV_INFO, "Synchronous offboard: no client yet, vehicle time runs")
            elif ev.kind == "start_ended":
                self.log(f"synchronous offboard: {who} commands without streaming: vehicle time runs")
            elif ev.kind == "ended":
                self.log(f"synchronous offboard: {who} released at t={t:.3f} s (left OFFBOARD)")
            elif ev.kind in ("refused", "overflow"):
                why = ("stamped {:.1f} s ahead of vehicle time: time_boot_ms must be the vehicle time it is for"
                       .format((ev.stamp_us - max(ev.t_us, 0)) * 1e-6) if ev.kind == "refused"
                       else "too many messages queued")
                self._report_sync_refusal(f"Synchronous offboard: setpoint refused, {why}")

    def _report_sync_refusal(self, text: str) -> None:
        wall = time.monotonic()
        if wall - getattr(self, "_sync_refusal_at", -10.0) >= 1.0:  # at most once a second, as other refusals
            self._sync_refusal_at = wall
            self.streams.statustext(SEV_CRITICAL, text)

    def _datalink_clock(self, wall: float, heartbeat: bool = False) -> float:
        """The clock COM_DL_LOSS_T runs on (module docstring): wall time since start when free-running. In lockstep
        the time since the last GCS HEARTBEAT is the smaller of the wall and the vehicle time elapsed since it
        (the loss needs both: more than COM_DL_LOSS_T of each), as the value at that heartbeat plus that
        smaller elapsed time; ``heartbeat``: one arrives now, and the elapsed times start again from here.
        Never decreasing, so the commander can take it as a clock."""
        if not self.lockstep:
            return wall - self.boot_wall
        now = self._dl_clock + max(0.0, min(wall - self._dl_wall, self.vehicle_t - self._dl_vehicle))
        if heartbeat:
            self._dl_clock, self._dl_wall, self._dl_vehicle = now, wall, self.vehicle_t
        return now

    def _log_rejects(self) -> None:
        """One line per second at most when malformed input was dropped (counts by reason since the last line),
        and one for the parameter changes held back by `_on_param`'s rate limit."""
        wall = time.monotonic()
        if self._params_pending and wall - self._params_logged_at >= 1.0:
            self._params_logged_at, self._params_lines = wall, 0
            pending, self._params_pending = self._params_pending, {}
            self.log("more param changes (not logged one by one): " + ", ".join(
                f"{k} = {v} (x{n})" for k, (n, v) in sorted(pending.items())))
        if wall - self._rejects_logged_at < 1.0 or wall - self._rejects_checked_at < REJECTS_CHECK_S:
            return
        self._rejects_checked_at = wall  # (summing every link's counters at every servicing cost each step)
        total = {}
        for src, counter, last in ([(l.name, l.codec.rejects, l.codec.last_reject) for l in self.links]
                                   + [("plant", self.plant.codec.rejects, self.plant.codec.last_reject)]):
            for k, v in counter.items():
                total[(src, k)] = v
        new = {k: v - self._rejects_seen.get(k, 0) for k, v in total.items() if v != self._rejects_seen.get(k, 0)}
        if new:
            self._rejects_logged_at = wall
            self._rejects_seen = total
            self.log("dropped malformed input: " + ", ".join(f"{src}.{k}={v}" for (src, k), v in sorted(new.items())))

    def _on_fence_plan(self, items) -> None:
        """A new fence plan from the mission protocol: into the commander's geofence (Commander.load_fence_plan)."""
        n = self.commander.load_fence_plan(items, self.origin)
        self.streams.flush_texts()
        self.log(f"fence plan: {len(items)} items, shapes in force: {n}" if items else "fence plan cleared")

    def _receiver_datalink_clock(self, heartbeat: bool) -> float:
        return self._datalink_clock(time.monotonic(), heartbeat=heartbeat)

    def _timesync_ns(self) -> int:
        """TIMESYNC tc1: our clock, vehicle time in lockstep, else since start (ns)."""
        if self.lockstep:
            return int(self.vehicle_t * 1e9)
        return int((time.monotonic() - self.boot_wall) * 1e9)

    # ---- shutdown ------------------------------------------------------------------------------------
    def final_line(self) -> str:
        rej = {}
        for l in self.links:
            for k, v in l.rejects().items():
                rej[f"{l.name}.{k}"] = v
        for k, v in self.plant.rejects().items():
            rej[f"plant.{k}"] = v
        loop_cpu, proc_cpu = self.stats.cpu_per_step_us()
        return (f"fcu instance {self.instance} exiting: steps={self.stats.steps} t={self.vehicle_t:.3f} s "
                f"overruns={self.stats.overruns} mean_compute_us={1e6 * self.stats.sum_compute_s / max(1, self.stats.steps):.1f} "
                f"max_compute_us={1e6 * self.stats.max_compute_s:.0f} "
                f"max_compute_cpu_us={1e6 * self.stats.max_compute_cpu_s:.0f} "
                f"cpu_us_per_step={loop_cpu:.1f}/{proc_cpu:.1f} plant_duplicates={self.plant.duplicates} "
                f"plant_reordered={self.plant.reordered} "
                f"plant_restarts={self.plant.restarts} safe_commands={self.safe_sends} "
                f"adapt_saturated_skips={self.ctrl.saturated_skips} adapt_limited={self.ctrl.law.limited_steps} "
                f"attitude_setpoints={self.commander.attitude_offboard.accepted} "
                f"attitude_refused={self.commander.attitude_offboard.refused} "
                f"rejects={rej}"
                + (f" sync_waits={self.sync.waits} sync_wait_s={self.sync.wait_s:.3f} sync_lapses={self.sync.lapses} "
                   f"sync_queued={self.sync.queued} sync_refused={self.sync.refused}" if self.sync is not None else ""))

    def close(self) -> None:
        if getattr(self, "telemetry", None) is not None:
            self.telemetry.close()
            self.telemetry = None
        for l in self.links:
            l.close()
        self.plant.close()

