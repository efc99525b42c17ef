"""The VN-100 registers vnhost knows, one frozen dataclass each: id, title, access, fields and units.

The field kinds and the codec are in ``base``; register 44's meanings per firmware in ``hsi``.
"""

from dataclasses import dataclass
from typing import ClassVar, Optional, Tuple

from ..errors import ParseError
from ..protocol import parse_int
from .base import IDENTITY, ZERO3, Mat3, Register, Vec3, _register
from .hsi import HSI_MODE_WIRE, HSI_OUTPUT_WIRE, _meaning, _wire, firmware_generation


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
