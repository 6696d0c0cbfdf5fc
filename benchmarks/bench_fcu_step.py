"""The fcu's cost per control step, in one process: the real FcuApp (its sockets, commander, controller, streams)
stepped on states from an in-process plant, with an offboard client streaming the seed trajectory over UDP.

Measures thread CPU time (time.thread_time) around each control step (`FcuApp._on_state`) and around each
servicing of the GCS links (`FcuApp._service_gcs`), so the figure does not depend much on the machine's load
(wall time on a shared 2-core machine does). No plant daemon, no Zenoh: what is left is the fcu's own work.

Run:  .venv/bin/python benchmarks/bench_fcu_step.py --seconds 20 --instance 40 [--telemetry] [--phases]
Prints one JSON line: steps, mean / median / p99 CPU µs per control step, CPU µs per GCS service, load.
``--phases`` splits each control step by phase (issue 14), median, p99 and mean CPU µs each: ``commander``
(``commander_state``, Commander.on_state, plus ``commander_tick``, Commander.tick), ``controller`` (the control
law and adaptive update), ``send`` (the actuator datagram), ``streams`` (GCS streams: most steps send nothing, one
in five services a 10 ms slot, so the mean and p99 say more than the median), ``telemetry`` (queueing the tick's
Zenoh samples, with ``--telemetry``; no subscriber; the encoding runs on the publisher's drain thread, which thread
CPU time of the loop does not count), ``other`` (the rest of the step: bookkeeping, health monitor, sync release,
and the wrappers that time the phases); and ``receive`` is the GCS links' servicing (datagrams in, decode,
handling: one setpoint, its re-plan and its geofence check), per servicing at 50 Hz, split into ``receive_link``
(GcsPort.receive: the socket and the MAVLink parser), ``receive_decode`` (setpoint_decode.py: PX4's reading of the
message), ``receive_replan`` (SetpointReference.update/engage: the new reference), ``receive_fence`` (the geofence
reach check: Commander._fence_reach, the stop of the coasting reference) and ``receive_other`` (the rest: routing,
the static fence check, the commander's bookkeeping, the wrappers). The phase wrappers add a few µs to the step:
compare whole-step figures with runs without ``--phases``.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SEED = os.path.join(ROOT, "configs", "scenarios", "seed_lissajous.toml")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="vehicle seconds of OFFBOARD flight")
    ap.add_argument("--instance", type=int, default=40)
    ap.add_argument("--set", action="append", default=[], help="extra config override")
    ap.add_argument("--telemetry", action="store_true", help="publish telemetry (the fcu's Zenoh router)")
    ap.add_argument("--phases", action="store_true", help="split the step's CPU time by phase")
    args = ap.parse_args()

    from pymavlink.dialects.v20 import common as mav

    from fcu.core.reference import reference_from_config
    from fcu.daemon.app import FcuApp
    from fcu.daemon.plant_port import PlantState
    from geoadapt.config import load_config
    from plant.core.plant import Plant

    cfg = load_config(SEED, [f"fcu.telemetry.enabled={str(args.telemetry).lower()}", *args.set], variant="adaptive")
    app = FcuApp(cfg, args.instance, log=lambda *a, **k: None, telemetry=args.telemetry)
    plant = Plant.from_config(cfg)
    plant.release()
    ref = reference_from_config(cfg)
    dt = 1.0 / cfg["fcu.rate_hz"]
    period_us = int(round(dt * 1e6))
    sysid = 1 + args.instance
    fcu_addr = (cfg["link.host"], cfg["link.offboard_local_port_base"] + args.instance)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((cfg["link.host"], 0))
    link = mav.MAVLink(None, srcSystem=245, srcComponent=190)

    def send(msg):
        sock.sendto(msg.pack(link), fcu_addr)

    def setpoint(t):
        s = ref.sample(t)
        send(mav.MAVLink_set_position_target_local_ned_message(
            int(t * 1000), sysid, 1, mav.MAV_FRAME_LOCAL_NED, 0, *s.x, *s.v, *s.a, s.yaw, s.yaw_rate))

    def state(k):
        st = plant.state
        return PlantState(k * period_us, tuple(st.position), tuple(st.attitude), tuple(st.velocity),
                          tuple(st.body_rates))

    cpu = time.thread_time
    step_us, service_us = [], []
    k = 0
    phase_now: dict[str, float] = {}
    phase_us: dict[str, list[float]] = {}

    def timed(obj, attr, name):
        """Wrap obj.attr so that its CPU time adds to this step's phase `name`."""
        f = getattr(obj, attr)

        def wrapper(*a, **kw):
            c0 = cpu()
            try:
                return f(*a, **kw)
            finally:
                phase_now[name] = phase_now.get(name, 0.0) + cpu() - c0
        setattr(obj, attr, wrapper)

    svc_now: dict[str, float] = {}
    svc_us: dict[str, list[float]] = {}

    def timed_svc(owner, attr, name):
        """Wrap owner.attr (a class: every instance, e.g. the copies on_trajectory_setpoint plans on; or a module)
        so that its CPU time adds to this GCS servicing's part `name`."""
        f = getattr(owner, attr)

        def wrapper(*a, **kw):
            c0 = cpu()
            try:
                return f(*a, **kw)
            finally:
                svc_now[name] = svc_now.get(name, 0.0) + cpu() - c0
        setattr(owner, attr, wrapper)

    if args.phases:
        from fcu.commander.commander import Commander
        from fcu.commander.setpoint_reference import SetpointReference
        from fcu.daemon import receiver as receiver_mod
        from fcu.daemon.gcs_port import GcsPort
        timed_svc(GcsPort, "receive", "receive_link")
        timed_svc(receiver_mod, "decode_setpoint", "receive_decode")
        timed_svc(SetpointReference, "update", "receive_replan")
        timed_svc(SetpointReference, "engage", "receive_replan")
        timed_svc(Commander, "_fence_reach", "receive_fence")
        timed(app.commander, "on_state", "commander_state")
        timed(app.commander, "tick", "commander_tick")
        timed(app.ctrl, "step", "controller")
        timed(app.plant, "send_actuators", "send")
        timed(app.streams, "service", "streams")
        if app.telemetry is not None:
            timed(app.telemetry, "publish_tick", "telemetry")

    def step(measure):
        nonlocal k
        st = state(k)
        phase_now.clear()
        c0 = cpu()
        app._on_state(st, budget_s=0.0)
        c1 = cpu()
        if measure:
            step_us.append((c1 - c0) * 1e6)
            if args.phases:
                for name in ("commander_state", "commander_tick", "controller", "send", "streams", "telemetry"):
                    phase_us.setdefault(name, []).append(phase_now.get(name, 0.0) * 1e6)
                phase_us.setdefault("commander", []).append(
                    (phase_now.get("commander_state", 0.0) + phase_now.get("commander_tick", 0.0)) * 1e6)
                phase_us.setdefault("other", []).append((c1 - c0 - sum(phase_now.values())) * 1e6)
        plant.step(app.last_motors, dt)
        k += 1

    def service(measure):
        time.sleep(0.0005)  # let the datagrams arrive
        svc_now.clear()
        c0 = cpu()
        app._service_gcs()
        c1 = cpu()
        if measure:
            service_us.append((c1 - c0) * 1e6)
            if args.phases:
                for name in ("receive_link", "receive_decode", "receive_replan", "receive_fence"):
                    svc_us.setdefault(name, []).append(svc_now.get(name, 0.0) * 1e6)
                svc_us.setdefault("receive_other", []).append((c1 - c0 - sum(svc_now.values())) * 1e6)

    try:
        setpoint(0.0)
        service(False)
        step(False)
        send(mav.MAVLink_command_long_message(sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        send(mav.MAVLink_command_long_message(sysid, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        service(False)
        n = int(round(args.seconds / dt))
        for i in range(n):
            t = k * dt
            if i % 10 == 0:  # 50 Hz setpoints, as gcs flies
                setpoint(t)
                service(True)
            step(i > n // 10)  # the first tenth warms up
        assert app.commander.armed and app.commander.nav_state.name == "OFFBOARD", "not flying OFFBOARD"
    finally:
        sock.close()
        app.close()
    st = plant.state
    err = max(abs(a - b) for a, b in zip(st.position, ref.sample(k * dt).x))
    out = {"steps": len(step_us), "mean_step_cpu_us": round(statistics.fmean(step_us), 1),
           "median_step_cpu_us": round(statistics.median(step_us), 1),
           "p99_step_cpu_us": round(sorted(step_us)[int(0.99 * len(step_us))], 1),
           "mean_service_cpu_us": round(statistics.fmean(service_us), 1),
           "final_position_error_m": round(err, 4), "load": os.getloadavg()[0]}
    if args.phases:
        def p99(v):
            return sorted(v)[int(0.99 * len(v))]
        phases = {k: {"median_us": round(statistics.median(v), 1), "p99_us": round(p99(v), 1),
                      "mean_us": round(statistics.fmean(v), 1)}
                  for k, v in phase_us.items() if any(v)}
        phases["receive"] = {"median_us": round(statistics.median(service_us), 1),
                             "p99_us": round(p99(service_us), 1), "mean_us": round(statistics.fmean(service_us), 1),
                             "per": "GCS servicing (50 Hz), one setpoint each"}
        for k, v in svc_us.items():
            phases[k] = {"median_us": round(statistics.median(v), 1), "p99_us": round(p99(v), 1),
                         "mean_us": round(statistics.fmean(v), 1)}
        out["phases"] = phases
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
