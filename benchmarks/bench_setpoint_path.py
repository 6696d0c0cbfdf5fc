"""The commander's share of the fcu's cost, piece by piece, measured so that a shared machine's load matters little:
the seed flight in one process (Commander + controller + plant/core, 500 Hz, SET_POSITION_TARGET_LOCAL_NED dicts
of the seed Lissajous at 50 Hz, geofence on, as the daemon's receiver hands them over), and each pure piece replayed
K times on that flight's own inputs, keeping the least thread CPU time of the K (the figure a quiet core gives;
preemption and cold caches only ever add to it).

Pieces (issue 14): ``on_state`` (Commander.on_state), ``sample`` (the tick's BlendedReference.sample at a new
instant), ``fence_monitor`` (the geofence breach check's computation every FENCE_CHECK_S: the reference ahead,
its stopping point, the sample now), ``decode`` (setpoint_decode of one message), ``replan`` (SetpointReference.update:
the new reference of one setpoint, from a warm memo of the current one as in the daemon), ``fence_reach``
(Commander._fence_reach: the coast and stop of the new reference). Complements bench_fcu_step.py (the real FcuApp,
sockets and all, but at the mercy of the load).

Run:  .venv/bin/python benchmarks/bench_setpoint_path.py [--seconds 8] [--repeat 9]
Prints one JSON line: per piece median / p90 / mean of the per-call minima (µs), calls, load.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SEED = os.path.join(ROOT, "configs", "scenarios", "seed_lissajous.toml")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="vehicle seconds of OFFBOARD flight")
    ap.add_argument("--repeat", type=int, default=9, help="replays per call (the least CPU time is kept)")
    args = ap.parse_args()

    from fcu.commander import Commander, LandDetector, build_param_store
    from fcu.commander import commander as commander_mod
    from fcu.commander.braking import stopping_point
    from fcu.commander.geofence import Geofence
    from fcu.commander.reference_model import state_of
    from fcu.commander.setpoint_reference import SetpointReference
    from fcu.commander.topics import VehicleCommand
    from fcu.core.controller import AdaptiveGeometricController
    from fcu.core.reference import reference_from_config
    from fcu.daemon import receiver
    from geoadapt.config import load_config
    from plant.core.plant import Plant

    cfg = load_config(SEED, [], variant="adaptive")
    cmdr = Commander(build_param_store(cfg, sysid=1), sysid=1, compid=1,
                     land_detector=LandDetector(free_space=not cfg["plant.ground.enabled"]),
                     geofence=Geofence.from_config(cfg))
    ctrl = AdaptiveGeometricController.from_config(cfg)
    plant = Plant.from_config(cfg)
    plant.release()
    ref = reference_from_config(cfg)
    dt = 1.0 / cfg["fcu.rate_hz"]
    K = max(1, args.repeat)
    cpu = time.thread_time_ns
    mins: dict[str, list[float]] = {}

    def least(name, f, setup=lambda: None):
        """Keep the least thread CPU time of K calls f(setup()) (setup not timed)."""
        best = None
        for _ in range(K):
            arg = setup()
            c0 = cpu()
            f(arg)
            c = cpu() - c0
            best = c if best is None else min(best, c)
        mins.setdefault(name, []).append(best / 1000.0)

    def cold(r):
        r._last_sample = r._last_state = (None, None)  # a fresh instant: no memo

    def decode(msg, attitude, sysid, compid, _orig=receiver.decode_setpoint):
        least("decode", lambda _: _orig(msg, attitude, sysid, compid))
        return _orig(msg, attitude, sysid, compid)

    def update(self, now, current, sp, limits, _orig=SetpointReference.update):
        state_of(current, now)  # the daemon's tick sampled `now` already: the current reference's memo is warm
        least("replan", lambda twin: _orig(twin, now, current, sp, limits), lambda: copy.copy(self))
        return _orig(self, now, current, sp, limits)

    def fence_reach(self, now, r, _orig=commander_mod.Commander._fence_reach):
        least("fence_reach", lambda _: _orig(self, now, r), lambda: cold(r))
        cold(r)
        return _orig(self, now, r)

    receiver.decode_setpoint = decode
    SetpointReference.update = update
    commander_mod.Commander._fence_reach = fence_reach
    on_state = commander_mod.Commander.on_state

    def setpoint(t):
        s = ref.sample(t)
        return dict(target_system=1, target_component=1, coordinate_frame=1, type_mask=0, x=s.x[0], y=s.x[1],
                    z=s.x[2], vx=s.v[0], vy=s.v[1], vz=s.v[2], afx=s.a[0], afy=s.a[1], afz=s.a[2], yaw=s.yaw,
                    yaw_rate=s.yaw_rate)

    last_f = None
    n = int(round(args.seconds / dt))
    fence_every = int(round(commander_mod.FENCE_CHECK_S / dt))
    for i in range(n):
        t = i * dt
        st = plant.state
        x, v, q, w = tuple(st.position), tuple(st.velocity), tuple(st.attitude), tuple(st.body_rates)
        least("on_state", lambda twin: on_state(twin, t, x, v, q, w), lambda: copy.copy(cmdr))
        on_state(cmdr, t, x, v, q, w)
        if i == 5:
            for c, p in ((176, (1, 6, 0, 0, 0, 0, 0)), (400, (1, 0, 0, 0, 0, 0, 0))):
                cmdr.handle_command(t, VehicleCommand.of(c, p, (245, 190), (1, 1), 0))
        r = cmdr.reference
        if cmdr.armed and r._rest_sample is None:
            least("sample", lambda _: r.sample(t), lambda: cold(r))
            if i % fence_every == 0:
                brake = cmdr._brake_limits()
                least("fence_monitor", lambda _: (stopping_point(r.state(t + commander_mod.FENCE_CHECK_S), brake,
                                                                 commander_mod.BLEND_T_MIN), r.sample(t)),
                      lambda: cold(r))
            cold(r)
        tick = cmdr.tick(t, thrust=last_f, hover_thrust=ctrl.law.m_hat * ctrl.g)
        if i % 10 == 0:  # 50 Hz setpoints, after the tick (the daemon services the links between steps)
            receiver.deliver_setpoint(cmdr, t, setpoint(t))
        if tick.armed:
            out = ctrl.step(x, v, q, w, tick.sample, dt, adapt=tick.adapt_allowed)
            motors, last_f = out.mix.commands, out.tracking.f
        else:
            motors = (0.0,) * 4
        plant.step(motors, dt)
    assert cmdr.armed and cmdr.nav_state.name == "OFFBOARD", "not flying OFFBOARD"
    out = {"repeat": K, "load": os.getloadavg()[0]}
    for name, v in mins.items():
        v = v[len(v) // 10:]  # the first tenth warms up (engaging, the first long blends)
        out[name] = {"calls": len(v), "median_us": round(statistics.median(v), 1),
                     "p90_us": round(sorted(v)[int(0.9 * len(v))], 1), "mean_us": round(statistics.fmean(v), 1)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
