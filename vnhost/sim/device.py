"""A simulated VN-100: the register map, the command set and the asynchronous output, driven by time.

The engine owns no clock and no port. A transport (the in-process ``vnsim://`` port or the
pseudo-terminal server) hands it the bytes it received with ``receive(data, now)`` and collects what
it sends with ``output(now)``; ``next_event()`` says when it next has something to say, so a virtual
clock can jump straight there.
"""

import copy
import math
import re
from collections import deque

import numpy as np

from ..protocol import ASYNC_RATES, ASYNC_TYPES, BAUD_RATES, checksum8, crc16
from ..registers import REGISTERS, firmware_generation, HSI_OUTPUT_WIRE
from .options import from_mapping
from .profiles import PROFILES
from .world import SlowTumble, quaternion_from_matrix, seeded_world, ypr_from_matrix

INPUT_BUFFER = 256
WNV_SECONDS = 0.5
REBOOT_SECONDS = 1.5

# Error codes, as the manual numbers them.
E_OVERFLOW, E_CHECKSUM, E_COMMAND, E_FEW, E_MANY, E_PARAM, E_REGISTER, E_ACCESS, E_BAUD = (
    2, 3, 4, 5, 6, 7, 8, 9, 12)

# Fixed field widths of the asynchronous output (VectorNav's sample VNYMR line).
_ASYNC_FORMAT = {"ypr": "%+08.3f", "quat": "%+09.6f", "mag": "%+08.4f", "accel": "%+07.3f",
                 "gyro": "%+010.6f", "temp": "%+05.1f", "pressure": "%+07.3f"}
_ASYNC_GROUPS = {
    "YPR": ("ypr",), "QTN": ("quat",), "QMR": ("quat", "mag", "accel", "gyro"), "MAG": ("mag",),
    "ACC": ("accel",), "GYR": ("gyro",), "MAR": ("mag", "accel", "gyro"),
    "YMR": ("ypr", "mag", "accel", "gyro"), "IMU": ("mag_imu", "accel", "gyro", "temp", "pressure"),
}
_SENSOR_REGISTERS = {8: ("ypr",), 9: ("quat",), 17: ("mag",), 18: ("accel",), 19: ("gyro",),
                     20: ("mag", "accel", "gyro"), 27: ("ypr", "mag", "accel", "gyro")}
_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*\Z")


class CommandError(Exception):
    def __init__(self, code):
        super().__init__(code)
        self.code = code


