"""A simulated VN-100: registers, commands, asynchronous output, the on-board estimator and faults.

The engine owns no clock and no port. A transport (the in-process ``vnsim://`` port or the
pseudo-terminal server) hands it the bytes it received with ``receive(data, now)`` and collects what
it sends with ``output(now)``; ``next_event()`` says when it next has something to say, so a virtual
clock can jump straight there. Everything that happens between two calls (estimator ticks, async
samples, faults) is run in time order, so the bytes depend only on the seed, the options and the
input with its times, never on how often the transport calls in.
"""

import copy
import math
import re
from collections import deque

import numpy as np

from ..protocol import ASYNC_RATES, ASYNC_TYPES, BAUD_RATES, checksum8, crc16
from ..registers import HSI_MODE_WIRE, HSI_OUTPUT_WIRE, REGISTERS, HsiMode, HsiOutput, firmware_generation
from .binary_output import BINARY_REGISTERS, FACTORY as BINARY_FACTORY, BinaryOutputs
from .estimator import TICK, OnboardEstimator
from .motion import make_motion
from .options import AUTO_START_SECONDS, from_mapping
from .profiles import PROFILES
from .truth import Truth
from ..geometry import quaternion_from_matrix, ypr_from_matrix
from .world import World, draw_hard_iron, draw_soft_iron

INPUT_BUFFER = 256
WNV_SECONDS = 0.5
REBOOT_SECONDS = 1.5
NOISE_BURST = 96                   # bytes of line noise a noise_at fault sends
ATTITUDE_ERROR = 0.002             # radians: how well the attitude filter knows the vertical

# Error codes, as the manual numbers them.
E_OVERFLOW, E_CHECKSUM, E_COMMAND, E_FEW, E_MANY, E_PARAM, E_REGISTER, E_ACCESS, E_BAUD = (
    2, 3, 4, 5, 6, 7, 8, 9, 12)

# Fixed field widths of the asynchronous output (VectorNav's sample VNYMR line).
_ASYNC_FORMAT = {"ypr": "%+08.3f", "quat": "%+09.6f", "mag": "%+08.4f", "mag_imu": "%+08.4f",
                 "accel": "%+07.3f", "gyro": "%+010.6f", "temp": "%+05.1f", "pressure": "%+07.3f"}
_ASYNC_GROUPS = {
    "YPR": ("ypr",), "QTN": ("quat",), "QMR": ("quat", "mag", "accel", "gyro"), "MAG": ("mag",),
    "ACC": ("accel",), "GYR": ("gyro",), "MAR": ("mag", "accel", "gyro"),
    "YMR": ("ypr", "mag", "accel", "gyro"), "IMU": ("mag_imu", "accel", "gyro", "temp", "pressure"),
}
_SENSOR_REGISTERS = {8: ("ypr",), 9: ("quat",), 17: ("mag",), 18: ("accel",), 19: ("gyro",),
                     20: ("mag", "accel", "gyro"), 27: ("ypr", "mag", "accel", "gyro")}
_MEASUREMENT_REGISTERS = (15, 54, 80, 239)   # read by other clients: sim/binary_output.py
_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*\Z")
_IDENTITY12 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


class CommandError(Exception):
    def __init__(self, code):
        super().__init__(code)
        self.code = code


def make_world(options, rng):
    """The World that the options describe; ``seed`` values are drawn from ``rng``."""
    hard = options["hard_iron"]
    soft = options["soft_iron"]
    hard = draw_hard_iron(rng) if hard == "seed" else np.array(hard)
    soft = draw_soft_iron(rng) if soft == "seed" else np.array(soft).reshape(3, 3)
    return World(field=options["field"], dip_deg=options["dip"], hard_iron=hard, soft_iron=soft,
                 noise=options["noise"], dc_bias=options["dc_bias"], dc_period=options["dc_period"],
                 ac_ripple=options["ac_ripple"], ac_freq=options["ac_freq"], gradient=options["gradient"],
                 gyro_noise=options["gyro_noise"], gyro_bias=options["gyro_bias"],
                 gyro_scale=options["gyro_scale"], gyro_sign=int(options["gyro_sign"]),
                 gyro_units=options["gyro_units"])


