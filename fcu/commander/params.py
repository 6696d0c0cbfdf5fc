"""The fcu parameter store: PX4-style parameters over the MAVLink parameter protocol, as pure data.

Semantics (MAVLink parameter protocol, https://mavlink.io/en/services/parameter.html; PX4
src/modules/mavlink/mavlink_parameters.cpp; MAVSDK core/mavlink_parameter_client.cpp for the client side):

- Names ≤ 16 characters; PX4 types only: INT32 (6) and REAL32 (9). On the wire every value travels in
  PARAM_VALUE's float field; INT32 values are *bytewise* encoded (the int's 4 bytes reinterpreted as
  a float), as PX4 and MAVSDK's PX4 mode do — see `encode_param_value` / `decode_param_value`.
- The list order is stable (sorted by name, like PX4); `param_index` is the position in it,
  `param_count` the number of parameters (the `_HASH_CHECK` pseudo-parameter is not counted).
- PARAM_SET answers with PARAM_VALUE carrying the *current* value even when the write is refused
  (range, type, read-only, non-finite): the value stays unchanged and a reason is returned for a
  STATUSTEXT (plus a MAV_PARAM_ERROR code for an optional PARAM_ERROR). An unknown name gets PX4's
  behaviour: no PARAM_VALUE, STATUSTEXT "[pm] unknown param: X". PARAM_REQUEST_READ of an unknown name
  or index is answered with silence. (PX4 itself does not range-check; refusing is our addition.)
- `_HASH_CHECK` (PX4): a PARAM_VALUE with index 65535, type UINT32, value = CRC32 over the names and
  values, sent first in a list; PARAM_SET of `_HASH_CHECK` tells the sender to stop the list.
  MAVSDK ignores it; QGC uses it to reuse its cache.
- Listeners: `subscribe(callback)`; `callback(name, value)` is called after every successful change so
  the daemon can apply it at its next control step.

`build_param_store(cfg, sysid)` builds the fcu's table, defaults from the configuration (`cfg[key]`).
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

from geoadapt.config_schema import KEYS
from geoadapt.gain_limits import Model, gain_problem, model_from_config

from .geofence import GF_ACTIONS

# MAV_PARAM_TYPE (MAVLink common.xml)
INT32 = 6
REAL32 = 9
UINT32 = 5

HASH_CHECK_NAME = "_HASH_CHECK"
HASH_CHECK_INDEX = 65535  # PX4 sends param_index -1 in a uint16 field

# MAV_PARAM_ERROR codes (PARAM_ERROR, id 345)
ERR_DOES_NOT_EXIST = 1
ERR_VALUE_OUT_OF_RANGE = 2
ERR_READ_ONLY = 5
ERR_TYPE_MISMATCH = 7

_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}  # MAV_PARAM_TYPE → struct format


def encode_param_value(value, param_type: int) -> float:
    """The float to put in PARAM_VALUE/PARAM_SET.param_value for `value` of MAV_PARAM_TYPE `param_type`.

    REAL32: the value rounded to float32. Integer types up to 32 bits: bytewise, i.e. the integer's
    little-endian bytes (zero-padded to 4) read as a float32. Note a Python float cannot carry a
    *signalling* NaN bit pattern (it is quieted on conversion), so integers whose 4 bytes form one
    (0x7F800001..0x7FBFFFFF, 0xFF800001..0xFFBFFFFF) do not survive; other values round-trip.
    """
    if param_type == REAL32:
        v = float(value)
        try:
            return struct.unpack("<f", struct.pack("<f", v))[0]
        except OverflowError:
            raise ValueError(f"{value!r} does not fit a float32") from None
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        raise ValueError(f"MAV_PARAM_TYPE {param_type} not supported (only 1..6 and 9 fit a float)")
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"{value!r} is not an integer")
        value = int(value)
    try:
        raw = struct.pack(fmt, value)
    except struct.error:
        raise ValueError(f"{value!r} out of range for MAV_PARAM_TYPE {param_type}") from None
    return struct.unpack("<f", raw.ljust(4, b"\0"))[0]


def decode_param_value(wire: float, param_type: int):
    """Inverse of `encode_param_value`: the value a param_value float carries for `param_type`."""
    if param_type == REAL32:
        return float(wire)
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        raise ValueError(f"MAV_PARAM_TYPE {param_type} not supported (only 1..6 and 9 fit a float)")
    raw = struct.pack("<f", wire)
    return struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. min/max are inclusive unless min_exclusive; None = unbounded.

    config_key: the configuration key whose value is the default (and which a change maps back to).
    """

    name: str
    type: int
    default: Any
    min: float | None = None
    max: float | None = None
    unit: str = ""
    description: str = ""
    readonly: bool = False
    config_key: str | None = None
    min_exclusive: bool = False
    choices: tuple | None = None  # INT32 enums with gaps (e.g. NAV_DLL_ACT has no 4): the admissible values

    def __post_init__(self):
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"param name {self.name!r}: 1..16 ASCII characters")
        if self.type not in (INT32, REAL32):
            raise ValueError(f"param {self.name}: type must be INT32 (6) or REAL32 (9)")

    def check(self, value) -> str | None:
        """None if `value` is admissible, else the reason."""
        if self.type == REAL32 and not math.isfinite(value):
            return f"{self.name}: value must be finite"
        if self.min is not None and (value < self.min or (self.min_exclusive and value == self.min)):
            return f"{self.name}: {_fmt(value)} out of range ({'>' if self.min_exclusive else '>='} {_fmt(self.min)})"
        if self.max is not None and value > self.max:
            return f"{self.name}: {_fmt(value)} out of range (<= {_fmt(self.max)})"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}: {_fmt(value)} is not one of {', '.join(_fmt(c) for c in self.choices)}"
        return None


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


