"""The register value type: a frozen dataclass with an id, access and field layout, and the wire codec.

Each register class lists its fields as ``(attribute, kind, unit)``; the kinds are ``s`` text, ``i``
integer, ``f`` float, ``v`` three floats, ``q`` four floats, ``m`` a 3x3 matrix sent row-major,
``i8`` eight integers, and ``i?`` an optional trailing integer (the port field of registers 5-7).
``Register`` reads and writes those fields as the device prints them; ``REGISTERS`` is the table of
every class by id, filled by ``_register``, and ``register_class`` looks one up by id or name.
"""

from dataclasses import dataclass, fields as dc_fields
from typing import ClassVar, Tuple

from ..errors import ConfigError, ParseError
from ..protocol import format_float, parse_float, parse_int

_WIDTH = {"s": 1, "i": 1, "f": 1, "v": 3, "q": 4, "m": 9, "i8": 8, "i?": 1}

Vec3 = Tuple[float, float, float]
Mat3 = Tuple[Vec3, Vec3, Vec3]

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
ZERO3 = (0.0, 0.0, 0.0)


class Register:
    """Base of the register values. Subclasses are frozen dataclasses with the class attributes below."""

    id: ClassVar[int]
    title: ClassVar[str]
    writable: ClassVar[bool] = False
    layout: ClassVar[tuple] = ()

    @classmethod
    def field_count(cls):
        """(least, most) fields on the wire."""
        most = sum(_WIDTH[kind] for _, kind, _ in cls.layout)
        optional = sum(1 for _, kind, _ in cls.layout if kind == "i?")
        return most - optional, most

    @classmethod
    def decode(cls, fields):
        """From the fields of a reply (register id already removed)."""
        least, most = cls.field_count()
        if not least <= len(fields) <= most:
            raise ParseError("register {} has {} fields, expected {}".format(
                cls.id, len(fields), least if least == most else "{}-{}".format(least, most)))
        values, i = [], 0
        for _, kind, _ in cls.layout:
            if kind == "i?":
                values.append(parse_int(fields[i]) if i < len(fields) else None)
                i += 1
                continue
            n = _WIDTH[kind]
            chunk = fields[i:i + n]
            i += n
            if kind == "s":
                values.append(chunk[0].strip())
            elif kind in ("i", "i8"):
                ints = tuple(parse_int(f) for f in chunk)
                values.append(ints[0] if kind == "i" else ints)
            else:
                floats = tuple(parse_float(f) for f in chunk)
                if kind == "f":
                    values.append(floats[0])
                elif kind == "m":
                    values.append((floats[0:3], floats[3:6], floats[6:9]))
                else:
                    values.append(floats)
        return cls(*values)

    def encode(self):
        """The fields of a write, as text the device accepts."""
        out = []
        for attr, kind, _ in self.layout:
            value = getattr(self, attr)
            if kind == "s":
                out.append(str(value))
            elif kind == "i?":
                if value is not None:
                    out.append("%d" % value)
            elif kind == "i":
                out.append("%d" % value)
            elif kind == "i8":
                out.extend("%d" % v for v in value)
            elif kind == "f":
                out.append(format_float(value))
            elif kind == "m":
                out.extend(format_float(v) for row in value for v in row)
            else:
                out.extend(format_float(v) for v in value)
        return out

    def flat(self):
        """The values as one flat list of numbers (or text), in wire order."""
        out = []
        for attr, kind, _ in self.layout:
            value = getattr(self, attr)
            if kind == "m":
                out.extend(v for row in value for v in row)
            elif kind in ("v", "q", "i8"):
                out.extend(value)
            elif not (kind == "i?" and value is None):
                out.append(value)
        return out

    def to_dict(self):
        """JSON-ready: matrices as lists of lists, vectors as lists."""
        out = {}
        for f in dc_fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[f.name] = value
        return out


def _register(cls):
    cls = dataclass(frozen=True)(cls)
    REGISTERS[cls.id] = cls
    return cls


REGISTERS = {}


def register_class(key):
    """The register class for an id (int or digits) or a class name (case-insensitive)."""
    if isinstance(key, type) and issubclass(key, Register):
        return key
    text = str(key).strip()
    if text.isdigit():
        cls = REGISTERS.get(int(text))
        if cls is None:
            raise ConfigError("register {} is not known to vnhost (known: {})".format(
                text, ", ".join(str(i) for i in sorted(REGISTERS))))
        return cls
    for cls in REGISTERS.values():
        if cls.__name__.lower() == text.lower().replace("_", ""):
            return cls
    raise ConfigError("unknown register {!r}".format(key))
