"""The fcu's Zenoh telemetry: one call per control tick queues every topic of geoadapt/<N>/fcu/.

The session is a router listening on tcp/127.0.0.1:(7447 + N); the plant connects to it as a client and tools
as clients (or peers), so one endpoint gives a tool both daemons' keys. Publishing never blocks the loop: encoded
samples go into TelemetryPublisher's bounded queue, drained by its own thread (drops are counted and
published in fcu/timing). Frames and units as everywhere: NED/FRD, SI, quaternions w-x-y-z, timestamps =
vehicle time in µs.
"""
from __future__ import annotations

import math

from fcu.core.inertia import J_bar
from geoadapt.telemetry.keys import daemon_prefix
from geoadapt.telemetry.publisher import TelemetryPublisher
from geoadapt.telemetry.schema import declare_schema_queryable
from geoadapt.telemetry.session import daemon_config, declare_liveliness_token, parse_endpoints, telemetry_endpoint
from geoadapt.telemetry.types import FCU_TOPICS, TOPIC_TYPES

NAN3 = (math.nan, math.nan, math.nan)
ZERO3 = (0.0, 0.0, 0.0)
ZERO4 = (0.0, 0.0, 0.0, 0.0)
NAN8 = (math.nan,) * 8
# fcu/status failsafe_flags bits (VehicleStatus.msg leaves their meaning to the fcu; new bits only get added)
OFFBOARD_LOST, STATE_LOST, ACTION_PENDING, GCS_LOST, DATALINK_FAILSAFE = 1, 2, 4, 8, 16
GEOFENCE_FAILSAFE, ESTIMATOR_FAILSAFE = 32, 64


def failsafe_bits(fs) -> int:
    """fcu/status failsafe_flags from a commander FailsafeFlags: 1 offboard signal lost (OFFBOARD fell back
    to Hold), 2 vehicle state lost, 4 a failsafe action pending (holding for COM_FAIL_ACT_T), 8 GCS
    connection lost (no GCS HEARTBEAT for COM_DL_LOSS_T), 16 the NAV_DLL_ACT failsafe took over, 32 the
    geofence action GF_ACTION took over, 64 the estimator health monitor tripped (adaptation stopped)."""
    return ((OFFBOARD_LOST if fs.offboard_lost else 0) | (STATE_LOST if fs.state_lost else 0)
            | (ACTION_PENDING if fs.action_pending else 0) | (GCS_LOST if fs.gcs_lost else 0)
            | (DATALINK_FAILSAFE if fs.datalink else 0) | (GEOFENCE_FAILSAFE if fs.geofence else 0)
            | (ESTIMATOR_FAILSAFE if fs.estimator else 0))


def _enc(topic):
    return TOPIC_TYPES[topic].encoder


