"""ROS 2 CDR (XCDR1, little endian) codecs for fixed-size messages, compiled from ROS 2 ``.msg`` text.

Wire format (OMG DDS-XTypes / the encoding rmw_fastrtps and rmw_cyclonedds use, MCAP ``cdr``):

- a 4-byte encapsulation header ``00 01 00 00`` (representation CDR_LE, options 0);
- then the fields in declaration order; each primitive is aligned to its own size (1, 2, 4 or 8 bytes)
  measured from the end of the header, with zero padding bytes; fixed arrays ``T[N]`` are N
  consecutive elements aligned like T, with no length prefix; ``bool`` is one byte 0/1.

Only fixed-size messages are supported (primitives and fixed arrays of primitives): no strings,
sequences or nested types, so every message of a type has the same length and one precompiled
``struct.Struct`` with explicit ``x`` padding encodes it. ``encode`` and ``decode`` are generated Python
functions (see :func:`compile_msg`), which keeps the hot path to one ``Struct.pack`` call.

Pure code: no I/O, clocks or globals beyond the module's constant tables.
"""

from __future__ import annotations

import keyword
import re
import struct
from dataclasses import dataclass
from typing import Any, Callable

CDR_LE_HEADER = b"\x00\x01\x00\x00"
CDR_BE_HEADER = b"\x00\x00\x00\x00"

# ROS 2 primitive type -> (struct code, size in bytes). ``byte`` and ``char`` are uint8 on the wire in ROS 2.
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("B", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}

# rosidl_adapter's naming rules: fields lower_snake_case without "__" or a trailing "_", constants UPPER_CASE.
FIELD_NAME_RE = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
CONSTANT_NAME_RE = re.compile(r"^[A-Z](?:[A-Z0-9_]*[A-Z0-9])?$")
_FIELD_TYPE_RE = re.compile(r"^([a-z][a-z0-9]*)(?:\[(\d+)\])?$")

# Trailing bytes some DDS stacks append to pad the payload to a multiple of 4 (RTPS encapsulation options).
_MAX_TRAILING_PAD = 7


class MsgDefinitionError(ValueError):
    """A ``.msg`` text uses syntax or types this codec does not support."""


class TelemetryEncodeError(ValueError):
    """Values that do not fit the message type (names the field)."""


class TelemetryDecodeError(ValueError):
    """Bytes that are not a valid CDR message of the expected type."""


@dataclass(frozen=True)
class Field:
    """One field: ROS 2 primitive ``type``; ``count`` is None for a scalar or N for ``type[N]``."""

    name: str
    type: str
    count: int | None = None

    @property
    def n_values(self) -> int:
        return 1 if self.count is None else self.count


@dataclass(frozen=True)
class Constant:
    type: str
    name: str
    value: int | float | bool


def parse_msg(text: str, what: str = "msg") -> tuple[list[Field], list[Constant]]:
    """Parse ROS 2 ``.msg`` text restricted to fixed-size primitives and fixed arrays.

    Raises MsgDefinitionError naming ``what`` and the line for anything else (strings, sequences,
    nested types, default values, bad names).
    """
    fields: list[Field] = []
    constants: list[Constant] = []
    seen: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()  # no string constants are supported, so '#' always starts a comment
        if not line:
            continue
        where = f"{what}:{lineno}: {raw.strip()!r}"
        parts = line.split(None, 1)
        if len(parts) != 2:
            raise MsgDefinitionError(f"{where}: expected 'TYPE NAME' or 'TYPE NAME=VALUE'")
        if "=" in parts[1]:  # a constant (the type token itself may hold '<=' of a bounded type)
            cname, value_text = (x.strip() for x in parts[1].split("=", 1))
            ctype = parts[0]
            if ctype not in PRIMITIVES:
                raise MsgDefinitionError(f"{where}: constant type {ctype!r} is not a primitive")
            if not CONSTANT_NAME_RE.match(cname):
                raise MsgDefinitionError(f"{where}: constant name {cname!r} must be UPPER_CASE")
            constants.append(Constant(ctype, cname, _parse_constant(ctype, value_text, where)))
            continue
        parts = line.split()
        if len(parts) != 2:
            raise MsgDefinitionError(f"{where}: expected 'TYPE NAME' (default values are not supported)")
        ftype, fname = parts
        m = _FIELD_TYPE_RE.match(ftype)
        if not m or m.group(1) not in PRIMITIVES:
            raise MsgDefinitionError(
                f"{where}: type {ftype!r} is not a fixed-size primitive or fixed array (strings, sequences, "
                "bounded arrays and nested types are not supported)"
            )
        if not FIELD_NAME_RE.match(fname) or keyword.iskeyword(fname):
            raise MsgDefinitionError(f"{where}: field name {fname!r} must be lower_snake_case (ROS 2 rule)")
        if fname in seen:
            raise MsgDefinitionError(f"{where}: duplicate field {fname!r}")
        seen.add(fname)
        count = int(m.group(2)) if m.group(2) is not None else None
        if count is not None and count < 1:
            raise MsgDefinitionError(f"{where}: array length must be >= 1")
        fields.append(Field(fname, m.group(1), count))
    if not fields:
        raise MsgDefinitionError(f"{what}: no fields")
    return fields, constants


