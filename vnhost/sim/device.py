"""A simulated VN-100: registers, commands, asynchronous output, the on-board estimator and faults.

The engine owns no clock and no port. A transport (the in-process ``vnsim://`` port or the
pseudo-terminal server) hands it the bytes it received with ``receive(data, now)`` and collects what
it sends with ``output(now)``; ``next_event()`` says when it next has something to say, so a virtual
clock can jump straight there. Everything that happens between two calls (estimator ticks, async
samples, faults) is run in time order, so the bytes depend only on the seed, the options and the
input with its times, never on how often the transport calls in.

The device is put together from its parts: the command handlers (``commands.py``, mixed in), the
wire formats (``wire.py``), the faults (``faults.py``), the output pipeline from the world to the
measured values (``pipeline.py``), the binary outputs (``binary_output.py``) and its own register
tables (``tables.py``). What stays here is the state, the time order of what it does and its queues.
"""

import copy
import math
import re
from collections import deque

import numpy as np

from . import pipeline, wire
from .binary_output import FACTORY as BINARY_FACTORY, BinaryOutputs
from .commands import INPUT_BUFFER, PORT2, Commands
from .estimator import TICK, OnboardEstimator
from .faults import Faults, schedule
from .options import AUTO_START_SECONDS, from_mapping
from .profiles import PROFILES
from .tables import ASYNC_TYPES, CHECKSUM_CRC16, E_OVERFLOW, HSI_MODE, HSI_OUTPUT, IDENTITY12, firmware_generation
from .truth import Truth
from . import world as _world
from .vehicles import make_motion, vehicle_variants
from .world import World, draw_hard_iron, draw_soft_iron

REBOOT_SECONDS = 1.5


def make_world(options, rng):
    """The World that the options describe; ``seed`` values are drawn from ``rng``."""
    hard = options["hard_iron"]
    soft = options["soft_iron"]
    hard = draw_hard_iron(rng) if hard == "seed" else np.array(hard)
    soft = draw_soft_iron(rng) if soft == "seed" else _world.draw_induced_soft_iron(rng) if soft == "induced" \
        else np.array(soft).reshape(3, 3)
    # the literature's effects, drawn after the irons (so that a seed keeps its irons) where asked
    drawn = {name: getattr(_world, "draw_" + name)(rng) if options[key] == "seed" else options[key]
             for name, key in (("gyro_axes", "gyro_axes"), ("gyro_bias_walk", "gyro_bias_walk"),
                               ("accel_bias", "accel_bias"), ("accel_scale", "accel_scale"),
                               ("hard_iron_drift", "hard_iron_drift"), ("mag_delay", "mag_delay_ms"))}
    if options["mag_delay_ms"] != "seed":
        drawn["mag_delay"] = options["mag_delay_ms"] / 1000.0
    return World(field=options["field"], dip_deg=options["dip"], hard_iron=hard, soft_iron=soft,
                 noise=options["noise"], dc_bias=options["dc_bias"], dc_period=options["dc_period"],
                 ac_ripple=options["ac_ripple"], ac_freq=options["ac_freq"], gradient=options["gradient"],
                 gyro_noise=options["gyro_noise"], gyro_bias=options["gyro_bias"],
                 gyro_scale=options["gyro_scale"], gyro_sign=int(options["gyro_sign"]),
                 gyro_units=options["gyro_units"], seed=options["seed"], **drawn)


def _lever_arm(options):
    """The lever arm in metres: given, or drawn in the range of a hand-held device (10-30 cm from the
    wrist) from the seed, apart from the world's draws."""
    if options["lever_arm"] != "seed":
        return options["lever_arm"]
    return float(np.random.default_rng([int(options["seed"]), 7, 1]).uniform(*_world.LEVER_ARM_RANGE))


