"""Fuzz datagrams for the daemons' sockets (seeded, fast), the reference accounting of what a receiver must
count for them, and the paced sender + plant-link relay child process that tests/test_fuzz.py runs.

Frames are built at the byte level (random payload bytes, float fields patched with struct, hand-rolled
MAVLink 1/2 framing and CRC) rather than through pymavlink's encoder, which costs ~30 us a message:
100 000 datagrams take 1.1-1.3 s here. Every message of the ``common`` dialect can appear.

Categories (:data:`CATEGORIES`), one label per datagram:

- ``random``: random bytes, 0..300 B (a third start with a frame magic byte, 0xFD or 0xFE).
- ``bit_flip``: a valid frame with 1..3 bits flipped (CRC-16 catches every such error at these lengths).
- ``truncated``: a valid frame cut short.
- ``oversized``: a datagram over 2048 B, or a CRC-valid frame whose payload is longer than its message.
- ``mavlink1``: valid MAVLink 1 frames (accepted and harmless: wrong target, or nothing to act on).
- ``nan_inf``: CRC-valid frames with NaN/+-Inf in float fields (at least one +-Inf, never "unused").
- ``huge``: CRC-valid frames with every float field huge (+-1e20..3.4e38; +-1e300 for doubles),
  including messages addressed to the vehicle that it must refuse (setpoints, commands, PARAM_SET).
- ``wrong_target``: valid frames that would matter if obeyed, but are not for this receiver. GCS
  profile: force-disarm, land, takeoff, mode changes, far setpoints and gain changes addressed to
  another system or component. ``to_fcu``: ODOMETRY in frames other than LOCAL_NED. ``to_plant``:
  actuator commands stamped with a time that is not the state's (a lockstep plant ignores them).
- ``unknown_msgid``: MAVLink 2 (and 1) frames with a message id outside the dialect.
- ``bad_flags``: MAVLink 2 frames with incompat flags other than SIGNED.
- ``multi_frame``: several frames (valid, broken, junk between them) in one datagram.
- ``spoof`` (``foreign`` profile only): valid, *plausible* frames of the link's protocol (PX4 HEARTBEAT,
  ODOMETRY, actuator commands) sent from an address that is not the peer: must be ignored.

Profiles say what the valid frames may contain, so that nothing a correct receiver would obey is ever
sent: ``gcs`` (the fcu's offboard and GCS sockets), ``to_fcu`` (the fcu's plant-link socket, sent from
the plant's address), ``to_plant`` (the plant's socket, sent from the fcu's address), ``foreign``
(either plant-link socket, from any other address).

Conventions in the plausible frames: world NED, body FRD, quaternion w-x-y-z body FRD -> NED, SI units.
"""
from __future__ import annotations

import collections
import math
import os
import random
import re
import select
import socket
import struct
import time

from pymavlink.dialects.v10 import common as mavlink1

from geoadapt.mavlink_codec import MavCodec, crc16_mcrf4xx, mavlink2

__all__ = [
    "CATEGORIES",
    "PROFILES",
    "FuzzSet",
    "fuzz_datagrams",
    "reference_outcome",
    "reference_for",
    "run_reference",
    "run_fuzzer",
    "proc_net_udp",
]

CATEGORIES = ("random", "bit_flip", "truncated", "oversized", "mavlink1", "nan_inf", "huge", "wrong_target",
              "unknown_msgid", "bad_flags", "multi_frame", "spoof")
PROFILES = ("gcs", "to_fcu", "to_plant", "foreign")

# relative weights of the categories (``spoof``, foreign profile only: 12)
_WEIGHTS = {
    "random": 14, "bit_flip": 14, "truncated": 10, "oversized": 7, "mavlink1": 9, "nan_inf": 12, "huge": 12,
    "wrong_target": 8, "unknown_msgid": 6, "bad_flags": 3, "multi_frame": 5,
}

ODOMETRY, HIL_ACTUATOR_CONTROLS = 331, 93
_HUGE_F = (3.4e38, -3.4e38, 1e38, -1e38, 1e30, -1e30, 1e20, -1e20)
_HUGE_D = (1e300, -1e300, 1.7e308, -1.7e308)
_NONFINITE = (math.nan, math.inf, -math.inf)
_BLOB_N = 4096