def _parse_constant(ctype: str, text: str, where: str) -> int | float | bool:
    try:
        if ctype == "bool":
            if text.lower() in ("true", "1"):
                return True
            if text.lower() in ("false", "0"):
                return False
            raise ValueError(text)
        if ctype.startswith("float"):
            return float(text)
        value = int(text, 0)
        struct.pack("<" + PRIMITIVES[ctype][0], value)  # range check
        return value
    except (ValueError, struct.error):
        raise MsgDefinitionError(f"{where}: bad {ctype} constant value {text!r}") from None


@dataclass(frozen=True)
class Layout:
    """Byte layout of a message body (after the 4-byte header)."""

    fmt: str                      # struct format, little endian, explicit 'x' padding
    offsets: dict[str, int]       # field name -> offset from the start of the body
    body_size: int                # bytes after the header


def layout(fields: list[Field]) -> Layout:
    """CDR layout: align every primitive to its size relative to the end of the encapsulation header."""
    fmt = ["<"]
    offsets: dict[str, int] = {}
    pos = 0
    for f in fields:
        code, size = PRIMITIVES[f.type]
        pad = (-pos) % size
        if pad:
            fmt.append(f"{pad}x")
            pos += pad
        offsets[f.name] = pos
        fmt.append(code if f.count is None else f"{f.count}{code}")
        pos += size * f.n_values
    return Layout("".join(fmt), offsets, pos)


class MsgType:
    """A compiled fixed-size ROS 2 message type.

    ``encode(**fields)``, ``encode(v1, v2, ...)`` or ``encode((v1, v2, ...))`` -> CDR bytes (header included);
    arrays are any sequences of the right length. If the type has a ``version`` field (geoadapt's own types),
    it is filled with ``MESSAGE_VERSION`` and left out of the positional order; passing ``version=`` is allowed
    only with that value. ``decode(bytes) -> dict`` (arrays as tuples; a wrong length, header or version raises
    TelemetryDecodeError). ``encoder`` / ``decoder`` are the raw generated functions for hot loops
    (``encoder`` takes the values positionally or by name; it raises struct.error/ValueError/TypeError on bad input
    instead of TelemetryEncodeError). ``unpack(bytes)`` gives the flat tuple of primitive values.
    """

    def __init__(self, name: str, package: str, msg_text: str):
        self.name = name
        self.package = package
        self.schema_name = f"{package}/msg/{name}"
        self.msg_text = msg_text
        self.fields, self.constants = parse_msg(msg_text, self.schema_name)
        self.constant_values = {c.name: c.value for c in self.constants}
        self.layout = layout(self.fields)
        self.struct = struct.Struct(self.layout.fmt)
        self.size = len(CDR_LE_HEADER) + self.layout.body_size
        assert self.struct.size == self.layout.body_size
        self.field_names = tuple(f.name for f in self.fields)
        self.versioned = bool(self.fields) and self.fields[0].name == "version"
        if self.versioned:
            if self.fields[0].type != "uint8" or "MESSAGE_VERSION" not in self.constant_values:
                raise MsgDefinitionError(
                    f"{self.schema_name}: a 'version' field must be the first field, uint8, with a MESSAGE_VERSION constant"
                )
        self.version = int(self.constant_values.get("MESSAGE_VERSION", 0))
        # Positional order for encode(): every field except the implicit version.
        self.value_names = self.field_names[1:] if self.versioned else self.field_names
        ts = self.layout.offsets.get("timestamp")
        self.timestamp_offset = None if ts is None else len(CDR_LE_HEADER) + ts
        self.encoder, self.decoder = compile_msg(self)

    def __repr__(self) -> str:
        return f"MsgType({self.schema_name}, {self.size} B)"

    def encode(self, *args: Any, **kwargs: Any) -> bytes:
        if len(args) == 1 and not kwargs and isinstance(args[0], (tuple, list)):
            args = tuple(args[0])
        try:
            return self.encoder(*args, **kwargs)
        except (struct.error, TypeError, ValueError) as exc:
            raise TelemetryEncodeError(self._explain(args, kwargs, exc)) from None

    def decode(self, data: bytes | bytearray | memoryview) -> dict[str, Any]:
        return self.decoder(data)

    def unpack(self, data: bytes | bytearray | memoryview) -> tuple:
        """Flat tuple of every primitive value (arrays expanded), after the same checks as decode()."""
        self.decoder(data)  # validation (length, header, version)
        return self.struct.unpack_from(data, len(CDR_LE_HEADER))

    def _explain(self, args: tuple, kwargs: dict, exc: Exception) -> str:
        """Find which field is wrong, for a clear error (only runs after a failed encode)."""
        prefix = self.schema_name
        if len(args) > len(self.value_names):
            return f"{prefix}: {len(args)} positional values given, the type has {len(self.value_names)} ({', '.join(self.value_names)})"
        values = dict(zip(self.value_names, args))
        for k, v in kwargs.items():
            if k in values:
                return f"{prefix}: field {k!r} given twice"
            if k not in self.field_names:
                return f"{prefix}: unknown field {k!r} (fields: {', '.join(self.field_names)})"
            values[k] = v
        if self.versioned and "version" in values and values["version"] != self.version:
            return f"{prefix}: version must be {self.version}, got {values['version']!r}"
        missing = [n for n in self.value_names if n not in values]
        if missing:
            return f"{prefix}: missing field(s) {', '.join(missing)}"
        for f in self.fields:
            if f.name not in values:
                continue
            v = values[f.name]
            items = [v]
            if f.count is not None:
                try:
                    items = list(v)
                except TypeError:
                    return f"{prefix}.{f.name}: expected a sequence of {f.count} {f.type}, got {type(v).__name__}"
                if len(items) != f.count:
                    return f"{prefix}.{f.name}: expected {f.count} values, got {len(items)}"
            code = "<" + PRIMITIVES[f.type][0]
            for item in items:
                try:
                    struct.pack(code, item)
                except (struct.error, TypeError, ValueError) as e:
                    return f"{prefix}.{f.name}: {item!r} is not a valid {f.type} ({e})"
        return f"{prefix}: {exc}"