class SimulatedVN100:
    """The device. ``options`` as in ``vnhost.sim.options``; ``world`` and ``motion`` may be given."""

    def __init__(self, options=None, world=None, motion=None):
        self.options = from_mapping(options or {})
        self.profile = PROFILES[self.options["profile"]]
        self.generation = firmware_generation(self.profile.firmware)
        self.rng = np.random.default_rng(self.options["seed"])
        self.world = world if world is not None else seeded_world(self.rng)
        self.motion = motion if motion is not None else SlowTumble()
        fmt = self.options["number_format"]
        self.number_format = self.profile.number_format if fmt == "profile" else fmt
        errfmt = self.options["error_format"]
        self.error_format = self.profile.error_format if errfmt == "profile" else errfmt
        self.line_ending = {"crlf": b"\r\n", "lf": b"\n", "cr": b"\r"}[self.options["line_ending"]]
        self.flash = self._factory_registers()
        self.regs = copy.deepcopy(self.flash)
        self.received = []            # every command line accepted, for tests: (time, text)
        self._inbuf = b""
        self._replies = deque()       # (time, bytes), in time order
        self._origin, self._k = 0.0, 0   # async samples fall at _origin + k / rate
        self._busy_until = -math.inf
        self._reboot_until = -math.inf
        self._async_paused = False
        self.known_disturbance = False

    # ---- state ---------------------------------------------------------------------------------

    def _factory_registers(self):
        p = self.profile
        return {
            5: [115200], 6: [14], 7: [40],
            21: [1.0, 0.0, 1.8, 0.0, 0.0, -9.793746],
            23: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            30: [0, 0, 0, 0, 1, 0, 1],
            44: list(p.reg44),
            47: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        }

    @property
    def baud(self):
        return self.regs[5][0]

    def _reg23(self):
        r = self.regs[23]
        return np.array(r[:9], dtype=float).reshape(3, 3), np.array(r[9:], dtype=float)

    def _reg47(self):
        r = self.regs[47]
        return np.array(r[:9], dtype=float).reshape(3, 3), np.array(r[9:], dtype=float)

    def compensate(self, raw):
        """The output pipeline: raw, then register 23, then register 47 when HSIOutput says so.

        Returns (after register 23, output)."""
        output_mode = self.regs[44][1]
        if self.generation == 1 and output_mode == 0:
            return raw, raw
        C23, B23 = self._reg23()
        after23 = C23 @ (raw - B23)
        if output_mode == 3:
            C47, B47 = self._reg47()
            return after23, C47 @ (after23 - B47)
        return after23, after23

    def sample(self, t):
        """Every sensor value at time t, as the groups the output formats name."""
        R, omega = self.motion.attitude(t)
        raw = self.world.raw_mag(R, self.rng)
        after23, mag = self.compensate(raw)
        return {
            "ypr": ypr_from_matrix(R), "quat": quaternion_from_matrix(R), "mag": tuple(mag),
            "mag_imu": tuple(after23), "accel": tuple(self.world.accel(R, self.rng)),
            "gyro": tuple(self.world.gyro(omega, self.rng)), "temp": (25.0,), "pressure": (101.325,),
        }

    # ---- input ---------------------------------------------------------------------------------

    def receive(self, data, now):
        """Bytes from the host at time ``now``."""
        if now < self._reboot_until:
            return
        self._inbuf += data
        while True:
            match = re.search(rb"\r\n|\n|\r", self._inbuf)
            if match is None:
                break
            line, self._inbuf = self._inbuf[:match.start()], self._inbuf[match.end():]
            self._line(line, now)
        if len(self._inbuf) > INPUT_BUFFER:
            self._inbuf = b""
            self._error(E_OVERFLOW, now)

    def _line(self, line, now):
        start = line.rfind(b"$")
        if start < 0:
            return
        line = line[start + 1:]
        if len(line) > INPUT_BUFFER:
            return self._error(E_OVERFLOW, now)
        body, star, tail = line.rpartition(b"*")
        if not star or not self._checksum_ok(body, tail):
            return self._error(E_CHECKSUM, now)
        try:
            text = body.decode("ascii")
        except UnicodeDecodeError:
            return self._error(E_COMMAND, now)
        parts = text.split(",")
        if not parts[0].startswith("VN"):
            return self._error(E_COMMAND, now)
        self.received.append((now, text))
        handler = getattr(self, "_cmd_" + parts[0][2:], None)
        if handler is None:
            return self._error(E_COMMAND, now)
        try:
            handler(parts[1:], now)
        except CommandError as exc:
            self._error(exc.code, now)

    @staticmethod
    def _checksum_ok(body, tail):
        if tail.upper() in (b"XX", b"XXXX"):
            return True
        if not re.fullmatch(rb"[0-9A-Fa-f]+", tail):
            return False
        if len(tail) == 2:
            return int(tail, 16) == checksum8(body)
        if len(tail) == 4:
            return int(tail, 16) == crc16(body)
        return False

    # ---- commands ------------------------------------------------------------------------------

    def _cmd_RRG(self, args, now):
        if not args:
            raise CommandError(E_FEW)
        if len(args) > 1:
            raise CommandError(E_MANY)
        reg = self._register_id(args[0])
        self._reply(now, "RRG", [self._id_text(reg)] + self._read(reg, now))

    def _cmd_WRG(self, args, now):
        if not args:
            raise CommandError(E_FEW)
        reg = self._register_id(args[0])
        cls = REGISTERS.get(reg)
        if reg not in self.regs or reg == 47:
            raise CommandError(E_ACCESS)
        least, most = cls.field_count()
        values = args[1:]
        if len(values) < least:
            raise CommandError(E_FEW)
        if len(values) > most:
            raise CommandError(E_MANY)
        numbers = [self._number(v) for v in values[:least]]
        after = getattr(self, "_write_%d" % reg, self._write_plain)(reg, numbers, now)
        self._reply(now, "WRG", [self._id_text(reg)] + self._format_register(reg, after))
        if reg == 5:
            self.regs[5] = after  # the reply goes out at the old rate first

    def _cmd_WNV(self, args, now):
        if args:
            raise CommandError(E_MANY)
        self.flash = copy.deepcopy(self.regs)
        self._busy_until = max(now, self._busy_until) + WNV_SECONDS
        self._reply(now, "WNV", [])

    def _cmd_RST(self, args, now):
        if args:
            raise CommandError(E_MANY)
        self._reply(now, "RST", [])
        self._reboot(now)

    def _cmd_RFS(self, args, now):
        if args:
            raise CommandError(E_MANY)
        self._reply(now, "RFS", [])
        self.flash = self._factory_registers()
        self._reboot(now)

    def _cmd_ASY(self, args, now):
        self._cmd_switch(args, now, "ASY")
        self._async_paused = args[0].strip() == "0"

    def _cmd_KMD(self, args, now):
        self._cmd_switch(args, now, "KMD")
        self.known_disturbance = args[0].strip() == "1"

    def _cmd_TAR(self, args, now):
        if not self.profile.has_tar:
            raise CommandError(E_COMMAND)
        self._reply(now, "TAR", [])

    def _cmd_switch(self, args, now, name):
        if not args:
            raise CommandError(E_FEW)
        if len(args) > 1:
            raise CommandError(E_MANY)
        if args[0].strip() not in ("0", "1"):
            raise CommandError(E_PARAM)
        self._reply(now, name, [args[0].strip()])

    def _reboot(self, now):
        self._reboot_until = now + REBOOT_SECONDS
        self.regs = copy.deepcopy(self.flash)
        self._async_paused = False
        self._inbuf = b""
        self._restart_samples(self._reboot_until)

    def _restart_samples(self, start):
        self._origin, self._k = start, 0

    @property
    def _next_sample(self):
        rate = self.regs[7][0]
        return self._origin + self._k / rate if rate else math.inf

    # ---- registers -----------------------------------------------------------------------------

    def _register_id(self, text):
        if not re.fullmatch(r"\s*\d{1,3}\s*", text):
            raise CommandError(E_PARAM)
        reg = int(text)
        if reg not in self.regs and reg not in (1, 2, 3, 4, 46) and reg not in _SENSOR_REGISTERS:
            raise CommandError(E_REGISTER)
        if reg == 46 and not self.profile.has_reg46 and self.generation < 3:
            raise CommandError(E_REGISTER)
        return reg

    def _read(self, reg, now):
        p = self.profile
        if reg == 1:
            return [p.model]
        if reg == 2:
            return ["%d" % p.hardware_revision]
        if reg == 3:
            return [p.serial_number]
        if reg == 4:
            return [p.firmware]
        if reg in _SENSOR_REGISTERS:
            values = self.sample(now)
            return [self._format_number(v) for group in _SENSOR_REGISTERS[reg] for v in values[group]]
        if reg == 46:
            return ["0", "0", self._format_number(0.0)] + [self._format_number(0.0)] * 3 + ["0"] * 8
        return self._format_register(reg, self.regs[reg])

    def _format_register(self, reg, values):
        kinds = []
        for _, kind, _ in REGISTERS[reg].layout:
            kinds.extend([kind] * {"m": 9, "v": 3, "q": 4, "i8": 8}.get(kind, 1))
        return ["%d" % v if kind in ("i", "i?", "i8") else self._format_number(v)
                for v, kind in zip(values, kinds)]

    def _format_number(self, value):
        if self.number_format == "exp":
            return "%+.6E" % value
        if self.number_format == "short":
            text = ("%.7g" % value).upper()
            return "0" if text == "-0" else text
        return "%+.6f" % value

    @staticmethod
    def _number(text):
        if not _NUMBER.match(text):
            raise CommandError(E_PARAM)
        return float(text)

    @staticmethod
    def _integers(numbers):
        if any(v != int(v) for v in numbers):
            raise CommandError(E_PARAM)
        return [int(v) for v in numbers]

    def _write_plain(self, reg, numbers, now):
        if not all(math.isfinite(v) for v in numbers):
            raise CommandError(E_PARAM)
        self.regs[reg] = list(numbers)
        return self.regs[reg]

    def _write_5(self, reg, numbers, now):
        (baud,) = self._integers(numbers)
        if baud not in BAUD_RATES:
            raise CommandError(E_PARAM)
        return [baud]

    def _write_6(self, reg, numbers, now):
        (ador,) = self._integers(numbers)
        if ador not in ASYNC_TYPES:
            raise CommandError(E_PARAM)
        self._check_bandwidth(ador, self.regs[7][0])
        self.regs[6] = [ador]
        return self.regs[6]

    def _write_7(self, reg, numbers, now):
        (rate,) = self._integers(numbers)
        if rate not in ASYNC_RATES and not (rate == 0 and self.profile.async_rate_zero):
            raise CommandError(E_PARAM)
        self._check_bandwidth(self.regs[6][0], rate)
        self.regs[7] = [rate]
        self._restart_samples(now + (1.0 / rate if rate else 0.0))
        return self.regs[7]

    def _write_30(self, reg, numbers, now):
        values = self._integers(numbers)
        if values[4] not in (1, 3) or values[6] not in (0, 1, 2) or any(v < 0 for v in values):
            raise CommandError(E_PARAM)
        self.regs[30] = values
        return values

    def _write_44(self, reg, numbers, now):
        mode, output, rate = self._integers(numbers)
        if mode not in (0, 1, 2) or output not in HSI_OUTPUT_WIRE[self.generation].values() \
                or not 1 <= rate <= 5:
            raise CommandError(E_PARAM)
        if mode == 2:
            self.regs[47] = self._factory_registers()[47]
            previous = self.regs[44][0]
            mode = 1 if self.profile.hsi_reset_readback == "run" else previous
        self.regs[44] = [mode, output, rate]
        return self.regs[44]

    def _check_bandwidth(self, ador, rate):
        header = ASYNC_TYPES.get(ador)
        if header is None or not rate:
            return
        length = len(self._async_line(header, self.sample(0.0), 0))
        if length * 10 * rate > self.baud:
            raise CommandError(E_BAUD)

    # ---- output --------------------------------------------------------------------------------

    def _frame(self, body):
        data = body.encode("ascii")
        if self.regs[30][4] == 3:
            return b"$" + data + b"*%04X" % crc16(data) + self.line_ending
        return b"$" + data + b"*%02X" % checksum8(data) + self.line_ending

    def _id_text(self, reg):
        return "%02d" % reg if self.options["pad_ids"] else "%d" % reg

    def _reply(self, now, name, fields):
        when = max(now, self._busy_until)
        if self._replies:
            when = max(when, self._replies[-1][0])
        self._replies.append((when, self._frame(",".join(["VN" + name] + list(fields)))))

    def _error(self, code, now):
        mode = self.regs[30][6]
        if mode == 0:
            return
        text = "%02X" % code if self.error_format == "hex" else "%02d" % code
        self._reply(now, "ERR", [text])
        if mode == 2:
            self.regs[6] = [0]

    def _async_active(self):
        return (not self._async_paused and ASYNC_TYPES.get(self.regs[6][0]) is not None
                and self.regs[7][0] > 0)

    def _async_line(self, header, values, count):
        fields = []
        for group in _ASYNC_GROUPS[header]:
            fmt = _ASYNC_FORMAT["mag" if group == "mag_imu" else group]
            fields.extend(fmt % v for v in values[group])
        serial_count, serial_status = self.regs[30][0], self.regs[30][1]
        if serial_count:
            fields.append("T%d" % count)
        if serial_status:
            fields.append("S0000")
        return self._frame(",".join(["VN" + header] + fields))

    def next_event(self):
        """Simulated time of the next byte this device will send (inf if none is due)."""
        t = self._replies[0][0] if self._replies else math.inf
        if self._async_active():
            t = min(t, max(self._next_sample, self._reboot_until))
        return t

    def output(self, now):
        """Everything sent up to time ``now``, replies and asynchronous lines in time order."""
        out = []
        rate = self.regs[7][0]
        while True:
            reply_t = self._replies[0][0] if self._replies else math.inf
            active = self._async_active()
            sample_t = max(self._next_sample, self._reboot_until) if active else math.inf
            if reply_t <= now and reply_t <= sample_t:
                out.append(self._replies.popleft()[1])
            elif sample_t <= now:
                header = ASYNC_TYPES[self.regs[6][0]]
                count = int(round(sample_t * rate))
                out.append(self._async_line(header, self.sample(sample_t), count))
                self._k += 1
            else:
                break
        if not self._async_active() and self._next_sample < now:
            self._restart_samples(now)
        return b"".join(out)
