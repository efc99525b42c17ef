"""VN-100 registers as small immutable values: id, access, field order and units; encode and decode.

Each register class lists its fields as ``(attribute, kind, unit)``; the kinds are ``s`` text, ``i``
integer, ``f`` float, ``v`` three floats, ``q`` four floats, ``m`` a 3x3 matrix sent row-major,
``i8`` eight integers, and ``i?`` an optional trailing integer (the port field of registers 5-7).

Register 44 (Magnetometer Calibration Control) holds wire numbers whose meaning depends on the
firmware generation read from register 4 (AN012's 1.x, the manual's 2.x, the SDK's 3.x); ``HsiMode``
and ``HsiOutput`` name them by meaning and ``MagCalControl`` maps both ways.
"""

import enum
from dataclasses import dataclass, fields as dc_fields
from typing import ClassVar, Optional, Tuple

from .errors import ConfigError, ParseError
from .protocol import format_float, parse_float, parse_int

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


@_register
class ModelNumber(Register):
    id = 1
    title = "Model Number"
    layout = (("model", "s", ""),)
    model: str


@_register
class HardwareRevision(Register):
    id = 2
    title = "Hardware Revision"
    layout = (("revision", "i", ""),)
    revision: int


@_register
class SerialNumber(Register):
    id = 3
    title = "Serial Number"
    layout = (("serial_number", "i", ""),)
    serial_number: int


@_register
class FirmwareVersion(Register):
    id = 4
    title = "Firmware Version"
    layout = (("version", "s", ""),)
    version: str

    @property
    def generation(self):
        """1, 2 or 3: which register 44 enums apply (newer majors are taken as 3.x)."""
        return firmware_generation(self.version)


@_register
class SerialBaudRate(Register):
    id = 5
    title = "Serial Baud Rate"
    writable = True
    layout = (("baud", "i", "bit/s"), ("port", "i?", ""))
    baud: int
    port: Optional[int] = None


@_register
class AsyncDataOutputType(Register):
    id = 6
    title = "Async Data Output Type"
    writable = True
    layout = (("ador", "i", ""), ("port", "i?", ""))
    ador: int
    port: Optional[int] = None


@_register
class AsyncDataOutputFrequency(Register):
    id = 7
    title = "Async Data Output Frequency"
    writable = True
    layout = (("rate", "i", "Hz"), ("port", "i?", ""))
    rate: int
    port: Optional[int] = None


@_register
class YawPitchRoll(Register):
    id = 8
    title = "Yaw Pitch Roll"
    layout = (("ypr", "v", "deg"),)
    ypr: Vec3


@_register
class Quaternion(Register):
    id = 9
    title = "Quaternion"
    layout = (("quat", "q", ""),)
    quat: Tuple[float, float, float, float]


@_register
class MagneticMeasurements(Register):
    id = 17
    title = "Magnetic Measurements"
    layout = (("mag", "v", "G"),)
    mag: Vec3


@_register
class AccelerationMeasurements(Register):
    id = 18
    title = "Acceleration Measurements"
    layout = (("accel", "v", "m/s^2"),)
    accel: Vec3


@_register
class AngularRateMeasurements(Register):
    id = 19
    title = "Angular Rate Measurements"
    layout = (("gyro", "v", "rad/s"),)
    gyro: Vec3


@_register
class MagAccelRates(Register):
    id = 20
    title = "Magnetic, Acceleration and Angular Rates"
    layout = (("mag", "v", "G"), ("accel", "v", "m/s^2"), ("gyro", "v", "rad/s"))
    mag: Vec3
    accel: Vec3
    gyro: Vec3


@_register
class ReferenceVectors(Register):
    id = 21
    title = "Magnetic and Gravity Reference Vectors"
    writable = True
    layout = (("mag_ref", "v", "G"), ("acc_ref", "v", "m/s^2"))
    mag_ref: Vec3
    acc_ref: Vec3


