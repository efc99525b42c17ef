"""The VN-100 ASCII protocol, pure: framing, checksums, parsing and formatting. No I/O.

A packet on the wire is ``$VN<CMD>[,<field>]*<checksum>\\r\\n``. The checksum is the 8-bit XOR of
every byte between ``$`` and ``*`` (two hex digits) or CRC-16/XMODEM over the same bytes (four hex
digits); ``XX`` / ``XXXX`` bypass it. The device may interleave asynchronous output, binary packets
(sync byte 0xFA) and line noise with its replies: ``LineSplitter`` cuts the byte stream into candidate
text packets and counts what it had to skip, ``parse_packet`` checks and splits one of them.
"""

import re
from collections import namedtuple

from .errors import ChecksumError, FramingError, ParseError

#: Longest text packet accepted (the device's output buffer is 2048 bytes).
MAX_PACKET = 2048

#: Reply headers: everything else that parses is asynchronous output (or an error message).
COMMANDS = frozenset(("RRG", "WRG", "WNV", "RFS", "RST", "ASY", "KMD", "TAR", "SGB", "FWU", "CMD",
                      "BOM", "KAD"))

#: Baud rates of the VN-100 serial port (register 5).
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 460800, 921600)
#: Asynchronous output rates in Hz (register 7).
ASYNC_RATES = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200)

CHECKSUM_8 = "8"
CHECKSUM_16 = "16"
CHECKSUM_BYPASS = "bypass"

Packet = namedtuple("Packet", "cmd fields checksum")
Packet.__doc__ = """One text packet: ``cmd`` without the ``VN`` prefix ('RRG', 'YMR', 'ERR'), ``fields``
as a tuple of strings, ``checksum`` as CHECKSUM_8, CHECKSUM_16 or CHECKSUM_BYPASS."""


def checksum8(data):
    """XOR of all bytes of ``data``: the VN-100's 8-bit checksum."""
    n = len(data)
    if n == 0:
        return 0
    # Fold the bytes as one integer in halves: far faster in CPython than a byte loop. Bits above
    # the half being folded may hold garbage; they never reach the low byte.
    bits = 8 * (1 << (n - 1).bit_length())
    x = int.from_bytes(data, "little")
    while bits > 8:
        bits >>= 1
        x ^= x >> bits
    return x & 0xFF


def _crc16_table():
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC16_TABLE = _crc16_table()


def crc16(data):
    """CRC-16/XMODEM (poly 0x1021, init 0, no reflection): ``crc16(b"123456789") == 0x31C3``."""
    crc = 0
    table = _CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def frame(cmd, fields=(), checksum=CHECKSUM_8):
    """The bytes of one packet, terminated by CRLF: ``frame('RRG', ['44'])`` is ``b'$VNRRG,44*73\\r\\n'``."""
    body = ",".join(["VN" + cmd] + [str(f) for f in fields]).encode("ascii")
    if checksum == CHECKSUM_16:
        tail = b"%04X" % crc16(body)
    elif checksum == CHECKSUM_BYPASS:
        tail = b"XX"
    else:
        tail = b"%02X" % checksum8(body)
    return b"$" + body + b"*" + tail + b"\r\n"


_HEX = re.compile(rb"[0-9A-Fa-f]+\Z")
_NOT_PRINTABLE = bytes(b for b in range(256) if not 0x20 <= b <= 0x7E)
_PRINTABLE = bytes(range(0x20, 0x7F))


