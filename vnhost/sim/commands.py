"""The simulated VN-100's command handling: one command line in, a reply or an error out.

``Commands`` is mixed into ``SimulatedVN100`` (``device.py``), which keeps the state and the
queues: here are the parsing of a line (``$VN<CMD>,...*<checksum>``), the handlers of RRG, WRG, WNV,
RFS, RST, ASY, KMD and TAR, and the checks a write passes before it changes a register (field
counts, numbers, the values each register accepts, the link's bandwidth). Registers 5-7 take the
optional serial-port field (1, 2, or ``?`` for the active port) in reads and writes, and the reply
echoes the port; the host is on port 1, and port 2's registers are kept apart (nothing listens there). Error codes and values
are the VN-100 user manual's (commands, registers, error codes), from the simulator's own tables.
"""

import copy
import math
import re

import numpy as np

from . import wire
from .binary_output import BINARY_REGISTERS, MEASUREMENT_REGISTERS
from .tables import (ASYNC_RATES, ASYNC_TYPES, BAUD_RATES, CHECKSUM_8BIT, CHECKSUM_CRC16, E_ACCESS,
                     E_BAUD, E_OVERFLOW, E_CHECKSUM, E_COMMAND, E_FEW, E_MANY, E_PARAM, E_REGISTER, HSI_MODE,
                     HSI_OUTPUT, IDENTITY12, REGISTERS, field_count)

INPUT_BUFFER = 256                 # characters of a command line the device holds (error 2 beyond)
WNV_SECONDS = 0.5
SERIAL_PORT_REGISTERS = (5, 6, 7)  # registers with the optional serial-port field
ACTIVE_PORT = 1                    # the serial port the host is on (``?`` names it)
PORT2 = "port2"                    # key of serial port 2's registers 5-7 in the register dict


class CommandError(Exception):
    """A command refused with the ``$VNERR`` code ``code``."""

    def __init__(self, code):
        super().__init__(code)
        self.code = code


