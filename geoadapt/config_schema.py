"""The configuration schema, as data: one `Key` entry per configuration key.

Conventions for every key (shared by the fcu, the plant and the tools): SI units; world frame NED and
body frame FRD; e3 = [0, 0, 1] points DOWN, gravity acts along +g e3, rotor thrust along -R e3;
quaternions are w-x-y-z and rotate body FRD into world NED.

Adding a key is one `Key(...)` entry in `SCHEMA` (and a regenerated `docs/configuration.md`:
``python -m geoadapt.config_docs > docs/configuration.md``). Checks that involve two keys are one
`Check(...)` entry in `CHECKS`. The loader and validator live in `geoadapt.config`; this module holds
no logic beyond describing the keys and rendering values/ranges as text (shared by error messages
and the docs, so both say the same thing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

# Value types. Vectors come back as tuples of floats, matrices as tuples of row tuples.
FLOAT = "float"  # int accepted and converted; bool rejected; must be finite
INT = "int"  # bool rejected; float rejected (even 500.0); optionally restricted to `choices`
BOOL = "bool"
STR = "str"  # non-empty; optionally restricted to `choices`
VEC3 = "vec3"  # 3 floats
QUAT = "quat"  # 4 floats w-x-y-z, norm within QUAT_NORM_TOL of 1 (rejected otherwise, never normalised)
MAT3 = "mat3"  # 3x3 floats, symmetric; `spd` / `physical` flags add checks
FLOATS = "floats"  # list of floats; optional fixed `length`, `increasing`
TABLE_LIST = "table_list"  # array of tables, each validated against the sub-schema `items`

TYPES = (FLOAT, INT, BOOL, STR, VEC3, QUAT, MAT3, FLOATS, TABLE_LIST)

QUAT_NORM_TOL = 1e-6
# Relative tolerance for mat3 symmetry: |a_ij - a_ji| <= SYMMETRY_RTOL * max|a|.
SYMMETRY_RTOL = 1e-9


@dataclass(frozen=True)
class Key:
    """One configuration key.

    name: dotted key (``fcu.gains.kx``); inside a table_list sub-schema, a bare item key (``t_s``).
    gt/ge/lt/le: bounds for numbers (applied per element for vec3/floats).
    required: only for table_list items: the item must give it (no default).
    nullable: the key may be absent and then reads as None (optional values with no default).
    default_text: docs text for a default computed at load time (e.g. the file stem).
    """

    name: str
    type: str
    default: Any
    doc: str
    unit: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple = ()  # str: the allowed strings; int: the allowed values
    length: int | None = None
    increasing: bool = False
    spd: bool = False
    physical: bool = False
    required: bool = False
    nullable: bool = False
    items: tuple["Key", ...] = ()
    default_text: str | None = None

    def __post_init__(self) -> None:
        # Catch schema typos at import time rather than at some user's first load.
        if self.type not in TYPES:
            raise TypeError(f"schema entry {self.name!r}: unknown type {self.type!r}")
        if self.gt is not None and self.ge is not None or self.lt is not None and self.le is not None:
            raise TypeError(f"schema entry {self.name!r}: give at most one lower and one upper bound")
        if self.physical and not self.spd:
            raise TypeError(f"schema entry {self.name!r}: physical implies spd")
        if (self.type == TABLE_LIST) != bool(self.items):
            raise TypeError(f"schema entry {self.name!r}: table_list needs items (and only it may have them)")


@dataclass(frozen=True)
class Check:
    """A check across two keys; a failure is reported against `key` (the first key).

    op: "<" / "<=" (key op other, scalars); "within" (scalar key within the 2-list other, inclusive);
    "eigs_within" (every eigenvalue of the mat3 key within the 2-list other, inclusive); "contains" (the
    2-list key brackets the number written in other); "latlon" (the key's first two entries are a
    latitude and a longitude in degrees; `other` is the key itself). "within" and "eigs_within" pass
    when other is absent.
    """

    key: str
    op: str
    other: str
    doc: str


# Reusable shapes.
_ZERO3 = (0.0, 0.0, 0.0)
_SEED_J = ((0.08, 0.0, 0.0), (0.0, 0.08, 0.0), (0.0, 0.0, 0.14))
_SEED_J_HAT = ((0.07, 0.0, 0.0), (0.0, 0.07, 0.0), (0.0, 0.0, 0.13))

PAYLOAD_EVENT_ITEMS: tuple[Key, ...] = (
    Key("t_s", FLOAT, None, "Time of the event after launch (the release of the launch clamp at the first armed command; t = 0 of `gcs simulate`).", "s", ge=0.0, le=86400.0, required=True),
    Key("mass_scale", FLOAT, 1.0, "New true mass = mass_scale x vehicle.mass (relative to vehicle.mass, not cumulative).", gt=0.0, le=100.0),
    Key("inertia_scale", FLOAT, 1.0, "New true inertia = inertia_scale x vehicle.inertia (not cumulative).", gt=0.0, le=100.0),
    Key("mass", FLOAT, None, "Absolute new true mass; wins over mass_scale.", "kg", gt=0.0, le=1e4, nullable=True),
    Key(
        "inertia",
        MAT3,
        None,
        "Absolute new true inertia (body FRD, about the centre of mass); wins over inertia_scale.",
        "kg·m²",
        spd=True,
        physical=True,
        nullable=True,
    ),
)

def _realtime_keys(d: str, other: str) -> tuple[Key, Key]:
    """``<d>.realtime`` and ``<d>.realtime_priority``: the same two keys for both daemons (geoadapt/realtime.py)."""
    return (
        Key(f"{d}.realtime", STR, "auto",
            f"Scheduling of the {d}'s loop thread: auto = SCHED_FIFO at {d}.realtime_priority when free-running, "
            "where the system allows it (root or CAP_SYS_NICE), else fair scheduling, as PX4 on Linux; on = "
            "SCHED_FIFO, also in lockstep, or fail at start; off = fair scheduling. A woken fair-scheduled loop can "
            f"wait a slice behind the {other}, the clients and the Zenoh threads (geoadapt/realtime.py).",
            choices=("auto", "on", "off")),
        Key(f"{d}.realtime_priority", INT, 10,
            f"SCHED_FIFO priority of the {d}'s loop thread when {d}.realtime applies it.", ge=1, le=98),
    )


SCHEMA: tuple[Key, ...] = (
    # ---- world
    Key("world.gravity", FLOAT, 9.81, "Gravitational acceleration g; gravity acts along +e3 (down, NED).", "m/s²", gt=0.0, le=100.0),
    # ---- vehicle (the plant's truth; the fcu's model comes from fcu.initial_estimate)
    Key("vehicle.mass", FLOAT, 4.0, "True mass m (seed eq 42).", "kg", gt=0.0, le=1e4),
    Key(
        "vehicle.inertia",
        MAT3,
        _SEED_J,
        "True inertia J about the centre of mass, body FRD axes (seed eq 42).",
        "kg·m²",
        spd=True,
        physical=True,
    ),
    Key(
        "vehicle.arm_length",
        FLOAT,
        0.25,
        "Distance of each rotor centre from the body origin; quad-X, rotors at ±45° from the body x axis.",
        "m",
        gt=0.0,
        le=100.0,
    ),
    Key("vehicle.rotor.max_thrust", FLOAT, 20.0, "Thrust of one rotor at full command (u = 1).", "N", gt=0.0, le=1e6),
    Key("vehicle.rotor.min_thrust", FLOAT, 0.0, "Thrust of one rotor at zero command (u = 0).", "N", ge=0.0, le=1e6),
    Key(
        "vehicle.rotor.moment_coefficient",
        FLOAT,
        0.016,
        "Yaw reaction torque per newton of rotor thrust.",
        "m",
        gt=0.0,
        le=10.0,
    ),
    Key(
        "vehicle.rotor.thrust_model_factor",
        FLOAT,
        1.0,
        "PX4 THR_MDL_FAC k: thrust/max = k u² + (1 − k) u for command u in [0, 1].",
        ge=0.0,
        le=1.0,
    ),
    Key(
        "vehicle.rotor.time_constant_s",
        FLOAT,
        0.0,
        "First-order rotor lag time constant; 0 = ideal (thrust follows the command instantly).",
        "s",
        ge=0.0,
        le=10.0,
    ),
    # ---- fcu (controller)
    Key("fcu.rate_hz", INT, 500, "Control loop rate (free-running; in lockstep the plant's state rate drives it).", "Hz", ge=50, le=2000),
    Key("fcu.estimate_rate_hz", FLOAT, 10.0, "Rate of the estimate telemetry (NAMED_VALUE_FLOAT m_hat, J*_hat).", "Hz", gt=0.0, le=2000.0),
    Key("fcu.initial_estimate.mass", FLOAT, 3.6, "Initial mass estimate m̂(0); also the nominal m0 of errata E7.", "kg", gt=0.0, le=1e4),
    Key(
        "fcu.initial_estimate.inertia",
        MAT3,
        _SEED_J_HAT,
        "Initial inertia estimate Ĵ(0), body FRD axes (seed eq 42).",
        "kg·m²",
        spd=True,
        physical=True,
    ),
    Key("fcu.gains.kx", FLOAT, 2.0, "Position gain k_x (seed eq 44); see the gain limits below.", "N/m", gt=0.0, le=1e4),
    Key("fcu.gains.kv", FLOAT, 16.0, "Velocity gain k_v (seed eq 44); see the gain limits below.", "N·s/m", gt=0.0, le=1e4),
    Key("fcu.gains.kR", FLOAT, 10.0, "Attitude gain k_R (seed eq 44); see the gain limits below.", "N·m", gt=0.0, le=1e4),
    Key("fcu.gains.kW", FLOAT, 1.0, "Angular-rate gain k_Ω (seed eq 44); see the gain limits below.", "N·m·s", gt=0.0, le=1e3),
    Key("fcu.gains.c1", FLOAT, 0.5, "Translational cross-term constant c1 in e1 = (c1/m0) e_x + e_v (eq 35, errata E7); see the gain limits below.", ge=0.0, le=100.0),
    Key("fcu.gains.c2", FLOAT, 0.5, "Rotational cross-term constant c2 in e2 = c2 e_R + e_Ω (eq 35); see the gain limits below.", ge=0.0, le=100.0),
    Key("fcu.adaptation.enabled", BOOL, True, "Run the adaptive law (eq 40); false holds P̂ at the initial estimate."),
    Key("fcu.adaptation.gamma_mass", FLOAT, 1.0, "Adaptation gain γ for the mass block of P̂ (errata E11); 1 = seed.", ge=0.0, le=1e6),
    Key("fcu.adaptation.gamma_inertia", FLOAT, 1.0, "Adaptation gain γ for the inertia block of P̂ (errata E11); 1 = seed.", ge=0.0, le=1e6),
    Key("fcu.adaptation.leakage", FLOAT, 0.0, "Leakage: pull of P̂⁻¹ toward the prior P̂(0)⁻¹; 0 = none (seed).", "1/s", ge=0.0, le=100.0),
    Key("fcu.adaptation.law", STR, "natural",
        "Adaptive law: natural = the seed's (eq 40, tracking error only); composite = natural plus a filtered "
        "prediction-error term with a least-squares memory, in the same P(4) geometry (docs/math.md).",
        choices=("natural", "composite")),
    Key("fcu.adaptation.composite.tau", FLOAT, 0.1,
        "Composite law: time constant τ of each of the two filter stages F = 1/(τs + 1).", "s", ge=0.001, le=10.0),
    Key("fcu.adaptation.composite.forgetting", FLOAT, 0.1,
        "Composite law: forgetting rate λ of the least-squares memory (it remembers about 1/λ).", "1/s",
        ge=0.001, le=10.0),
    Key("fcu.adaptation.composite.gamma_pred_inertia", FLOAT, 100.0,
        "Composite law: gain γ_pJ of the inertia prediction term, relative to the initial estimate's scale "
        "(k_J = γ_pJ / ‖Σ̂(0)‖_F²); a direction's relative rate is about γ_pJ × its information.", ge=0.0,
        le=1e8),
    Key("fcu.adaptation.composite.gamma_pred_mass", FLOAT, 1e-2,
        "Composite law: gain γ_pm of the mass prediction term, relative to the initial estimate "
        "(k_m = γ_pm / m̂(0)²).", ge=0.0, le=100.0),
    Key("fcu.adaptation.composite.rate_noise_std", FLOAT, 0.01,
        "Composite law: the fcu's figure for its gyro noise (std per axis and sample); directions of the "
        "information matrix below 10× what this noise alone produces are not used.", "rad/s", ge=0.0, le=1.0),
    Key("fcu.adaptation.mass_range", FLOATS, (0.5, 2.0),
        "[min, max] of the mass estimate m̂ as factors of fcu.initial_estimate.mass (m̂ is clamped there); "
        "used unless mass_bounds is given.", gt=0.0, le=100.0, length=2, increasing=True),
    Key("fcu.adaptation.inertia_range", FLOATS, (0.5, 2.0),
        "[min, max] of the eigenvalues of Σ̂ = ½tr(Ĵ)1 − Ĵ (the second moments ∫x² dm of the mass "
        "distribution along its principal axes, each ½(J_j + J_k − J_i)) as factors of the smallest and the "
        "largest eigenvalue of the initial estimate's Σ̂(0) (clipped there: physically consistent with margin); "
        "used unless inertia_eig_bounds is given.", gt=0.0, le=100.0, length=2, increasing=True),
    Key("fcu.adaptation.mass_bounds", FLOATS, None,
        "Absolute [min, max] of the mass estimate m̂; absent = mass_range × fcu.initial_estimate.mass.",
        "kg", gt=0.0, le=1e5, length=2, increasing=True, nullable=True),
    Key("fcu.adaptation.inertia_eig_bounds", FLOATS, None,
        "Absolute [min, max] of the eigenvalues of Σ̂; absent = inertia_range × [λmin, λmax] of Σ̂(0).",
        "kg·m²", gt=0.0, le=1e4, length=2, increasing=True, nullable=True),
    # ---- scenario
    Key("scenario.name", STR, None, "Scenario name used in summaries and logs.", default_text="file stem"),
    Key("scenario.duration_s", FLOAT, 60.0, "Length of the run in simulated time (at most a day).", "s", gt=0.0, le=86400.0),
    Key("scenario.trajectory.type", STR, "lissajous", "Desired trajectory: lissajous (x_d,i = c_i + a_i sin(ω_i t + φ_i)) or hover (x_d = center).", choices=("lissajous", "hover")),
    Key(
        "scenario.trajectory.center",
        VEC3,
        _ZERO3,
        "Centre c of the trajectory, world NED: x_d,i = c_i + a_i sin(ω_i t + φ_i).",
        "m",
        ge=-1e5,
        le=1e5,
    ),
    Key("scenario.trajectory.amplitude", VEC3, (1.0, 1.0, 1.0), "Amplitudes a_i per NED axis.", "m", ge=-1e4, le=1e4),
    Key(
        "scenario.trajectory.frequency",
        VEC3,
        (0.1, 0.1, 1.0 / 15.0),
        "Angular frequencies ω_i per NED axis (seed eq 41: 1/10, 1/10, 1/15).",
        "rad/s",
        ge=-100.0,
        le=100.0,
    ),
    Key(
        "scenario.trajectory.phase",
        VEC3,
        (0.0, math.pi / 2.0, math.pi / 4.0),
        "Phases φ_i per NED axis (seed eq 41: cos(t/10) = sin(t/10 + π/2)).",
        "rad",
        ge=-1e3,
        le=1e3,
    ),
    Key("scenario.trajectory.yaw0", FLOAT, 0.0, "Desired yaw at t = 0: ψ_d = yaw0 + yaw_rate t; b1d = [cos ψ_d, sin ψ_d, 0].", "rad", ge=-1e3, le=1e3),
    Key("scenario.trajectory.yaw_rate", FLOAT, -0.1, "Desired yaw rate (seed eq 41: ψ_d = −t/10).", "rad/s", ge=-100.0, le=100.0),
    Key("scenario.trajectory.yaw_amplitude", FLOAT, 0.0,
        "Amplitude A_ψ of an added heading oscillation ψ += A_ψ sin(ω_ψ t) (excites the yaw axis).", "rad", ge=0.0, le=100.0),
    Key("scenario.trajectory.yaw_frequency", FLOAT, 0.0, "Frequency ω_ψ of the heading oscillation.", "rad/s", ge=0.0, le=100.0),
    Key("scenario.trajectory.ramp_s", FLOAT, 0.0,
        "Ramp the Lissajous up from rest: its oscillations (positions and heading) are multiplied by a C⁴ "
        "smoothstep that grows from 0 to 1 over this time, so with phases 0 the reference starts at rest at the "
        "centre; 0 = no ramp.", "s", ge=0.0, le=3600.0),
    # ---- plant (simulator)
    Key("plant.initial_state.position", VEC3, _ZERO3, "Initial position, world NED.", "m", ge=-1e5, le=1e5),
    Key("plant.initial_state.velocity", VEC3, _ZERO3, "Initial velocity, world NED.", "m/s", ge=-1e3, le=1e3),
    Key(
        "plant.initial_state.attitude",
        QUAT,
        (1.0, 0.0, 0.0, 0.0),
        "Initial attitude quaternion w-x-y-z, body FRD → world NED (unit norm within 1e-6).",
    ),
    Key("plant.initial_state.body_rates", VEC3, _ZERO3, "Initial angular velocity Ω, body FRD.", "rad/s", ge=-1e3, le=1e3),
    Key("plant.ground.enabled", BOOL, False, "Simulate a ground plane (false = free space, as in the seed)."),
    Key("plant.ground.z", FLOAT, 0.0, "NED z of the ground surface (the ground is at z >= this, since +z is down).", "m", ge=-1e5, le=1e5),
    Key("plant.wind.force", VEC3, _ZERO3, "Constant external force on the vehicle, world NED.", "N", ge=-1e6, le=1e6),
    Key("plant.noise.enabled", BOOL, False, "Add Gaussian noise to the state the plant sends."),
    Key("plant.noise.seed", INT, 0, "Seed of the noise generator (runs are deterministic for a seed).", ge=0, le=2 ** 63 - 1),
    Key("plant.noise.position_std", FLOAT, 0.0, "Standard deviation of position noise, per axis.", "m", ge=0.0, le=100.0),
    Key("plant.noise.velocity_std", FLOAT, 0.0, "Standard deviation of velocity noise, per axis.", "m/s", ge=0.0, le=100.0),
    Key("plant.noise.attitude_std", FLOAT, 0.0, "Standard deviation of attitude noise (rotation angle, per axis).", "rad", ge=0.0, le=math.pi),
    Key("plant.noise.rate_std", FLOAT, 0.0, "Standard deviation of body-rate noise, per axis.", "rad/s", ge=0.0, le=100.0),
    Key(
        "plant.payload_events",
        TABLE_LIST,
        (),
        "Changes of the true mass/inertia during the run ([[plant.payload_events]] tables; entries below).",
        items=PAYLOAD_EVENT_ITEMS,
    ),
    Key("plant.integrator_substeps", INT, 1, "Integrator substeps per plant step.", ge=1, le=100),
    Key("plant.lockstep", BOOL, True, "Lockstep: advance only after the command answering the last state arrives."),
    Key("plant.speed_factor", FLOAT, 0.0, "Pacing: 1 = real time, k = k x real time, 0 = as fast as possible.", ge=0.0, le=1e4),
    Key("plant.command_timeout_s", FLOAT, 0.5, "Free-running: cut the motors when no command arrives for this long.", "s", gt=0.0, le=3600.0),
    Key("plant.lockstep_timeout_s", FLOAT, 0.2, "Lockstep: re-send the state after waiting this long for its command.", "s", gt=0.0, le=60.0),
    Key("plant.rate_hz", INT, 500, "Rate at which the plant sends state (its step in lockstep).", "Hz", ge=1, le=10000),
    Key("plant.heartbeat_timeout_s", FLOAT, 3.0,
        "fcu lost when nothing valid arrives from it for this long (wall clock); a PX4 HEARTBEAT from a new "
        "address may then take over the plant link.", "s", gt=0.0, le=3600.0),
    Key("plant.fcu_address", STR, "auto",
        "fcu peer of the plant link: auto = lock to the source of the first PX4 HEARTBEAT; host:port = send to "
        "that address from the start and accept nothing from elsewhere."),
    Key("plant.spin_s", FLOAT, 0.0003,
        "Busy-poll window, when plant.spin lets the plant spin: for the fcu's command after a send (lockstep), "
        "or before each step's deadline (free-running).",
        "s", ge=0.0, le=0.01),
    Key("plant.spin", STR, "auto",
        "Busy-poll (plant.spin_s) instead of sleeping: on, off, or auto = only with at least 4 usable CPUs (a "
        "spinning daemon takes a core from the fcu, the client and the telemetry threads on a smaller machine).",
        choices=("auto", "on", "off")),
    *_realtime_keys("plant", "fcu"),
    Key("plant.telemetry.enabled", BOOL, True, "Publish Zenoh telemetry (plant/truth, inertia, wind, sim) every step."),
    # ---- link (the instance number N is added to every port at run time)
    Key("link.host", STR, "127.0.0.1", "Address both daemons bind and send to (loopback by default)."),
    Key("link.plant_port_base", INT, 4560, "fcu ⇄ plant MAVLink port; + instance.", ge=1, le=65535),
    Key("link.offboard_port_base", INT, 14540, "Offboard API (MAVSDK-style) MAVLink port; + instance.", ge=1, le=65535),
    Key("link.gcs_remote_port", INT, 14550,
        "UDP port the fcu sends its GCS link to, the same for every instance (no + instance: PX4 SITL sends every "
        "vehicle's GCS link to 14550, QGroundControl's port, and a GCS tells the vehicles apart by system id).",
        ge=1, le=65535),
    Key("link.zenoh_port_base", INT, 7447, "TCP port of the fcu's Zenoh router (the plant and tools connect to it as clients); + instance.", ge=1, le=65535),
    Key("link.offboard_local_port_base", INT, 14580,
        "Local port the fcu sends its offboard-API link from (PX4 SITL: 14580); + instance.", ge=1, le=65535),
    Key("link.gcs_local_port_base", INT, 18570,
        "Local port the fcu sends its GCS link from (PX4 SITL: 18570); + instance.", ge=1, le=65535),
    # ---- fcu daemon
    Key("fcu.lockstep", BOOL, True,
        "Lockstep: one control step per state received from the plant, Δt from the stamps; "
        "false = free-running loop at fcu.rate_hz on the monotonic clock."),
    Key("fcu.state_timeout_s", FLOAT, 0.5,
        "State feed lost when no ODOMETRY arrives for this long (wall clock); in lockstep only for a plant whose "
        "port is closed (see fcu.state_timeout_lockstep_s).", "s", gt=0.0, le=60.0),
    Key("fcu.state_timeout_lockstep_s", FLOAT, 5.0,
        "Lockstep: the state feed is lost when the plant has been silent this long (wall clock) while its port is "
        "still open (a hung or CPU-starved plant: the vehicle clock stands still, nothing moves). A plant whose "
        "port is closed (killed: the fcu probes it with a HEARTBEAT and gets ICMP port unreachable) is lost "
        "after fcu.state_timeout_s, as free-running.", "s", gt=0.0, le=3600.0),
    Key("fcu.state_lost.descent_accel_g", FLOAT, 0.05,
        "Safe command while the state feed is lost and the vehicle is armed in the air: four equal motors "
        "(no torque), collective m̂ g (1 − δ) with δ = this fraction of g until the vehicle descends at "
        "`descent_speed` (from its last known vertical velocity), then δ = 0 (fcu/core/safe_command.py). "
        "On the ground or disarmed: motors off.", ge=0.0, le=0.5),
    Key("fcu.state_lost.descent_speed", FLOAT, 0.5,
        "Open-loop descent speed the safe command aims at while the state feed is lost (exact only if m̂ is "
        "the true mass).", "m/s", ge=0.0, le=5.0),
    Key("fcu.datalink.loss_timeout_s", FLOAT, 10.0,
        "Default of PX4's COM_DL_LOSS_T: the GCS connection is lost when no HEARTBEAT of type MAV_TYPE_GCS "
        "has arrived for this long (wall clock), counted only once one has been seen.", "s", ge=5.0, le=300.0),
    Key("fcu.datalink.loss_action", INT, 0,
        "Default of PX4's NAV_DLL_ACT, the GCS-connection-loss failsafe while armed: 0 disabled (PX4's default), "
        "1 Hold, 2 Return (lands here: no Return mode), 3 Land, 5 Terminate and 6 Lockdown (both disarm); 4 is "
        "not a value. Not taken in Land; Hold, then the action after COM_FAIL_ACT_T, as PX4.", ge=0, le=6),
    Key("fcu.offboard.synchronous", BOOL, False,
        "Synchronous offboard (lockstep only; beyond PX4): a SET_POSITION_TARGET_LOCAL_NED whose time_boot_ms is "
        "a vehicle time not yet flown is applied when the vehicle clock reaches it, the messages its sender sends "
        "after it are handled at that same step, and the fcu does not compute the control for vehicle time t "
        "until that client has sent a setpoint stamped later than t (docs/protocol.md). False = PX4's "
        "behaviour (a setpoint applies when it arrives), which clients such as MAVSDK expect. Announced by the "
        "read-only parameter GA_OFB_SYNC and a STATUSTEXT."),
    Key("fcu.offboard.sync_timeout_s", FLOAT, 2.0,
        "Synchronous offboard: the longest wall-clock wait for the synchronous client's next setpoint; then the "
        "fcu runs on without it (STATUSTEXT) and PX4's offboard-loss rules (COM_OF_LOSS_T, vehicle clock) "
        "apply, so a dead client still trips the failsafe.", "s", gt=0.0, le=60.0),
    Key("fcu.offboard.sync_start_timeout_s", FLOAT, 10.0,
        "Synchronous offboard: how long (wall clock) the fcu holds vehicle time at 0 for a first client to "
        "stream time-stamped setpoints (nothing flies before it; holding makes the whole run a function of "
        "vehicle time; a command before any such setpoint ends the hold at once); 0 = do not wait.", "s",
        ge=0.0, le=3600.0),
    Key("fcu.geofence.enabled", BOOL, True,
        "Refuse setpoints and takeoff targets outside the box or faster than max_speed (STATUSTEXT with the "
        "reason); Land, Hold and failsafe actions are never refused. On by default, with a box that fits the "
        "seed's trajectory (within 1 m of the origin) ten times over."),
    Key("fcu.geofence.box_min", VEC3, (-10.0, -10.0, -10.0),
        "Lower corner of the fence box, world NED (box_min[2] is the ceiling: +z is down); < box_max per axis.",
        "m", ge=-1e5, le=1e5),
    Key("fcu.geofence.box_max", VEC3, (10.0, 10.0, 10.0),
        "Upper corner of the fence box, world NED (box_max[2] is the floor).", "m", ge=-1e5, le=1e5),
    Key("fcu.geofence.max_speed", FLOAT, 5.0, "Largest setpoint speed (norm of the given velocity components).",
        "m/s", gt=0.0, le=100.0),
    Key("fcu.geofence.margin", FLOAT, 1.0,
        "How far inside the box a moving reference must come to rest (setpoint paths and the predicted stop): "
        "room for the vehicle's tracking error behind it. The vehicle itself must stay inside the box.",
        "m", ge=0.0, le=100.0),
    Key("fcu.geofence.action", INT, 2,
        "Default of PX4's GF_ACTION, what a breach or a predicted breach in OFFBOARD or Takeoff does: 2 Hold "
        "(brake to a stop, PX4's default), 3 Return (lands here: no Return mode), 5 Land (brake, then land). "
        "PX4's 0 None, 1 Warning and 4 Terminate are not offered.", choices=(2, 3, 5)),
    Key("fcu.health.enabled", BOOL, True,
        "Estimator health monitor (fcu/commander/health.py): while adapting, m̂ at a bound, the Σ̂ eigenvalue "
        "clip engaging, or the position error above position_error_max for trip_delay_s stops the adaptation "
        "and puts back an estimate (`action`), with a STATUSTEXT and a failsafe flag until disarm."),
    Key("fcu.health.position_error_max", FLOAT, 3.0,
        "Tracking-error envelope of the health monitor: |e_x| above this while adapting (for trip_delay_s) trips it.",
        "m", gt=0.0, le=1000.0),
    Key("fcu.health.trip_delay_s", FLOAT, 0.5,
        "How long the tracking error must stay above the envelope before the monitor trips (vehicle time).",
        "s", ge=0.0, le=60.0),
    Key("fcu.health.action", STR, "last_healthy",
        "The estimate a trip puts back: last_healthy = the newest healthy snapshot at least 1 s older than the trip "
        "(else the initial estimate), initial = the initial estimate P̂(0), freeze = the estimate the trip found.",
        choices=("last_healthy", "initial", "freeze")),
    Key("fcu.spin_s", FLOAT, 0.0003,
        "Busy-poll window, when fcu.spin lets the fcu spin: for the plant's state (lockstep), or before each "
        "tick's deadline (free-running).",
        "s", ge=0.0, le=0.01),
    Key("fcu.spin", STR, "auto",
        "Busy-poll (fcu.spin_s) instead of sleeping: on, off, or auto = only with at least 4 usable CPUs (a "
        "spinning daemon takes a core from the plant, the client and the telemetry threads on a smaller machine).",
        choices=("auto", "on", "off")),
    *_realtime_keys("fcu", "plant"),
    Key("fcu.telemetry.enabled", BOOL, True, "Publish Zenoh telemetry every control tick."),
    Key("fcu.telemetry.connect", STR, None,
        "Other Zenoh routers the fcu's router also connects to, comma-separated proto/host:port (e.g. "
        "\"tcp/127.0.0.1:7447\", vehicle 0's fcu): several vehicles then share one key space, and a tool on any "
        "one router sees geoadapt/*/** of all of them (`gcs fleet` sets it). Retried in the background; absent "
        "= none (the default).", nullable=True),
    Key("fcu.geodetic_origin", FLOATS, (47.397742, 8.545594, 488.0),
        "Geodetic position of the local NED origin: [latitude deg, longitude deg, altitude m AMSL] "
        "(PX4 SITL's default home); latitude in [-90, 90], longitude in [-180, 180].", length=3, ge=-1e5, le=1e5),
    Key("fcu.gcs.signing_key_file", STR, None,
        "MAVLink 2 signing on the GCS link (to link.gcs_remote_port) only: path of the 32-byte secret key (32 raw bytes, 64 hex "
        "digits, or PX4's 40-byte mavlink-signing-key.bin with its timestamp). With a key, every frame the fcu "
        "sends there is signed and unsigned or badly signed frames are dropped except HEARTBEAT and RADIO_STATUS; "
        "absent = no signing (the default). The offboard-API link (14540 + N) is never signed: MAVSDK cannot sign.",
        nullable=True),
    Key("fcu.gcs.allowed_sysids", FLOATS, (),
        "MAVLink system ids the fcu listens to on its GCS links (e.g. [245, 255]); messages from any other system "
        "are ignored and counted (`sysid_not_allowed`). Empty = everyone (the default, as PX4).", ge=1, le=255),
)

CHECKS: tuple[Check, ...] = (
    Check("vehicle.rotor.min_thrust", "<", "vehicle.rotor.max_thrust", "a rotor's thrust range must not be empty"),
    Check("fcu.estimate_rate_hz", "<=", "fcu.rate_hz", "the estimate is published at most once per control tick"),
    Check("fcu.adaptation.mass_range", "contains", "1", "the initial estimate must be admissible"),
    Check("fcu.adaptation.inertia_range", "contains", "1", "the initial estimate must be admissible"),
    Check("fcu.initial_estimate.mass", "within", "fcu.adaptation.mass_bounds", "the initial estimate must be admissible"),
    Check(
        "fcu.initial_estimate.inertia",
        "eigs_within",
        "fcu.adaptation.inertia_eig_bounds",
        "the initial estimate must be admissible",
    ),
    Check("fcu.geodetic_origin", "latlon", "fcu.geodetic_origin", "latitude in [-90, 90] deg, longitude in [-180, 180] deg"),
)

KEYS: dict[str, Key] = {k.name: k for k in SCHEMA}


def _sections(keys: tuple[Key, ...]) -> dict[str, tuple[str, ...]]:
    """Map every section prefix ("" = root) to its direct children, in schema order."""
    children: dict[str, list[str]] = {}
    for key in keys:
        parts = key.name.split(".")
        for i in range(len(parts)):
            parent = ".".join(parts[:i])
            child = parts[i]
            lst = children.setdefault(parent, [])
            if child not in lst:
                lst.append(child)
    return {p: tuple(c) for p, c in children.items()}


SECTIONS: dict[str, tuple[str, ...]] = _sections(SCHEMA)
TOP_LEVEL: tuple[str, ...] = SECTIONS[""]

if len(KEYS) != len(SCHEMA) or any(name in SECTIONS for name in KEYS):
    raise TypeError("schema: duplicate key, or a key that is also a section")


# ---- text rendering shared by error messages and the docs


def format_value(value: Any) -> str:
    """Render a value as a TOML literal (what the user would write in a file)."""
    if value is None:
        return "(none)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {format_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _num(x: float) -> str:
    # Bounds read better as "> 0" than "> 0.0".
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return format_value(x)


def interval_text(key: Key) -> str:
    """Bounds as text: "> 0", ">= 0", "[50, 2000]", "(0, 1]"; "" when unbounded."""
    lo = ("(", key.gt) if key.gt is not None else ("[", key.ge) if key.ge is not None else None
    hi = (")", key.lt) if key.lt is not None else ("]", key.le) if key.le is not None else None
    if lo and hi:
        return f"{lo[0]}{_num(lo[1])}, {_num(hi[1])}{hi[0]}"
    if lo:
        return f"{'>' if lo[0] == '(' else '>='} {_num(lo[1])}"
    if hi:
        return f"{'<' if hi[0] == ')' else '<='} {_num(hi[1])}"
    return ""


def range_text(key: Key) -> str:
    """Everything a value must satisfy beyond its type, as one short phrase (docs 'range' column)."""
    parts = []
    if key.choices:
        parts.append("one of " + ", ".join(str(c) for c in key.choices))
    if key.type == FLOATS and key.length is not None:
        parts.append(f"length {key.length}")
    if key.increasing:
        parts.append("increasing")
    iv = interval_text(key)
    if iv:
        parts.append(("each " + iv) if key.type in (VEC3, FLOATS) else iv)
    if key.type == QUAT:
        parts.append("unit norm (±" + f"{QUAT_NORM_TOL:.0e}".replace("e-0", "e-") + ")")
    if key.type == MAT3:
        parts.append("symmetric")
    if key.spd:
        parts.append("positive definite")
    if key.physical:
        parts.append("principal moments satisfy the triangle inequality")
    return "; ".join(parts)


TYPE_TEXT = {
    FLOAT: "float",
    INT: "int",
    BOOL: "bool",
    STR: "str",
    VEC3: "vec3",
    QUAT: "quat",
    MAT3: "mat3",
    FLOATS: "floats",
    TABLE_LIST: "table list",
}


def type_text(key: Key) -> str:
    if key.type == FLOATS and key.length is not None:
        return f"floats[{key.length}]"
    return TYPE_TEXT[key.type]
