"""VectorNav binary output packets (registers 75-77): layout, encoding, decoding. No I/O.

Drivers such as the ROS 2 VectorNav driver and VectorNav's SDK examples switch the ASCII output off
and stream binary packets, so a device set up by them talks in these. A packet is::

    0xFA | groups (1 byte) | one u16 field mask per group bit set (little-endian) | payload | CRC

the payload holding each group's fields in bit order (groups in bit order too), little-endian
(u64 times, f32 values, u16 status words), and the CRC-16/XMODEM of everything after the sync byte,
big-endian, so that the CRC over the whole packet after the sync byte is 0. Group bits: 0 common,
1 time, 2 IMU, 3 GNSS, 4 attitude, 5 INS. Field sizes are VectorNav's (``SIZES``); the fields
named in ``FIELDS`` are the ones vnhost reads and the simulator writes, the others are carried
through by size (zeros in the simulator, skipped by the reader).

``StreamSplitter`` cuts a byte stream in which ASCII lines and binary packets are interleaved:
binary packets are taken out whole (CRC checked), everything else goes to the ASCII line splitter.
"""

import struct

from .errors import FramingError
from .protocol import AsyncMessage, LineSplitter, crc16

SYNC = 0xFA
#: The IMU's own rate, of which a binary output's RateDivisor takes a fraction (VN-100: 800 Hz).
IMU_RATE = 800.0

#: Field sizes in bytes, per group bit then field bit (0: not defined).
SIZES = {
    0: (8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8, 0),          # common
    1: (8, 8, 8, 2, 8, 8, 8, 4, 4, 1, 0, 0, 0, 0, 0, 0),                   # time
    2: (2, 12, 12, 12, 4, 4, 16, 12, 12, 12, 12, 2, 40, 0, 0, 0),          # IMU
    3: (8, 8, 2, 1, 1, 24, 24, 12, 12, 12, 4, 4, 2, 28, 0, 0),             # GNSS (12 TimeInfo, 13 DOP)
    4: (2, 12, 16, 36, 12, 12, 12, 12, 12, 12, 28, 24, 0, 0, 0, 0),        # attitude
    5: (2, 24, 24, 12, 12, 12, 12, 12, 12, 4, 4, 68, 64, 0, 0, 0),         # INS
}
GROUP_NAMES = {0: "common", 1: "time", 2: "imu", 3: "gnss", 4: "attitude", 5: "ins", 6: "gnss2"}

#: (group bit, field bit) -> (value name, struct format): what is read and written by name. The
#: common group's MagPres and the IMU group's Mag are compensated (registers 23 and 47 as HSIOutput
#: says); the IMU group's UncompMag is before both.
FIELDS = {
    (0, 0): ("time_startup", "<Q"), (0, 3): ("ypr", "<3f"), (0, 4): ("quat", "<4f"),
    (0, 5): ("gyro", "<3f"), (0, 8): ("accel", "<3f"), (0, 9): ("imu", "<6f"),
    (0, 10): ("mag_pres", "<5f"), (0, 11): ("delta", "<7f"), (0, 12): ("ins_status", "<H"),
    (1, 0): ("time_startup", "<Q"),
    (2, 1): ("mag_uncomp", "<3f"), (2, 2): ("accel_uncomp", "<3f"), (2, 3): ("gyro_uncomp", "<3f"),
    (2, 4): ("temp", "<f"), (2, 5): ("pressure", "<f"), (2, 8): ("mag", "<3f"), (2, 9): ("accel", "<3f"),
    (2, 10): ("gyro", "<3f"),
    (4, 1): ("ypr", "<3f"), (4, 2): ("quat", "<4f"),
}


def bits(mask):
    return [i for i in range(16) if mask >> i & 1]


def payload_length(groups, masks):
    """Payload bytes for ``masks`` ({group bit: field mask}); None if a field has no known size."""
    total = 0
    for g in bits(groups):
        sizes = SIZES.get(g)
        for f in bits(masks.get(g, 0)):
            size = sizes[f] if sizes else 0
            if not size:
                return None
            total += size
    return total


def packet_length(groups, masks):
    n = payload_length(groups, masks)
    return None if n is None else 2 + 2 * len(bits(groups)) + n + 2


def encode(groups, masks, values):
    """A whole packet (sync byte to CRC) for ``masks``; a field missing from ``values`` is zeros."""
    body = bytearray([groups])
    for g in bits(groups):
        body += struct.pack("<H", masks.get(g, 0))
    for g in bits(groups):
        for f in bits(masks.get(g, 0)):
            name_fmt = FIELDS.get((g, f))
            value = values.get(name_fmt[0]) if name_fmt else None
            if value is None:
                body += bytes(SIZES[g][f])
            else:
                fmt = name_fmt[1]
                body += struct.pack(fmt, *(value if isinstance(value, (tuple, list)) else (value,)))
    body += struct.pack(">H", crc16(bytes(body)))
    return bytes([SYNC]) + bytes(body)