class ParamValue(NamedTuple):
    """The fields of one PARAM_VALUE (22) message, in pymavlink's argument order; param_value is already
    wire-encoded (bytewise for INT32)."""

    param_id: str
    param_value: float
    param_type: int
    param_count: int
    param_index: int

    def mavlink_args(self) -> tuple:
        """Arguments for pymavlink `param_value_encode/send` (which wants param_id as bytes)."""
        return (self.param_id.encode("ascii"), self.param_value, self.param_type, self.param_count,
                self.param_index)


class _SetPair(NamedTuple):
    reply: ParamValue | None
    error: str | None


class SetResult(_SetPair):
    """Outcome of a PARAM_SET; unpacks as `reply, error = store.set(...)`.

    reply: the PARAM_VALUE to send (the current value, also after a refusal); None → send nothing.
    error: reason text for a STATUSTEXT, None on success.
    Also: changed (the value changed and listeners were called), error_code (MAV_PARAM_ERROR, for an
    optional PARAM_ERROR), stop_list (PARAM_SET of _HASH_CHECK: stop an ongoing list, as PX4).
    """

    def __new__(cls, reply, changed=False, error=None, error_code=None, stop_list=False):
        self = super().__new__(cls, reply, error)
        self.changed = changed
        self.error_code = error_code
        self.stop_list = stop_list
        return self


def _param_name(param_id) -> str:
    if isinstance(param_id, (bytes, bytearray)):
        param_id = bytes(param_id).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(param_id).split("\0", 1)[0]


