"""`Plant.step` vectorised across N vehicles (numpy): rotors (ideal or first-order lag), quad-X allocation,
classical RK4 on (x, v, q, Ω) with the quaternion re-normalised, constant wind force.

The same floating-point operations in the same order as plant.core.rotors / rigid_body, so a lane of the
batch reproduces the scalar plant to rounding (in practice bit for bit). Not supported here (callers fall
back to the scalar Plant, see `unsupported_features`): the ground plane, measurement noise, payload
events and the launch clamp.

Frames and units as everywhere: world NED (z down), body FRD, gravity +g e3, thrust along −R e3, SI,
quaternions w-x-y-z body FRD → world NED; motor commands normalised 0..1 in PX4's quad-X order.
State arrays: position, velocity, body_rates are (3, N), attitude (4, N). Pure: no clock, no I/O.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def unsupported_features(plant) -> list[str]:
    """What a scalar Plant uses that BatchPlant does not model (empty list: the batch is exact for it)."""
    out = []
    if plant.ground is not None:
        out.append("ground plane")
    if plant.noise is not None:
        out.append("measurement noise")
    if plant.payload.next_time != math.inf or plant.payload.fired:
        out.append("payload events")
    if plant.clamped:
        out.append("launch clamp")
    return out


def _rates(qw, qx, qy, qz, wx, wy, wz, fm, cx, cy, cz, Mx, My, Mz, J, Ji):
    """rigid_body._rates per lane: acceleration, q̇, Ω̇ (c = g e3 + F_ext/m, fm = f/m)."""
    s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    k = fm * s
    ax = cx - k * (qx * qz + qw * qy)
    ay = cy - k * (qy * qz - qw * qx)
    az = cz - fm * (1.0 - s * (qx * qx + qy * qy))
    dqw = -0.5 * (qx * wx + qy * wy + qz * wz)
    dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
    dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
    dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = J
    hx = j00 * wx + j01 * wy + j02 * wz
    hy = j10 * wx + j11 * wy + j12 * wz
    hz = j20 * wx + j21 * wy + j22 * wz
    tx = Mx - (wy * hz - wz * hy)
    ty = My - (wz * hx - wx * hz)
    tz = Mz - (wx * hy - wy * hx)
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = Ji
    return (ax, ay, az, dqw, dqx, dqy, dqz,
            i00 * tx + i01 * ty + i02 * tz,
            i10 * tx + i11 * ty + i12 * tz,
            i20 * tx + i21 * ty + i22 * tz)


def rk4_step(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fm, cx, cy, cz, Mx, My, Mz, J, Ji, dt):
    """rigid_body.rk4_step per lane (thrust/mass fm, c = g e3 + F_ext/m and M held over dt); 13 arrays out."""
    h2 = 0.5 * dt
    a1x, a1y, a1z, d1w, d1x, d1y, d1z, o1x, o1y, o1z = _rates(
        qw, qx, qy, qz, wx, wy, wz, fm, cx, cy, cz, Mx, My, Mz, J, Ji)
    v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
    a2x, a2y, a2z, d2w, d2x, d2y, d2z, o2x, o2y, o2z = _rates(
        qw + h2 * d1w, qx + h2 * d1x, qy + h2 * d1y, qz + h2 * d1z,
        wx + h2 * o1x, wy + h2 * o1y, wz + h2 * o1z, fm, cx, cy, cz, Mx, My, Mz, J, Ji)
    v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
    a3x, a3y, a3z, d3w, d3x, d3y, d3z, o3x, o3y, o3z = _rates(
        qw + h2 * d2w, qx + h2 * d2x, qy + h2 * d2y, qz + h2 * d2z,
        wx + h2 * o2x, wy + h2 * o2y, wz + h2 * o2z, fm, cx, cy, cz, Mx, My, Mz, J, Ji)
    v4x, v4y, v4z = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
    a4x, a4y, a4z, d4w, d4x, d4y, d4z, o4x, o4y, o4z = _rates(
        qw + dt * d3w, qx + dt * d3x, qy + dt * d3y, qz + dt * d3z,
        wx + dt * o3x, wy + dt * o3y, wz + dt * o3z, fm, cx, cy, cz, Mx, My, Mz, J, Ji)
    h6 = dt / 6.0
    nqw = qw + h6 * (d1w + 2.0 * (d2w + d3w) + d4w)
    nqx = qx + h6 * (d1x + 2.0 * (d2x + d3x) + d4x)
    nqy = qy + h6 * (d1y + 2.0 * (d2y + d3y) + d4y)
    nqz = qz + h6 * (d1z + 2.0 * (d2z + d3z) + d4z)
    n = 1.0 / np.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
    return (px + h6 * (vx + 2.0 * (v2x + v3x) + v4x),
            py + h6 * (vy + 2.0 * (v2y + v3y) + v4y),
            pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z),
            vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x),
            vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y),
            vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z),
            nqw * n, nqx * n, nqy * n, nqz * n,
            wx + h6 * (o1x + 2.0 * (o2x + o3x) + o4x),
            wy + h6 * (o1y + 2.0 * (o2y + o3y) + o4y),
            wz + h6 * (o1z + 2.0 * (o2z + o3z) + o4z))


def _col(values) -> np.ndarray:
    return np.array(values, dtype=float)


class BatchPlant:
    """N quadrotor truth models stepped together (see the module docstring).

    Per-lane parameters (arrays of shape (N,)): mass, inertia J and J⁻¹ (3 rows of 3 arrays), gravity,
    wind force (3 arrays, world NED, N), rotor max/min thrust, thrust-model factor, lag time constant,
    arm geometry d = arm/√2 and yaw moment coefficient. `substeps` is shared by the batch.
    """

    def __init__(self, mass, inertia, inertia_inv, gravity, wind, max_thrust, min_thrust, factor, time_constant,
                 d, moment_coefficient, position, velocity, attitude, body_rates, rotor_thrusts=None,
                 substeps: int = 1):
        self.mass, self.gravity = _col(mass), _col(gravity)
        n = self.mass.shape[0]
        self.n = n
        self.J = tuple(tuple(_col(inertia[i][j]) for j in range(3)) for i in range(3))
        self.Ji = tuple(tuple(_col(inertia_inv[i][j]) for j in range(3)) for i in range(3))
        self.wind = tuple(_col(wind[i]) for i in range(3))
        self.max_thrust, self.min_thrust, self.factor = _col(max_thrust), _col(min_thrust), _col(factor)
        self.time_constant = _col(time_constant)
        self.d, self.c_m = _col(d), _col(moment_coefficient)
        self.neg_d = -self.d
        self.position = np.array(position, dtype=float).reshape(3, n)
        self.velocity = np.array(velocity, dtype=float).reshape(3, n)
        self.attitude = np.array(attitude, dtype=float).reshape(4, n)
        self.body_rates = np.array(body_rates, dtype=float).reshape(3, n)
        self.thrusts = (np.zeros((4, n)) if rotor_thrusts is None else np.array(rotor_thrusts, float).reshape(4, n))
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.substeps = substeps
        self.time = 0.0
        self.nonfinite_commands = np.zeros(n, dtype=np.int64)
        self._ideal = self.time_constant == 0.0
        self._h = -1.0
        self._a = self._b = np.zeros(n)

    @classmethod
    def from_plants(cls, plants: Sequence) -> "BatchPlant":
        """Stack scalar Plants (current state, parameters and rotor thrusts). ValueError if one of them uses a
        feature the batch does not model (see `unsupported_features`) or the substeps differ."""
        for i, p in enumerate(plants):
            bad = unsupported_features(p)
            if bad:
                raise ValueError(f"plant {i}: not supported by the batch plant: {', '.join(bad)}")
        subs = {p.substeps for p in plants}
        if len(subs) != 1:
            raise ValueError(f"all plants of a batch need the same integrator substeps, got {sorted(subs)}")
        prm = [p.params for p in plants]
        rotors = [p.rotors for p in plants]
        mat = lambda attr: [[[getattr(q, attr)[i][j] for q in prm] for j in range(3)] for i in range(3)]  # noqa: E731
        st = [p.state for p in plants]
        return cls(
            [q.mass for q in prm], mat("inertia"), mat("inertia_inv"), [q.gravity for q in prm],
            [[p.wind_force[i] for p in plants] for i in range(3)],
            [r.model.max_thrust for r in rotors], [r.model.min_thrust for r in rotors],
            [r.model.factor for r in rotors], [r.time_constant for r in rotors],
            [p.allocation.d for p in plants], [p.allocation.moment_coefficient for p in plants],
            [[s.position[i] for s in st] for i in range(3)], [[s.velocity[i] for s in st] for i in range(3)],
            [[s.attitude[i] for s in st] for i in range(4)], [[s.body_rates[i] for s in st] for i in range(3)],
            [[r.thrusts[i] for r in rotors] for i in range(4)], subs.pop())

    # ---- rotors (plant.core.rotors) ------------------------------------------------------------------------
    def commanded_thrusts(self, commands):
        """Steady thrusts for 4 command arrays; non-finite commands become u = 0 and are counted per lane."""
        out = []
        k = self.factor
        one_k = 1.0 - k
        for u in commands:
            u = np.asarray(u, dtype=float)
            bad = ~np.isfinite(u)
            if bad.any():
                self.nonfinite_commands += bad
                u = np.where(bad, 0.0, u)
            uc = np.minimum(u, 1.0)
            t = self.max_thrust * (k * uc * uc + one_k * uc)
            t = np.where(t < self.min_thrust, self.min_thrust, np.where(t < self.max_thrust, t, self.max_thrust))
            out.append(np.where(u <= 0.0, 0.0, t))
        return out

    def lag(self, tc, h: float):
        """RotorBank.lag per lane: exact first-order lag over h; returns the mean thrusts over the interval."""
        if self._ideal.all():
            self.thrusts = np.array(tc)
            return tc
        if h != self._h:
            # math.exp per lane, as the scalar RotorBank computes it
            a = np.array([math.exp(-h / tau) if tau > 0.0 else 0.0 for tau in self.time_constant])
            b = np.array([(tau / h) * (1.0 - ai) if tau > 0.0 else 0.0 for tau, ai in zip(self.time_constant, a)])
            self._h, self._a, self._b = h, a, b
        a, b, ideal = self._a, self._b, self._ideal
        t0 = self.thrusts
        self.thrusts = np.array([np.where(ideal, c, c + (t - c) * a) for t, c in zip(t0, tc)])
        return [np.where(ideal, c, c + (t - c) * b) for t, c in zip(t0, tc)]

    def wrench(self, thrusts):
        """QuadXAllocation.wrench per lane: (f, (Mx, My, Mz)) in N and N·m, body FRD."""
        t1, t2, t3, t4 = thrusts
        d, c = self.d, self.c_m
        return (t1 + t2 + t3 + t4,
                (self.neg_d * (t1 - t2 - t3 + t4), d * (t1 - t2 + t3 - t4), c * (t1 + t2 - t3 - t4)))

    # ---- stepping (Plant.step) -------------------------------------------------------------------------------
    def step(self, motor_commands, dt: float) -> None:
        """Hold 4 arrays of normalised motor commands (PX4 quad-X order) for dt seconds of simulated time."""
        dt = float(dt)
        if not (dt > 0.0 and dt < math.inf):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if len(motor_commands) != 4:
            raise ValueError(f"expected 4 motor command arrays (PX4 quad-X order), got {len(motor_commands)}")
        with np.errstate(all="ignore"):
            n = self.substeps
            h = dt / n
            m = self.mass
            cx = self.wind[0] / m
            cy = self.wind[1] / m
            cz = self.gravity + self.wind[2] / m
            tc = self.commanded_thrusts(motor_commands)
            for _ in range(n):
                f, M = self.wrench(self.lag(tc, h))
                px, py, pz = self.position
                vx, vy, vz = self.velocity
                qw, qx, qy, qz = self.attitude
                wx, wy, wz = self.body_rates
                out = rk4_step(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, f / m, cx, cy, cz,
                               M[0], M[1], M[2], self.J, self.Ji, h)
                self.position = np.array(out[0:3])
                self.velocity = np.array(out[3:6])
                self.attitude = np.array(out[6:10])
                self.body_rates = np.array(out[10:13])
                self.time += h

    def lane_state(self, i: int):
        """Lane i's state as plain-float tuples (position, velocity, attitude, body_rates)."""
        return (tuple(float(c) for c in self.position[:, i]), tuple(float(c) for c in self.velocity[:, i]),
                tuple(float(c) for c in self.attitude[:, i]), tuple(float(c) for c in self.body_rates[:, i]))