def decode(packet):
    """The named values of a whole packet: a dict with ``mag``, ``accel``, ``gyro`` (tuples) where the
    packet carries them, the others by their FIELDS names, and ``groups`` / ``masks``."""
    if len(packet) < 4 or packet[0] != SYNC:
        raise FramingError("not a binary packet")
    if crc16(bytes(packet[1:])) != 0:
        raise FramingError("binary packet with a bad CRC")
    groups = packet[1]
    masks, at = {}, 2
    for g in bits(groups):
        masks[g] = struct.unpack_from("<H", packet, at)[0]
        at += 2
    if packet_length(groups, masks) != len(packet):
        raise FramingError("binary packet of the wrong length")
    values = {}
    for g in bits(groups):
        for f in bits(masks[g]):
            size = SIZES[g][f]
            name_fmt = FIELDS.get((g, f))
            if name_fmt:
                unpacked = struct.unpack_from(name_fmt[1], packet, at)
                values.setdefault(name_fmt[0], unpacked if len(unpacked) > 1 else unpacked[0])
            at += size
    if "mag_pres" in values:                  # compensated mag, temperature, pressure
        mp = values.pop("mag_pres")
        values.setdefault("mag", tuple(mp[:3]))
        values.setdefault("temp", mp[3])
        values.setdefault("pressure", mp[4])
    values["groups"], values["masks"] = groups, masks
    return values


def message(packet, time=None):
    """An AsyncMessage with the header ``BIN`` for a whole packet."""
    return AsyncMessage("BIN", decode(packet), time)


class StreamSplitter:
    """Cuts bytes into ASCII candidate lines (as LineSplitter does) and whole binary packets."""

    MAX_BINARY = 600

    def __init__(self):
        self.lines = LineSplitter()
        self._pending = b""
        self.bad_packets = 0

    @property
    def skipped_bytes(self):
        return self.lines.skipped_bytes

    def reset(self):
        self.lines.reset()
        self._pending = b""

    def feed(self, data):
        """Add bytes; returns (ASCII candidate lines, binary packets) that they complete."""
        buf = self._pending + data if self._pending else data
        self._pending = b""
        if SYNC not in buf:
            return self.lines.feed(buf), []
        lines, packets = [], []
        while buf:
            at = buf.find(SYNC)
            if at < 0:
                lines += self.lines.feed(buf)
                break
            if at:
                lines += self.lines.feed(buf[:at])
                buf = buf[at:]
            n = self._complete(buf)
            if n == 0:                           # wait for the rest of a packet
                self._pending = buf
                break
            if n > 0:
                packets.append(bytes(buf[:n]))
                buf = buf[n:]
            else:                                # a 0xFA that starts no packet: text or noise
                lines += self.lines.feed(buf[:1])
                buf = buf[1:]
        return lines, packets

    def _complete(self, buf):
        """Length of the valid packet at the start of ``buf``, 0 if more bytes are needed, -1 if none."""
        if len(buf) < 2:
            return 0
        groups = buf[1]
        if not groups or groups & 0xC0:
            return -1
        head = 2 + 2 * len(bits(groups))
        if len(buf) < head:
            return 0
        masks = {g: struct.unpack_from("<H", buf, 2 + 2 * i)[0] for i, g in enumerate(bits(groups))}
        if not all(masks.values()):
            return -1
        n = packet_length(groups, masks)
        if n is None or n > self.MAX_BINARY:
            return -1
        if len(buf) < n:
            return 0
        if crc16(bytes(buf[1:n])) != 0:
            self.bad_packets += 1
            return -1
        return n


#: Which fields give each value vnhost reads, compensated as the ASCII output is.
PROVIDES = {"mag": ((0, 10), (2, 8)), "accel": ((0, 8), (2, 9)), "gyro": ((0, 5), (2, 10))}


def carries(output, *names):
    """Whether a BinaryOutput register value streams (AsyncMode on) every value in ``names``."""
    if not output.rate():
        return False
    masks = output.masks()
    return all(any(masks.get(g, 0) >> f & 1 for g, f in PROVIDES[name]) for name in names)


def load(outputs):
    """Bytes per second that BinaryOutput register values stream."""
    total = 0.0
    for out in outputs:
        if out.rate():
            total += (packet_length(out.group, out.masks()) or 0) * out.rate()
    return total