class Commands:
    """The command handlers of ``SimulatedVN100``."""

    def _line(self, line, now):
        start = line.rfind(b"$")
        if start < 0:
            return
        line = line[start + 1:]
        if len(line) > INPUT_BUFFER:
            return self._error(E_OVERFLOW, now)
        body, star, tail = line.rpartition(b"*")
        if not star or not wire.checksum_ok(body, tail):
            return self._error(E_CHECKSUM, now)
        try:
            text = body.decode("ascii")
        except UnicodeDecodeError:
            return self._error(E_COMMAND, now)
        if self.faults.fails_checksum():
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
        self._maybe_hold(text)

    def _maybe_hold(self, text):
        """``hold_after`` = (command prefix, n): after the n-th command line starting with the prefix
        has been handled (its reply sent), the device takes no more input until ``release()``, and
        ``on_hold(text)`` is told: what a fault matrix needs to stop a host between two writes."""
        if text == "VNWNV" and self.on_wnv is not None:
            self.on_wnv()
        if self.hold_after is None or not (text + ",").startswith(self.hold_after[0] + ","):
            return
        self._hold_seen += 1
        if self._hold_seen == self.hold_after[1]:
            self.held = True
            if self.on_hold is not None:
                self.on_hold(text)

    def release(self):
        """Take input again after a hold."""
        self.held = False

    # ---- commands ------------------------------------------------------------------------------

    def _cmd_RRG(self, args, now):
        _count(args, 1, 2)
        reg = self._register_id(args[0])
        port = self._serial_port(reg, args[1:])
        if port == 2:
            fields = self._format_register(reg, self.regs[PORT2][reg])
        else:
            fields = self._read(reg, now)
        self._reply(now, "RRG", [self._id_text(reg)] + fields + ([str(port)] if port else []))

    def _serial_port(self, reg, extra):
        """The optional serial-port field of registers 5-7 (manual: 1, 2, or ``?`` for the port the
        command came in on, which the reply names; 0 too, which VectorNav's SDK sends for that port
        in every read it makes): the port, or None when not given."""
        if not extra:
            return None
        if reg not in SERIAL_PORT_REGISTERS or len(extra) > 1:
            raise CommandError(E_MANY)
        text = extra[0].strip()
        if text in ("?", "0"):
            return ACTIVE_PORT
        if text not in ("1", "2"):
            raise CommandError(E_PARAM)
        return int(text)

    def _cmd_WRG(self, args, now):
        _count(args, 1, None)
        reg = self._register_id(args[0])
        if not REGISTERS[reg].writable:
            raise CommandError(E_ACCESS)
        if reg in BINARY_REGISTERS:
            return self._write_binary(reg, args[1:], now)
        least, most = field_count(REGISTERS[reg])
        values = args[1:]
        _count(values, least, most)
        port = self._serial_port(reg, values[least:])
        numbers = [_number(v) for v in values[:least]]
        if port == 2:
            return self._write_port2(reg, numbers, now)
        after = getattr(self, "_write_%d" % reg, self._write_plain)(reg, numbers, now)
        self._reply(now, "WRG", [self._id_text(reg)] + self._format_register(reg, after) + ([str(port)] if port else []))
        if reg == 5:
            self.regs[5] = after  # the reply goes out at the old rate first

    def _write_port2(self, reg, numbers, now):
        """Registers 5-7 of serial port 2, which nothing is connected to here: checked like port 1's, kept."""
        (value,) = _integers(numbers)
        allowed = {5: BAUD_RATES, 6: ASYNC_TYPES, 7: ASYNC_RATES}[reg]
        if value not in allowed and not (reg == 7 and value == 0 and self.profile.async_rate_zero):
            raise CommandError(E_PARAM)
        port2 = self.regs[PORT2]
        ador = value if reg == 6 else port2[6][0]
        rate = value if reg == 7 else port2[7][0]
        if reg != 5 and self._ascii_load(ador, rate) * 10 > port2[5][0]:
            raise CommandError(E_BAUD)
        port2[reg] = [value]
        self._reply(now, "WRG", [self._id_text(reg)] + self._format_register(reg, port2[reg]) + ["2"])

    def _cmd_WNV(self, args, now):
        _count(args, 0, 0)
        self.flash = copy.deepcopy(self.regs)
        self._busy_until = max(now, self._busy_until) + WNV_SECONDS
        self._reply(now, "WNV", [])

    def _cmd_RST(self, args, now):
        _count(args, 0, 0)
        self._reply(now, "RST", [])
        self._reboot(now)

    def _cmd_RFS(self, args, now):
        _count(args, 0, 0)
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
        _count(args, 1, 1)
        if args[0].strip() not in ("0", "1"):
            raise CommandError(E_PARAM)
        self._reply(now, name, [args[0].strip()])

    # ---- reading -------------------------------------------------------------------------------

    def _register_id(self, text):
        if not re.fullmatch(r"\s*\d{1,3}\s*", text):
            raise CommandError(E_PARAM)
        reg = int(text)
        if reg not in REGISTERS:
            raise CommandError(E_REGISTER)
        return reg

    def _read(self, reg, now):
        p = self.profile
        identity = {1: p.model, 2: "%d" % p.hardware_revision, 3: p.serial_number, 4: p.firmware}
        if reg in identity:
            return [identity[reg]]
        if reg in wire.SENSOR_REGISTERS:
            values = self.sample(now, self._rng_reads)
            return [self._format_number(v) for group in wire.SENSOR_REGISTERS[reg] for v in values[group]]
        if reg == 46:
            return self._format_register(46, self._status())
        if reg in BINARY_REGISTERS:
            return self.binary.format(self.regs[reg])
        if reg in MEASUREMENT_REGISTERS:
            return [self._format_number(v) for v in self.binary.measurement(reg, now, self._rng_reads)]
        return self._format_register(reg, self.regs[reg])

    def _status(self):
        e = self.estimator
        if not self.profile.has_reg46 or not e.mags:
            return [0, 0, 0.0, 0.0, 0.0, 0.0] + [0] * 8
        return [e.last_bin, len(e.mags), e.residual] + [float(v) for v in e.mags[-1]] + list(e.bins)

    def _format_register(self, reg, values):
        return wire.format_fields(REGISTERS[reg].kinds, values, self.number_format)

    def _format_number(self, value):
        return wire.format_number(value, self.number_format)

    # ---- writing -------------------------------------------------------------------------------

    def _write_plain(self, reg, numbers, now):
        _finite(numbers)
        self.regs[reg] = list(numbers)
        return self.regs[reg]

    def _write_5(self, reg, numbers, now):
        (baud,) = _integers(numbers)
        if baud not in BAUD_RATES:
            raise CommandError(E_PARAM)
        return [baud]

    def _write_6(self, reg, numbers, now):
        (ador,) = _integers(numbers)
        if ador not in ASYNC_TYPES:
            raise CommandError(E_PARAM)
        self._check_bandwidth(ador, self.regs[7][0])
        self.regs[6] = [ador]
        return self.regs[6]

    def _write_7(self, reg, numbers, now):
        (rate,) = _integers(numbers)
        if rate not in ASYNC_RATES and not (rate == 0 and self.profile.async_rate_zero):
            raise CommandError(E_PARAM)
        self._check_bandwidth(self.regs[6][0], rate)
        self.regs[7] = [rate]
        self._origin, self._k = now + (1.0 / rate if rate else 0.0), 0
        return self.regs[7]

    def _write_23(self, reg, numbers, now):
        _finite(numbers)
        if abs(np.linalg.det(np.array(numbers[:9]).reshape(3, 3))) < 1e-9:
            raise CommandError(E_PARAM)
        self.regs[23] = list(numbers)
        return self.regs[23]

    def _write_30(self, reg, numbers, now):
        values = _integers(numbers)
        if values[4] not in (CHECKSUM_8BIT, CHECKSUM_CRC16) or values[6] not in (0, 1, 2) \
                or any(v < 0 for v in values):
            raise CommandError(E_PARAM)
        self.regs[30] = values
        return values

    def _write_44(self, reg, numbers, now):
        mode, output, rate = _integers(numbers)
        modes = HSI_MODE[self.generation]
        if mode not in modes.values() or output not in HSI_OUTPUT[self.generation].values() \
                or not 1 <= rate <= 5:
            raise CommandError(E_PARAM)
        if mode == modes["reset"]:
            self.estimator.reset()
            self.regs[47] = list(IDENTITY12)
            self.motion.start_at(now)
            mode = modes["run"] if self.hsi_reset_readback == "run" else self.regs[44][0]
        self.regs[44] = [mode, output, rate]
        return self.regs[44]

    def _ascii_load(self, ador, rate):
        """Bytes per second of the ASCII output ``ador`` at ``rate`` Hz."""
        return wire.async_load(ASYNC_TYPES.get(ador), rate)

    def _check_bandwidth(self, ador, rate):
        """Error 12 when the ASCII output asked for and the binary outputs would not fit the link."""
        ascii_load = self._ascii_load(ador, rate)
        binary_load = self.binary.load()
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


def _count(args, least, most):
    """Error 5 for fewer fields than ``least``, 6 for more than ``most`` (None: no limit)."""
    if len(args) < least:
        raise CommandError(E_FEW)
    if most is not None and len(args) > most:
        raise CommandError(E_MANY)


def _number(text):
    value = wire.number(text)
    if value is None:
        raise CommandError(E_PARAM)
    return value


def _finite(numbers):
    if not all(math.isfinite(v) for v in numbers):
        raise CommandError(E_PARAM)


def _integers(numbers):
    if any(v != int(v) for v in numbers):
        raise CommandError(E_PARAM)
    return [int(v) for v in numbers]
