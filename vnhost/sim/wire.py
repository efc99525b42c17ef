"""What the simulated VN-100 puts on the wire, and how it checks what it receives: checksums, framing,
numbers, the layouts of the asynchronous lines and measurement registers, and binary packets.

Computed here from the VN-100 user manual (checksums, asynchronous and binary output), not borrowed from the client's
``vnhost.protocol`` and ``vnhost.binary``: a checksum or a layout the client got wrong would otherwise be agreed with by
the simulator, and no test against it would fail. ``tests/test_sim_tables.py`` checks the two
against each other and against the manual's verified strings.
"""

import functools
import operator
import re
import struct


def checksum8(data):
    """The 8-bit checksum: XOR of every byte between ``$`` and ``*``."""
    return functools.reduce(operator.xor, data, 0)


def _crc_step(crc):
    for _ in range(8):
        crc = (crc << 1) ^ 0x1021 if crc & 0x8000 else crc << 1
    return crc & 0xFFFF


_CRC_BY_TOP_BYTE = [_crc_step(top << 8) for top in range(256)]


def crc16(data):
    """CRC-16/XMODEM: polynomial 0x1021, init 0, no reflection, no final XOR."""
    crc = 0
    for byte in data:
        crc = (crc << 8 & 0xFF00) ^ _CRC_BY_TOP_BYTE[crc >> 8 ^ byte]
    return crc


def frame(body, crc, ending):
    """``$<body>*<checksum><ending>`` as bytes; ``crc`` picks CRC-16 over the 8-bit checksum."""
    data = body.encode("ascii")
    tail = b"%04X" % crc16(data) if crc else b"%02X" % checksum8(data)
    return b"$" + data + b"*" + tail + ending


_HEX = re.compile(rb"[0-9A-Fa-f]+\Z")


def checksum_ok(body, tail):
    """Whether the checksum ``tail`` after ``*`` matches ``body``: two hex digits for the 8-bit
    checksum, four for CRC-16, ``XX``/``XXXX`` to bypass it."""
    if tail.upper() in (b"XX", b"XXXX"):
        return True
    if not _HEX.match(tail) or len(tail) not in (2, 4):
        return False
    return int(tail, 16) == (checksum8(body) if len(tail) == 2 else crc16(body))


# ---- numbers -------------------------------------------------------------------------------------

_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*\Z")


def number(text):
    """A decimal field of a write as a float, or None when it is not one (inf and nan are not)."""
    return float(text) if _NUMBER.match(text) else None


def format_number(value, number_format):
    """A float as a register reply prints it: ``fixed`` (+1.000000), ``exp`` (+1.000000E+00, old
    firmware) or ``short`` (1, 0.25: the shortest form, as newer firmware prints)."""
    if number_format == "exp":
        return "%+.6E" % value
    if number_format == "short":
        text = ("%.7g" % value).upper()
        return "0" if text == "-0" else text
    return "%+.6f" % value


def format_fields(kinds, values, number_format):
    """Register values as reply fields, each by its kind (``i`` integer, else a float)."""
    return ["%d" % v if kind == "i" else format_number(v, number_format) for v, kind in zip(values, kinds)]


# ---- asynchronous output -------------------------------------------------------------------------

#: The sensor groups: (values, fixed field format), the widths of VectorNav's sample VNYMR line.
#: ``mag`` is the magnetic output (after registers 23 and 47 as HSIOutput says); ``mag_uncomp``, VNIMU's,
#: is the uncompensated field (before registers 23 and 47), as the manual says.
GROUPS = {"ypr": (3, "%+08.3f"), "quat": (4, "%+09.6f"), "mag": (3, "%+08.4f"), "mag_uncomp": (3, "%+08.4f"),
          "accel": (3, "%+07.3f"), "gyro": (3, "%+010.6f"), "temp": (1, "%+05.1f"),
          "pressure": (1, "%+07.3f")}

#: Header -> the groups of its fields, in order (section 6).
ASYNC_LAYOUT = {
    "YPR": ("ypr",), "QTN": ("quat",), "QMR": ("quat", "mag", "accel", "gyro"), "MAG": ("mag",),
    "ACC": ("accel",), "GYR": ("gyro",), "MAR": ("mag", "accel", "gyro"),
    "YMR": ("ypr", "mag", "accel", "gyro"), "IMU": ("mag_uncomp", "accel", "gyro", "temp", "pressure"),
}

#: The registers that read the groups of an asynchronous line (printed as other registers are).
SENSOR_REGISTERS = {8: ("ypr",), 9: ("quat",), 17: ("mag",), 18: ("accel",), 19: ("gyro",),
                    20: ("mag", "accel", "gyro"), 27: ("ypr", "mag", "accel", "gyro")}


