"""MAVLink 2 codec shared by both daemons: framing, validation, reject accounting and signing.

Socket-free: bytes in, pymavlink message objects out (and back). Always the MAVLink 2 ``common``
dialect (``pymavlink.dialects.v20.common``), whatever ``MAVLINK20``/``MAVLINK_DIALECT`` say; mavutil is
never imported. Field conventions are those of the MAVLink messages themselves (local frames NED,
body frames FRD, quaternions w-x-y-z body FRD -> NED, SI units unless a field says otherwise).

Receive path (:meth:`MavCodec.decode_datagram`): one UDP datagram is split into frames by this module
(a datagram may hold several frames, MAVLink 1 or 2). Each datagram is parsed from a fresh state, so a
bad datagram never poisons the next one, and nothing is ever raised. Everything refused is counted in
``codec.rejects`` (a :class:`collections.Counter`) under one of :data:`REJECT_REASONS`, and described
in ``codec.last_reject``. One count is one *event*: one rejected frame, or one contiguous run of
unusable bytes. After a frame that fails before its CRC could be trusted (garbage, truncated, bad CRC,
unknown msgid, bad incompat flags) the parser skips to the next position where a CRC-valid frame
starts, so the skipped bytes count once, under the reason of where the run began.

Reasons:

- ``empty``: a zero-length datagram.
- ``oversized``: the datagram is longer than ``max_datagram`` (default 2048 B, >7 max-size frames;
  dropped whole, unparsed), or a CRC-valid frame whose payload length exceeds its message's size.
- ``garbage``: bytes that are not a frame start (neither 0xFD nor 0xFE).
- ``truncated``: a frame start whose header or body runs past the end of the datagram.
- ``bad_incompat``: a MAVLink 2 frame with incompat flags other than SIGNED (the spec says drop).
- ``unknown_msgid``: a msgid not in the common dialect (its CRC cannot be checked without CRC_EXTRA).
- ``bad_crc``: CRC-16/MCRF4XX mismatch (with the message's CRC_EXTRA).
- ``unsigned`` / ``bad_signature`` / ``replay``: signing is on and the frame is unsigned, has a wrong
  signature, or has a timestamp not newer than its stream's last (or a new stream > 1 min behind);
  msgids in ``allow_unsigned`` are accepted anyway (PX4's allowlist behaviour).
- ``non_finite``: a NaN or +-Inf in a float field, except NaN in fields listed in ``nan_ok`` and any value
  in fields listed in ``raw_ok`` (PARAM_SET.param_value: INT32 parameters travel bytewise, so their bit
  patterns may read as NaN or +-Inf; the parameter store judges the value and answers it).
- ``decode_error``: pymavlink could not build the message object from a CRC-valid frame.

MAVLink 1 frames are accepted and decoded (PX4 accepts them) and counted in ``codec.accepted_v1``
under ``"mavlink1"``. They cannot be signed, so with signing on only allowlisted v1 frames pass.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html): signature = first 48 bits of
SHA-256(key + header + payload + CRC + link_id + timestamp); timestamp in 10 us units since
2015-01-01 UTC. Unlike pymavlink 2.4.50 (which records a stream's timestamp *before* checking the
signature, so one forged frame with a huge timestamp locks the real stream out), the signature is
verified first and a stream's timestamp only advances on a correctly signed frame. The outgoing
timestamp is kept >= wall time on every send so a long-running sender never falls more than a minute
behind a freshly started receiver (which would then reject it as a stale stream).
"""

from __future__ import annotations

import collections
import hashlib
import math
import os
import time
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink2

try:  # same CRC pymavlink uses; fastcrc is a hard dependency of pymavlink, the fallback is 3-4x slower
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx

    def crc16_mcrf4xx(data, extra: bytes = b"") -> int:
        """CRC-16/MCRF4XX (X.25 as used by MAVLink) of ``data`` followed by ``extra``."""
        return _mcrf4xx(extra, _mcrf4xx(data, 0xFFFF)) if extra else _mcrf4xx(data, 0xFFFF)

except ImportError:  # pragma: no cover - exercised only on trimmed installs

    def crc16_mcrf4xx(data, extra: bytes = b"") -> int:
        """CRC-16/MCRF4XX (X.25 as used by MAVLink) of ``data`` followed by ``extra``."""
        c = mavlink2.x25crc(bytes(data))
        if extra:
            c.accumulate(extra)
        return c.crc