def parse_packet(line):
    """Check and split one packet. ``line`` may carry its ``$`` and line ending or not.

    Raises FramingError (ChecksumError for a mismatch); returns a Packet.
    """
    if isinstance(line, str):
        try:
            line = line.encode("ascii")
        except UnicodeEncodeError:
            raise FramingError("non-ASCII characters in packet") from None
    line = line.strip(b"\r\n")
    if line.startswith(b"$"):
        line = line[1:]
    if len(line) > MAX_PACKET:
        raise FramingError("packet longer than {} bytes".format(MAX_PACKET))
    if line.translate(None, _PRINTABLE):
        raise FramingError("control or non-ASCII byte in packet")
    body, star, tail = line.rpartition(b"*")
    if not star:
        raise FramingError("no checksum in packet {!r}".format(_show(line)))
    size = len(tail)
    value = int(tail, 16) if size in (2, 4) and _HEX.match(tail) else None
    if size == 2 and value is not None:
        kind = CHECKSUM_8
        if value != checksum8(body):
            raise ChecksumError("bad checksum *{} (expected *{:02X}) in {!r}".format(
                tail.decode(), checksum8(body), _show(line)))
    elif size == 4 and value is not None:
        kind = CHECKSUM_16
        if value != crc16(body):
            raise ChecksumError("bad CRC16 *{} (expected *{:04X}) in {!r}".format(
                tail.decode(), crc16(body), _show(line)))
    elif tail.upper() in (b"XX", b"XXXX"):
        kind = CHECKSUM_BYPASS
    else:
        raise FramingError("malformed checksum {!r}".format(tail.decode()))
    parts = body.decode("ascii").split(",")
    name = parts[0]
    if len(name) < 3 or not name.startswith("VN") or not name[2:].isalnum():
        raise FramingError("not a VN packet: {!r}".format(_show(line)))
    return Packet(name[2:].upper(), tuple(parts[1:]), kind)


def _show(data, limit=60):
    text = data.decode("ascii", "replace")
    return text if len(text) <= limit else text[:limit] + "..."


class LineSplitter:
    """Cuts a byte stream into candidate text packets (the bytes after ``$``, without the ending).

    A line ends at CR, LF or CRLF; a second ``$`` starts over at it; bytes outside a packet (binary
    packets, line noise) are skipped and counted in ``skipped_bytes``.
    """

    def __init__(self, max_pending=4 * MAX_PACKET):
        self._pending = b""
        self._max_pending = max_pending
        self.skipped_bytes = 0

    def feed(self, data):
        """Add bytes; return the list of complete candidate packets they finish."""
        buf = self._pending + data if self._pending else data
        pieces = buf.replace(b"\r", b"\n").split(b"\n")
        tail = pieces.pop()
        out = []
        for piece in pieces:
            if not piece:
                continue
            start = piece.rfind(b"$")
            if start < 0:
                self.skipped_bytes += len(piece)
                continue
            self.skipped_bytes += start
            out.append(piece[start + 1:])
        if len(tail) > self._max_pending:
            start = tail.rfind(b"$")
            keep = tail[start:] if 0 <= start and len(tail) - start <= self._max_pending else b""
            self.skipped_bytes += len(tail) - len(keep)
            tail = keep
        self._pending = tail
        return out

    def reset(self):
        """Forget a partial packet (after the port was flushed or reopened)."""
        self._pending = b""


# ---- numbers -------------------------------------------------------------------------------------

_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_SPECIAL = re.compile(r"[+-]?(?:nan|inf|infinity)\Z", re.IGNORECASE)
_INT = re.compile(r"[+-]?\d+\Z")


def parse_float(text):
    """A decimal field as the device prints it: ``5``, ``+1.0647``, ``-00.0049``, ``+1.000000E+00``.

    NaN and infinity are read as such (a degenerate on-board solution can print them); callers that
    need finite values check. Anything else raises ParseError.
    """
    s = text.strip()
    if _FLOAT.match(s) or _SPECIAL.match(s):
        return float(s)
    raise ParseError("not a number: {!r}".format(text))


def parse_int(text):
    """An integer field; also accepts an integral float form such as ``+5.000000E+00``."""
    s = text.strip()
    if _INT.match(s):
        return int(s)
    value = parse_float(s)
    if value != value or value in (float("inf"), float("-inf")) or value != int(value):
        raise ParseError("not an integer: {!r}".format(text))
    return int(value)


def field_resolution(text):
    """Half a unit in the last digit the device printed: how far a value read back may be off."""
    s = text.strip()
    mantissa, _, exponent = s.upper().partition("E")
    decimals = len(mantissa.partition(".")[2])
    scale = int(exponent) if exponent else 0
    return 0.5 * 10.0 ** (scale - decimals)


def format_float(value):
    """A float as the device accepts it: fixed point, enough digits for a float32 near unity."""
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError("cannot send a non-finite value to the device")
    text = "%.8f" % value
    return "0.00000000" if text == "-0.00000000" else text


def parse_error_code(text):
    """``$VNERR`` code: decimal on firmware 1.x/2.x, hex on 3.x; hex when a letter A-F appears."""
    s = text.strip()
    if not s or not _HEX.match(s.encode("ascii", "replace")):
        raise ParseError("bad error code {!r}".format(text))
    if any(c in "abcdefABCDEF" for c in s):
        return int(s, 16)
    return int(s, 10)


