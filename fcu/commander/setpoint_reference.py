"""The OFFBOARD reference: streamed `TrajectorySetpoint`s turned into a smooth (C⁴) reference.

Per axis (x, y, z NED and yaw), for a setpoint that arrived at vehicle time t_k (τ = t − t_k):

- position given (+ velocity, + acceleration as feed-forwards; NaN velocity/acceleration → 0):
      tail x(t) = p + v τ + ½ a τ²,  v(t) = v + a τ,  a(t) = a        (level 0)
- velocity only: the position integrates the commanded velocity from where the reference is when the
  setpoint arrives (level 1; acceleration feed-forward if given);
- acceleration only: likewise doubly integrated (level 2);
- nothing on an axis (e.g. vz ignored): that axis brakes to a stop and holds (level 1 with v = 0).
- yaw given: ψ(t) = ψ_sp + ψ̇_sp τ (yaw_rate NaN → 0); yaw NaN and yaw_rate given: the yaw integrates
  the rate; both NaN: keep the current yaw (a smooth stop of any turn).

Jerk and snap of the tails are zero. Each new setpoint re-plans from the current reference with a
C⁴ blend (`reference_model.plan`), normally over t_min (0.5 s): for a 20-50 Hz stream of a smooth
trajectory the mismatch at each arrival is O(jerk·dt²), so the reference follows the stream with
sub-millimetre ripple and recovers a smooth acceleration even when the stream carries none. A large
jump (e.g. the first setpoint after engaging) stretches the blend so the limits hold.

A resend of an identical setpoint (MAVSDK repeats the last one at 20 Hz) is the *same* setpoint: it
keeps its original arrival time, so the extrapolation p + v τ continues instead of restarting.

Position-only setpoints (no velocity, no acceleration) go through the reference model, with one
refinement so that a position-only *stream* does not lag: if consecutive position-only setpoints
arrive ≤ STREAM_GAP apart and the implied speed |Δp|/Δt is plausible (≤ `stream_speed`), the target
is treated as moving at that finite-difference velocity (level 0 with v = Δp/Δt, re-planned at each
arrival; yaw likewise with Δψ/Δt if its implied rate is ≤ `stream_yaw_rate`). Otherwise (the first
one, a jump, or a stream that stopped) it is a goto: a minimum-snap move to rest at the target
within the speed limits — not re-planned while the same target keeps arriving.

Heading limits of a stream: PX4 flies an OFFBOARD yaw setpoint as it comes; the auto-mode limits
MPC_YAWRAUTO_MAX / MPC_YAWRAUTO_ACC (`Limits.yaw_rate`, `yaw_acc`) apply to its own plans (takeoff, goto,
hold), and the rate controller caps the yaw rate at MC_YAWRATE_MAX (200 °/s by default;
PX4 src/modules/mc_rate_control/mc_rate_control_params.c). So streamed setpoints are blended under
`offboard_limits`: that rate cap and no acceleration limit (still C⁴, over t_min at least); a position-only
goto keeps the auto limits. With the auto limits a stream whose heading
accelerates faster than MPC_YAWRAUTO_ACC (0.35 rad/s²; the excitation scenario's 1 rad at 1.5 rad/s needs
2.25) made every re-plan stretch its blend; the lag grew past π, the next target unwrapped to the next
branch and the reference ran away by thousands of radians; and engaging on a heading turning faster than
MPC_YAWRAUTO_MAX planned a catch-up of 417 s (tests/test_commander_reference.py).
"""
from __future__ import annotations

import math

from .reference_model import (ACCELERATION, POSITION, VELOCITY, AxisCommand, BlendedReference, Limits, plan,
                              wrap_pi)
from .setpoint import TrajectorySetpoint

MC_YAWRATE_MAX = math.radians(200.0)  # rad/s: PX4's default yaw-rate cap of the rate controller
STREAM_GAP = 0.5  # s: position-only setpoints further apart than this are separate gotos
STREAM_EPS = 1e-4  # m (rad for yaw): smaller changes count as "the same target"


def _finite(x) -> bool:
    return x == x and not math.isinf(x)


def axis_commands(sp: TrajectorySetpoint, vel_override=None, yaw_rate_override=None) -> list:
    """The four AxisCommands a setpoint commands (see the module docstring).

    vel_override: per-axis velocity feed-forward for position axes without one (finite-difference
    velocity of a position-only stream); yaw_rate_override likewise for a given yaw.
    """
    cmds = []
    for i in range(3):
        p, v, a = sp.position[i], sp.velocity[i], sp.acceleration[i]
        a_ff = a if _finite(a) else 0.0
        if _finite(p):
            v_ff = v if _finite(v) else (vel_override[i] if vel_override is not None else 0.0)
            cmds.append(AxisCommand(POSITION, p, v_ff, a_ff))
        elif _finite(v):
            cmds.append(AxisCommand(VELOCITY, 0.0, v, a_ff))
        elif _finite(a):
            cmds.append(AxisCommand(ACCELERATION, 0.0, 0.0, a))
        else:
            cmds.append(AxisCommand(VELOCITY, 0.0, 0.0, 0.0))
    yaw, rate = sp.yaw, sp.yaw_rate
    if _finite(yaw):
        r = rate if _finite(rate) else (yaw_rate_override if yaw_rate_override is not None else 0.0)
        cmds.append(AxisCommand(POSITION, yaw, r, 0.0))
    elif _finite(rate):
        cmds.append(AxisCommand(VELOCITY, 0.0, rate, 0.0))
    else:
        cmds.append(AxisCommand(VELOCITY, 0.0, 0.0, 0.0))
    return cmds


