"""Builders for the messages the fcu sends on its GCS links, filled as PX4 fills them.

Pure: each function takes a pymavlink ``MAVLink`` object (for its ``*_encode`` methods) and plain
values, and returns a message object. Frames: LOCAL_* messages are NED (m, m/s); attitude quaternions
are w-x-y-z body FRD -> NED; GLOBAL_* positions come from a flat-earth projection about the configured
geodetic origin (fine over the few hundred metres a SITL flies).
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

EARTH_RADIUS_M = 6371000.0

# SYS_STATUS sensor bits PX4 reports for a healthy multicopter with an external position source.
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
           | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION)
PREARM_CHECK = mav.MAV_SYS_STATUS_PREARM_CHECK

# AUTOPILOT_VERSION capabilities PX4 advertises (protocol-facts §3.7: 58607).
PX4_CAPABILITIES = 58607
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "1.15.0 official"-compatible numbering


def ned_to_geodetic(origin, x, y, z):
    """(lat deg, lon deg, alt m AMSL) of NED (x, y, z) relative to origin (lat0, lon0, alt0)."""
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(x / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(y / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - z


def quat_to_euler(q):
    """(roll, pitch, yaw) rad, ZYX, of a w-x-y-z quaternion body FRD -> NED."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def heartbeat(m, base_mode, custom_mode, system_status):
    return m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base_mode, custom_mode, system_status)


def local_position_ned(m, t_ms, x, v):
    return m.local_position_ned_encode(t_ms, x[0], x[1], x[2], v[0], v[1], v[2])


def attitude_quaternion(m, t_ms, q, w):
    return m.attitude_quaternion_encode(t_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0])


def attitude(m, t_ms, q, w):
    r, p, y = quat_to_euler(q)
    return m.attitude_encode(t_ms, r, p, y, w[0], w[1], w[2])


def global_position_int(m, t_ms, origin, home_z, x, v, q):
    lat, lon, alt = ned_to_geodetic(origin, *x)
    hdg = math.degrees(quat_to_euler(q)[2]) % 360.0
    return m.global_position_int_encode(t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                        int(round((home_z - x[2]) * 1000)), _cm(v[0]), _cm(v[1]), _cm(v[2]),
                                        int(round(hdg * 100)) % 36000)


def _cm(v):
    return max(-32768, min(32767, int(round(v * 100))))


def home_position(m, t_us, origin, home):
    lat, lon, alt = ned_to_geodetic(origin, *home)
    return m.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                  home[0], home[1], home[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us)


def sys_status(m, armable: bool, healthy: bool = True, load_permille: int = 0):
    health = SENSORS if healthy else 0
    if armable:
        health |= PREARM_CHECK
    present = SENSORS | PREARM_CHECK
    return m.sys_status_encode(present, present, health, load_permille, 16000, -1, -1, 0, 0, 0, 0, 0, 0)


def extended_sys_state(m, landed_state):
    return m.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, landed_state)


def position_target_local_ned(m, t_ms, ref):
    """The reference the controller is tracking (POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED)."""
    return m.position_target_local_ned_encode(t_ms, mav.MAV_FRAME_LOCAL_NED, 0, ref.x[0], ref.x[1], ref.x[2],
                                              ref.v[0], ref.v[1], ref.v[2], ref.a[0], ref.a[1], ref.a[2],
                                              ref.yaw, ref.yaw_rate)


def autopilot_version(m, uid: int):
    return m.autopilot_version_encode(PX4_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                      0, 0, uid, [0] * 18)


def named_value_float(m, t_ms, name: str, value: float):
    return m.named_value_float_encode(t_ms, name.encode()[:10], value)


def statustext(m, severity: int, text: str):
    return m.statustext_encode(severity, text.encode()[:50])


def command_ack(m, command, result, target_system, target_component, progress=0, result_param2=0):
    return m.command_ack_encode(command, result, progress, result_param2, target_system, target_component)