# ---- asynchronous output -------------------------------------------------------------------------

#: ADOR number -> header, for register 6 (manual, table "Asynchronous Data Output Type").
ASYNC_TYPES = {0: None, 1: "YPR", 2: "QTN", 8: "QMR", 10: "MAG", 11: "ACC", 12: "GYR", 13: "MAR",
               14: "YMR", 19: "IMU"}

#: Header -> the groups of fields, in order: (name, count).
ASYNC_LAYOUT = {
    "YPR": (("ypr", 3),),
    "QTN": (("quat", 4),),
    "QMR": (("quat", 4), ("mag", 3), ("accel", 3), ("gyro", 3)),
    "MAG": (("mag", 3),),
    "ACC": (("accel", 3),),
    "GYR": (("gyro", 3),),
    "MAR": (("mag", 3), ("accel", 3), ("gyro", 3)),
    "YMR": (("ypr", 3), ("mag", 3), ("accel", 3), ("gyro", 3)),
    "IMU": (("mag", 3), ("accel", 3), ("gyro", 3), ("temp", 1), ("pressure", 1)),
}


def async_types(*groups):
    """The ADOR numbers (register 6) whose lines carry every group named:
    ``async_types("mag", "accel")`` is {8, 13, 14, 19} (VNQMR, VNMAR, VNYMR, VNIMU)."""
    return frozenset(ador for ador, header in ASYNC_TYPES.items()
                     if header and all(g in dict(ASYNC_LAYOUT[header]) for g in groups))


#: Types whose lines carry the magnetometer and the accelerometer: what collecting samples needs.
MAG_ACCEL_TYPES = async_types("mag", "accel")
#: Types whose "mag" skips the device's compensation (the spec's table: VNIMU, "uncompensated mag").
UNCOMPENSATED_MAG_TYPES = frozenset(ador for ador, header in ASYNC_TYPES.items() if header == "IMU")
#: Types whose "mag" is the compensated field the device's users see: {8, 10, 13, 14}.
COMPENSATED_MAG_TYPES = async_types("mag") - UNCOMPENSATED_MAG_TYPES

_EXTRA = re.compile(r"[TS][0-9A-Fa-f]+\Z")
_LAYOUT_SIZE = {cmd: sum(n for _, n in layout) for cmd, layout in ASYNC_LAYOUT.items()}


def _numbers(fields):
    """parse_float of every field. float() alone is the fast path: besides what parse_float takes it
    accepts only underscores between digits, so a field with one goes the strict way."""
    try:
        if "_" not in "".join(fields):
            return list(map(float, fields))
    except ValueError:
        pass
    return [parse_float(f) for f in fields]


AsyncMessage = namedtuple("AsyncMessage", "header values time")
AsyncMessage.__doc__ = """An asynchronous output line: ``header`` is its header ('YMR'), ``values`` a
dict of tuples by group ('mag', 'accel', ...; 'temp' and 'pressure' are floats; VNIMU's 'mag' is
uncompensated, see UNCOMPENSATED_MAG_TYPES), ``time`` when it was received on the reader's clock (None if unknown)."""


def parse_async(packet, time=None):
    """Decode an asynchronous packet by its layout; raises ParseError on a wrong field count."""
    fields = packet.fields
    values = {}
    if fields and fields[-1][:1] in ("T", "S") and _EXTRA.match(fields[-1]):
        fields = list(fields)
        while fields and _EXTRA.match(fields[-1]):  # register 30 may append ,T<count> and ,S<status>
            extra = fields.pop()
            values["count" if extra[0] == "T" else "status"] = extra[1:]
    layout = ASYNC_LAYOUT.get(packet.cmd)
    if layout is None:
        values["raw"] = tuple(fields)
        return AsyncMessage(packet.cmd, values, time)
    if len(fields) != _LAYOUT_SIZE[packet.cmd]:
        raise ParseError("VN{} has {} fields, expected {}".format(packet.cmd, len(fields), _LAYOUT_SIZE[packet.cmd]))
    numbers = _numbers(fields)
    i = 0
    for name, n in layout:
        values[name] = numbers[i] if n == 1 else tuple(numbers[i:i + n])
        i += n
    return AsyncMessage(packet.cmd, values, time)