def compile_msg(mt: MsgType) -> tuple[Callable[..., bytes], Callable[[Any], dict]]:
    """Generate ``encode`` and ``decode`` functions for ``mt`` (code generation, like namedtuple).

    The encoder unpacks each array with a tuple assignment, so a wrong array length raises instead of
    being silently truncated; the decoder slices the flat unpacked tuple into fields.
    """
    pack = mt.struct.pack
    header = CDR_LE_HEADER
    params = list(mt.value_names)
    enc_lines = []
    pack_args = []
    for f in mt.fields:
        if f.name == "version" and mt.versioned:
            pack_args.append("version")
            continue
        if f.count is None:
            pack_args.append(f.name)
        else:
            names = [f"_{f.name}_{i}" for i in range(f.count)]
            enc_lines.append(f"    {', '.join(names)}, = {f.name}")
            pack_args.extend(names)
    signature = ", ".join(params)
    if mt.versioned:
        signature += f", *, version={mt.version}"
        enc_lines.insert(0, f"    if version != {mt.version}: raise ValueError('version must be {mt.version}')")
    enc_src = (
        f"def encode({signature}):\n"
        + "".join(line + "\n" for line in enc_lines)
        + f"    return _header + _pack({', '.join(pack_args)})\n"
    )

    size = mt.size
    dec_items = []
    i = 0
    for f in mt.fields:
        if f.count is None:
            dec_items.append(f"{f.name!r}: v[{i}]")
            i += 1
        else:
            dec_items.append(f"{f.name!r}: v[{i}:{i + f.count}]")
            i += f.count
    version_check = ""
    if mt.versioned:
        version_check = (
            f"    if v[0] != {mt.version}:\n"
            f"        raise _DecodeError(f'{mt.schema_name}: version {{v[0]}} on the wire, this decoder reads {mt.version}')\n"
        )
    dec_src = (
        "def decode(data):\n"
        "    n = len(data)\n"
        f"    if n < {size} or n > {size + _MAX_TRAILING_PAD}:\n"
        f"        raise _DecodeError(f'{mt.schema_name}: {{n}} bytes, expected {size}')\n"
        "    if data[0:2] != b'\\x00\\x01':\n"
        "        raise _DecodeError(_header_error(data))\n"
        f"    v = _unpack_from(data, 4)\n"
        + version_check
        + "    return {" + ", ".join(dec_items) + "}\n"
    )
    ns: dict[str, Any] = {
        "_header": header,
        "_pack": pack,
        "_unpack_from": mt.struct.unpack_from,
        "_DecodeError": TelemetryDecodeError,
        "_header_error": lambda data: _header_error(mt.schema_name, data),
    }
    exec(compile(enc_src, f"<cdr encode {mt.schema_name}>", "exec"), ns)
    exec(compile(dec_src, f"<cdr decode {mt.schema_name}>", "exec"), ns)
    encode, decode = ns["encode"], ns["decode"]
    encode.__doc__ = f"Encode {mt.schema_name} to CDR bytes (header included). Fields: {', '.join(mt.value_names)}."
    decode.__doc__ = f"Decode CDR bytes of {mt.schema_name} into a dict of fields."
    return encode, decode


def _header_error(schema_name: str, data: Any) -> str:
    head = bytes(data[0:4])
    if head[0:2] == CDR_BE_HEADER[0:2]:
        return f"{schema_name}: big-endian CDR (header {head.hex(' ')}) is not supported"
    return f"{schema_name}: not a CDR little-endian payload (header {head.hex(' ')}, expected 00 01 ..)"
