"""The simulated VN-100's own register tables, written from the VN-100 user manual.

The client has its tables in ``vnhost.registers`` and ``vnhost.protocol``; the simulator does not
import them: a wrong entry there would be copied here, and the simulator could then not catch it.
``tests/test_sim_tables.py`` compares the two copies entry by entry, so a mistake in either shows.

A register is its id, name, whether it can be written, and the kind of each field on the wire
(``i`` integer, ``f`` float, ``s`` text); ``optional`` trailing fields (the port of registers 5-7)
may be left out of a write.
"""

from collections import namedtuple

Register = namedtuple("Register", "id name writable kinds optional")


def _reg(id_, name, writable, kinds, optional=0):
    return Register(id_, name, writable, tuple(kinds), optional)


def field_count(register):
    """(least, most) fields a write carries after the register id."""
    return len(register.kinds) - register.optional, len(register.kinds)


_V3 = "fff"
_M3 = "f" * 9

#: Every register the simulator answers, by id (manual, section 4; 75-77 from section 8).
REGISTERS = {r.id: r for r in (
    _reg(1, "Model Number", False, "s"),
    _reg(2, "Hardware Revision", False, "i"),
    _reg(3, "Serial Number", False, "i"),
    _reg(4, "Firmware Version", False, "s"),
    _reg(5, "Serial Baud Rate", True, "ii", optional=1),
    _reg(6, "Async Data Output Type", True, "ii", optional=1),
    _reg(7, "Async Data Output Frequency", True, "ii", optional=1),
    _reg(8, "Yaw Pitch Roll", False, _V3),
    _reg(9, "Quaternion", False, "ffff"),
    _reg(15, "Quaternion, Magnetic, Acceleration and Angular Rates", False, "ffff" + _V3 * 3),
    _reg(17, "Magnetic Measurements", False, _V3),
    _reg(18, "Acceleration Measurements", False, _V3),
    _reg(19, "Angular Rate Measurements", False, _V3),
    _reg(20, "Magnetic, Acceleration and Angular Rates", False, _V3 * 3),
    _reg(21, "Magnetic and Gravity Reference Vectors", True, _V3 * 2),
    _reg(23, "Magnetometer Compensation", True, _M3 + _V3),
    _reg(27, "Yaw Pitch Roll, Magnetic, Acceleration and Angular Rates", False, _V3 * 4),
    _reg(30, "Communication Protocol Control", True, "i" * 7),
    _reg(44, "Magnetometer Calibration Control", True, "iii"),
    _reg(46, "Magnetometer Calibration Status", False, "iif" + _V3 + "i" * 8),
    _reg(47, "Calculated Magnetometer Calibration", False, _M3 + _V3),
    _reg(54, "IMU Measurements", False, _V3 * 3 + "ff"),
    _reg(75, "Binary Output 1", True, "iii" + "i" * 7, optional=7),
    _reg(76, "Binary Output 2", True, "iii" + "i" * 7, optional=7),
    _reg(77, "Binary Output 3", True, "iii" + "i" * 7, optional=7),
    _reg(80, "Delta Theta and Delta Velocity", False, "f" + _V3 * 2),
    _reg(239, "Yaw Pitch Roll, True Body Acceleration and Angular Rates", False, _V3 * 3),
)}

#: Register 5: the serial port's baud rates.
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 460800, 921600)
#: Register 7: the asynchronous output rates, Hz (0, off, on newer firmware only).
ASYNC_RATES = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200)
#: Register 6: ADOR number -> the header of the asynchronous line (section 6).
ASYNC_TYPES = {0: None, 1: "YPR", 2: "QTN", 8: "QMR", 10: "MAG", 11: "ACC", 12: "GYR", 13: "MAR",
               14: "YMR", 19: "IMU"}

#: Register 30, SerialChecksum: what the device appends to what it sends.
CHECKSUM_8BIT, CHECKSUM_CRC16 = 1, 3

#: Register 44 by firmware generation (section 5): meaning -> wire number. HSIMode 2 resets the
#: estimator and is never read back. HSIOutput 0 (no compensation) exists on 1.x only.
HSI_MODE = {generation: {"off": 0, "run": 1, "reset": 2} for generation in (1, 2, 3)}
HSI_OUTPUT = {
    1: {"none": 0, "register 23": 1, "onboard": 3},
    2: {"register 23": 1, "onboard": 3},
    3: {"register 23": 1, "onboard": 3},
}

# $VNERR codes (section 3).
E_OVERFLOW, E_CHECKSUM, E_COMMAND, E_FEW, E_MANY, E_PARAM, E_REGISTER, E_ACCESS, E_BAUD = (
    2, 3, 4, 5, 6, 7, 8, 9, 12)


def firmware_generation(version):
    """1, 2 or 3 from a version such as ``2.1.0.0`` (later majors behave as 3.x)."""
    return max(1, min(int(str(version).split(".")[0]), 3))

#: Registers 23 and 47 at the factory and after a reset: C identity, B zero.
IDENTITY12 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