@_register
class MagCompensation(Register):
    """Register 23: the user's hard/soft-iron compensation, m_comp = C (m - B)."""

    id = 23
    title = "Magnetometer Compensation"
    writable = True
    layout = (("C", "m", ""), ("B", "v", "G"))
    C: Mat3 = IDENTITY
    B: Vec3 = ZERO3


@_register
class YprMagAccelRates(Register):
    id = 27
    title = "Yaw Pitch Roll, Magnetic, Acceleration and Angular Rates"
    layout = (("ypr", "v", "deg"), ("mag", "v", "G"), ("accel", "v", "m/s^2"), ("gyro", "v", "rad/s"))
    ypr: Vec3
    mag: Vec3
    accel: Vec3
    gyro: Vec3


@_register
class CommunicationProtocolControl(Register):
    id = 30
    title = "Communication Protocol Control"
    writable = True
    layout = (("serial_count", "i", ""), ("serial_status", "i", ""), ("spi_count", "i", ""),
              ("spi_status", "i", ""), ("serial_checksum", "i", ""), ("spi_checksum", "i", ""),
              ("error_mode", "i", ""))
    serial_count: int = 0
    serial_status: int = 0
    spi_count: int = 0
    spi_status: int = 0
    serial_checksum: int = 1
    spi_checksum: int = 0
    error_mode: int = 1

    CHECKSUM_8BIT: ClassVar[int] = 1
    CHECKSUM_CRC16: ClassVar[int] = 3


@_register
class MagCalControl(Register):
    """Register 44, as wire numbers; ``mode()``/``output()`` give their meaning for a firmware generation."""

    id = 44
    title = "Magnetometer Calibration Control"
    writable = True
    layout = (("hsi_mode", "i", ""), ("hsi_output", "i", ""), ("converge_rate", "i", ""))
    hsi_mode: int
    hsi_output: int
    converge_rate: int

    def mode(self, generation):
        """The HsiMode this wire value means, or None when the firmware does not define it."""
        return _meaning(HSI_MODE_WIRE, generation, self.hsi_mode)

    def output(self, generation):
        """The HsiOutput this wire value means, or None when the firmware does not define it."""
        return _meaning(HSI_OUTPUT_WIRE, generation, self.hsi_output)

    @classmethod
    def build(cls, mode, output, converge_rate, generation):
        """From meanings, for the firmware generation given."""
        return cls(_wire(HSI_MODE_WIRE, generation, mode), _wire(HSI_OUTPUT_WIRE, generation, output),
                   converge_rate)

    def replace(self, generation, mode=None, output=None, converge_rate=None):
        """A copy with the fields given (by meaning) changed."""
        return MagCalControl(
            self.hsi_mode if mode is None else _wire(HSI_MODE_WIRE, generation, mode),
            self.hsi_output if output is None else _wire(HSI_OUTPUT_WIRE, generation, output),
            self.converge_rate if converge_rate is None else converge_rate)


@_register
class MagCalStatus(Register):
    """Register 46 on older firmware: the on-board estimator's 8 bins (all zero on firmware 3.x)."""

    id = 46
    title = "Magnetometer Calibration Status"
    layout = (("last_bin", "i", ""), ("num_meas", "i", ""), ("avg_residual", "f", "G"),
              ("last_meas", "v", "G"), ("bins", "i8", ""))
    last_bin: int
    num_meas: int
    avg_residual: float
    last_meas: Vec3
    bins: Tuple[int, int, int, int, int, int, int, int]


@_register
class CalculatedMagCal(Register):
    """Register 47: the on-board estimate, m_comp = C (m - B), applied after register 23."""

    id = 47
    title = "Calculated Magnetometer Calibration"
    layout = (("C", "m", ""), ("B", "v", "G"))
    C: Mat3 = IDENTITY
    B: Vec3 = ZERO3


