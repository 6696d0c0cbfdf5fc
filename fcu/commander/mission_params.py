"""PX4 parameters the mission, the geofence plan, the return and DO_REPOSITION read (issue 19). Pure data.

They are part of the fcu's table (fcu/commander/params.py `build_param_specs` appends them). Defaults and ranges are PX4's (navigator_params.c,
mission_params.c, rtl_params.c, multicopter_position_control params), except where a comment says why not.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .braking import BrakeLimits
from .params import REAL32, ParamSpec
from .reference_model import Limits


def _real(name, default, lo, hi, unit, desc):
    return ParamSpec(name, REAL32, float(default), lo, hi, unit, desc)


MISSION_PARAM_SPECS = (
    _real("NAV_ACC_RAD", 10.0, 0.05, 200.0, "m",
          "Default horizontal acceptance radius of a waypoint (used when the item's is 0 or NaN)"),
    _real("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "Vertical acceptance radius of a waypoint (multicopter)"),
    _real("MIS_YAW_ERR", 12.0, 0.0, 90.0, "deg", "Heading error within which a waypoint's yaw counts as reached"),
    _real("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s",
          "Largest horizontal speed a DO_CHANGE_SPEED or DO_REPOSITION may ask for"),
    _real("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m", "Return: climb to this height above home before returning"),
    _real("RTL_DESCEND_ALT", 30.0, 0.0, 100.0, "m", "Return: descend to this height above home before landing"),
    _real("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "s", "Return: hover this long before landing (-1: hover, do not land)"),
    _real("RTL_MIN_DIST", 10.0, 0.5, 100.0, "m",
          "Return: closer than this to the return point, return at the current altitude (no climb)"),
)


class NavigatorParams(NamedTuple):
    """What the navigator reads (SI: m, m/s, rad, s). `limits` / `takeoff_limits` / `brake`: the commander's
    reference limits (MPC_*), the takeoff climb (MPC_TKO_SPEED) and the braking (MPC_ACC_*, MPC_JERK_AUTO)."""

    acceptance_radius: float = 10.0
    altitude_acceptance: float = 0.8
    yaw_error: float = math.radians(12.0)
    takeoff_alt: float = 2.5
    land_speed: float = 0.7
    cruise_speed: float = 5.0
    max_speed: float = 12.0
    rtl_return_alt: float = 60.0
    rtl_descend_alt: float = 30.0
    rtl_land_delay: float = 0.0
    rtl_min_dist: float = 10.0
    limits: Limits = Limits()
    takeoff_limits: Limits = Limits()
    brake: BrakeLimits = BrakeLimits()


def navigator_params(params, limits: Limits, takeoff_limits: Limits, brake: BrakeLimits) -> NavigatorParams:
    """From a ParamStore (or any mapping name → value) holding the fcu table and MISSION_PARAM_SPECS; a missing
    name takes its PX4 default."""
    def P(name, default):
        return float(params[name]) if name in params else default

    return NavigatorParams(P("NAV_ACC_RAD", 10.0), P("NAV_MC_ALT_RAD", 0.8), math.radians(P("MIS_YAW_ERR", 12.0)),
                           P("MIS_TAKEOFF_ALT", 2.5), P("MPC_LAND_SPEED", 0.7), P("MPC_XY_CRUISE", 5.0),
                           P("MPC_XY_VEL_MAX", 12.0), P("RTL_RETURN_ALT", 60.0), P("RTL_DESCEND_ALT", 30.0),
                           P("RTL_LAND_DELAY", 0.0), P("RTL_MIN_DIST", 10.0), limits, takeoff_limits, brake)