class SimulatedVN100:
    """The device. ``options`` as in ``vnhost.sim.options``; ``world`` and ``motion`` may be given."""

    def __init__(self, options=None, world=None, motion=None):
        o = self.options = from_mapping(options or {})
        self.profile = PROFILES[o["profile"]]
        self.generation = firmware_generation(self.profile.firmware)
        seeds = np.random.SeedSequence(o["seed"]).spawn(4)
        world_rng, self.rng, self._rng_reads, self._rng_faults = (np.random.default_rng(s) for s in seeds)
        self.world = world if world is not None else make_world(o, world_rng)
        start = None if o["motion_start"] in ("auto", "reset") else o["motion_start"]
        self._auto_start = o["motion_start"] == "auto" and motion is None
        self._first_command = None
        self.motion = motion if motion is not None else make_motion(
            o["motion"], start, turn_rate=o["turn_rate"], hand_accel=o["hand_accel"], pauses=o["pauses"],
            seed=o["seed"])
        self.truth = Truth(self.world, self.motion)
        self.estimator = OnboardEstimator(use_gravity=o["estimator"] == "gravity")
        fmt = o["number_format"]
        self.number_format = self.profile.number_format if fmt == "profile" else fmt
        errfmt = o["error_format"]
        self.error_format = self.profile.error_format if errfmt == "profile" else errfmt
        readback = o["hsi_reset"]
        self.hsi_reset_readback = self.profile.hsi_reset_readback if readback == "profile" else readback
        self.line_ending = {"crlf": b"\r\n", "lf": b"\n", "cr": b"\r"}[o["line_ending"]]
        self.binary = BinaryOutputs(self)
        self.flash = self._factory_registers()
        if o["baud_mismatch"]:
            self.flash[5] = [o["baud_mismatch"]]
        self.regs = copy.deepcopy(self.flash)
        self.binary.reloaded(0.0)
        self.host_baud = None         # the rate the host's port is set to, where the transport knows it
        self.received = []            # every command line accepted: (time, text), for tests
        self.closed = False           # close_at has passed: the transport should drop the port
        self.known_disturbance = False
        self._inbuf = b""
        self._replies = deque()       # (time, bytes), in time order
        self._samples = deque()       # (time, bytes), in time order
        self._origin, self._k = 0.0, 0    # async samples fall at _origin + k / rate
        self._next_tick = 0.0
        self._busy_until = -math.inf
        self._reboot_until = -math.inf
        self._silent = False
        self._async_paused = False
        self._faults = sorted((t, name) for name in ("noise_at", "reset_at", "silent_at", "close_at", "replug_at")
                              for t in [o[name]] if t is not None)
        self._replug_until = None
        self.last_time = 0.0

    # ---- state ---------------------------------------------------------------------------------

    def _factory_registers(self):
        flash = {
            5: [115200], 6: [14], 7: [40],
            21: [1.0, 0.0, 1.8, 0.0, 0.0, -9.793746],
            23: list(_IDENTITY12),
            30: [0, 0, 0, 0, 1, 0, 1],
            44: list(self.profile.reg44),
            47: list(_IDENTITY12),
            75: list(BINARY_FACTORY), 76: list(BINARY_FACTORY), 77: list(BINARY_FACTORY),
        }
        flash[6] = [self.options["ascii_output"]]
        if self.options["binary_output"]:
            flash[75] = BinaryOutputs.parse(self.options["binary_output"].split(","))
        if self.options["calibrated"]:  # calibrated earlier: register 23 holds the solution of then
            C, B = self.truth.true_solution
            B = B - np.array(self.options["drift"])
            flash[23] = [float(v) for v in C.ravel()] + [float(v) for v in B]
            flash[44] = [HSI_MODE_WIRE[self.generation][HsiMode.OFF],
                         HSI_OUTPUT_WIRE[self.generation][HsiOutput.REGISTER_23], flash[44][2]]
        return flash

    @property
    def baud(self):
        return self.regs[5][0]

    def compensate(self, raw):
        """The output pipeline: raw, then register 23, then register 47 when HSIOutput says so.

        Returns (after register 23, output)."""
        output_mode = self.regs[44][1]
        if self.generation == 1 and output_mode == 0:
            return raw, raw
        r23 = self.regs[23]
        after23 = np.array(r23[:9]).reshape(3, 3) @ (raw - np.array(r23[9:]))
        if output_mode == 3:
            r47 = self.regs[47]
            return after23, np.array(r47[:9]).reshape(3, 3) @ (after23 - np.array(r47[9:]))
        return after23, after23

    def sample(self, t, rng=None):
        """Every sensor value at time t, as the groups the output formats name."""
        rng = self.rng if rng is None else rng
        R, omega, linear, position = self.motion.state(t)
        raw = self.world.raw_mag(R, t, rng, position)
        after23, mag = self.compensate(raw)
        return {
            "ypr": ypr_from_matrix(R), "quat": quaternion_from_matrix(R), "mag": tuple(mag),
            "mag_imu": tuple(after23), "accel": tuple(self.world.accel(R, rng, linear)),
            "gyro": tuple(self.world.gyro(omega, rng)), "temp": (25.0,), "pressure": (101.325,),
        }

    def truth_report(self):
        """The truth (``vnhost.sim.truth``) for the registers as they are now."""
        return self.truth.report(self.regs[23], self.regs[44], self.regs[47], self.generation)

    # ---- time ----------------------------------------------------------------------------------

    def _advance(self, now):
        """Run estimator ticks, async samples and faults due up to ``now``, in time order."""
        if self._auto_start and self.motion.start is None and self._first_command is not None \
                and now >= self._first_command + AUTO_START_SECONDS:
            self.motion.start_at(self._first_command + AUTO_START_SECONDS)
        self.last_time = max(self.last_time, now)
        while True:
            fault_t = self._faults[0][0] if self._faults else math.inf
            sample_t = self._next_sample() if self._async_active() else math.inf
            binary_t, binary_reg = self.binary.next_time()
            t = min(fault_t, self._next_tick, sample_t, binary_t)
            if t > now:
                break
            if t == binary_t and t < min(fault_t, self._next_tick, sample_t):
                self.binary.emit(t, binary_reg)
            elif t == fault_t:
                self._fault(*self._faults.pop(0))
            elif t == self._next_tick:
                self._tick(t)
                self._next_tick = t + TICK
            else:
                self._emit_sample(t)
        if not self._async_active() and self._next_sample() < now:
            self._origin, self._k = now, 0

    def _next_sample(self):
        rate = self.regs[7][0] * (1.0 + self.options["clock_error"])
        if not rate:
            return math.inf
        return max(self._origin + self._k / rate, self._reboot_until)

    def _tick(self, t):
        if self.regs[44][0] != 1 or self.known_disturbance or t < self._reboot_until:
            return
        R, _, _, position = self.motion.state(t)
        after23, _ = self.compensate(self.world.raw_mag(R, t, self.rng, position))
        down = R[2] + self.rng.normal(0.0, ATTITUDE_ERROR, 3)   # R^T (0, 0, 1), off by a filter's error
        down /= np.linalg.norm(down)
        self.estimator.step(t, after23, down, self.regs[44][2])
        self.regs[47] = [float(v) for v in self.estimator.C.ravel()] + [float(v) for v in self.estimator.B]

    def _emit_sample(self, t):
        """One asynchronous line: measured at t (with jitter), sent at t (or at the next USB lump)."""
        header = ASYNC_TYPES[self.regs[6][0]]
        count = int(round(t * self.regs[7][0]))
        jitter, burst = self.options["jitter_ms"] / 1000.0, self.options["burst_ms"] / 1000.0
        measured = t + (float(self._rng_faults.normal(0.0, jitter)) if jitter else 0.0)
        sent = math.ceil(t / burst - 1e-9) * burst if burst else t
        self._samples.append((sent, self._async_line(header, self.sample(measured), count)))
        self._k += 1

    def _fault(self, t, name):
        if name == "noise_at":
            noise = bytes(self._rng_faults.integers(0, 256, NOISE_BURST, dtype=np.uint8))
            self._samples.append((t, noise.replace(b"\n", b"$")))
        elif name == "reset_at":
            self._reboot(t)
        elif name == "silent_at":
            self._silent = True
        elif name == "close_at":
            self.closed = True
        elif name == "replug_at":
            self.closed = True
            self._replug_until = t + self.options["replug_seconds"]

    def plug_in(self, now):
        """The port is opened again after ``replug_at``: True once the device is back (with its
        registers as they were, or from flash when it lost power), False while it is still away."""
        self._advance(now)
        if not self.closed:
            return True
        if self._replug_until is None or now < self._replug_until:
            return False
        self.closed, self._replug_until = False, None
        self._replies.clear()     # what it sent while unplugged went nowhere
        self._samples.clear()
        self._inbuf = b""
        if self.options["replug_power"] == "lost":
            self._reboot(now)
        return True

    def next_event(self):
        """Simulated time of the next byte this device will send (inf if none is due)."""
        if self._silent:
            return math.inf
        times = [self._replies[0][0] if self._replies else math.inf,
                 self._samples[0][0] if self._samples else math.inf,
                 self._faults[0][0] if self._faults else math.inf]
        if self._async_active():
            times.append(self._next_sample())
        times.append(self.binary.next_time()[0])
        return min(times)

    def output(self, now):
        """Everything sent up to time ``now``, replies and asynchronous lines in time order."""
        self._advance(now)
        out = []
        while True:
            reply_t = self._replies[0][0] if self._replies else math.inf
            sample_t = self._samples[0][0] if self._samples else math.inf
            if min(reply_t, sample_t) > now:
                break
            queue = self._replies if reply_t <= sample_t else self._samples
            out.append(self._line_fault(queue.popleft()[1]))
        if self._silent:
            return b""
        data = b"".join(out)
        if data and self._baud_mismatched():
            data = bytes(self._rng_faults.integers(0, 256, len(data), dtype=np.uint8))
        return data

    def _baud_mismatched(self):
        return (self.options["baud_mismatch"] is not None and self.host_baud is not None
                and self.host_baud != self.baud)

    def _line_fault(self, line):
        rate = self.options["corrupt_rate"]
        if rate and len(line) > 4 and self._rng_faults.random() < rate:
            i = int(self._rng_faults.integers(1, len(line) - 4))
            line = line[:i] + bytes([line[i] ^ 0x04]) + line[i + 1:]
        return line

    # ---- input ---------------------------------------------------------------------------------

    def receive(self, data, now):
        """Bytes from the host at time ``now``."""
        self._advance(now)
        if now < self._reboot_until or self._silent or self._baud_mismatched():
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
        if self.options["err_rate"] and self._rng_faults.random() < self.options["err_rate"]:
            return self._error(E_CHECKSUM, now)
        parts = text.split(",")
        if not parts[0].startswith("VN"):
            return self._error(E_COMMAND, now)
        self.received.append((now, text))
        if self._first_command is None:
            self._first_command = now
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
        if reg in BINARY_REGISTERS:
            return self._write_binary(reg, args[1:], now)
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
        r47 = self.regs[47]
        self.estimator.reset(np.array(r47[:9]).reshape(3, 3), r47[9:])
        self._async_paused = False
        self.known_disturbance = False
        self._inbuf = b""
        self._origin, self._k = self._reboot_until, 0
        self.binary.reloaded(self._reboot_until)

    # ---- registers -----------------------------------------------------------------------------

    def _register_id(self, text):
        if not re.fullmatch(r"\s*\d{1,3}\s*", text):
            raise CommandError(E_PARAM)
        reg = int(text)
        if reg not in self.regs and reg not in (1, 2, 3, 4, 46) and reg not in _SENSOR_REGISTERS \
                and reg not in _MEASUREMENT_REGISTERS:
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
            values = self.sample(now, self._rng_reads)
            return [self._format_number(v) for group in _SENSOR_REGISTERS[reg] for v in values[group]]
        if reg == 46:
            return self._format_register(46, self._status())
        if reg in _MEASUREMENT_REGISTERS:
            return [self._format_number(v) for v in self.binary.measurement(reg, now, self._rng_reads)]
        if reg in BINARY_REGISTERS:
            return self.binary.format(self.regs[reg])
        return self._format_register(reg, self.regs[reg])

    def _status(self):
        e = self.estimator
        if not self.profile.has_reg46 or not e.mags:
            return [0, 0, 0.0, 0.0, 0.0, 0.0] + [0] * 8
        return [e.last_bin, len(e.mags), e.residual] + [float(v) for v in e.mags[-1]] + list(e.bins)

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
        self._origin, self._k = now + (1.0 / rate if rate else 0.0), 0
        return self.regs[7]

    def _write_23(self, reg, numbers, now):
        if not all(math.isfinite(v) for v in numbers):
            raise CommandError(E_PARAM)
        if abs(np.linalg.det(np.array(numbers[:9]).reshape(3, 3))) < 1e-9:
            raise CommandError(E_PARAM)
        self.regs[23] = list(numbers)
        return self.regs[23]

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
            self.estimator.reset()
            self.regs[47] = list(_IDENTITY12)
            self.motion.start_at(now)
            mode = 1 if self.hsi_reset_readback == "run" else self.regs[44][0]
        self.regs[44] = [mode, output, rate]
        return self.regs[44]

    def _ascii_load(self, ador, rate):
        """Bytes per second of the ASCII output ``ador`` at ``rate`` Hz."""
        header = ASYNC_TYPES.get(ador)
        if header is None or not rate:
            return 0.0
        fields = sum(len(_ASYNC_FORMAT[g] % 0.0) + 1 for g in _ASYNC_GROUPS[header]
                     for _ in range({"ypr": 3, "quat": 4}.get(g, 1 if g in ("temp", "pressure") else 3)))
        return (len("$VN" + header + "*XX\r\n") + fields) * rate

    def _check_bandwidth(self, ador, rate, regs=None):
        """Error 12 when the ASCII output asked for and the binary outputs would not fit the link."""
        ascii_load = self._ascii_load(ador, rate)
        binary_load = self.binary.load(regs)
        if ascii_load and (ascii_load + binary_load) * 10 > self.baud:
            raise CommandError(E_BAUD)
        if ascii_load * 10 > self.baud:
            raise CommandError(E_BAUD)

    def _write_binary(self, reg, args, now):
        values = self.binary.parse(args)
        if values is None:
            raise CommandError(E_PARAM)
        trial = dict(self.regs)
        trial[reg] = values
        active_ascii = 0.0 if self._async_paused else self._ascii_load(self.regs[6][0], self.regs[7][0])
        if (self.binary.load(trial) + active_ascii) * 10 > self.baud and values[0]:
            raise CommandError(E_BAUD)
        self.regs[reg] = values
        self.binary.written(reg, now)
        self._reply(now, "WRG", [self._id_text(reg)] + self.binary.format(values))

    # ---- output --------------------------------------------------------------------------------

    def _frame(self, body):
        data = body.encode("ascii")
        if self.regs[30][4] == 3:
            return b"$" + data + b"*%04X" % crc16(data) + self.line_ending
        return b"$" + data + b"*%02X" % checksum8(data) + self.line_ending

    def _id_text(self, reg):
        return "%02d" % reg if self.options["pad_ids"] else "%d" % reg

    def _reply(self, now, name, fields):
        if self.options["drop_rate"] and self._rng_faults.random() < self.options["drop_rate"]:
            return
        when = max(now + self.options["delay_ms"] / 1000.0, self._busy_until)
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
            fmt = _ASYNC_FORMAT[group]
            fields.extend(fmt % v for v in values[group])
        if self.regs[30][0]:
            fields.append("T%d" % count)
        if self.regs[30][1]:
            fields.append("S0000")
        return self._frame(",".join(["VN" + header] + fields))
