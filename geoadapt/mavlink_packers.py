"""Precompiled MAVLink 2 packers for any pymavlink message type: the frame pymavlink would send, byte for byte, for
a sixth of its cost (issue 14: the fcu's streams send ~440 messages a second; pymavlink builds a message object,
then packs it field by field through attribute lookups, ~8 µs a message here, where one ``struct.Struct.pack``
and the plant link's framing take ~1.5 µs).

``FAST.<name>_encode(*args)`` takes the arguments of pymavlink's ``MAVLink.<name>_encode`` (the same order and
values) and returns a :class:`Fields`; :meth:`geoadapt.mavlink_codec.MavCodec.encode` frames it as pymavlink
would (MAVLink 2, trailing zeros of the payload dropped, CRC-16/MCRF4XX with the message's CRC_EXTRA), or, when
the link signs, builds the pymavlink message and signs it the usual way. So a builder written against
pymavlink's ``*_encode`` API (fcu/daemon/gcs_messages.py) serves both: hand it ``link.mav`` for a message object,
``FAST`` for the fast path. tests/test_mavlink_packers.py checks the frames against pymavlink for every message
of the common dialect.

Each packer is generated once per type from the pymavlink class: its struct (``unpacker``) in wire order
(``ordered_fieldnames``), array fields element by element and char fields as one bytes value, exactly as the
class's own ``pack`` does.
"""
from __future__ import annotations

import inspect
from typing import NamedTuple

from geoadapt.mavlink_codec import mavlink2
from geoadapt.plant_link import frame_v2

__all__ = ["FAST", "Fields", "Packer", "packer_for"]


class Packer:
    """The packer of one pymavlink message class `cls`: ``payload(args)`` for the args of its constructor."""

    __slots__ = ("cls", "msgid", "crc_extra", "payload", "n_args", "params", "defaults")

    def __init__(self, cls):
        self.cls = cls
        self.msgid = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        index = {name: i for i, name in enumerate(cls.fieldnames)}
        terms = []
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
            i = index[name]
            if n and types[name] != "char":
                terms.extend(f"a[{i}][{k}]" for k in range(n))
            else:
                terms.append(f"a[{i}]")
        src = f"lambda a: pack({', '.join(terms)})"
        self.payload = eval(compile(src, f"<mavlink packer {cls.msgname}>", "eval"), {"pack": cls.unpacker.pack})
        self.n_args = len(cls.fieldnames)
        # pymavlink's MAVLink.<name>_encode: its defaults (extension fields, HEARTBEAT's mavlink_version) and keywords
        encode = getattr(mavlink2.MAVLink, f"{cls.msgname.lower()}_encode")
        self.params = list(inspect.signature(encode).parameters.values())[1:]
        self.defaults = tuple(p.default for p in self.params)

    def fill(self, args) -> tuple:
        """Positional `args` with the trailing defaults added (fast path), else bound as pymavlink binds them."""
        tail = self.defaults[len(args):]
        if inspect.Parameter.empty in tail or len(args) > self.n_args:
            return self.bind(args, {})
        return args + tail

    def bind(self, args, kwargs) -> tuple:
        bound = inspect.Signature(self.params).bind(*args, **kwargs)
        bound.apply_defaults()
        return tuple(bound.arguments[p.name] for p in self.params)

    def fields(self, args, kwargs) -> Fields:
        """Fields for `args` / `kwargs` as pymavlink's encode method takes them (defaults filled in)."""
        return Fields(self, self.bind(args, kwargs) if kwargs else self.fill(args))


class Fields(NamedTuple):
    """A message to send: its packer and the args of pymavlink's ``<name>_encode`` (see the module docstring)."""

    packer: Packer
    args: tuple

    def frame_unsigned(self, seq: int, sysid: int, compid: int) -> bytes:
        """The unsigned MAVLink 2 frame pymavlink's ``pack`` gives for this message with these header values."""
        p = self.packer
        return frame_v2(seq, sysid, compid, p.msgid, p.crc_extra, p.payload(self.args))

    def message(self):
        """The pymavlink message object (for signing, or for anything that inspects it)."""
        return self.packer.cls(*self.args)

    def get_type(self) -> str:
        return self.packer.cls.msgname


_PACKERS: dict[str, Packer] = {}


def packer_for(name: str) -> Packer:
    """The packer of message `name` as pymavlink's encode methods spell it (``attitude``, ``named_value_float``)."""
    p = _PACKERS.get(name)
    if p is None:
        cls = getattr(mavlink2, f"MAVLink_{name}_message", None)
        if cls is None:
            raise AttributeError(f"no MAVLink message {name!r} in the common dialect")
        p = _PACKERS[name] = Packer(cls)
    return p


class _FastBuilders:
    """``FAST.<name>_encode(*args) -> Fields``: pymavlink's encode methods, returning what to pack."""

    def __getattr__(self, attr: str):
        if not attr.endswith("_encode"):
            raise AttributeError(attr)
        p = packer_for(attr[: -len("_encode")])

        n, fields = p.n_args, p.fields

        def encode(*args, **kwargs):
            return Fields(p, args) if len(args) == n and not kwargs else fields(args, kwargs)

        setattr(self, attr, encode)  # next time: a plain attribute
        return encode


FAST = _FastBuilders()