class ParamStore:
    """The parameter table: values, PARAM_VALUE encoding, set/read semantics, change listeners."""

    def __init__(self, specs, validator: Callable[[str, Any, dict], str | None] | None = None):
        """validator(name, value, values) → None or the reason a value that passed its own range is still
        refused given the other current values (checks across parameters, e.g. the gain limits)."""
        self._validator = validator
        specs = sorted(specs, key=lambda s: s.name)
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("duplicate parameter names")
        self._specs = {s.name: s for s in specs}
        self._names = tuple(names)
        self._index = {n: i for i, n in enumerate(names)}
        self._values = {}
        for s in specs:
            v = int(s.default) if s.type == INT32 else float(s.default)
            why = s.check(v)
            if why is not None:
                raise ValueError(f"default of {why}")
            self._values[s.name] = v
        self._listeners: list[Callable[[str, Any], None]] = []
        # advances at every store (a value equal to the old one too: -0.0 replacing 0.0 is another value), so what
        # is derived from parameters can be kept until it does (the commander's Limits, BrakeLimits; issue 14)
        self.generation = 0

    # -- table -----------------------------------------------------------------------------------
    @property
    def count(self) -> int:
        return len(self._names)

    def names(self) -> tuple:
        return self._names

    def __contains__(self, name) -> bool:
        return name in self._specs

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def get(self, name: str):
        """Current value (int for INT32, float for REAL32). KeyError for an unknown name."""
        return self._values[name]

    def __getitem__(self, name: str):
        return self._values[name]

    def bound_values(self) -> dict:
        """{config key: current value} for parameters bound to a configuration key (INT32 0/1 of a
        bool key comes back as bool)."""
        out = {}
        for name, s in self._specs.items():
            if s.config_key is not None:
                v = self._values[name]
                out[s.config_key] = bool(v) if isinstance(s.default, bool) else v
        return out

    # -- listeners -------------------------------------------------------------------------------
    def subscribe(self, callback: Callable[[str, Any], None]) -> Callable[[], None]:
        """Call `callback(name, value)` after each successful change; returns an unsubscribe function."""
        self._listeners.append(callback)

        def unsubscribe():
            if callback in self._listeners:
                self._listeners.remove(callback)

        return unsubscribe

    # -- protocol ------------------------------------------------------------------------------
    def value_message(self, name_or_index) -> ParamValue:
        """PARAM_VALUE for a parameter by name or index (KeyError / IndexError if none)."""
        name = self._names[name_or_index] if isinstance(name_or_index, int) else name_or_index
        s = self._specs[name]
        return ParamValue(name, encode_param_value(self._values[name], s.type), s.type, self.count, self._index[name])

    def hash_check(self) -> ParamValue:
        """PX4's `_HASH_CHECK` PARAM_VALUE: CRC32 over names and wire values, UINT32 bytewise."""
        crc = 0
        for name in self._names:
            s = self._specs[name]
            crc = zlib.crc32(name.encode("ascii"), crc)
            crc = zlib.crc32(struct.pack("<f", encode_param_value(self._values[name], s.type)), crc)
        return ParamValue(HASH_CHECK_NAME, encode_param_value(crc, UINT32), UINT32, self.count, HASH_CHECK_INDEX)

    def list_messages(self, include_hash: bool = True) -> list:
        """Reply to PARAM_REQUEST_LIST: [_HASH_CHECK,] then every parameter in index order."""
        msgs = [self.hash_check()] if include_hash else []
        msgs.extend(self.value_message(i) for i in range(self.count))
        return msgs

    list_values = list_messages

    def read(self, param_id="", param_index: int = -1) -> ParamValue | None:
        """Reply to PARAM_REQUEST_READ: by index if param_index >= 0, else by name; None = silence."""
        if param_index is not None and param_index >= 0:
            if param_index < self.count:
                return self.value_message(param_index)
            return None
        name = _param_name(param_id)
        if name == HASH_CHECK_NAME:
            return self.hash_check()
        return self.value_message(name) if name in self._specs else None

    def set(self, param_id, param_value: float, param_type: int) -> SetResult:
        """Apply a PARAM_SET (param_value as on the wire, bytewise for INT32)."""
        name = _param_name(param_id)
        if name == HASH_CHECK_NAME:
            return SetResult(None, stop_list=True)
        s = self._specs.get(name)
        if s is None:
            return SetResult(None, error=f"[pm] unknown param: {name}", error_code=ERR_DOES_NOT_EXIST)
        current = self.value_message(name)
        if int(param_type) != s.type:
            return SetResult(current, error=f"[pm] param types mismatch param: {name}", error_code=ERR_TYPE_MISMATCH)
        if s.readonly:
            return SetResult(current, error=f"[pm] {name} is read-only", error_code=ERR_READ_ONLY)
        try:
            value = decode_param_value(float(param_value), s.type)
        except (ValueError, TypeError, OverflowError) as e:
            return SetResult(current, error=f"[pm] {name}: {e}", error_code=ERR_VALUE_OUT_OF_RANGE)
        why = s.check(value)
        if why is None and self._validator is not None:
            why = self._validator(name, value, self._values)
        if why is not None:
            return SetResult(current, error=f"[pm] {why}", error_code=ERR_VALUE_OUT_OF_RANGE)
        return self._store(name, value)

    def set_value(self, name: str, value) -> SetResult:
        """Set from a native value (int / float), e.g. from a local tool; same checks as `set`."""
        s = self._specs.get(name)
        if s is None:
            return SetResult(None, error=f"[pm] unknown param: {name}", error_code=ERR_DOES_NOT_EXIST)
        try:
            wire = encode_param_value(value, s.type)
        except (ValueError, TypeError) as e:
            return SetResult(self.value_message(name), error=f"[pm] {name}: {e}", error_code=ERR_VALUE_OUT_OF_RANGE)
        return self.set(name, wire, s.type)

    def _store(self, name, value) -> SetResult:
        old = self._values[name]
        self._values[name] = value
        self.generation += 1
        changed = value != old
        if changed:
            for cb in list(self._listeners):
                cb(name, value)
        return SetResult(self.value_message(name), changed=changed)