__all__ = [
    "MavCodec",
    "REJECT_REASONS",
    "DEFAULT_NAN_OK",
    "DEFAULT_RAW_OK",
    "DEFAULT_ALLOW_UNSIGNED",
    "SigningKeyError",
    "load_key_file",
    "load_key_and_timestamp",
    "is_finite_msg",
    "signing_timestamp_now",
    "crc16_mcrf4xx",
    "mavlink2",
]

REJECT_REASONS = (
    "empty",
    "oversized",
    "garbage",
    "truncated",
    "bad_incompat",
    "unknown_msgid",
    "bad_crc",
    "unsigned",
    "bad_signature",
    "replay",
    "non_finite",
    "decode_error",
)

_STX_V2 = 0xFD
_STX_V1 = 0xFE
_SIG_LEN = 13
_MAX_FRAME = 10 + 255 + 2 + _SIG_LEN  # 280 B, the largest MAVLink 2 frame
_EPOCH_2015 = 1420070400  # unix seconds of 2015-01-01T00:00:00Z, the signing epoch
_STALE_STREAM = 6_000_000  # 1 minute in 10 us units: a new stream further behind is rejected

DEFAULT_ALLOW_UNSIGNED = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS


def _float_fields(cls) -> tuple[str, ...]:
    return tuple(n for n, t in zip(cls.fieldnames, cls.fieldtypes) if t in ("float", "double"))


# Fields where the protocol uses NaN to mean "unused"/"unknown" (PX4 reads them with PX4_ISFINITE).
DEFAULT_NAN_OK: dict[str, frozenset[str]] = {
    "COMMAND_LONG": frozenset(f"param{i}" for i in range(1, 8)),
    "COMMAND_INT": frozenset(f"param{i}" for i in range(1, 5)),
    "SET_POSITION_TARGET_LOCAL_NED": frozenset(_float_fields(mavlink2.MAVLink_set_position_target_local_ned_message)),
    # same type_mask semantics as LOCAL_NED
    "SET_POSITION_TARGET_GLOBAL_INT": frozenset(_float_fields(mavlink2.MAVLink_set_position_target_global_int_message)),
    "SET_ATTITUDE_TARGET": frozenset(_float_fields(mavlink2.MAVLink_set_attitude_target_message)),
    # mission items: NaN params mean "default / unchanged" (e.g. NAV_WAYPOINT yaw p4, as COMMAND_INT; MAVSDK sends
    # NaN there); a NaN altitude (or MISSION_ITEM's float lat/lon) reaches the mission protocol, which refuses it
    # with its MAV_MISSION_RESULT (fcu/commander/mission_items.py) instead of a silent drop
    "MISSION_ITEM_INT": frozenset({"param1", "param2", "param3", "param4", "z"}),
    "MISSION_ITEM": frozenset({"param1", "param2", "param3", "param4", "x", "y", "z"}),
    # the spec's "unknown covariance" is NaN; the plant link sends all-NaN covariances
    "ODOMETRY": frozenset({"pose_covariance", "velocity_covariance"}),
}

# Fields whose float is a bit pattern rather than a number: never refused here (see the module docstring).
DEFAULT_RAW_OK: dict[str, frozenset[str]] = {"PARAM_SET": frozenset({"param_value"})}

_MAP = mavlink2.mavlink_map
_EXTRA = {mid: bytes((cls.crc_extra,)) for mid, cls in _MAP.items()}
_PAYLOAD_MAX = {mid: cls.unpacker.size for mid, cls in _MAP.items()}
_FLOATS = {mid: _float_fields(cls) for mid, cls in _MAP.items()}


class SigningKeyError(ValueError):
    """A signing key file or key that cannot be used (wrong size, not hex, all zero, unreadable)."""


