"""Unit quaternions and rotation matrices in plain Python floats.

Conventions: quaternions are (w, x, y, z), Hamilton product, and rotate **body FRD -> world NED**:
v_world = q * (0, v_body) * conj(q) = R(q) v_body. Rotation matrices are tuples of three row tuples.
The attitude kinematics Rdot = R Omega^ (seed eq. of motion, errata header) read qdot = 1/2 q * (0, Omega).

Everything here is scalar tuple arithmetic: at 3x3 size numpy's per-call overhead dominates.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)


def quat_mul(p: Quat, q: Quat) -> Quat:
    """Hamilton product p * q (apply q first, then p, when both rotate vectors)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def quat_conj(q: Quat) -> Quat:
    """Conjugate (the inverse for a unit quaternion): world NED -> body FRD."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_norm(q: Quat) -> float:
    return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def quat_normalize(q: Quat) -> Quat:
    """Scale to unit norm and pick the w >= 0 hemisphere (q and -q are the same rotation).

    Raises ValueError for a zero or non-finite quaternion, which has no rotation to normalise to.
    """
    n = quat_norm(q)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion {q!r}: norm {n}")
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_to_dcm(q: Quat) -> Mat3:
    """R(q), body FRD -> world NED. Exactly orthonormal for any nonzero q (divides by |q|^2)."""
    w, x, y, z = q
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return (
        (1.0 - yy - zz, xy - wz, xz + wy),
        (xy + wz, 1.0 - xx - zz, yz - wx),
        (xz - wy, yz + wx, 1.0 - xx - yy),
    )


def dcm_to_quat(R: Mat3) -> Quat:
    """Shepperd's method: pick the largest of (tr R, R00, R11, R22) to avoid dividing by a small number.

    Returns the unit quaternion with w >= 0. R must be a rotation matrix (not checked: garbage in, garbage out).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(1.0 + tr)  # s = 4 w
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)  # s = 4 x
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)  # s = 4 y
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)  # s = 4 z
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return quat_normalize(q)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q) v for unit q: body FRD vector -> world NED."""
    w, x, y, z = q
    vx, vy, vz = v
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def quat_from_rotvec(phi: Vec3) -> Quat:
    """exp map: rotation by |phi| rad about phi/|phi|. Series near 0 keeps it smooth."""
    px, py, pz = phi
    theta2 = px * px + py * py + pz * pz
    if theta2 < 1e-12:
        # sin(t/2)/t = 1/2 - t^2/48 + ..., cos(t/2) = 1 - t^2/8 + ...
        k = 0.5 - theta2 / 48.0
        return quat_normalize((1.0 - theta2 / 8.0, k * px, k * py, k * pz))
    theta = math.sqrt(theta2)
    k = math.sin(0.5 * theta) / theta
    return (math.cos(0.5 * theta), k * px, k * py, k * pz)


def quat_to_rotvec(q: Quat) -> Vec3:
    """log map, inverse of quat_from_rotvec, angle in [0, pi]."""
    w, x, y, z = quat_normalize(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Aerospace ZYX Euler angles (yaw about NED z, then pitch, then roll), rad."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_yaw(q: Quat) -> float:
    """ZYX yaw angle (heading, rad, positive nose right about NED +z) of q."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def quat_level(q: Quat) -> Quat:
    """Same heading as q with zero roll and pitch: rotation about NED z only."""
    psi = quat_yaw(q)
    return (math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi))


def orthonormality_error(R: Mat3) -> float:
    """max |(R^T R - I)_ij|: how far R is from SO(3)'s orthogonality condition."""
    err = 0.0
    for i in range(3):
        for j in range(3):
            dot = R[0][i] * R[0][j] + R[1][i] * R[1][j] + R[2][i] * R[2][j]
            err = max(err, abs(dot - (1.0 if i == j else 0.0)))
    return err