def async_body(header, values, count=None, status=False):
    """The text of one asynchronous line without ``$`` and checksum; register 30 may ask for the
    sample ``count`` (``,T<n>``) and a ``status`` word (``,S0000``) at the end."""
    fields = ["VN" + header]
    for group in ASYNC_LAYOUT[header]:
        fmt = GROUPS[group][1]
        fields.extend(fmt % v for v in values[group])
    if count is not None:
        fields.append("T%d" % count)
    if status:
        fields.append("S0000")
    return ",".join(fields)


def async_load(header, rate):
    """Bytes per second of the asynchronous line ``header`` at ``rate`` Hz (0 for none)."""
    if header is None or not rate:
        return 0.0
    fields = sum(GROUPS[g][0] * (len(GROUPS[g][1] % 0.0) + 1) for g in ASYNC_LAYOUT[header])
    return (len("$VN" + header + "*XX\r\n") + fields) * rate


# ---- binary output packets (registers 75-77) -----------------------------------------------------

IMU_RATE = 800.0                   # Hz: a binary output sends every RateDivisor-th IMU sample
SYNC = 0xFA

#: Bytes of each field by group bit (0 common, 1 time, 2 IMU, 3 GNSS, 4 attitude, 5 INS), then by
#: field bit, from VectorNav's SDK 0.99 (the manual, section 8, lists the common group); a field not
#: listed has no fixed size, and a register asking for it is refused.
BINARY_SIZES = {
    0: (8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8),
    1: (8, 8, 8, 2, 8, 8, 8, 4, 4, 1),
    2: (2, 12, 12, 12, 4, 4, 16, 12, 12, 12, 12, 2, 40),
    3: (8, 8, 2, 1, 1, 24, 24, 12, 12, 12, 4, 4, 2, 28),
    4: (2, 12, 16, 36, 12, 12, 12, 12, 12, 12, 28, 24, 12, 4),
    5: (2, 24, 24, 12, 12, 12, 12, 12, 12, 4, 4, 68, 64),
}

#: (group bit, field bit) -> (value name, little-endian struct format) of the fields the simulator
#: fills; the others are sent as zeros. Common MagPres and IMU Mag are compensated as the ASCII
#: output is, IMU UncompMag is the raw field.
BINARY_FIELDS = {
    (0, 0): ("time_startup", "<Q"), (0, 3): ("ypr", "<3f"), (0, 4): ("quat", "<4f"), (0, 5): ("gyro", "<3f"),
    (0, 8): ("accel", "<3f"), (0, 9): ("imu", "<6f"), (0, 10): ("mag_pres", "<5f"), (0, 11): ("delta", "<7f"),
    (0, 12): ("ins_status", "<H"), (1, 0): ("time_startup", "<Q"), (2, 1): ("mag_uncomp", "<3f"),
    (2, 2): ("accel_uncomp", "<3f"), (2, 3): ("gyro_uncomp", "<3f"), (2, 4): ("temp", "<f"),
    (2, 5): ("pressure", "<f"), (2, 8): ("mag", "<3f"), (2, 9): ("accel", "<3f"), (2, 10): ("gyro", "<3f"),
    (4, 1): ("ypr", "<3f"), (4, 2): ("quat", "<4f"),
}


def bits(mask):
    """The bits set in ``mask``, lowest first."""
    return [i for i in range(16) if mask >> i & 1]


def _fields(groups, masks):
    return [(g, f) for g in bits(groups) for f in bits(masks.get(g, 0))]


def binary_length(groups, masks):
    """Bytes of a whole packet (sync byte to CRC) for ``masks`` ({group bit: field mask}), or None
    when a field has no known size."""
    sizes = [BINARY_SIZES.get(g, ())[f:f + 1] for g, f in _fields(groups, masks)]
    if not all(sizes):
        return None
    return 2 + 2 * len(bits(groups)) + sum(size[0] for size in sizes) + 2


def binary_packet(groups, masks, values):
    """A whole packet: sync byte, groups, one little-endian field mask per group, the fields in bit
    order, then the CRC-16 of everything after the sync byte, big-endian."""
    body = bytearray([groups])
    for g in bits(groups):
        body += struct.pack("<H", masks.get(g, 0))
    for g, f in _fields(groups, masks):
        name, fmt = BINARY_FIELDS.get((g, f), (None, None))
        value = values.get(name)
        if value is None:
            body += bytes(BINARY_SIZES[g][f])
        else:
            body += struct.pack(fmt, *(value if isinstance(value, (tuple, list)) else (value,)))
    body += struct.pack(">H", crc16(bytes(body)))
    return bytes([SYNC]) + bytes(body)