# -- the fcu's table -------------------------------------------------------------------------------

def _real(name, default, lo=None, hi=None, unit="", desc="", key=None, lo_excl=False, readonly=False):
    return ParamSpec(name, REAL32, float(default), lo, hi, unit, desc, readonly, key, lo_excl)


def _int(name, default, lo=None, hi=None, unit="", desc="", key=None, readonly=False, choices=None):
    return ParamSpec(name, INT32, default, lo, hi, unit, desc, readonly, key, choices=choices)


# COM_OBL_RC_ACT values (PX4 commander_params.c).
OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold", 6: "Terminate",
               7: "Disarm"}
# NAV_DLL_ACT values (PX4 navigator_params.c; 4 is unused). Here Return lands (no Return mode) and
# Terminate / Lockdown disarm (no flight termination).
DLL_ACTIONS = {0: "Disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate", 6: "Lockdown"}


LAWS = ("natural", "composite")  # GA_LAW values
COMPOSITE = (  # (parameter, configuration key, unit, description)
    ("GA_TAU", "fcu.adaptation.composite.tau", "s", "Composite law: filter time constant tau"),
    ("GA_LAMBDA", "fcu.adaptation.composite.forgetting", "1/s", "Composite law: forgetting rate lambda"),
    ("GA_GAMMA_PJ", "fcu.adaptation.composite.gamma_pred_inertia", "", "Composite law: prediction gain, inertia"),
    ("GA_GAMMA_PM", "fcu.adaptation.composite.gamma_pred_mass", "", "Composite law: prediction gain, mass"),
    ("GA_GYR_NOISE", "fcu.adaptation.composite.rate_noise_std", "rad/s", "Composite law: gyro noise (noise floor)"),
)
# The GA_* parameter <-> gain mapping, in one place: parameter -> field of fcu/core's Gains (eq 44, 35),
# AdaptiveGains (eq 40) and CompositeGains; each field is the last part of the parameter's configuration key
# (tests/test_commander_params.py checks it against the table). The gain validator and the daemon's parameter
# handler (fcu/daemon/app.py `_on_param`) read it from here.
GAIN_PARAMS = {"GA_KX": "kx", "GA_KV": "kv", "GA_KR": "kR", "GA_KW": "kW", "GA_C1": "c1", "GA_C2": "c2"}
ADAPTIVE_PARAMS = {"GA_ADAPT_EN": "enabled", "GA_GAMMA_M": "gamma_mass", "GA_GAMMA_J": "gamma_inertia",
                   "GA_LEAK": "leakage"}
COMPOSITE_PARAMS = {name: key.rsplit(".", 1)[1] for name, key, _unit, _desc in COMPOSITE}