def _blob(code: str, values) -> bytes:
    return struct.pack(f"<{len(values)}{code}", *values)


def _make_blobs() -> dict:
    r = random.Random("fuzz_frames blobs")
    sane = [r.uniform(-100.0, 100.0) for _ in range(_BLOB_N)]
    nonfinite = [r.choice(_NONFINITE) if r.random() < 0.5 else r.uniform(-1.0, 1.0) for _ in range(_BLOB_N)]
    return {
        "sane": {"f": _blob("f", sane), "d": _blob("d", sane)},
        "huge": {"f": _blob("f", [r.choice(_HUGE_F) for _ in range(_BLOB_N)]),
                 "d": _blob("d", [r.choice(_HUGE_D) for _ in range(_BLOB_N)])},
        "nonfinite": {"f": _blob("f", nonfinite), "d": _blob("d", nonfinite)},
    }


_BLOBS = _make_blobs()
_PERIOD_US = 2000  # the plant's state period at 500 Hz: fuzz command stamps are never multiples of it


class _Layout:
    """Wire layout of one message's payload: size, CRC_EXTRA and field offsets (from pymavlink's format)."""

    __slots__ = ("msgid", "name", "size", "extra", "floats", "fields")

    def __init__(self, cls):
        self.msgid = cls.id
        self.name = cls.msgname
        self.size = cls.unpacker.size
        self.extra = bytes((cls.crc_extra,))
        self.floats: list[tuple[int, str, int]] = []  # (offset, 'f' | 'd', count)
        self.fields: dict[str, tuple[int, str, int]] = {}
        off = 0
        tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format[1:])
        for name, (count, code) in zip(cls.ordered_fieldnames, tokens):
            n = int(count) if count else 1
            size = n if code == "s" else n * struct.calcsize("<" + code)  # "16s": 16 bytes
            if code in "fd":
                self.floats.append((off, code, n))
            self.fields[name] = (off, code, n)
            off += size
        assert off == self.size, (self.name, off, self.size)


_V2 = {mid: _Layout(cls) for mid, cls in mavlink2.mavlink_map.items()}
_V1 = {mid: _Layout(cls) for mid, cls in mavlink1.mavlink_map.items()}
_V2_IDS = sorted(_V2)
_V1_IDS = sorted(_V1)
_WITH_FLOATS = [m for m in _V2_IDS if _V2[m].floats]
_V1_WITH_FLOATS = [m for m in _V1_IDS if _V1[m].floats]
_UNKNOWN_V2 = [m for m in range(0, 1 << 24, 4099) if m not in mavlink2.mavlink_map]
_UNKNOWN_V1 = [m for m in range(256) if m not in mavlink1.mavlink_map]
_HDR9 = struct.Struct("<BBBBBBHB")
# the messages each receiver acts on (GCS: setpoints local/global, COMMAND_LONG/INT, PARAM_SET, attitude)
_CURATED = {"gcs": (84, 86, 76, 75, 23, 82), "to_fcu": (ODOMETRY,), "to_plant": (HIL_ACTUATOR_CONTROLS,),
            "foreign": (ODOMETRY, HIL_ACTUATOR_CONTROLS, 84, 76)}


# ---------------------------------------------------------------------------- framing
def frame2(msgid: int, payload: bytes, sysid: int, compid: int, seq: int, incompat: int = 0,
           signature: bytes = b"", truncate: bool = True) -> bytes:
    """A MAVLink 2 frame with the right CRC (``signature``: the 13 trailing bytes of a signed frame)."""
    if truncate and payload and payload[-1] == 0:
        payload = payload.rstrip(b"\x00") or b"\x00"
    extra = _V2[msgid].extra if msgid in _V2 else b"\x00"
    body = _HDR9.pack(len(payload), incompat, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16) + payload
    return b"\xfd" + body + struct.pack("<H", crc16_mcrf4xx(body, extra)) + signature


def frame1(msgid: int, payload: bytes, sysid: int, compid: int, seq: int) -> bytes:
    """A MAVLink 1 frame with the right CRC."""
    extra = _V1[msgid].extra if msgid in _V1 else b"\x00"
    body = bytes((len(payload), seq & 0xFF, sysid, compid, msgid)) + payload
    return b"\xfe" + body + struct.pack("<H", crc16_mcrf4xx(body, extra))


