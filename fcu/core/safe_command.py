"""The open-loop safe motor command for a lost state feed (issue 7). Pure: no sockets, clocks or globals.

Without a vehicle state the controller has nothing to close a loop on, so the fcu flies open loop:

- **Level**: four equal motor thrusts, i.e. zero body torque M = 0 (mixer.py's allocation with M = 0).
  That is as level as an open loop can be: the attitude and body rates the vehicle had when the feed
  was lost are kept (nothing damps them); a vehicle that was hovering stays about level.
- **Slow descent**: the collective thrust is the hover estimate reduced by a fraction δ,

      f(τ) = m̂ g (1 − δ(τ)),   τ = time since the loss was declared (s),

  where δ = +a_d / g while the vehicle speeds up from its last known vertical velocity v_z0 (NED, +down)
  to the descent speed v_d, i.e. for τ < (v_d − v_z0) / a_d, and δ = 0 afterwards (it coasts down at
  v_d). If it was already descending faster than v_d, δ = −a_d / g (more thrust) for (v_z0 − v_d) / a_d.
  With thrust along −R e3 and gravity +g e3 (NED, e3 down), a level vehicle of true mass m accelerates
  down at g − f/m = g (m − m̂ (1 − δ)) / m: the profile is exact only when m̂ = m; a low estimate
  descends faster (measured in tests/test_failsafe_state_lost.py).
- **Zero** on the ground or disarmed: motors stopped, nothing to hold up.

Every input is checked: a non-finite or non-positive m̂ or g, a non-finite τ, or any NaN gives zero
commands — NaN never reaches a motor. Thrusts are clamped to the rotor range [T_min, T_max] and mapped to
normalised commands with the mixer's inverse thrust curve (PX4 THR_MDL_FAC).
"""
from __future__ import annotations

import math

ZERO4 = (0.0, 0.0, 0.0, 0.0)


def descent_fraction(lost_for_s: float, g: float, descent_accel_g: float, descent_speed: float,
                     vz0: float = 0.0) -> float:
    """δ(τ) of the module docstring: the fraction of the hover thrust taken off at time τ = lost_for_s.

    descent_accel_g: a_d / g (dimensionless, ≥ 0); descent_speed: v_d (m/s, ≥ 0, +down); vz0: the last
    known NED vertical velocity (m/s, +down). Returns 0 for a non-finite input.
    """
    if not (math.isfinite(lost_for_s) and math.isfinite(g) and math.isfinite(descent_accel_g)
            and math.isfinite(descent_speed) and math.isfinite(vz0)) or g <= 0.0 or descent_accel_g <= 0.0:
        return 0.0
    a = descent_accel_g * g
    dv = descent_speed - vz0  # > 0: must speed up downwards (less thrust)
    if not a > 0.0 or lost_for_s < 0.0 or lost_for_s * a >= abs(dv):  # (a may underflow to 0)
        return 0.0
    return descent_accel_g if dv > 0.0 else -descent_accel_g


def safe_thrust(m_hat: float, g: float, lost_for_s: float, descent_accel_g: float = 0.05,
                descent_speed: float = 0.5, vz0: float = 0.0) -> float:
    """Collective thrust f (N) of the safe command while airborne; 0.0 for invalid input."""
    if not (math.isfinite(m_hat) and math.isfinite(g)) or m_hat <= 0.0 or g <= 0.0:
        return 0.0
    f = m_hat * g * (1.0 - descent_fraction(lost_for_s, g, descent_accel_g, descent_speed, vz0))
    return f if math.isfinite(f) and f > 0.0 else 0.0


def safe_motor_commands(m_hat: float, g: float, mixer, lost_for_s: float, *, armed: bool = True,
                        on_ground: bool = False, descent_accel_g: float = 0.05, descent_speed: float = 0.5,
                        vz0: float = 0.0) -> tuple:
    """The 4 normalised motor commands (PX4 quad-X order) to send while the state feed is lost.

    m_hat: last mass estimate (kg); g: gravity (m/s²); mixer: `fcu.core.mixer.QuadXMixer` (rotor range
    and thrust curve); lost_for_s: time since the loss was declared (s); armed / on_ground: the commander's
    view (zeros unless armed and airborne); descent_accel_g, descent_speed, vz0: see `descent_fraction`.
    """
    if not armed or on_ground:
        return ZERO4
    f = safe_thrust(m_hat, g, lost_for_s, descent_accel_g, descent_speed, vz0)
    if f <= 0.0:
        return ZERO4
    T = min(max(0.25 * f, mixer.T_min), mixer.T_max)  # equal motors: M = 0
    u = mixer.thrust_to_command(T)
    if not math.isfinite(u):
        return ZERO4
    return (u, u, u, u)