class SimulatedVN100(Commands):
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
            seed=o["seed"], lever_arm=_lever_arm(o), peak_rate=o["peak_rate"], **vehicle_variants(o))
        self.truth = Truth(self.world, self.motion)
        self.estimator = OnboardEstimator(use_gravity=o["estimator"] == "gravity")
        fmt = o["number_format"]
        self.number_format = self.profile.number_format if fmt == "profile" else fmt
        errfmt = o["error_format"]
        self.error_format = self.profile.error_format if errfmt == "profile" else errfmt
        readback = o["hsi_reset"]
        self.hsi_reset_readback = self.profile.hsi_reset_readback if readback == "profile" else readback
        self.line_ending = {"crlf": b"\r\n", "lf": b"\n", "cr": b"\r"}[o["line_ending"]]
        self.faults = Faults(o, self._rng_faults)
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
        self._faults = schedule(o)     # (time, name) of the scheduled faults still to come
        self._replug_until = None
        self.last_time = 0.0
        self.hold_after, self.on_hold, self.held, self._hold_seen = None, None, False, 0   # Commands._maybe_hold
        self.on_wnv = None            # told of every WNV received (a fault matrix counts them)

    # ---- state ---------------------------------------------------------------------------------

    def _factory_registers(self):
        flash = {
            5: [115200], 6: [14], 7: [40],
            21: [1.0, 0.0, 1.8, 0.0, 0.0, -9.793746],
            23: list(IDENTITY12),
            30: [0, 0, 0, 0, 1, 0, 1],
            44: list(self.profile.reg44),
            47: list(IDENTITY12),
            75: list(BINARY_FACTORY), 76: list(BINARY_FACTORY), 77: list(BINARY_FACTORY),
        }
        flash[6] = [self.options["ascii_output"]]
        flash[PORT2] = {5: [115200], 6: [14], 7: [40]}   # serial port 2's registers 5-7
        if self.options["binary_output"]:
            flash[75] = BinaryOutputs.parse(self.options["binary_output"].split(","))
        if self.options["calibrated"]:  # calibrated earlier: register 23 holds the solution of then
            C, B = self.truth.true_solution
            B = B - np.array(self.options["drift"])
            flash[23] = pipeline.register_values(C, B)
            flash[44] = [HSI_MODE[self.generation]["off"], HSI_OUTPUT[self.generation]["register 23"],
                         flash[44][2]]
        return flash

    @property
    def baud(self):
        return self.regs[5][0]

    def compensate(self, raw):
        """The output pipeline for the registers as they are now: (after register 23, output)."""
        return pipeline.compensate(raw, self.regs, self.generation)

    def sample(self, t, rng=None):
        """Every sensor value at time t, as the groups the output formats name."""
        return pipeline.measure(self.world, self.motion, t, self.rng if rng is None else rng, self.regs,
                                self.generation)

    def truth_report(self):
        """The truth (``vnhost.sim.truth``) for the registers as they are now (the hard iron as it is now)."""
        return self.truth.report(self.regs[23], self.regs[44], self.regs[47], self.generation, t=self.last_time)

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
                self.faults.fire(self, *self._faults.pop(0))
            elif t == self._next_tick:
                self._tick(t)
                self._next_tick = t + TICK
            else:
                self._emit_sample(t)
        if not self._async_active() and self._next_sample() < now:
            self._origin, self._k = now, 0

    def _next_sample(self):
        rate = self.faults.rate(self.regs[7][0])
        if not rate:
            return math.inf
        return max(self._origin + self._k / rate, self._reboot_until)

    def _tick(self, t):
        if self.known_disturbance or t < self._reboot_until:
            return
        pipeline.onboard_step(self.estimator, self.world, self.motion, t, self.rng, self.regs, self.generation)

    def _emit_sample(self, t):
        """One asynchronous line: measured at t (with jitter), sent at t (or at the next USB lump)."""
        header = ASYNC_TYPES[self.regs[6][0]]
        count = int(round(t * self.regs[7][0])) if self.regs[30][0] else None
        measured, sent = self.faults.sample_times(t)
        body = wire.async_body(header, self.sample(measured), count, bool(self.regs[30][1]))
        self._samples.append((sent, self._frame(body)))
        self._k += 1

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
            out.append(self.faults.corrupt(queue.popleft()[1]))
        if self._silent:
            return b""
        data = b"".join(out)
        if data and self._baud_mismatched():
            data = self.faults.garble(data)
        return data

    def _baud_mismatched(self):
        return self.faults.baud_mismatched(self.host_baud, self.baud)

    # ---- input ---------------------------------------------------------------------------------

    def receive(self, data, now):
        """Bytes from the host at time ``now``."""
        self._advance(now)
        if now < self._reboot_until or self._silent or self._baud_mismatched() or self.held:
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

    def power_cycle(self, now):
        """The power is cut and comes back at ``now``: what was on its way out is lost, the registers
        reload from flash as the last WNV left it (or the factory's), the device reboots."""
        self._advance(now)
        self._replies.clear()
        self._samples.clear()
        self._busy_until = -math.inf
        self._reboot(now)

    def _reboot(self, now):
        self._reboot_until = now + REBOOT_SECONDS
        self.regs = copy.deepcopy(self.flash)
        self.estimator.reset(*pipeline.matrix_offset(self.regs[47]))
        self._async_paused = False
        self.known_disturbance = False
        self._inbuf = b""
        self._origin, self._k = self._reboot_until, 0
        self.binary.reloaded(self._reboot_until)

    # ---- output --------------------------------------------------------------------------------

    def _frame(self, body):
        return wire.frame(body, self.regs[30][4] == CHECKSUM_CRC16, self.line_ending)

    def _id_text(self, reg):
        return "%02d" % reg if self.options["pad_ids"] else "%d" % reg

    def _reply(self, now, name, fields):
        if self.faults.drops_reply():
            return
        when = max(now + self.faults.reply_delay(), self._busy_until)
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