class FuzzSet:
    """Datagram factory for one profile (see the module docstring). ``sysid``: the receiving vehicle's."""

    def __init__(self, profile: str, seed: int, sysid: int):
        if profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
        self.profile = profile
        self.rng = random.Random(f"fuzz:{profile}:{seed}")
        self.sysid = sysid
        # message ids whose random content a correct receiver could take as real input on this link
        excluded = {"gcs": set(), "to_fcu": {ODOMETRY}, "to_plant": {HIL_ACTUATOR_CONTROLS}, "foreign": set()}[profile]
        self._ids = [m for m in _V2_IDS if m not in excluded]
        self._ids_f = [m for m in _WITH_FLOATS if m not in excluded]
        self._v1_ids = [m for m in _V1_IDS if m not in excluded]
        self._v1_ids_f = [m for m in _V1_WITH_FLOATS if m not in excluded]
        cats = [c for c in _WEIGHTS]
        if profile == "foreign":
            cats.append("spoof")
        self._cats = cats
        self._cum = []
        total = 0
        for c in cats:
            total += _WEIGHTS.get(c, 12)
            self._cum.append(total)
        self._total = total
        self.seq = 0

    # ---------------------------------------------------------------- payloads
    def _wrong_sys(self) -> int:
        r = 1 + int(self.rng.random() * 254)
        return r + 1 if r >= self.sysid else r  # 1..255 without our sysid, never 0 (broadcast)

    def _payload(self, lay: _Layout, floats: str, target: str = "wrong") -> bytearray:
        """Random payload; ``floats``: 'sane' | 'nonfinite' | 'huge'; ``target``: 'wrong' | 'us' | 'any'.

        Float fields are copied from precomputed blobs of packed values (packing them one by one
        dominated the generation time)."""
        rng = self.rng
        rnd = rng.random
        buf = bytearray(rng.randbytes(lay.size))
        blobs = _BLOBS[floats]
        for off, code, n in lay.floats:
            width = 4 if code == "f" else 8
            blob = blobs[code]
            k = int(rnd() * (_BLOB_N - n)) * width
            buf[off:off + n * width] = blob[k:k + n * width]
        if floats == "nonfinite":  # at least one +-Inf: NaN alone may mean "unused" and be accepted
            off, code, n = lay.floats[int(rnd() * len(lay.floats))]
            width = 4 if code == "f" else 8
            struct.pack_into("<" + code, buf, off + int(rnd() * n) * width, math.inf if rnd() < 0.5 else -math.inf)
        ts = lay.fields.get("target_system")
        if ts is not None and target != "any":
            buf[ts[0]] = self.sysid if target == "us" else self._wrong_sys()
        return buf

    def _src(self) -> tuple[int, int]:
        r = self.rng.getrandbits(16)
        return 1 + (r & 0xFF) % 255, r >> 8

    def _v2(self, msgid: int, payload, signed: bool | None = None) -> bytes:
        rng = self.rng
        self.seq += 1
        if signed is None:
            signed = rng.random() < 0.1
        sig = rng.randbytes(13) if signed else b""
        return frame2(msgid, bytes(payload), *self._src(), self.seq, incompat=1 if signed else 0, signature=sig)

    def _v1(self, msgid: int, payload) -> bytes:
        self.seq += 1
        return frame1(msgid, bytes(payload), *self._src(), self.seq)

    # ---------------------------------------------------------------- valid frames
    def valid(self) -> bytes:
        """A valid frame whose content this profile's receiver must not act on (random message type)."""
        rng = self.rng
        if self.profile in ("to_fcu", "to_plant") and rng.random() < 0.3:
            return self.wrong_target()
        mid = rng.choice(self._ids)
        return self._v2(mid, self._payload(_V2[mid], "sane"))

    def mavlink1(self) -> bytes:
        mid = self.rng.choice(self._v1_ids)
        return self._v1(mid, self._payload(_V1[mid], "sane"))

    def nan_inf(self) -> bytes:
        rng = self.rng
        if rng.random() < 0.15:  # MAVLink 1 too
            mid = rng.choice(self._v1_ids_f)
            return self._v1(mid, self._payload(_V1[mid], "nonfinite", target="any"))
        mid = self._curated_id() if rng.random() < 0.4 else rng.choice(_WITH_FLOATS)
        buf = self._payload(_V2[mid], "nonfinite", target="any")
        if mid == HIL_ACTUATOR_CONTROLS:  # the plant applies such a command with the NaNs zeroed: if stale
            self._stale_stamp(buf, _V2[mid])
        return self._v2(mid, buf)

    def _curated_id(self) -> int:
        """A message this profile's receiver acts on: NaN/Inf and huge values must be refused there."""
        return self.rng.choice(_CURATED[self.profile])

    def huge(self) -> bytes:
        rng = self.rng
        if rng.random() < 0.5:
            mid = rng.choice(self._ids_f)
            return self._v2(mid, self._payload(_V2[mid], "huge"))
        mid = self._curated_id()
        lay = _V2[mid]
        buf = self._payload(lay, "huge", target="us")
        if mid == 76:  # COMMAND_LONG to us: commands whose every-param-huge form must be refused
            struct.pack_into("<H", buf, lay.fields["command"][0], rng.choice((400, 176, 511, 512, 519, 520, 31000)))
            buf[lay.fields["target_component"][0]] = rng.choice((0, 1))
        elif mid == 75:  # COMMAND_INT: frame int, x/y int32, z float
            struct.pack_into("<H", buf, lay.fields["command"][0], rng.choice((400, 176, 511, 512, 31000)))
            buf[lay.fields["target_component"][0]] = 1
        elif mid == 84:  # SET_POSITION_TARGET_LOCAL_NED to us: LOCAL_NED, every field used
            buf[lay.fields["target_component"][0]] = rng.choice((0, 1))
            buf[lay.fields["coordinate_frame"][0]] = 1
            struct.pack_into("<H", buf, lay.fields["type_mask"][0], 0)
        elif mid == 23:  # PARAM_SET to us: a name the vehicle does not have
            off = lay.fields["param_id"][0]
            buf[off:off + 16] = f"FZ_{rng.randrange(10 ** 9):09d}".encode().ljust(16, b"\x00")
            buf[lay.fields["target_component"][0]] = 1
        elif mid == ODOMETRY:
            buf[lay.fields["frame_id"][0]] = 1
            buf[lay.fields["child_frame_id"][0]] = 1
        elif mid == HIL_ACTUATOR_CONTROLS:
            self._stale_stamp(buf, lay)
        return self._v2(mid, buf, signed=False)

    def _stale_stamp(self, buf, lay) -> None:
        # never a multiple of the state period: never the stamp of a state the plant sent
        t = self.rng.randrange(0, 1 << 40) * _PERIOD_US + self.rng.randrange(1, _PERIOD_US)
        struct.pack_into("<Q", buf, lay.fields["time_usec"][0], t)
        struct.pack_into("<Q", buf, lay.fields["flags"][0], 1)  # lockstep, as the fcu says

    def wrong_target(self) -> bytes:
        rng = self.rng
        p = self.profile
        if p == "to_fcu":  # plausible ODOMETRY, but in frames whose numbers mean something else
            lay = _V2[ODOMETRY]
            buf = self._payload(lay, "sane")
            frames = [f for f in range(0, 25) if f != 1]
            if rng.random() < 0.5:
                buf[lay.fields["frame_id"][0]], buf[lay.fields["child_frame_id"][0]] = rng.choice(frames), 1
            else:
                buf[lay.fields["frame_id"][0]], buf[lay.fields["child_frame_id"][0]] = 1, rng.choice(frames)
            return self._v2(ODOMETRY, buf, signed=False)
        if p == "to_plant":  # plausible actuator commands answering a state that was never sent
            lay = _V2[HIL_ACTUATOR_CONTROLS]
            buf = self._payload(lay, "sane")
            struct.pack_into("<16f", buf, lay.fields["controls"][0], *(rng.random() for _ in range(16)))
            self._stale_stamp(buf, lay)
            return self._v2(HIL_ACTUATOR_CONTROLS, buf, signed=False)
        # GCS: commands that would end the hover, addressed to another system or component
        m = mavlink2.MAVLink(None, srcSystem=rng.randrange(1, 256), srcComponent=rng.randrange(0, 256))
        m.seq = rng.randrange(256)
        other = self._wrong_sys()
        if rng.random() < 0.3:  # our system, another component (0 = broadcast is not wrong for these)
            ts, tc = self.sysid, rng.randrange(2, 256)
        else:
            ts, tc = other, rng.choice((0, 1))
        k = rng.randrange(8)
        if k == 0:
            msg = m.command_long_encode(ts, tc, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0)  # force disarm
        elif k == 1:
            msg = m.command_long_encode(ts, tc, 21, 0, 0, 0, 0, 0, 0, 0, 0)  # land
        elif k == 2:
            msg = m.command_long_encode(ts, tc, 22, 0, 0, 0, 0, 0, 0, 0, 50.0)  # take off to 50 m
        elif k == 3:
            msg = m.command_long_encode(ts, tc, 176, 0, 1, 4, 6, 0, 0, 0, 0)  # DO_SET_MODE AUTO.LAND
        elif k == 4:
            msg = m.set_mode_encode(other, 1, (4 << 16) | (6 << 24))  # SET_MODE AUTO.LAND (system only)
        elif k == 5:
            msg = m.set_position_target_local_ned_encode(0, ts, tc, 1, 0, 50.0, -50.0, -50.0, 0, 0, 0, 0, 0, 0, 1.0, 0)
        elif k == 6:
            msg = m.param_set_encode(other, 1, b"GA_KX", 1e6, mavlink2.MAV_PARAM_TYPE_REAL32)
        else:
            msg = m.command_int_encode(ts, tc, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)  # land (COMMAND_INT)
        return msg.pack(m)

    def spoof(self) -> bytes:
        """Plausible frames of the plant link (``foreign`` profile): the address alone must exclude them."""
        rng = self.rng
        k = rng.randrange(3)
        if k == 0:  # a PX4 HEARTBEAT: would take the plant over if the lock were not held
            buf = bytearray(struct.pack("<IBBBBB", 0, 2, 12, 1, 4, 3))
            return self._v2(0, buf, signed=False)
        if k == 1:  # ODOMETRY 5 m away, LOCAL_NED/LOCAL_NED, unit quaternion, current-looking stamp
            lay = _V2[ODOMETRY]
            buf = self._payload(lay, "sane")
            c = math.cos(0.3)
            struct.pack_into("<Q13f", buf, 0, rng.randrange(0, 10 ** 8), 5.0, -5.0, -5.0,
                             c, 0.0, 0.0, math.sqrt(1 - c * c), 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            struct.pack_into("<BBBBb", buf, lay.fields["frame_id"][0], 1, 1, 0, 6, 100)
            return self._v2(ODOMETRY, buf, signed=False)
        lay = _V2[HIL_ACTUATOR_CONTROLS]  # full throttle, armed, a plausible stamp
        buf = bytearray(struct.pack("<QQ16fB", rng.randrange(0, 10 ** 5) * _PERIOD_US, 1, *([1.0] * 4 + [0.0] * 12),
                                    129))
        return self._v2(HIL_ACTUATOR_CONTROLS, buf, signed=False)

    # ---------------------------------------------------------------- broken frames
    def random_bytes(self) -> bytes:
        rng = self.rng
        b = rng.randbytes(rng.randrange(0, 301))
        if b and rng.random() < 0.33:
            b = rng.choice((b"\xfd", b"\xfe")) + b[1:]
        return b

    def bit_flip(self) -> bytes:
        rng = self.rng
        g = bytearray(self.mavlink1() if rng.random() < 0.2 else self.valid())
        for _ in range(rng.randint(1, 3)):
            g[rng.randrange(len(g))] ^= 1 << rng.randrange(8)
        return bytes(g)

    def truncated(self) -> bytes:
        g = self.mavlink1() if self.rng.random() < 0.2 else self.valid()
        return g[: self.rng.randrange(1, len(g))]

    def oversized(self) -> bytes:
        rng = self.rng
        k = rng.randrange(3)
        if k == 0:
            return rng.randbytes(rng.randrange(2049, 8000))
        if k == 1:  # valid frames back to back, beyond the 2048 B datagram limit
            out = b""
            while len(out) <= 2048:
                out += self.valid()
            return out
        # a CRC-valid frame whose payload is longer than its message
        mid = rng.choice([m for m in self._ids if _V2[m].size < 255])
        n = rng.randrange(_V2[mid].size + 1, 256)
        return self._v2(mid, rng.randbytes(n - 1) + b"\x01", signed=False)

    def unknown_msgid(self) -> bytes:
        rng = self.rng
        n = rng.randrange(1, 256)
        if rng.random() < 0.2:
            return self._v1(rng.choice(_UNKNOWN_V1), rng.randbytes(n))
        return self._v2(rng.choice(_UNKNOWN_V2), rng.randbytes(n), signed=False)

    def bad_flags(self) -> bytes:
        g = bytearray(self.valid())
        if g[0] == 0xFE:  # v1 frames have no flags
            return bytes(g)
        g[2] = self.rng.randrange(2, 256)
        return bytes(g)

    def multi_frame(self) -> bytes:
        rng = self.rng
        parts = []
        for _ in range(rng.randint(2, 5)):
            k = rng.randrange(4)
            parts.append(self.valid() if k == 0 else self.bit_flip() if k == 1 else self.truncated() if k == 2
                         else rng.randbytes(rng.randrange(1, 20)))
        return b"".join(parts)[:1400]

    # ---------------------------------------------------------------- the mix
    def one(self) -> tuple[str, bytes]:
        """One datagram and its category."""
        r = self.rng.randrange(self._total)
        for c, edge in zip(self._cats, self._cum):
            if r < edge:
                break
        maker = {"random": self.random_bytes, "bit_flip": self.bit_flip, "truncated": self.truncated,
                 "oversized": self.oversized, "mavlink1": self.mavlink1, "nan_inf": self.nan_inf,
                 "huge": self.huge, "wrong_target": self.wrong_target, "unknown_msgid": self.unknown_msgid,
                 "bad_flags": self.bad_flags, "multi_frame": self.multi_frame, "spoof": self.spoof}[c]
        return c, maker()


def fuzz_datagrams(profile: str, n: int, seed: int, sysid: int) -> tuple[list[bytes], collections.Counter]:
    """``n`` datagrams of ``profile`` (seeded: the same arguments give the same bytes) and the count per category."""
    fs = FuzzSet(profile, seed, sysid)
    out: list[bytes] = []
    cats: collections.Counter = collections.Counter()
    one = fs.one
    for _ in range(n):
        c, d = one()
        cats[c] += 1
        out.append(d)
    return out, cats


def reference_outcome(datagrams, sysid: int, fast=None, compid: int = 1) -> dict:
    """What a receiver built on :class:`MavCodec` must count for ``datagrams``: decoded with a fresh codec,
    the same code the daemons run, after an optional fast-path decoder ``fast`` (bytes -> tuple | None; a
    datagram it takes never reaches the codec).

    Returns ``{"rejects": Counter by reason, "fast": datagrams the fast path took, "msgids": Counter of
    the msgids the codec accepted, "accepted": [messages of interest: ODOMETRY / HIL_ACTUATOR_CONTROLS]}``.
    """
    codec = MavCodec(sysid, compid)
    took = 0
    msgids: collections.Counter = collections.Counter()
    kept = []
    for d in datagrams:
        if fast is not None and fast(d) is not None:
            took += 1
            continue
        for m in codec.decode_datagram(d):
            mid = m.get_msgId()
            msgids[mid] += 1
            if mid in (ODOMETRY, HIL_ACTUATOR_CONTROLS):
                kept.append(m)
    return {"rejects": collections.Counter(codec.rejects), "fast": took, "msgids": msgids, "accepted": kept}


def proc_net_udp(path: str = "/proc/net/udp") -> dict[int, dict]:
    """Local UDP sockets of this network namespace by port: ``{port: {"rx_queue": bytes, "drops": n}}``.

    ``drops`` counts datagrams the kernel discarded because the socket's receive buffer was full; a fuzz
    sender that keeps it at 0 knows every datagram reached the process. (Linux; empty dict elsewhere.)
    """
    out: dict[int, dict] = {}
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()[1:]
    except OSError:
        return out
    for ln in lines:
        f = ln.split()
        if len(f) < 13:
            continue
        port = int(f[1].rsplit(":", 1)[1], 16)
        rx = int(f[4].split(":")[1], 16)
        cur = out.setdefault(port, {"rx_queue": 0, "drops": 0})
        cur["rx_queue"] += rx
        cur["drops"] += int(f[-1])
    return out


# ---------------------------------------------------------------------------- reference accounting (worker)
def reference_for(profile: str, seed: int, n: int, sysid: int, fast: str | None = None) -> dict:
    """Regenerate ``fuzz_datagrams(profile, n, seed, sysid)`` and account it as the receiver must.

    ``fast``: ``"odometry"`` (the fcu's plant port: ``decode_odometry`` first) or ``"actuators"`` (the
    plant: ``decode_actuators`` first) or None. Picklable result (runs in a worker process):
    ``{"categories", "rejects", "fast", "fast_implausible", "msgids"}`` with plain dicts.
    """
    from geoadapt.plant_link import decode_actuators, decode_odometry

    datagrams, cats = fuzz_datagrams(profile, n, seed, sysid)
    fn = {"odometry": decode_odometry, "actuators": decode_actuators, None: None}[fast]
    out = reference_outcome(datagrams, sysid, fn)
    implausible = 0
    if fast == "odometry":
        from fcu.daemon.plant_port import plausible_state

        for d in datagrams:
            got = decode_odometry(d)
            if got is not None and not plausible_state(got[4], got[5], got[6], got[7]):
                implausible += 1
    return {"categories": dict(cats), "rejects": dict(out["rejects"]), "fast": out["fast"],
            "fast_implausible": implausible, "msgids": dict(out["msgids"])}


def run_reference(conn, jobs: dict) -> None:
    """Child-process main: :func:`reference_for` of every job ``{key: args}`` at the lowest CPU priority (it
    shares the machine with the daemons), each result sent as ``{"key", "result"}`` (or ``{"error"}``)."""
    import traceback

    try:
        os.nice(19)
    except OSError:
        pass
    try:
        for key, args in jobs.items():
            conn.send({"key": key, "result": reference_for(*args)})
    except Exception:  # noqa: BLE001 - reported to the parent
        conn.send({"error": traceback.format_exc()})
    finally:
        conn.close()


# ---------------------------------------------------------------------------- paced sender (child process)
# What a datagram costs in a receive queue beyond its bytes (sk_buff truesize on loopback, generous),
# so the sender's estimate of the queue between two looks at /proc/net/udp errs on the safe side.
_SKB_OVERHEAD = 1024
class _Relay:
    """fcu <-> plant datagram relay: the fcu's plant link points at ``port``; the plant sees ``b``'s address as
    the fcu. Datagrams sent from ``a`` reach the fcu from the plant's address, from ``b`` the plant from the fcu's."""

    def __init__(self, plant: tuple):
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", 0))
        self.a.setblocking(False)
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.b.connect(plant)
        self.b.setblocking(False)
        self.port = self.a.getsockname()[1]
        self.fcu: tuple | None = None
        self.forwarded = 0

    def pump(self) -> None:
        a, b = self.a, self.b
        for _ in range(64):
            try:
                data, addr = a.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            self.fcu = addr
            try:
                b.send(data)
                self.forwarded += 1
            except OSError:
                pass
        for _ in range(64):
            try:
                data = b.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP refusal while the plant is not up
                continue
            if self.fcu is not None:
                try:
                    a.sendto(data, self.fcu)
                    self.forwarded += 1
                except OSError:
                    pass

    def close(self) -> None:
        self.a.close()
        self.b.close()


def run_fuzzer(conn, plan: dict) -> None:
    """Child-process main: relay the plant link (if ``plan["relay_plant"]``), generate every target's
    datagrams (relaying meanwhile), then on ``"go"`` send them, paced evenly over ``plan["duration_s"]``
    and held back while a target's receive queue (``/proc/net/udp``) is above ``plan["backlog_bytes"]``,
    so the kernel never has to drop one.

    A target: ``{"name", "profile", "seed", "n", "dest": (host, port) | "fcu_plant", "source": "own" |
    "relay_a" | "relay_b"}`` (``relay_a``: from the plant's address to the fcu; ``relay_b``: from the fcu's
    address to the plant; ``fcu_plant``: the fcu's plant-link port, learned by the relay). Messages to the
    parent: ``{"relay_port"}`` at start, ``{"ready"}`` once generated, ``{"report"}`` when every datagram
    is out, ``{"error"}`` on a failure. Ends on ``"stop"``.
    """
    import traceback

    relay = None
    socks = []
    try:
        relay = _Relay(tuple(plan["relay_plant"])) if plan.get("relay_plant") else None
        conn.send({"relay_port": relay.port if relay else None})
        pump = relay.pump if relay else (lambda: None)
        wait_socks = [relay.a, relay.b] if relay else []
        sysid = plan["sysid"]
        targets = []
        lists: dict = {}
        for t in plan["targets"]:
            key = (t["profile"], t["seed"], t["n"])
            if key not in lists:  # same profile, seed and count: the same bytes (sent to two sockets)
                fs = FuzzSet(t["profile"], t["seed"], sysid)
                data, cats = [], collections.Counter()
                while len(data) < t["n"]:
                    for _ in range(min(200, t["n"] - len(data))):
                        c, d = fs.one()
                        cats[c] += 1
                        data.append(d)
                    pump()  # keep the plant link alive while generating
                lists[key] = (data, cats)
            if t["source"] == "own":
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.1", 0))
                sock.setblocking(False)
                socks.append(sock)
            else:
                sock = relay.a if t["source"] == "relay_a" else relay.b
            targets.append({**t, "sock": sock, "data": lists[key][0], "cats": dict(lists[key][1]), "sent": 0,
                            "errors": 0, "held": 0, "max_queue": 0})
        conn.send({"ready": True})
        backlog = plan.get("backlog_bytes", 65536)
        duration = float(plan["duration_s"])
        started = done = False
        t0 = next_check = next_cmd = 0.0
        queues: dict = {}
        room: dict = {}
        while True:
            now = time.monotonic()
            if now >= next_cmd or not started or done:
                next_cmd = now + 0.01
                if conn.poll():
                    cmd = conn.recv()
                    if cmd == "stop":
                        break
                    if cmd == "go" and not started:
                        started, t0 = True, time.monotonic()
            pump()
            if not started or done:
                select.select(wait_socks, [], [], 0.01)
                continue
            if now >= next_check:  # receive queues now; room = what may still be sent until the next look
                queues = proc_net_udp()
                room = {port: backlog - v["rx_queue"] for port, v in queues.items()}
                next_check = now + 0.005
            frac = min(1.0, (now - t0) / duration)
            sent_any = False
            for t in targets:
                i = t["sent"]
                if i >= t["n"] or i >= frac * t["n"]:
                    continue
                if t["dest"] == "fcu_plant":
                    if relay.fcu is None:
                        continue
                    dest, port = relay.fcu, relay.fcu[1]
                elif t["source"] == "relay_b":  # connected to the plant
                    dest, port = None, plan["relay_plant"][1]
                else:
                    dest, port = tuple(t["dest"]), t["dest"][1]
                q = queues.get(port, {}).get("rx_queue", 0)
                if q > t["max_queue"]:
                    t["max_queue"] = q
                data = t["data"][i]
                cost = 2 * len(data) + _SKB_OVERHEAD  # kmalloc rounds a big head up to a power of two
                if room.get(port, backlog) < cost:
                    t["held"] += 1
                    continue
                room[port] = room.get(port, backlog) - cost
                try:
                    if dest is None:
                        t["sock"].send(data)
                    else:
                        t["sock"].sendto(data, dest)
                except OSError:
                    t["errors"] += 1
                t["sent"] = i + 1
                sent_any = True
            if all(t["sent"] >= t["n"] for t in targets):
                done = True
                conn.send({"report": {
                    "elapsed_s": time.monotonic() - t0,
                    "fcu_plant_port": relay.fcu[1] if relay and relay.fcu else None,
                    "relay_forwarded": relay.forwarded if relay else 0,
                    "targets": {t["name"]: {"sent": t["sent"], "send_errors": t["errors"], "held_checks": t["held"],
                                            "max_rx_queue_bytes": t["max_queue"], "categories": t["cats"]}
                                for t in targets},
                }})
            elif not sent_any:
                select.select(wait_socks, [], [], 0.0005)
    except Exception:  # noqa: BLE001 - reported to the parent, which fails the test with it
        try:
            conn.send({"error": traceback.format_exc()})
        except OSError:
            pass
    finally:
        for sock in socks:
            sock.close()
        if relay:
            relay.close()