def signing_timestamp_now(wall_s: float | None = None) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC) for ``wall_s`` (default: now)."""
    if wall_s is None:
        wall_s = time.time()
    return max(0, int((wall_s - _EPOCH_2015) * 100_000))


def _check_key(key) -> bytes:
    if not isinstance(key, (bytes, bytearray, memoryview)):
        raise SigningKeyError(f"signing key must be 32 bytes, got {type(key).__name__}")
    key = bytes(key)
    if len(key) != 32:
        raise SigningKeyError(f"signing key must be exactly 32 bytes, got {len(key)}")
    if key == bytes(32):
        raise SigningKeyError("signing key is all zero (PX4/ArduPilot treat that as 'signing disabled')")
    return key


def load_key_and_timestamp(path: str | os.PathLike) -> tuple[bytes, int | None]:
    """Read a signing key file; return ``(key, timestamp_or_None)``.

    Accepted layouts: 32 raw bytes (key); 40 raw bytes (32 B key + 8 B little-endian timestamp, PX4's
    ``mavlink-signing-key.bin``); or text holding exactly 64 hex digits (surrounding whitespace ignored).
    Anything else raises :class:`SigningKeyError` naming the file and what was found.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(4097)
    except OSError as e:
        raise SigningKeyError(f"cannot read signing key file {os.fspath(path)!r}: {e.strerror or e}") from e
    name = os.fspath(path)
    text = raw.strip()
    key: bytes | None = None
    ts: int | None = None
    if len(text) == 64:
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            key = None  # 64 bytes that are not hex: judged by size below
    if key is None:
        if len(raw) == 32:
            key = raw
        elif len(raw) == 40:
            key, ts = raw[:32], int.from_bytes(raw[32:], "little")
        else:
            raise SigningKeyError(
                f"signing key file {name!r} has {len(raw)} bytes; expected 32 (raw key), 40 (32 B key + "
                "8 B little-endian timestamp, PX4 mavlink-signing-key.bin) or 64 hex digits"
            )
    try:
        return _check_key(key), ts
    except SigningKeyError as e:
        raise SigningKeyError(f"signing key file {name!r}: {e}") from None


def load_key_file(path: str | os.PathLike) -> bytes:
    """Return the 32-byte signing key in ``path`` (see :func:`load_key_and_timestamp` for layouts)."""
    return load_key_and_timestamp(path)[0]


def is_finite_msg(msg, allow: Iterable[str] = frozenset(), raw: Iterable[str] = frozenset()) -> bool:
    """True if every float field (and array element) of ``msg`` is finite.

    Fields named in ``allow`` may be NaN (the protocol's "unused"); +-Inf is not accepted there. Fields
    named in ``raw`` are not checked at all (a bit pattern, e.g. PARAM_SET.param_value).
    """
    allow = allow if isinstance(allow, (set, frozenset)) else frozenset(allow)
    names = _FLOATS.get(msg.get_msgId())
    if names is None:
        names = _float_fields(msg)
    for name in names:
        if name in raw:
            continue
        v = getattr(msg, name)
        nan_ok = name in allow
        if isinstance(v, (list, tuple)):
            for x in v:
                if not math.isfinite(x) and not (nan_ok and x != x):
                    return False
        elif not math.isfinite(v) and not (nan_ok and v != v):
            return False
    return True