def offboard_limits(limits: Limits) -> Limits:
    """The limits a streamed setpoint is blended under: the heading as PX4 flies an OFFBOARD yaw (module
    docstring), the position axes unchanged."""
    v_xy, v_up, v_down, a_xy, a_up, a_down, yaw_rate, _, t_min = limits  # _replace's values, without its cost
    return Limits(v_xy, v_up, v_down, a_xy, a_up, a_down, max(yaw_rate, MC_YAWRATE_MAX), math.inf, t_min)


def _position_only(sp: TrajectorySetpoint) -> bool:
    return sp.has_position and not sp.has_velocity and not sp.has_acceleration


class SetpointReference:
    """Stateful builder of the OFFBOARD reference from accepted setpoints (pure: time is passed in).

    `engage(now, current, sp, t_arrival, limits)` starts (OFFBOARD engaged, armed) from the current
    reference with the latest setpoint; `update(now, current, sp, limits)` applies a new one that
    arrived at `now`. Both return the reference to fly (a `BlendedReference`; possibly `current`
    itself when nothing changed).
    """

    def __init__(self, stream_speed: float = 10.0, stream_yaw_rate: float = math.radians(120.0)):
        self.stream_speed = float(stream_speed)
        self.stream_yaw_rate = float(stream_yaw_rate)
        self._last = None  # (setpoint, arrival time) of the setpoint being flown
        self._prev_pos_only = None  # (arrival time, setpoint) of the previous position-only setpoint

    def copy(self) -> "SetpointReference":
        """A shallow copy (what copy.copy makes: a new instance with the same attributes), ~10x cheaper: the
        commander plans every setpoint on one, so that a refused setpoint leaves the stream state untouched."""
        twin = type(self).__new__(type(self))
        twin.__dict__.update(self.__dict__)
        return twin

    def engage(self, now, current, sp: TrajectorySetpoint, t_arrival, limits: Limits) -> BlendedReference:
        self._last = None
        self._prev_pos_only = None
        return self._apply(now, current, sp, t_arrival, limits)

    def update(self, now, current, sp: TrajectorySetpoint, limits: Limits) -> BlendedReference:
        return self._apply(now, current, sp, now, limits)

    def _apply(self, now, current, sp, t_arr, limits):
        if _position_only(sp):
            return self._apply_position_only(now, current, sp, t_arr, limits)
        self._prev_pos_only = None
        if self._last is not None and sp.same_as(self._last[0]):
            return current  # a resend: keep flying the same tail, anchored at its first arrival
        self._last = (sp, t_arr)
        return plan(now, current, axis_commands(sp), t_arr, offboard_limits(limits), kind="offboard")

    def _apply_position_only(self, now, current, sp, t_arr, limits):
        prev = self._prev_pos_only
        self._prev_pos_only = (t_arr, sp)
        vel = None
        yaw_rate = None
        if prev is not None:
            dt = t_arr - prev[0]
            psp = prev[1]
            same_axes = all(_finite(a) == _finite(b) for a, b in zip(sp.position, psp.position))
            if 0.0 < dt <= STREAM_GAP and same_axes:
                dp = [a - b if _finite(a) else 0.0 for a, b in zip(sp.position, psp.position)]
                dist = math.sqrt(sum(d * d for d in dp))
                if STREAM_EPS < dist <= self.stream_speed * dt:
                    vel = [d / dt for d in dp]
                if _finite(sp.yaw) and _finite(psp.yaw):
                    dpsi = wrap_pi(sp.yaw - psp.yaw)
                    if STREAM_EPS < abs(dpsi) <= self.stream_yaw_rate * dt:
                        yaw_rate = dpsi / dt
            elif dt == 0.0 and self._last is not None and self._last[0].same_as(sp):
                return current  # the same message twice in one instant
        if vel is None and yaw_rate is None:
            # a goto: plan once per distinct target
            if self._last is not None and self._last[1] == "goto" and sp.same_as(self._last[0]):
                return current
            self._last = (sp, "goto")
            return plan(now, current, axis_commands(sp), now, limits, kind="goto",
                        target=tuple(sp.position) if all(_finite(c) for c in sp.position) else None,
                        target_yaw=sp.yaw if _finite(sp.yaw) else None)
        self._last = (sp, t_arr)
        return plan(now, current, axis_commands(sp, vel, yaw_rate), t_arr, offboard_limits(limits), kind="offboard")