def build_param_specs(cfg, sysid: int = 1) -> list:
    """The parameter table; defaults of GA_* from the configuration, PX4 ones from PX4's defaults."""
    g = cfg.__getitem__
    return [
        # controller gains (seed eq 44) and cross-term constants (eq 35)
        _real("GA_KX", g("fcu.gains.kx"), 0.0, _hi("fcu.gains.kx"), "N/m", "Position gain k_x" + LIMITED,
              "fcu.gains.kx", lo_excl=True),
        _real("GA_KV", g("fcu.gains.kv"), 0.0, _hi("fcu.gains.kv"), "N s/m", "Velocity gain k_v" + LIMITED,
              "fcu.gains.kv", lo_excl=True),
        _real("GA_KR", g("fcu.gains.kR"), 0.0, _hi("fcu.gains.kR"), "N m", "Attitude gain k_R" + LIMITED,
              "fcu.gains.kR", lo_excl=True),
        _real("GA_KW", g("fcu.gains.kW"), 0.0, _hi("fcu.gains.kW"), "N m s", "Angular-rate gain k_Omega"
              + LIMITED, "fcu.gains.kW", lo_excl=True),
        _real("GA_C1", g("fcu.gains.c1"), 0.0, _hi("fcu.gains.c1"), "", "Translational cross-term c1" + LIMITED,
              "fcu.gains.c1"),
        _real("GA_C2", g("fcu.gains.c2"), 0.0, _hi("fcu.gains.c2"), "", "Rotational cross-term c2" + LIMITED,
              "fcu.gains.c2"),
        # adaptation (eq 40, errata E11)
        ParamSpec("GA_ADAPT_EN", INT32, bool(g("fcu.adaptation.enabled")), 0, 1, "",
                  "Run the adaptive law (1) or hold the estimate (0)", config_key="fcu.adaptation.enabled"),
        _real("GA_GAMMA_M", g("fcu.adaptation.gamma_mass"), 0.0, _hi("fcu.adaptation.gamma_mass"), "",
              "Adaptation gain, mass block", "fcu.adaptation.gamma_mass"),
        _real("GA_GAMMA_J", g("fcu.adaptation.gamma_inertia"), 0.0, _hi("fcu.adaptation.gamma_inertia"), "",
              "Adaptation gain, inertia block", "fcu.adaptation.gamma_inertia"),
        _real("GA_LEAK", g("fcu.adaptation.leakage"), 0.0, _hi("fcu.adaptation.leakage"), "1/s",
              "Leakage toward the prior", "fcu.adaptation.leakage"),
        # composite law (issue 16): ranges as in the configuration schema
        _int("GA_LAW", LAWS.index(g("fcu.adaptation.law")), 0, 1, "", "Adaptive law: 0 natural (seed), 1 composite"),
        *(_real(name, g(key), KEYS[key].ge, KEYS[key].le, unit, desc, key) for name, key, unit, desc in COMPOSITE),
        _real("GA_EST_RATE", g("fcu.estimate_rate_hz"), 0.0, float(g("fcu.rate_hz")), "Hz",
              "Rate of the estimate NAMED_VALUE_FLOAT", "fcu.estimate_rate_hz", lo_excl=True),
        # synchronous offboard (docs/protocol.md): read-only, so a client can tell how its setpoints are taken
        _int("GA_OFB_SYNC", int(bool(g("fcu.offboard.synchronous")) and bool(g("fcu.lockstep"))), 0, 1, "",
             "Synchronous offboard in effect (1: setpoints apply at their time_boot_ms, lockstep waits for them)",
             "fcu.offboard.synchronous", readonly=True),
        # PX4 commander / failsafe
        _real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "Offboard connection loss timeout"),
        _int("COM_OBL_RC_ACT", 0, 0, 7, "", "Offboard loss failsafe: " + ", ".join(
            f"{k} {v}" for k, v in OBL_ACTIONS.items())),
        _real("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, "s", "Delay in Hold before the failsafe action"),
        _real("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "Auto-disarm after landing (<= 0 disables)"),
        _real("COM_DL_LOSS_T", g("fcu.datalink.loss_timeout_s"), 5.0, 300.0, "s",
              "GCS connection lost after this long without a GCS HEARTBEAT (wall clock)",
              "fcu.datalink.loss_timeout_s"),
        _int("NAV_DLL_ACT", g("fcu.datalink.loss_action"), 0, 6, "", "GCS connection loss failsafe: " + ", ".join(
            f"{k} {v}" for k, v in DLL_ACTIONS.items()) + " (Return lands, Terminate/Lockdown disarm)",
             "fcu.datalink.loss_action", choices=tuple(DLL_ACTIONS)),
        _int("GF_ACTION", g("fcu.geofence.action"), 2, 5, "", "Geofence breach action: " + ", ".join(
            f"{k} {v}" for k, v in GF_ACTIONS.items()) + " (Return lands)", "fcu.geofence.action",
             choices=tuple(GF_ACTIONS)),
        # PX4 navigator / multicopter position control
        _real("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "Default takeoff altitude above the current position"),
        _real("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "Horizontal speed in autonomous modes"),
        _real("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "m/s", "Ascent speed in autonomous modes"),
        _real("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s", "Descent speed in autonomous modes"),
        _real("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "m/s", "Landing descent speed"),
        _real("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "Takeoff climb rate"),
        _real("MPC_ACC_HOR", 3.0, 2.0, 15.0, "m/s^2", "Horizontal acceleration in autonomous modes"),
        _real("MPC_ACC_UP_MAX", 4.0, 2.0, 15.0, "m/s^2", "Maximum upward acceleration"),
        _real("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0, "m/s^2", "Maximum downward acceleration"),
        _real("MPC_JERK_AUTO", 4.0, 1.0, 80.0, "m/s^3", "Jerk limit in autonomous modes (the Hold's braking)"),
        _real("MPC_YAWRAUTO_MAX", 60.0, 5.0, 360.0, "deg/s", "Maximum yaw rate in autonomous modes"),
        _real("MPC_YAWRAUTO_ACC", 20.0, 5.0, 360.0, "deg/s^2", "Maximum yaw acceleration in autonomous modes"),
        # MAVLink identity (read-only here: the instance fixes the system id)
        _int("MAV_SYS_ID", int(sysid), 1, 250, "", "MAVLink system id", readonly=True),
        _int("MAV_TYPE", 2, 0, 255, "", "MAV_TYPE (2 = quadrotor)", readonly=True),
    ] + _mission_param_specs()


def _mission_param_specs() -> list:
    """The navigator's, the return's and DO_REPOSITION's PX4 parameters (mission_params.py, which imports this
    module: hence the late import)."""
    from .mission_params import MISSION_PARAM_SPECS

    return list(MISSION_PARAM_SPECS)


def build_param_store(cfg, sysid: int = 1) -> ParamStore:
    """The fcu's ParamStore; `cfg` is a `geoadapt.config.Config` (anything with cfg[dotted_key]). A gain
    that passes its own range is still checked against the gain limits with the other current gains."""
    return ParamStore(build_param_specs(cfg, sysid), validator=gain_validator(model_from_config(cfg)))


LIMITED = " (also limited by the vehicle model, docs/configuration.md)"


def _hi(key):
    """The schema's upper bound of a configuration key: the parameter's max is the same number."""
    from geoadapt.config_schema import KEYS

    k = KEYS[key]
    return k.le if k.le is not None else k.lt


def gain_validator(model: Model):
    """validator for ParamStore: the gain limits (geoadapt/gain_limits.py) with the other current gains."""

    def check(name, value, values):
        g = GAIN_PARAMS.get(name)
        if g is None:
            return None
        gains = {v: float(values[p]) for p, v in GAIN_PARAMS.items()}
        gains[g] = float(value)
        bad = gain_problem(gains, model)
        return None if bad is None else f"{next(p for p, v in GAIN_PARAMS.items() if v == bad[0])}: {bad[1]}"

    return check