@dataclass(frozen=True)
class BinaryOutput(Register):
    """Registers 75-77 (Binary Output 1-3): AsyncMode (0 off, 1 or 2 a serial port, 3 both),
    RateDivisor (of the IMU's 800 Hz), OutputGroup, then one field mask per group bit set. On the
    wire the group and the field masks are hex (``$VNWRG,75,2,16,01,0029``); ``fields`` is the
    tuple of masks in group-bit order."""

    writable = True
    layout = (("async_mode", "i", ""), ("rate_divisor", "i", ""), ("group", "i", ""), ("fields", "i8", ""))
    async_mode: int = 0
    rate_divisor: int = 0
    group: int = 0
    fields: Tuple[int, ...] = ()

    @classmethod
    def field_count(cls):
        return 3, 3 + 7

    @classmethod
    def decode(cls, fields):
        if len(fields) < 3:
            raise ParseError("register {} has {} fields, expected at least 3".format(cls.id, len(fields)))
        try:
            group = int(fields[2].strip(), 16)
            masks = tuple(int(f.strip(), 16) for f in fields[3:])
        except ValueError:
            raise ParseError("register {}: the group and field masks are hex, not {!r}".format(
                cls.id, ",".join(fields[2:]))) from None
        if len(masks) != bin(group).count("1"):
            raise ParseError("register {}: group {:02X} takes {} field masks, not {}".format(
                cls.id, group, bin(group).count("1"), len(masks)))
        return cls(parse_int(fields[0]), parse_int(fields[1]), group, masks)

    @classmethod
    def from_flat(cls, flat):
        return cls(int(flat[0]), int(flat[1]), int(flat[2]), tuple(int(v) for v in flat[3:]))

    def encode(self):
        return ["%d" % self.async_mode, "%d" % self.rate_divisor, "%02X" % self.group] + \
            ["%04X" % m for m in self.fields]

    def flat(self):
        return [self.async_mode, self.rate_divisor, self.group] + list(self.fields)

    def masks(self):
        """{group bit: field mask}."""
        groups = [i for i in range(8) if self.group >> i & 1]
        return dict(zip(groups, self.fields))

    def rate(self):
        """Packets per second, 0 when off."""
        return 800.0 / self.rate_divisor if self.async_mode and self.rate_divisor else 0.0

    def off(self):
        return type(self)(0, self.rate_divisor, self.group, self.fields)


@_register
class BinaryOutput1(BinaryOutput):
    id = 75
    title = "Binary Output 1"


@_register
class BinaryOutput2(BinaryOutput):
    id = 76
    title = "Binary Output 2"


@_register
class BinaryOutput3(BinaryOutput):
    id = 77
    title = "Binary Output 3"


BINARY_OUTPUTS = (BinaryOutput1, BinaryOutput2, BinaryOutput3)


# ---- register 44 by firmware generation ----------------------------------------------------------

class HsiMode(enum.Enum):
    """What the on-board hard/soft-iron estimator does."""

    OFF = "off"
    RUN = "run"
    RESET = "reset"


class HsiOutput(enum.Enum):
    """Which compensation the magnetic output carries."""

    OFF = "no compensation"
    REGISTER_23 = "register 23 only"
    ONBOARD = "register 23 then on-board (register 47)"


HSI_MODE_WIRE = {
    1: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
    2: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
    3: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
}

# AN012 (1.x) names 0 CAL_OFF and 1 CAL_MANUAL; the manual (2.x) and SDK (3.x) name 1 and 3. The
# numbers read as bit flags (bit 0 register 23, bit 1 on-board), so 3 is taken as on-board on 1.x too.
HSI_OUTPUT_WIRE = {
    1: {HsiOutput.OFF: 0, HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
    2: {HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
    3: {HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
}


def firmware_generation(version):
    """1, 2 or 3 from a firmware version string such as ``2.1.0.0``; ParseError when unreadable."""
    try:
        major = int(str(version).strip().split(".")[0])
    except ValueError:
        raise ParseError("unreadable firmware version {!r}".format(version)) from None
    if major < 1:
        raise ParseError("unknown firmware version {!r}".format(version))
    return min(major, 3)


def _meaning(table, generation, wire):
    for meaning, number in table[generation].items():
        if number == wire:
            return meaning
    return None


def _wire(table, generation, meaning):
    try:
        return table[generation][meaning]
    except KeyError:
        raise ConfigError("firmware {}.x has no setting for {}".format(generation, meaning.value)) from None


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
