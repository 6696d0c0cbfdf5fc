"""The plant's Zenoh telemetry: one object, called once per step, that never blocks the loop.

Topics under ``geoadapt/<N>/plant/`` (types in ``geoadapt/msg/``, CDR, see geoadapt.telemetry):

- ``truth`` (px4_msgs VehicleOdometry): ground truth (no noise) every step; position/velocity world NED,
  q w-x-y-z body FRD -> NED, angular_velocity body FRD; variances 0 (it is the truth).
- ``inertia`` (TrueInertia), ``wind`` (Wind), ``sim`` (SimStatus): every ``SLOW_PERIOD_US`` of simulated
  time (10 Hz) and at once when the mass or inertia changes (a payload event).

Timestamps are simulated microseconds. The plant's session is a zenoh *client* of the fcu's router
at ``tcp/<link.host>:<link.zenoh_port_base + N>`` (geoadapt.telemetry.session: a client, so that the router
forwards the plant's keys to tools in peer mode too). It is opened on a background thread, retrying every
100 ms while the router is missing (fcu not up yet: a client's open raises), so it never delays the plant
link; samples before it is open are discarded. Once open, the client reconnects by itself after an fcu restart. ``close()`` always closes the session
(an open zenoh session hangs process exit).

:func:`make_telemetry` returns :class:`NullTelemetry` when telemetry is disabled or ``geoadapt.telemetry``
(or zenoh) cannot be imported; both classes have the same interface.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

__all__ = ["NullTelemetry", "ZenohTelemetry", "make_telemetry", "truth_encoder", "SLOW_PERIOD_US"]

SLOW_PERIOD_US = 100_000  # inertia / wind / sim status: 10 Hz of simulated time
_ZERO3 = (0.0, 0.0, 0.0)


def truth_encoder(mt: Any) -> Callable[[int, Any], bytes]:
    """``encode(t_usec, state)``: the plant/truth sample of a RigidBodyState, byte for byte what the generic encoder
    gives for ``mt.encoder(t, t, POSE_FRAME_NED, position, attitude, VELOCITY_FRAME_NED, velocity, body_rates,
    0, 0, 0, 0, 0)`` (variances 0: it is the truth; reset_counter and quality 0), for less: the constant tail
    (nine variances, reset_counter, quality) is packed once, and only the 17 values that change are packed per
    step. ``mt``: the VehicleOdometry MsgType; if its layout is not the one this expects (the .msg changed), the
    generic encoder is used instead. tests/test_plant_hot_path.py compares the two."""
    import struct

    from geoadapt.telemetry.cdr import CDR_LE_HEADER

    generic = mt.encoder

    def encode_generic(t_usec: int, state: Any) -> bytes:
        p, v, q, w = state
        return generic(t_usec, t_usec, 1, p, q, 1, v, w, _ZERO3, _ZERO3, _ZERO3, 0, 0)

    head = struct.Struct("<QQB3x3f4fB3x3f3f")  # timestamp .. angular_velocity
    if not (mt.layout.fmt == head.format + "3f3f3fBb" and mt.layout.offsets.get("position_variance") == head.size):
        return encode_generic
    tail = encode_generic(0, ((0.0,) * 3, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3))[len(CDR_LE_HEADER) + head.size:]
    pack = head.pack

    def encode(t_usec: int, state: Any) -> bytes:
        (x, y, z), (vx, vy, vz), (qw, qx, qy, qz), (p, q, r) = state
        return CDR_LE_HEADER + pack(t_usec, t_usec, 1, x, y, z, qw, qx, qy, qz, 1, vx, vy, vz, p, q, r) + tail

    return encode


class NullTelemetry:
    """Telemetry that does nothing (``--no-telemetry``, ``plant.telemetry.enabled = false``, no zenoh)."""

    enabled = False
    reason = "disabled"

    def publish_step(self, t_usec: int, plant: Any, steps: int, stalls: int, meter: Any) -> None:
        pass

    @property
    def dropped(self) -> int:
        return 0

    @property
    def published(self) -> int:
        return 0

    @property
    def ready(self) -> bool:
        return False

    def describe(self) -> str:
        return f"off ({self.reason})"

    def close(self) -> None:
        pass


class ZenohTelemetry:
    """Encodes and queues plant telemetry (see the module docstring); the zenoh work happens elsewhere."""

    enabled = True

    def __init__(self, instance: int, host: str, port_base: int, log: Callable[[str], None] = lambda s: None):
        from geoadapt.telemetry.keys import daemon_prefix
        from geoadapt.telemetry.session import telemetry_endpoint
        from geoadapt.telemetry.types import TOPIC_TYPES

        self.instance = instance
        self.endpoint = telemetry_endpoint(instance, port_base, host)
        self._host, self._port_base = host, port_base
        self.prefix = daemon_prefix(instance, "plant")
        self._enc_truth_state = truth_encoder(TOPIC_TYPES["plant/truth"])
        self._enc_inertia = TOPIC_TYPES["plant/inertia"].encoder
        self._enc_wind = TOPIC_TYPES["plant/wind"].encoder
        self._enc_sim = TOPIC_TYPES["plant/sim"].encoder
        self._log = log
        self._lock = threading.Lock()
        self._session: Any = None
        self._pub: Any = None
        self._tokens: list[Any] = []
        self._closing = False
        self._stop_open = threading.Event()  # set by close(): stop retrying the open
        self._final = (0, 0)  # (published, dropped) at close
        self.error: str = ""
        self._next_slow = 0
        self._last_params: Any = None
        self._last_mass: float | None = None
        self._last_inertia: Any = None
        self._thread = threading.Thread(target=self._open, name="plant telemetry open", daemon=True)
        self._thread.start()

    # ---- session (background thread) ----------------------------------------------------------------
    def _open(self) -> None:
        try:
            from geoadapt.telemetry.publisher import TelemetryPublisher
            from geoadapt.telemetry.schema import declare_schema_queryable
            from geoadapt.telemetry.session import daemon_config, declare_liveliness_token, open_session
            from geoadapt.telemetry.types import PLANT_TOPICS

            session = open_session(daemon_config(self.instance, "plant", self._port_base, self._host),
                                   stop_event=self._stop_open)
            if session is None:  # close() ran before the router appeared
                return
        except Exception as exc:  # noqa: BLE001 - telemetry must never take the daemon down
            self.error = f"{type(exc).__name__}: {exc}"
            self._log(f"telemetry disabled: cannot open zenoh session for {self.endpoint}: {self.error}")
            return
        with self._lock:
            if self._closing:  # close() ran while we were opening
                session.close()
                return
            self._session = session
            try:
                self._tokens.append(declare_liveliness_token(session, self.instance, "plant"))
                self._tokens.append(declare_schema_queryable(session, self.instance, PLANT_TOPICS))
                pub = TelemetryPublisher(session, self.prefix)
                pub.declare([t.split("/", 1)[1] for t in PLANT_TOPICS])
                self._pub = pub
            except Exception as exc:  # noqa: BLE001
                self.error = f"{type(exc).__name__}: {exc}"
                self._log(f"telemetry disabled: {self.error}")

    @property
    def ready(self) -> bool:
        return self._pub is not None

    def describe(self) -> str:
        return f"zenoh client -> {self.endpoint}, keys {self.prefix}/{{truth,inertia,wind,sim}}"

    # ---- hot path -------------------------------------------------------------------------------------
    def publish_step(self, t_usec: int, plant: Any, steps: int, stalls: int, meter: Any) -> None:
        """Queue this step's samples that a subscriber matches (TelemetryPublisher.wants: a sample nobody would
        receive is not encoded; zenoh dropped it at the publisher anyway). ``t_usec`` the simulated time after the
        step; ``plant`` a plant.core.Plant (``state`` truth, ``params`` mass and inertia 3x3 body FRD,
        ``wind_force`` world NED, N); ``meter`` the RateMeter (``value``: real-time factor). The slow topics run on
        their schedule whether or not anyone listens (so a subscriber sees the same instants either way), and
        their values are read only when they are due."""
        pub = self._pub
        if pub is None:
            return
        want = pub.wanted.get  # topic -> bool, kept by zenoh matching listeners; absent: True
        params = plant.params  # immutable: a payload event installs a new one (plant.core.plant)
        changed = False
        if params is not self._last_params:  # only then can mass or inertia differ from the last published
            self._last_params = params
            changed = params.mass != self._last_mass or params.inertia != self._last_inertia
        if not changed and t_usec < self._next_slow:
            if want("truth", True):
                pub.publish("truth", self._enc_truth_state(t_usec, plant.state))
            return
        self._next_slow = t_usec + SLOW_PERIOD_US
        mass, inertia = params.mass, params.inertia
        if changed:
            self._last_mass, self._last_inertia = mass, inertia
        items = []
        if want("truth", True):
            items.append(("truth", self._enc_truth_state(t_usec, plant.state)))
        if want("inertia", True):
            j = (inertia[0][0], inertia[1][1], inertia[2][2], inertia[0][1], inertia[0][2], inertia[1][2])
            items.append(("inertia", self._enc_inertia(t_usec, mass, j)))
        if want("wind", True):
            items.append(("wind", self._enc_wind(t_usec, plant.wind_force)))
        if want("sim", True):  # the drops counted once the samples before it are queued (as one by one)
            items.append(("sim", self._enc_sim(t_usec, steps, stalls, meter.value, pub.dropped_after(len(items)))))
        if items:
            pub.publish_many(items)

    @property
    def dropped(self) -> int:
        pub = self._pub
        return self._final[1] if pub is None else pub.dropped

    @property
    def published(self) -> int:
        pub = self._pub
        return self._final[0] if pub is None else pub.published

    # ---- lifetime --------------------------------------------------------------------------------------
    def close(self, timeout: float = 2.0) -> None:
        """Flush and close everything, the session last. Safe to call twice and while still opening."""
        self._stop_open.set()
        with self._lock:
            self._closing = True
            pub, session = self._pub, self._session
            self._pub = None
            self._session = None
        if pub is not None:
            pub.close()
            self._final = (pub.published, pub.dropped)
        if self._tokens:
            from geoadapt.telemetry.publisher import undeclare_all  # lazy, as above: no zenoh import without telemetry
            undeclare_all(self._tokens)
        self._tokens.clear()
        if session is not None:
            session.close()
        elif self._thread.is_alive():
            # still inside zenoh.open(): _open sees _closing and closes the session itself
            self._thread.join(timeout)


def make_telemetry(enabled: bool, instance: int, host: str, port_base: int,
                   log: Callable[[str], None] = lambda s: None) -> NullTelemetry | ZenohTelemetry:
    """ZenohTelemetry if enabled and importable, else NullTelemetry (with ``reason`` saying why)."""
    null = NullTelemetry()
    if not enabled:
        null.reason = "disabled"
        return null
    try:
        import zenoh  # noqa: F401

        import geoadapt.telemetry.publisher  # noqa: F401
        import geoadapt.telemetry.session  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - not installed / not written yet: run without telemetry
        null.reason = f"geoadapt.telemetry not importable: {type(exc).__name__}: {exc}"
        return null
    return ZenohTelemetry(instance, host, port_base, log)
