"""A second, independent VN-100 for tests: a few lines per behaviour, written apart from vnhost.sim.

It shares no code with vnhost (its own checksums via functools and binascii), answers RRG/WRG/ASY
from a small register map, and can play the spec's variants (unpadded ids, exponent numbers, hex
error codes, CR-only line ends, CRC16 replies, async lines interleaved, binary packets) and faults
(garbage, silence, $VNERR to everything, first replies dropped, replies delayed past a retransmit).
Time is virtual: an empty read advances the fake's clock by the port timeout.
"""

import binascii
import functools
import operator


class FakeClock:
    virtual = True
    speed = float("inf")

    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def sleep(self, dt):
        self.t += max(dt, 0.0)


def xor8(body):
    return functools.reduce(operator.xor, body, 0)


class FakeVN100:
    """pyserial-shaped. ``registers`` maps id -> list of field strings."""

    def __init__(self, pad_ids=True, number="fixed", hex_errors=False, line_end=b"\r\n", crc=False,
                 async_before_reply=False, binary_noise=False, garbage=False, silent=False,
                 error_code=None, drop_first=0, late_replies=False, firmware="2.1.0.0"):
        self.clock = FakeClock()
        self.timeout = 0.02
        self.baudrate = 115200
        self.is_open = True
        self.pad_ids, self.number, self.hex_errors = pad_ids, number, hex_errors
        self.line_end, self.crc = line_end, crc
        self.async_before_reply, self.binary_noise = async_before_reply, binary_noise
        self.garbage, self.silent, self.error_code = garbage, silent, error_code
        self.drop_first, self.late_replies = drop_first, late_replies
        self.registers = {1: ["VN-100T-CR"], 2: ["3"], 3: ["0100015800"], 4: [firmware], 5: ["115200"],
                          6: ["14"], 7: ["40"], 23: ["1", "0", "0", "0", "1", "0", "0", "0", "1", "0", "0", "0"],
                          30: ["0", "0", "0", "0", "3" if crc else "1", "0", "1"], 44: ["1", "3", "5"],
                          47: ["1", "0", "0", "0", "1", "0", "0", "0", "1", "0", "0", "0"]}
        self.sent_to_device = []
        self._out = b""
        self._held = []
        self._seen = {}

    def _num(self, text):
        value = float(text)
        if self.number == "exp":
            return "%+.6E" % value
        if self.number == "int" and value == int(value):
            return "%d" % value
        return "%+.4f" % value

    def _frame(self, body):
        data = body.encode()
        if self.crc:
            tail = "%04X" % binascii.crc_hqx(data, 0)
        else:
            tail = "%02X" % xor8(data)
        return b"$" + data + b"*" + tail.encode() + self.line_end

    def _send(self, body):
        if self.async_before_reply:
            self._out += self._frame("VNMAG,+0.2000,-0.1000,+0.4000")
        if self.binary_noise:
            self._out += bytes([0xFA, 0x01, 0x08, 0x00, 0x24, 0x0A, 0x33, 0x0D, 0xFF])
        self._out += self._frame(body)

    def write(self, data):
        for raw in data.split(b"\r\n"):
            if raw.startswith(b"$"):
                self._command(raw[1:].decode())
        return len(data)

    def _command(self, text):
        body = text.rsplit("*", 1)[0]
        self.sent_to_device.append(body)
        if self.silent:
            return
        if self.garbage:
            self._out += b"\x13\x88garbage\xfe$VN#@!*ZZ\r\n" * 3
            return
        if self.error_code is not None:
            code = ("%02X" if self.hex_errors else "%02d") % self.error_code
            self._send("VNERR," + code)
            return
        count = self._seen.get(body, 0)
        self._seen[body] = count + 1
        if count < self.drop_first:
            return
        parts = body.split(",")
        cmd, args = parts[0], parts[1:]
        if cmd in ("VNRRG", "VNWRG"):
            reg = int(args[0])
            if reg not in self.registers:
                self._send("VNERR," + ("%02X" if self.hex_errors else "%02d") % 8)
                return
            if cmd == "VNWRG":
                self.registers[reg] = list(args[1:])
            rid = "%02d" % reg if self.pad_ids else "%d" % reg
            values = [v if reg in (1, 3, 4) else self._num(v) for v in self.registers[reg]]
            reply = ",".join([cmd, rid] + values)
        else:
            reply = body
        if self.late_replies:
            # each reply is held back until the next request arrives
            self._held.append(reply)
            if len(self._held) > 1:
                self._send(self._held.pop(0))
            return
        while self._held:
            self._send(self._held.pop(0))
        self._send(reply)

    @property
    def in_waiting(self):
        return len(self._out)

    def read(self, size=1):
        if not self._out:
            self.clock.sleep(self.timeout)
            return b""
        chunk, self._out = self._out[:size], self._out[size:]
        return chunk

    def reset_input_buffer(self):
        self._out = b""

    def close(self):
        self.is_open = False


class serve_on_pty:
    """Serve a FakeVN100 on a real pseudo-terminal from a thread (real time): ``with serve_on_pty(f) as path``."""

    def __init__(self, fake):
        self.fake = fake

    def __enter__(self):
        import os
        import threading
        import tty
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()
        return os.ttyname(self.slave)

    def _serve(self):
        import os
        import select
        while not self.stop.is_set():
            readable, _, _ = select.select([self.master], [], [], 0.05)
            if readable:
                try:
                    self.fake.write(os.read(self.master, 4096))
                except OSError:
                    return
            data, self.fake._out = self.fake._out, b""
            if data:
                os.write(self.master, data)

    def __exit__(self, *exc):
        import os
        self.stop.set()
        self.thread.join(timeout=5)
        os.close(self.master)
        os.close(self.slave)