class FcuTelemetry:
    def __init__(self, cfg, instance: int, log=print):
        import zenoh

        self.endpoint = telemetry_endpoint(instance, cfg["link.zenoh_port_base"], cfg["link.host"])
        # fcu.telemetry.connect: link this router to others (a fleet's one key space, session.py)
        self.connect = parse_endpoints(cfg.get("fcu.telemetry.connect"))
        self.session = zenoh.open(daemon_config(instance, "fcu", cfg["link.zenoh_port_base"], cfg["link.host"],
                                                connect=self.connect))
        if self.connect:
            log(f"telemetry: router {self.endpoint} also connects to {', '.join(self.connect)}")
        try:
            self.token = declare_liveliness_token(self.session, instance, "fcu")
            self.queryable = declare_schema_queryable(self.session, instance)
            # lockstep has no deadline: a starved drain thread slows vehicle time rather than losing samples
            self.pub = TelemetryPublisher(self.session, daemon_prefix(instance, "fcu"),
                                          period_s=1.0 / cfg["fcu.rate_hz"], lossless=bool(cfg["fcu.lockstep"]))
            self.pub.declare([t.split("/", 1)[1] for t in FCU_TOPICS])
        except Exception:
            self.session.close()
            raise
        self.e_state, self.e_ref, self.e_att = _enc("fcu/state"), _enc("fcu/reference"), _enc("fcu/attitude_reference")
        self.e_err, self.e_ctl, self.e_mot = _enc("fcu/errors"), _enc("fcu/control"), _enc("fcu/actuator_motors")
        self.e_est, self.e_tim, self.e_sta = _enc("fcu/estimate"), _enc("fcu/timing"), _enc("fcu/status")
        self.log = log

    def publish_tick(self, t, st, ref, out, tick, ctrl, stats, dt, custom_mode=0) -> None:
        """Every fcu/ topic of one control tick that a subscriber matches (TelemetryPublisher.wants: a sample
        nobody receives is not encoded), queued in one burst (TelemetryPublisher.publish_many)."""
        want = self.pub.wanted.get
        ts = int(round(t * 1e6))
        items = []
        if want("state", True):
            items.append(("state", self.e_state(ts, st.t_usec, 1, st.x, st.q, 1, st.v, st.w, NAN3, NAN3, NAN3, 0,
                                                100)))
        law = ctrl.law
        if out is not None:
            tr = out.tracking
            mix = out.mix
            if want("reference", True):
                items.append(("reference", self.e_ref(ts, ref.x, ref.v, ref.a, ref.j, ref.yaw, ref.yaw_rate)))
            if want("attitude_reference", True):
                Rd = tr.Rd
                b1 = (math.cos(ref.yaw), math.sin(ref.yaw), 0.0)
                items.append(("attitude_reference", self.e_att(ts, b1, Rd[0] + Rd[1] + Rd[2], tr.Omega_d,
                                                               tr.Omega_d_dot)))
            if want("errors", True):
                items.append(("errors", self.e_err(ts, tr.e_x, tr.e_v, tr.e_R, tr.e_W, out.e1, out.e2)))
            if want("control", True):
                items.append(("control", self.e_ctl(ts, tr.f, tr.M, mix.thrusts, mix.commands, mix.saturated,
                                                    mix.yaw_limited)))
            motors = mix.commands
        else:
            motors = ZERO4
        if want("actuator_motors", True):
            items.append(("actuator_motors", self.e_mot(ts, st.t_usec, 0, motors + NAN8)))
        if want("estimate", True):
            if out is not None:
                B = out.B3
                Bflat = (B[0][0], B[0][1], B[0][2], 0.0, B[1][0], B[1][1], B[1][2], 0.0, B[2][0], B[2][1], B[2][2],
                         0.0, 0.0, 0.0, 0.0, out.B44)
            else:
                Bflat = (0.0,) * 16
            eig4 = tuple(sorted(_eig_sym3(law.Sigma_hat) + (law.m_hat,)))
            adapting = bool(out is not None and tick.adapt_allowed and law.gains.enabled)
            if law.composite:
                items.append(("estimate", self.e_est(ts, law.m_hat, J_bar(law.J_hat), eig4, Bflat, adapting, 1,
                                                     law.prediction_error, law.prediction_error_force,
                                                     law.information_min_eig, law.kept_directions)))
            else:
                items.append(("estimate", self.e_est(ts, law.m_hat, J_bar(law.J_hat), eig4, Bflat, adapting, 0,
                                                     ZERO3, ZERO3, 0.0, 0)))
        if want("timing", True):
            # the drops counted once this tick's samples before it are queued (as when each was published in turn)
            dropped = self.pub.dropped_after(len(items))
            items.append(("timing", self.e_tim(ts, dt, stats.compute_s, stats.overruns, stats.steps, dropped)))
        if want("status", True):
            fs = tick.failsafe
            items.append(("status", self.e_sta(ts, tick.armed, int(tick.nav_state), custom_mode, fs.active,
                                               failsafe_bits(fs), int(tick.landed_state))))
        if items:
            self.pub.publish_many(items)

    def publish_failsafe(self, t, t_usec, motors, armed, nav_state, custom_mode, fs, landed_state) -> None:
        """Outside control ticks (the state feed is lost): fcu/actuator_motors with the safe command and
        fcu/status. t: vehicle time (s; in lockstep it stands still while the plant is silent)."""
        ts = int(round(t * 1e6))
        self.pub.publish("actuator_motors", self.e_mot(ts, t_usec, 0, tuple(motors) + NAN8))
        self.pub.publish("status", self.e_sta(ts, armed, int(nav_state), custom_mode, fs.active, failsafe_bits(fs),
                                              int(landed_state)))

    def close(self) -> None:
        try:
            self.pub.close()
        finally:
            self.session.close()


def _eig_sym3(S):
    """Eigenvalues of a symmetric 3x3 (closed form, Smith 1961): cheaper than numpy at this size."""
    a, b, c = S[0]
    d, e, f = S[1][1], S[1][2], S[2][2]
    p1 = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    if p1 < 1e-30:
        return (a, d, f)
    p2 = (a - q) ** 2 + (d - q) ** 2 + (f - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    # B = (S - qI)/p, r = det(B)/2
    ba, bd, bf = (a - q) / p, (d - q) / p, (f - q) / p
    bb, bc, be = b / p, c / p, e / p
    r = 0.5 * (ba * (bd * bf - be * be) - bb * (bb * bf - be * bc) + bc * (bb * be - bd * bc))
    r = max(-1.0, min(1.0, r))
    phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return (e1, 3.0 * q - e1 - e3, e3)


def make_telemetry(cfg, instance, log):
    try:
        return FcuTelemetry(cfg, instance, log)
    except Exception as e:  # telemetry must never stop the controller from flying
        log(f"telemetry disabled: {e!r}")
        return None