class MavCodec:
    """MAVLink 2 encoder/decoder for one local identity ``(src_system, src_component)``.

    Build messages with the wrapped pymavlink object, e.g.
    ``codec.encode(codec.mav.heartbeat_encode(...))``. ``encode`` advances the sequence number
    (pymavlink's ``pack()`` does not). ``decode_datagram`` never raises; see the module docstring for
    the reject reasons. Not thread-safe: one codec per link and thread.
    """

    def __init__(
        self,
        src_system: int,
        src_component: int,
        *,
        nan_ok: dict[str, Iterable[str]] | None = None,
        max_datagram: int = 2048,
        clock: Callable[[], float] = time.time,
    ):
        if not (0 <= src_system <= 255 and 0 <= src_component <= 255):
            raise ValueError(f"src_system/src_component must be 0..255, got {src_system}/{src_component}")
        self.mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        # decode() runs on a key-less twin: signature policy is ours, and pymavlink's checker is unsafe
        self._rx = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        src = DEFAULT_NAN_OK if nan_ok is None else nan_ok
        self.nan_ok: dict[str, set[str]] = {k: set(v) for k, v in src.items()}
        self.max_datagram = int(max_datagram)
        self._clock = clock
        self.rejects: collections.Counter = collections.Counter()
        self.accepted_v1: collections.Counter = collections.Counter()
        self.last_reject: str = ""
        self.rx_frames = 0  # messages returned by decode_datagram
        self.unsigned_allowed = 0  # with signing on: unsigned/badly signed frames let through by allowlist
        self._key: bytes | None = None
        self._allow_unsigned: frozenset[int] = DEFAULT_ALLOW_UNSIGNED
        self._streams: dict[tuple[int, int, int], int] = {}

    # ------------------------------------------------------------------ identity / encode
    @property
    def src_system(self) -> int:
        return self.mav.srcSystem

    @property
    def src_component(self) -> int:
        return self.mav.srcComponent

    @property
    def seq(self) -> int:
        """Sequence number the next encoded frame will carry."""
        return self.mav.seq

    def encode(self, msg) -> bytes:
        """Pack ``msg`` (a pymavlink message, or a `geoadapt.mavlink_packers.Fields`: the same frame, precompiled)
        as a MAVLink 2 frame, signed if signing is on; advance seq."""
        mav = self.mav
        s = mav.signing
        frame_unsigned = getattr(msg, "frame_unsigned", None)
        if frame_unsigned is not None:
            if not s.sign_outgoing:
                buf = frame_unsigned(mav.seq, mav.srcSystem, mav.srcComponent)
                mav.seq = (mav.seq + 1) & 0xFF
                mav.total_packets_sent += 1
                mav.total_bytes_sent += len(buf)
                return buf
            msg = msg.message()
        if s.sign_outgoing:
            s.timestamp = max(s.timestamp, signing_timestamp_now(self._clock()))
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        return buf

    # ------------------------------------------------------------------ signing
    @property
    def signing_enabled(self) -> bool:
        return self._key is not None

    def enable_signing(
        self,
        secret_key: bytes,
        link_id: int,
        sign_outgoing: bool = True,
        allow_unsigned: Iterable[int] = DEFAULT_ALLOW_UNSIGNED,
        initial_timestamp: int | None = None,
    ) -> None:
        """Turn MAVLink 2 signing on: verify every received frame; sign outgoing ones if ``sign_outgoing``.

        ``allow_unsigned``: msgids accepted even unsigned or badly signed (default HEARTBEAT 0,
        RADIO_STATUS 109). ``initial_timestamp`` defaults to wall time (the spec's recommendation).
        """
        key = _check_key(secret_key)
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        s = self.mav.signing
        s.secret_key = key
        s.link_id = int(link_id)
        s.sign_outgoing = bool(sign_outgoing)
        now = signing_timestamp_now(self._clock())
        s.timestamp = max(now if initial_timestamp is None else int(initial_timestamp), s.timestamp)
        self._key = key
        self._allow_unsigned = frozenset(int(m) for m in allow_unsigned)
        self._streams = {}

    def disable_signing(self) -> None:
        """Back to unsigned: nothing is signed, signed and unsigned frames are both accepted."""
        s = self.mav.signing
        s.secret_key = None
        s.sign_outgoing = False
        self._key = None
        self._streams = {}

    def _local_timestamp(self) -> int:
        s = self.mav.signing
        s.timestamp = max(s.timestamp, signing_timestamp_now(self._clock()))
        return s.timestamp

    def _check_signature(self, frame: bytes, sysid: int, compid: int) -> str | None:
        """None if ``frame`` (a whole signed v2 frame) is correctly signed and fresh, else a reason."""
        assert self._key is not None  # only called on a signing link
        sig = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if sig != frame[-6:]:
            return "bad_signature"  # stream state untouched: a forgery cannot lock a stream out
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        key = (link_id, sysid, compid)
        last = self._streams.get(key)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + _STALE_STREAM < self._local_timestamp():
            return "replay"
        self._streams[key] = ts
        s = self.mav.signing
        if ts > s.timestamp:
            s.timestamp = ts  # spec: adopt a larger timestamp from a correctly signed frame
        return None

    # ------------------------------------------------------------------ decode
    def _reject(self, reason: str, detail: str) -> None:
        self.rejects[reason] += 1
        self.last_reject = f"{reason}: {detail}"

    @staticmethod
    def _probe(data: bytes, i: int, n: int):
        """Classify the frame candidate starting at ``data[i]`` (a 0xFD or 0xFE byte).

        Returns ``(None, flen, msgid, signed, hdr_len)`` for a complete, known, CRC-valid frame, else
        ``(reason, detail)``.
        """
        if data[i] == _STX_V2:
            if n - i < 12:
                return "truncated", f"{n - i} B left for a v2 frame at byte {i}"
            plen = data[i + 1]
            incf = data[i + 2]
            if incf & 0xFE:
                return "bad_incompat", f"incompat_flags=0x{incf:02x} at byte {i}"
            signed = incf & 1
            flen = 12 + plen + (_SIG_LEN if signed else 0)
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            hdr = 10
        else:
            if n - i < 8:
                return "truncated", f"{n - i} B left for a v1 frame at byte {i}"
            plen = data[i + 1]
            signed = 0
            flen = 8 + plen
            msgid = data[i + 5]
            hdr = 6
        if i + flen > n:
            return "truncated", f"msgid={msgid} needs {flen} B, {n - i} left at byte {i}"
        extra = _EXTRA.get(msgid)
        if extra is None:
            return "unknown_msgid", f"msgid={msgid} len={plen} at byte {i}"
        end = i + hdr + plen
        if crc16_mcrf4xx(data[i + 1 : end], extra) != (data[end] | (data[end + 1] << 8)):
            return "bad_crc", f"msgid={msgid} len={plen} at byte {i}"
        return None, flen, msgid, signed, hdr

    def _resync(self, data: bytes, start: int, n: int) -> int:
        """Position of the next CRC-valid frame at or after ``start`` (``n`` if none)."""
        find = data.find
        while start < n:
            a = find(b"\xfd", start)
            b = find(b"\xfe", start)
            if a < 0 and b < 0:
                return n
            j = b if a < 0 else a if b < 0 else min(a, b)
            if self._probe(data, j, n)[0] is None:
                return j
            start = j + 1
        return n

    def decode_datagram(self, data) -> list:
        """All valid messages in one UDP datagram, in order. Never raises; rejects are counted."""
        try:
            return self._decode(bytes(data))
        except Exception as e:  # a daemon never dies of its input; this is a bug guard, not control flow
            self._reject("decode_error", f"internal {type(e).__name__}: {e}")
            return []

    def _decode(self, data: bytes) -> list:
        n = len(data)
        out: list = []
        if n == 0:
            self._reject("empty", "zero-length datagram")
            return out
        if n > self.max_datagram:
            self._reject("oversized", f"datagram {n} B > {self.max_datagram} B")
            return out
        i = 0
        while i < n:
            if data[i] != _STX_V2 and data[i] != _STX_V1:
                self._reject("garbage", f"byte 0x{data[i]:02x} at {i} is not a frame start")
                i = self._resync(data, i + 1, n)
                continue
            probe = self._probe(data, i, n)
            if probe[0] is not None:
                self._reject(probe[0], probe[1])
                i = self._resync(data, i + 1, n)
                continue
            _, flen, msgid, signed, hdr = probe
            frame = data[i : i + flen]
            i += flen
            msg = self._accept(frame, msgid, signed, hdr)
            if msg is not None:
                out.append(msg)
        return out

    def _accept(self, frame: bytes, msgid: int, signed: int, hdr: int):
        """Post-CRC checks on one whole frame; the message, or None (counted)."""
        cls = _MAP[msgid]
        v1 = hdr == 6
        sysid, compid = (frame[3], frame[4]) if v1 else (frame[5], frame[6])

        def who() -> str:
            return f"{cls.msgname} from {sysid}/{compid}" + (" (MAVLink 1)" if v1 else "")

        plen = frame[1]
        if plen > _PAYLOAD_MAX[msgid]:
            self._reject("oversized", f"{who()}: payload {plen} B > {_PAYLOAD_MAX[msgid]} B")
            return None
        good_sig = False
        if self._key is not None:
            why = self._check_signature(frame, sysid, compid) if signed else "unsigned"
            if why is None:
                good_sig = True
            elif msgid in self._allow_unsigned:
                self.unsigned_allowed += 1
            else:
                self._reject(why, who())
                return None
        try:
            msg = self._rx.decode(bytearray(frame))
        except Exception as e:
            self._reject("decode_error", f"{who()}: {e}")
            return None
        if not is_finite_msg(msg, self.nan_ok.get(cls.msgname, ()), DEFAULT_RAW_OK.get(cls.msgname, ())):
            self._reject("non_finite", f"{who()}: NaN/Inf in a float field")
            return None
        if good_sig:
            msg._signed = True
            msg._link_id = frame[-13]
        if v1:
            self.accepted_v1["mavlink1"] += 1
        self.rx_frames += 1
        return msg
