"""VN-100 registers as small immutable values: id, access, field order and units; encode and decode.

Pure (no I/O): ``base`` is the value type and its wire codec, ``table`` the registers vnhost knows,
``hsi`` register 44's numbers per firmware generation, and ``DeviceInfo`` what identifying a device
found. Everything is imported from here: ``from vnhost.registers import MagCompensation``.
"""

from collections import namedtuple

from .base import IDENTITY, REGISTERS, ZERO3, Mat3, Register, Vec3, register_class
from .hsi import HSI_MODE_WIRE, HSI_OUTPUT_WIRE, HsiMode, HsiOutput, firmware_generation
from .table import (BINARY_OUTPUTS, AccelerationMeasurements, AngularRateMeasurements, AsyncDataOutputFrequency,
                    AsyncDataOutputType, BinaryOutput, BinaryOutput1, BinaryOutput2, BinaryOutput3, CalculatedMagCal,
                    CommunicationProtocolControl, FirmwareVersion, HardwareRevision, MagAccelRates,
                    MagCalControl, MagCalStatus, MagCompensation, MagneticMeasurements, ModelNumber,
                    Quaternion, ReferenceVectors, SerialBaudRate, SerialNumber, YawPitchRoll,
                    YprMagAccelRates)

DeviceInfo = namedtuple("DeviceInfo", "model hardware_revision serial_number firmware generation")
DeviceInfo.__doc__ = """What identifying a device read: ``model`` (register 1), ``hardware_revision``
(2) and ``serial_number`` (3), None where the model lacks the register, ``firmware`` (4), and the
``generation`` (1, 2 or 3) that decides register 44's meanings."""

__all__ = [
    "IDENTITY", "REGISTERS", "ZERO3", "Mat3", "Register", "Vec3", "register_class",
    "HSI_MODE_WIRE", "HSI_OUTPUT_WIRE", "HsiMode", "HsiOutput", "firmware_generation",
    "BINARY_OUTPUTS", "AccelerationMeasurements", "AngularRateMeasurements", "AsyncDataOutputFrequency",
    "AsyncDataOutputType", "BinaryOutput", "BinaryOutput1", "BinaryOutput2", "BinaryOutput3",
    "CalculatedMagCal", "CommunicationProtocolControl", "FirmwareVersion", "HardwareRevision",
    "MagAccelRates", "MagCalControl", "MagCalStatus", "MagCompensation", "MagneticMeasurements",
    "ModelNumber", "Quaternion", "ReferenceVectors", "SerialBaudRate", "SerialNumber", "YawPitchRoll",
    "YprMagAccelRates", "DeviceInfo",
]
