"""The calibration procedure (AN012, made safe) as a pure state machine: no I/O, no sleeps, no prompts.

The machine is stepped with the time and what arrived, and answers with the next action:

- ``Read(cls)`` / ``Write(value)`` / ``Persist()``: a register operation for the runner to carry out;
  step with ``reply=`` the value (or the exception it raised);
- ``Listen(seconds)``: collect asynchronous messages for up to that long; step with ``samples=``;
- ``Prompt(key, text)``: ask the operator; step with ``answer=`` ("enter", "yes", "no" or None when
  nobody is there);
- ``SaveBackup(data)``: write the backup file; step with ``reply=`` its path;
- ``Done(report)``: finished; the report says how.

Phases, in order: identify, backup, check (stream and field plausible), prepare (HSIOutput to
register 23 only), reset (HSIMode 2, then RUN, read back), collect (until the data say enough or
the time is up), stop (HSIMode 0), solve (read register 47, fit on the host, validate, choose),
apply (register 23 composed with what was there; HSIOutput register 23 only), verify (fresh data:
norm and dip spread), persist (WNV, after asking for stillness), then the report. Any failure after
the backup goes through rollback, which writes the backup back (or its folded equivalent). Every
transition goes through ``_enter``; the first failure's reason is kept; progress never reaches 100
before the result is verified and applied.
"""

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from ..errors import (ConfigError, DeviceError, NoDeviceError, NotEnoughDataError, PortError, ProtocolError,
                      RejectedError, VnhostError)
from ..registers import (BINARY_OUTPUTS, AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal,
                         FirmwareVersion, HsiMode, HsiOutput, MagCalControl,
                         MagCompensation, ModelNumber, SerialNumber)
from ..geometry import compose
from ..solver.fit import PREDICTION_SIGMAS
from .backup import BACKED_UP, backup_data, restore_plan, same
from .choice import alignment_report, choose, uncertain
from .vehicle import VERIFY_MAX_SECONDS, VERIFY_TURN_DEG, Refusal, VehicleRun

# ---- acceptance limits, with their physical meaning ---------------------------------------------
MIN_FIELD_G = 0.05            # raw field below this: not a magnetometer in Earth's field
MAX_FIELD_G = 3.0             # raw field above this: a magnet next to it, or saturation
MIN_RADIUS_G = 0.1            # compensated field radius: Earth's is 0.22-0.67 G, less inside a vehicle
MAX_RADIUS_G = 1.0
MAX_CONDITION = 4.0           # soft iron stretching one axis 4x more than another is not soft iron
MAX_HARD_IRON_G = 3.0
MAX_SOFT_IRON_DEVIATION = 0.6  # |C - I| entries (det-1 gauge) beyond this are not a plausible soft iron
CHECK_SECONDS = 2.0           # stream check before anything is written
MIN_COLLECT_SECONDS = 8.0     # never judge coverage on less
MIN_BINS_HOST = 6             # of AN012's 8 bins, before the host's prediction may end collection
MIN_HOST_SECONDS = 16.0       # nor before this: over shorter runs the tilt errors that the gravity
                              # alignment averages are too few for its prediction to be trusted
TARGET_PREDICTED_DEG = 0.5    # collection may stop once the host fit predicts this (2 sigma, worst case)
MAX_PREDICTED_DEG = 1.5       # no solution predicted to leave more heading error than this is written
REG47_TOLERANCE = 2e-4        # register 47 "stopped changing": entries (and B in G) move less than this...
REG47_STABLE_SECONDS = 4.0    # ...over this long
FIT_EVERY_SECONDS = 3.0       # host fit cadence while collecting
QUICK_FIT_SAMPLES = 800       # at most this many samples in a fit while collecting
VERIFY_SECONDS = 12.0         # fresh data for verification
MIN_SOLVE_SAMPLES = 30        # no solution, on-board or host, is taken from fewer samples
MIN_VERIFY_GRID_PCT = 15.0    # verification needs the device to move through this much of the sphere
DEFAULT_MAX_DIP_SPREAD_DEG = 0.5
DEFAULT_TIMEOUT_S = 120.0
STILL_RATE = 0.2              # rad/s: held still enough for WNV
STILL_WAIT_SECONDS = 5.0
MAX_RESETS = 3                # spontaneous resets ridden out in one run before it fails

PHASES = ("identify", "backup", "check", "prepare", "reset", "collect", "stop", "solve", "apply",
          "verify", "persist", "rollback", "done")
PROGRESS = {"identify": 1, "backup": 3, "check": 5, "prepare": 7, "reset": 9, "collect": 10, "stop": 60,
            "solve": 62, "apply": 70, "verify": 75, "persist": 95, "rollback": 0, "done": 100}

Read = namedtuple("Read", "cls")
Write = namedtuple("Write", "value verify")
Persist = namedtuple("Persist", "")
Listen = namedtuple("Listen", "seconds")
Prompt = namedtuple("Prompt", "key text")
SaveBackup = namedtuple("SaveBackup", "data")
Done = namedtuple("Done", "report")


@dataclass
class Options:
    source: str = "auto"                  # onboard | host | auto
    timeout: float = DEFAULT_TIMEOUT_S    # maximum collection seconds
    max_norm_variation: float = 1.0       # percent, half-range (AN012)
    max_dip_spread: float = DEFAULT_MAX_DIP_SPREAD_DEG
    converge_rate: int = 5
    persist: bool = True
    dry_run: bool = False
    allow_offsets_only: bool = False
    interactive: bool = False
    confirm: bool = False                 # ask before persisting
    max_predicted: float = MAX_PREDICTED_DEG  # degrees: refuse to write a solution predicted to be worse
    reference: object = None              # vnhost.reference.Reference, the local field: a vehicle's calibration needs it


class Failure(Exception):
    """A failure with a stable reason code, an exit-code class and a sentence."""

    def __init__(self, reason, message, kind=RejectedError):
        super().__init__(message)
        self.reason, self.message, self.kind = reason, message, kind


class Calibration:
    """One run of the procedure. Call ``start(now)``, then ``step(now, ...)`` with each result."""

    def __init__(self, options=None, port=None):
        self.options = options or Options()
        self.port = port
        self.phase = None
        self.progress = 0
        self.phase_seconds = {}
        self._phase_started = None
        self.failure = None
        self.info = None
        self.generation = None
        self.saved = {}
        self.backup_path = None
        self.written = False          # anything written to the device yet
        self.reset_done = False
        self.applied = False
        self.persisted = False
        self.samples = []             # (t, mag, accel, gyro) during collection
        self.collected = None         # Samples of the raw field collected, once solved (for the history)
        self.predictions = {}         # source -> predicted heading error of each candidate, degrees
        self._last_candidates = []    # the candidates of the last solve (procedure.choice.Candidate)
        self._verify_start = None
        self.alignment = None         # the written solution's alignment with gravity, for the report
        self._rotation_cov = None     # mean square error of the rotation left in the written solution
        self._bins_seen = np.zeros(8, bool)      # coverage only grows: AN012's bins and the grid's cells
        self._cells_seen = np.zeros(100, bool)   # once seen stay seen
        self._centre = None           # the centre bins are judged about, fixed once a host fit is trusted
        self._host_refusal = None
        self._still_advised = False
        self.reg47_history = []       # (t, flat values)
        self.coverage = {"bins_filled": 0, "grid_filled_pct": 0.0}
        self.predicted = math.inf
        self.host = None              # solver Solution in the frame after register 23
        self.onboard_raw = None
        self.host_raw = None
        self.solution = None          # (C, B) written to register 23, raw frame
        self.source = None
        self.source_reason = None
        self.verification = None
        self._offsets = False
        self.notes = []
        self._queue = []
        self._in_run = False
        self._after = None
        self._collect_start = None
        self._last_fit = -math.inf
        self._still_since = None
        self._abort_requested = None
        self.events = []              # (phase, text) for a front end to show
        self.stream = "ascii"         # which output is listened to: "ascii", or "binary" (registers 75-77)
        self.vehicle = VehicleRun(self.options.reference)   # a vehicle's motion, recognised (procedure.vehicle)

    # ---- the one transition function ---------------------------------------------------------

    def _enter(self, phase, now):
        if self.phase is not None and self._phase_started is not None:
            self.phase_seconds[self.phase] = self.phase_seconds.get(self.phase, 0.0) + now - self._phase_started
        self.phase = phase
        self._phase_started = now
        if phase == "done":
            self.progress = 100 if self._passed() else min(self.progress, 99)
        elif phase != "rollback":
            self.progress = max(self.progress, PROGRESS[phase])
        self.events.append((phase, "phase " + phase))

    def _passed(self):
        dry_run_verified = self.options.dry_run and bool(self.verification and self.verification.get("passed"))
        return self.failure is None and (self.applied or dry_run_verified) and self._abort_requested is None

    # ---- public API --------------------------------------------------------------------------

    def start(self, now):
        if self.options.dry_run and self.options.source == "onboard":
            raise ConfigError("--dry-run takes the host fit: a dry run resets nothing on board, so there is no "
                              "on-board solution of its own to take (--source auto or host)")
        self._enter("identify", now)
        return self._run([Read(ModelNumber), Read(FirmwareVersion), Read(SerialNumber)], self._identified, now)

    def abort(self, now, reason="interrupted", message="interrupted", kind=None):
        """Stop at once (a signal, Ctrl-C): roll back whatever was written. Returns the next action,
        or None while a rollback is already under way (it goes on: a second signal changes nothing)."""
        from ..errors import Interrupted
        if self.phase in ("rollback", "done"):
            return None
        self._abort_requested = reason
        if self.failure is None:
            self.failure = Failure(reason, message, kind or Interrupted)
        return self._fail_now(now)

    def device_reset(self, now):
        """The runner saw the device reset on its own (it fell silent, then its registers read back
        their flash values). Before anything was written: start again. Before the solution is
        applied: write back what the reset undid (register 23 as found, the asynchronous output,
        HSIOutput, the estimator's reset) and collect afresh. After it: fail and roll back, since
        what was verified is no longer what the device holds. Returns the next action."""
        self.resets = getattr(self, "resets", 0) + 1
        self._queue, self._in_run, self._after = [], False, None
        if self.phase in ("rollback", "done"):
            return None
        solution_sent = self.phase == "apply" and bool(getattr(self, "_replies", None))
        if self.resets > MAX_RESETS or solution_sent or self.phase in ("verify", "persist"):
            return self._fail(now, Failure("device_reset", "the device reset itself during {} (after the solution "
                                                           "was applied nothing it verified can be trusted): rolled "
                                                           "back, nothing written to flash".format(self.phase)
                                           if self.resets <= MAX_RESETS else
                                           "the device reset itself {} times during the run".format(self.resets),
                                           ProtocolError))
        self.notes.append("the device reset itself during {} (t = {:.1f} s); what the reset undid was written "
                          "again{}".format(self.phase, now, " and collection started afresh"
                                           if self.phase in ("reset", "collect", "stop", "solve", "apply") else ""))
        if self.phase in ("identify", "backup") or not self.written:
            self._forget_collection()
            return self.start(now)
        if self.phase == "check":
            return self._check(now)
        self._forget_collection()
        self.events.append((self.phase, "device reset"))
        actions = [Write(self.saved[MagCompensation], True)] + self._stream_writes()
        return self._run(actions, lambda now, _r: self._prepare(now), now)

    def _forget_collection(self):
        self.samples, self.reg47_history = [], []
        self.coverage = {"bins_filled": 0, "grid_filled_pct": 0.0}
        self.predicted, self.host, self._last_fit = math.inf, None, -math.inf
        # what was seen before the reset is not in the samples any more: the bins start again too
        self._bins_seen[:], self._cells_seen[:], self._centre = False, False, None
        self.vehicle = VehicleRun(self.options.reference)

    def step(self, now, reply=None, samples=None, answer=None):
        if self.phase == "done":
            return Done(self.report())
        if isinstance(reply, BaseException) and not isinstance(reply, VnhostError):
            raise reply
        if isinstance(reply, DeviceError) and reply.code == 12 and self.phase == "check" and \
                not getattr(self, "_binary_paused", False) and any(
                    self.saved.get(cls) is not None and self.saved[cls].rate() for cls in BINARY_OUTPUTS):
            # the link cannot carry the ASCII output beside the binary outputs: pause those, then retry
            self._binary_paused = True
            self.notes.append("the binary outputs were paused during the run: the link could not carry the "
                              "ASCII output beside them (error 12); they are restored after")
            self._queue, self._in_run, self._after = [], False, None
            return self._check(now)
        if isinstance(reply, VnhostError) and self.phase != "rollback":
            return self._device_failed(now, reply)
        if self._in_run:
            return self._next(now, reply)
        handler, self._after = self._after, None
        try:
            return handler(now, reply=reply, samples=samples, answer=answer)
        except Failure as failure:
            return self._fail(now, failure)

    # ---- sequencing --------------------------------------------------------------------------

    def _run(self, actions, then, now):
        """Do ``actions`` in turn (register operations), collect their replies, then call ``then``."""
        self._queue = list(actions)
        self._replies = []
        self._then = then
        self._in_run = True
        return self._next(now, None, first=True)

    def _next(self, now, reply, first=False):
        if not first:
            self._replies.append(reply)
        if self._queue:
            action = self._queue.pop(0)
            self._after = None
            return action
        then, replies = self._then, self._replies
        self._in_run = False
        try:
            return then(now, replies)
        except Failure as failure:
            return self._fail(now, failure)

    def _wait(self, action, handler):
        self._after = handler
        return action

    # ---- phases ------------------------------------------------------------------------------

    def _identified(self, now, replies):
        from ..device import DeviceInfo
        from ..registers import firmware_generation
        model, firmware, serial = replies
        self.generation = firmware_generation(firmware.version)
        self.info = DeviceInfo(model.model, None, serial.serial_number, firmware.version, self.generation)
        self._enter("backup", now)
        return self._run([Read(cls) for cls in BACKED_UP], self._backed_up, now)

    def _backed_up(self, now, replies):
        self.saved = {cls: value for cls, value in zip(BACKED_UP, replies) if value is not None}
        if self.options.dry_run:
            return self._check(now)
        return self._wait(SaveBackup(backup_data(self.info, self.saved, self.port)), self._backup_saved)

    def _backup_saved(self, now, reply, **_):
        self.backup_path = reply
        return self._check(now)

    def _binary_source(self):
        """The binary output (registers 75-77) that streams the magnetometer and the accelerometer,
        when the ASCII output does not (a device another program set up), else None."""
        from ..binary import carries
        if self.saved[AsyncDataOutputType].ador in (8, 13, 14, 19) and self.saved[AsyncDataOutputFrequency].rate:
            return None
        for cls in BINARY_OUTPUTS:
            if cls in self.saved and carries(self.saved[cls], "mag", "accel"):
                return self.saved[cls]
        return None

    def _stream_writes(self):
        """The writes that give the asynchronous output a magnetometer and an accelerometer, if needed:
        none where a binary output streams them (it is read as it is); ASCII VNYMR otherwise, with the
        binary outputs paused first once the link has refused to carry both (error 12)."""
        self.stream = "binary" if self._binary_source() is not None else "ascii"
        if self.stream == "binary":
            return []
        ador = self.saved[AsyncDataOutputType].ador
        rate = self.saved[AsyncDataOutputFrequency].rate
        actions = []
        if getattr(self, "_binary_paused", False):
            actions += [Write(self.saved[cls].off(), True) for cls in BINARY_OUTPUTS
                        if cls in self.saved and self.saved[cls].rate()]
        if ador not in (8, 13, 14, 19):
            actions.append(Write(AsyncDataOutputType(14, self.saved[AsyncDataOutputType].port), True))
        if rate == 0:
            actions.append(Write(AsyncDataOutputFrequency(40, self.saved[AsyncDataOutputFrequency].port), True))
        self._stream_changed = tuple(type(a.value) for a in actions)
        return actions

    def _check(self, now):
        self._enter("check", now)
        ador = self.saved[AsyncDataOutputType].ador
        actions = self._stream_writes()
        if actions and self.options.dry_run:
            raise Failure("no_stream", "the asynchronous output carries no magnetometer and accelerometer "
                                       "(register 6 = {}); a dry run changes nothing".format(ador))
        if actions:
            self.written = True
            return self._run(actions, lambda now, _r: self._wait(Listen(CHECK_SECONDS), self._checked), now)
        return self._wait(Listen(CHECK_SECONDS), self._checked)

    def _checked(self, now, samples=None, **_):
        mags = [m.values["mag"] for m in samples or [] if "mag" in m.values]
        if len(mags) < 3:
            raise Failure("no_stream", "no asynchronous magnetometer output arrived in {:.0f} s".format(CHECK_SECONDS),
                          NoDeviceError)
        norms = np.linalg.norm(np.array(mags), axis=1)
        field = float(np.median(norms))  # as output: any compensation keeps it near Earth's
        if not MIN_FIELD_G <= field <= MAX_FIELD_G:
            raise Failure("implausible_field", "the field reads {:.3f} G; Earth's is 0.22-0.67 G (is the sensor "
                                               "next to a magnet or steel, or not a magnetometer in Gauss?)".format(field))
        if self.options.dry_run:
            return self._start_collect(now)
        if self.options.interactive:
            return self._wait(Prompt("start", "Make sure the device is in a magnetically clean environment "
                                              "(several feet from re-bar, desks, chairs, structural steel) and "
                                              "ready to be rotated, then press Enter."), self._prepare)
        return self._prepare(now)

    def _prepare(self, now, answer=None, **_):
        self._enter("prepare", now)
        control = self.saved[MagCalControl]
        wanted = control.replace(self.generation, output=HsiOutput.REGISTER_23)
        self.written = True
        return self._run([Write(wanted, True)], self._prepared, now)

    def _prepared(self, now, replies):
        self._enter("reset", now)
        reset = MagCalControl.build(HsiMode.RESET, HsiOutput.REGISTER_23, self.options.converge_rate, self.generation)
        run = MagCalControl.build(HsiMode.RUN, HsiOutput.REGISTER_23, self.options.converge_rate, self.generation)
        self.reset_done = True
        return self._run([Write(reset, True), Write(run, True)], self._reset, now)

    def _reset(self, now, replies):
        if replies[-1].mode(self.generation) is not HsiMode.RUN:
            raise Failure("estimator_not_running", "register 44 did not read back HSIMode RUN after the reset")
        return self._start_collect(now)

    def _start_collect(self, now):
        self._enter("collect", now)
        self._collect_start = now
        self.events.append(("collect", "rotate"))
        return self._wait(Listen(1.0), self._collected)

    def _collected(self, now, samples=None, answer=None, **_):
        self._take(samples)
        elapsed = now - self._collect_start
        if now - self._last_fit >= FIT_EVERY_SECONDS and len(self.samples) >= 30:
            self._last_fit = now
            self._quick_fit()
        if answer == "enter" or elapsed >= self.options.timeout or self._enough(now, elapsed):
            if answer == "enter":
                self.notes.append("collection ended early by the operator after {:.0f} s".format(elapsed))
            elif elapsed >= self.options.timeout:
                self.notes.append("collection ended at the time limit ({:.0f} s)".format(self.options.timeout))
            return self._stop(now)
        self.progress = max(self.progress, int(PROGRESS["collect"] + 45 * min(1.0, self._completeness(elapsed))))
        return self._run([Read(CalculatedMagCal)], self._reg47_read, now)

    def _reg47_read(self, now, replies):
        self.reg47_history.append((now, replies[0].flat()))
        return self._wait(Listen(1.0), self._collected)

    def _take(self, messages):
        for m in messages or []:
            v = m.values
            if "mag" not in v:
                continue
            self.samples.append((m.time if m.time is not None else 0.0, v["mag"], v.get("accel"), v.get("gyro")))

    def _arrays(self):
        from ..solver.data import Samples, regular_times
        t = regular_times([s[0] for s in self.samples], self.stream_rate())
        mag = np.array([s[1] for s in self.samples], float)
        accel = np.array([s[2] for s in self.samples], float) if all(s[2] is not None for s in self.samples) else None
        gyro = np.array([s[3] for s in self.samples], float) if all(s[3] is not None for s in self.samples) else None
        if t.size and np.any(np.diff(t) <= 0):
            t = None
        return Samples(mag, t, accel, gyro, units="G")

    def stream_rate(self):
        if getattr(self, "stream", "ascii") == "binary":
            return self._binary_source().rate()
        rate = self.saved.get(AsyncDataOutputFrequency)
        return rate.rate if rate is not None and rate.rate else 40

    def _quick_fit(self, final=False):
        from ..solver.ellipsoid import sphere_seed
        from ..solver.fit import fit
        data = self._arrays()
        if self.options.dry_run:  # nothing was reset: fit the raw field behind whatever the output carried
            data = self._raw_samples(data, quiet=True)
        step = 1 if final else max(1, len(data) // QUICK_FIT_SAMPLES)
        everything = len(data)
        if step > 1:  # while collecting, an evenly spaced subset keeps each fit quick
            data = data.subset(np.arange(len(data)) % step == 0)
        try:
            self.host = fit(data, robust=final)
            sigma = self.host.heading_sigma(len(data) / max(everything, 1)) if step > 1 else \
                self.host.heading_sigma_deg
            self.predicted = PREDICTION_SIGMAS * float(np.max(sigma))
            if self._centre is None and self.host.model >= 9:
                self._centre = np.array(self.host.B)
            centre = self.host.B if self._centre is None else self._centre
        except VnhostError as exc:
            self.host, self.predicted = None, math.inf
            self._host_refusal = exc
            centre = sphere_seed(data.mag)[0] if self._centre is None else self._centre
        self._grow_coverage(data.mag, centre)
        self._observe_vehicle(data, final)
        self.events.append(("collect", "coverage"))

    def _grow_coverage(self, mags, centre):
        """Bins and cells once seen stay seen (a person told to fill a bin must not see it empty again)."""
        from ..solver.coverage import coverage, directions, grid_cell, octant, suggest
        U = directions(mags, centre)
        if len(U):
            self._bins_seen[np.unique(octant(U))] = True
            self._cells_seen[np.unique(grid_cell(U))] = True
        cov = coverage(mags, centre)
        cov.update(suggest(U, self._cells_seen.astype(int)))   # what is still missing of all that was seen
        cov["bins"] = [max(int(n), 1) if seen else 0 for n, seen in zip(cov["bins"], self._bins_seen)]
        cov["bins_filled"] = int(np.sum(self._bins_seen))
        cov["grid_filled_pct"] = float(np.mean(self._cells_seen) * 100.0)
        vertical = (self.host.alignment or {}).get("vertical") if self.host is not None else None
        if self.options.interactive and self.host is not None and vertical and self._vertical_limits():
            self._still_advised = True
            why = ("the gyro disagrees with the accelerometer (scale {:+.2f}), so the vertical comes from still "
                   "moments".format(vertical["gyro_scale"]) if vertical.get("gyro_consistent") is False else
                   "the vertical limits the result")
            cov["suggestion"] = why + ": hold the device still for a second at this attitude, then turn it to another"
        elif self._still_advised and vertical:
            cov["suggestion"] = "enough still moments ({}): keep turning calmly".format(vertical["still_moments"])
        self.coverage = cov

    def _vertical_limits(self):
        """The prediction misses the target mostly because of the rotation's (the vertical's) part."""
        if self.predicted <= TARGET_PREDICTED_DEG:
            return False
        from ..solver.fit import rotation_heading_sigma_deg
        rotation_only = rotation_heading_sigma_deg(self.host.rotation_cov, self.host.basis[2])
        return PREDICTION_SIGMAS * float(np.max(rotation_only)) > 0.7 * self.predicted

    def _reg47_stable(self, now):
        """Register 47 has moved less than REG47_TOLERANCE since a reading at least
        REG47_STABLE_SECONDS old (however sparse the readings), and is not the reset value."""
        history = self.reg47_history
        older = [i for i, (t, _) in enumerate(history) if t <= now - REG47_STABLE_SECONDS]
        if not older or len(history) - older[-1] < 2:
            return False
        window = np.array([v for _, v in history[older[-1]:]])
        return bool(np.all(np.ptp(window, axis=0) < REG47_TOLERANCE)) and \
            not np.allclose(window[-1], [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0])

    def _completeness(self, elapsed):
        """How far collection is towards what it needs (bins, time, the predicted error), 0 to 1."""
        if self.vehicle.active:
            return self.vehicle.completeness()
        bins = min(1.0, self.coverage.get("bins_filled", 0) / float(MIN_BINS_HOST))
        accuracy = min(1.0, TARGET_PREDICTED_DEG / self.predicted) if self.predicted > 0 else 1.0
        seconds = min(1.0, elapsed / MIN_HOST_SECONDS)
        return (bins + accuracy + seconds) / 3.0

    def _enough(self, now, elapsed):
        """The completion rule: the data say enough for a solution to be written.

        Enough once the host fit predicts a heading error within the target from the information in
        the data, the vertical's error included (so with vigorous hand motion it takes longer: as long
        as honesty needs), after MIN_HOST_SECONDS and with MIN_BINS_HOST of AN012's 8 bins; three turns
        about the axes can leave a bin empty. Every candidate is judged against the host fit, so no
        other can be predicted better before it is. ``--source onboard`` waits for register 47 to
        stop changing with all 8 bins filled (writing it earlier would write a moving target)."""
        if self.vehicle.active:
            return self.vehicle.enough(elapsed, MIN_HOST_SECONDS)
        bins = self.coverage.get("bins_filled", 0)
        if elapsed < MIN_COLLECT_SECONDS or bins < MIN_BINS_HOST:
            return False
        if self.options.source == "onboard" and not self.options.dry_run:
            return bins == 8 and self._reg47_stable(now)
        return self.predicted <= TARGET_PREDICTED_DEG and elapsed >= MIN_HOST_SECONDS

    def _stop(self, now):
        self._quick_fit(final=True)
        if self.options.dry_run:
            return self._solve(now, None)
        self._enter("stop", now)
        stop = MagCalControl.build(HsiMode.OFF, HsiOutput.REGISTER_23, self.options.converge_rate, self.generation)
        return self._run([Write(stop, True), Read(CalculatedMagCal)], lambda now, r: self._solve(now, r[1]), now)

    # ---- solve: validate and choose -----------------------------------------------------------

    def _frame_raw(self, C, B):
        """A solution for the field after register 23, as one for the raw field (composed)."""
        reg23 = self.saved[MagCompensation]
        return compose(np.array(reg23.C), np.array(reg23.B), np.asarray(C), np.asarray(B))

    def _solve(self, now, reg47):
        from ..solver.coverage import MIN_SWEEP_DEG, sweep_deg
        self._enter("solve", now)
        data = self._arrays()
        raw_data = self.collected = self._raw_samples(data)
        turned = sweep_deg(data.mag)
        if len(raw_data) < MIN_SOLVE_SAMPLES or turned < MIN_SWEEP_DEG:
            raise Failure("not_enough_motion", "not enough motion to calibrate: {} samples, the field turned {:.0f} "
                          "deg in the device's frame (at least {} samples and {:.0f} deg); nothing was applied".format(
                              len(raw_data), turned, MIN_SOLVE_SAMPLES, MIN_SWEEP_DEG), NotEnoughDataError)
        if reg47 is not None:
            self.onboard_raw = self._frame_raw(np.array(reg47.C), np.array(reg47.B))
        if self.vehicle.active:
            return self._vehicle_solve(now, raw_data)
        if self.host is None:
            # one observability test for every source: what the host fit cannot support, the on-board
            # solution is not taken from either
            refusal = self._host_refusal or RejectedError("not enough data for a host fit")
            if "planar" in str(refusal):
                if self.options.allow_offsets_only:
                    return self._offsets_only(now, raw_data)
                raise Failure("planar_motion", str(refusal))
            raise Failure("host_fit_refused", "{}; the on-board solution is not judged on data that cannot "
                                              "support a fit".format(refusal))
        self.host_raw = (self.host.C, self.host.B) if self.options.dry_run else \
            self._frame_raw(self.host.C, self.host.B)
        aligned = self.host.alignment or {}
        if aligned.get("implausible"):
            from ..solver.fit import rotation_note
            raise Failure("rotation_implausible", rotation_note(aligned))
        self._last_candidates = self._candidates(raw_data)
        best, reason = choose(self._last_candidates, self.options.source)
        if best is None:
            raise Failure("onboard_invalid" if self.options.source == "onboard" else "host_invalid", reason)
        self.solution, self.source, self.source_reason = (best.C, best.B), best.source, reason
        self._rotation_cov, self.predicted = best.rotation_cov, best.predicted
        self.predictions = {c.source: c.predicted for c in self._last_candidates}
        if best.predicted > self.options.max_predicted:
            raise Failure("heading_uncertain", uncertain(best, self.alignment, self.options.max_predicted),
                          NotEnoughDataError)
        if self.options.dry_run:
            return self._dry_run_done(now, raw_data)
        return self._apply(now)

    def _candidates(self, raw_data):
        """The solutions that may be written, each with the heading error it is predicted to leave."""
        from ..solver.align import SIGNIFICANCE, align, left_in
        from .choice import Candidate, predicted
        host, dip = self.host, self.host.basis[2]      # the dip its prediction was taken at
        out = []
        problem = self._invalid(self.host_raw, raw_data)
        if problem:
            self.notes.append("the host solution fails validation: " + problem)
        else:
            out.append(Candidate("host", *self.host_raw, host.predicted_heading_error_deg, host.rotation_cov,
                                 "; ".join(n for n in host.notes if "alignment with gravity" in n)))
        self.alignment = alignment_report(host.alignment, host.model == 12)
        self.notes.extend((host.alignment or {}).get("notes", []))
        if self.onboard_raw is None:
            return out
        problem = self._invalid(self.onboard_raw, raw_data)
        if problem:
            self.notes.append("the on-board solution fails validation: " + problem)
            return out
        if host.model < 9:
            self.notes.append("the on-board solution was not used: the data support only model {} (the soft iron is "
                              "not observable from them)".format(host.model))
            return out
        C, B = self.onboard_raw
        a = align(C, B, raw_data) if raw_data.accel is not None else None
        out.append(Candidate("onboard", C, B, predicted((C, B), self.host_raw, host.heading_sigma_deg, dip),
                             left_in(a), ""))
        if a and a["compose"]:
            C2 = np.array(a["rotation"]) @ C
            out.append(Candidate("onboard+gravity", C2, B, predicted((C2, B), self.host_raw, host.heading_sigma_deg, dip),
                                 np.array(a["covariance"]),
                                 "the alignment with gravity found a rotation of {:.2f} deg ({:.1f} sigma, at least {:.0f}) "
                                 "left in the on-board solution, composed onto it".format(
                                     a["rotation_deg"], a["significance"], SIGNIFICANCE)))
        return out

    def _dry_run_done(self, now, raw_data):
        """A dry run's verdict: its own verification (the solution on the data it collected) must pass."""
        self.verification = self._metrics(raw_data, *self.solution)
        self.verification["predicted"] = True
        v = self.verification
        if not v["passed"]:
            why = ""
            if self.saved[MagCalControl].output(self.generation) is HsiOutput.ONBOARD:
                why = ("; the output carried the on-board solution as it kept changing (HSIOutput use on-board), "
                       "so the raw field could not be recovered well enough: calibrate without --dry-run")
            raise Failure("verification_failed", "dry run: the solution fails verification on the data collected: "
                          "norm half-range {:.2f} % (limit {} %), dip spread {} (limit {} deg), {:.0f} % of the "
                          "sphere{}".format(v["norm_half_range_pct"], self.options.max_norm_variation,
                                            "-" if v["dip_spread_deg"] is None else "%.2f deg" % v["dip_spread_deg"],
                                            self.options.max_dip_spread, v["grid_filled_pct"], why))
        self._enter("done", now)
        return Done(self.report())

    def _raw_samples(self, data, quiet=False):
        """Samples of the field after register 23 taken back to the raw field."""
        from ..solver.data import Samples
        reg23 = self.saved[MagCompensation]
        C23, B23 = np.array(reg23.C), np.array(reg23.B)
        if not (self.options.dry_run and self.saved[MagCalControl].output(self.generation) is HsiOutput.ONBOARD):
            raw = data.mag @ np.linalg.inv(C23).T + B23
            return Samples(raw, data.t, data.accel, data.gyro, units="G")
        # a dry run changes nothing, so the output carried register 47 as it evolved: undo each sample
        # with the reading of register 47 that was current when it was taken
        if not quiet:
            self.notes.append("dry run: the output carried the on-board solution; each sample was taken back to "
                              "the raw field with the register 47 read around it")
        readings = [(-math.inf, self.saved[CalculatedMagCal].flat())] + self.reg47_history
        times = np.array([t for t, _ in readings])
        raw = np.empty_like(data.mag)
        received = np.array([s[0] for s in self.samples])
        for k, (t, flat) in enumerate(readings):
            end = times[k + 1] if k + 1 < len(readings) else math.inf
            pick = (received >= t) & (received < end)
            if np.any(pick):
                C, B = self._frame_raw(np.array(flat[:9]).reshape(3, 3), np.array(flat[9:]))
                raw[pick] = data.mag[pick] @ np.linalg.inv(C).T + B
        return Samples(raw, data.t, data.accel, data.gyro, units="G")

    def _invalid(self, solution, raw_data):
        """None when a raw-frame solution is acceptable, else the reason."""
        return implausible(*solution, raw=raw_data.mag)

    def _offsets_only(self, now, raw_data):
        from ..solver.fit import planar_offsets
        reg23 = self.saved[MagCompensation]
        C, B = planar_offsets(raw_data, np.array(reg23.C), np.array(reg23.B))
        self.solution, self.source = (C, B), "host-offsets"
        self.source_reason = "planar motion: offsets only in the plane of motion, as asked (--allow-offsets-only)"
        self.notes.append("planar motion: only the hard iron in the plane of motion was calibrated; the soft iron "
                          "and the vertical offset are as they were")
        self._offsets = True
        return self._apply(now)

    # ---- a vehicle (procedure.vehicle: the motion recognised, the envelope fit, its verification) --

    def _observe_vehicle(self, data, final):
        reg23 = self.saved.get(MagCompensation)
        prior = (np.array(reg23.C), np.array(reg23.B)) if self.options.dry_run and reg23 else (np.eye(3), np.zeros(3))
        self.vehicle.observe(data, prior, fit=not final)   # the final fit is the solve's, on every sample
        if self.vehicle.active:
            self.predicted = self.vehicle.predicted
            self.coverage["suggestion"] = self.vehicle.advice()

    def _vehicle_solve(self, now, raw_data):
        reg23 = self.saved[MagCompensation]
        onboard = None if self.onboard_raw is None or self._invalid(self.onboard_raw, raw_data) else self.onboard_raw
        try:
            candidates, best, reason, notes = self.vehicle.solve(raw_data, (np.array(reg23.C), np.array(reg23.B)),
                                                                 onboard, self.options.max_predicted)
        except Refusal as refusal:
            raise Failure(refusal.reason, refusal.message, refusal.kind) from None
        self.notes.extend(notes)
        self.host_raw = (candidates[0].C, candidates[0].B)
        problem = self._invalid(self.host_raw, raw_data)
        if problem:
            raise Failure("host_invalid", "the vehicle's envelope fit fails validation: " + problem)
        self._last_candidates = candidates
        self.solution, self.source, self.source_reason = (best.C, best.B), best.source, reason
        self._rotation_cov, self.predicted = best.rotation_cov, best.predicted
        self.predictions = {c.source: c.predicted for c in candidates}
        return self._dry_run_done(now, raw_data) if self.options.dry_run else self._apply(now)

    def _vehicle_verifying(self, elapsed):
        """A vehicle's verification goes on until its fresh data have turned far enough."""
        return self.vehicle.active and len(self.samples) >= 3 and self.vehicle.verify_more(self._arrays(), elapsed)

    def _vehicle_verified(self):
        if self.vehicle.active and self.vehicle.verify_more(self._arrays(), 0.0):
            raise Failure("verification_no_motion", "the vehicle hardly turned while verifying (less than {:.0f} deg in "
                                                    "{:.0f} s): keep driving".format(VERIFY_TURN_DEG, VERIFY_MAX_SECONDS),
                          NotEnoughDataError)

    # ---- apply, verify, persist -------------------------------------------------------------

    def _apply(self, now):
        self._enter("apply", now)
        C, B = self.solution
        value = MagCompensation(tuple(tuple(float(v) for v in row) for row in C), tuple(float(v) for v in B))
        output = MagCalControl.build(HsiMode.OFF, HsiOutput.REGISTER_23, self.options.converge_rate, self.generation)
        self.written = True
        self._applied_values = (value, output)
        return self._run([Write(value, True), Write(output, True)], self._applied, now)

    def _metrics(self, data, C=None, B=None):
        from ..solver.coverage import coverage
        from ..solver.metrics import verify
        gyro_ok = (self.alignment or {}).get("gyro_consistent")
        if self.vehicle.active:   # a vehicle's vertical: the lean of its turns out, its gyro judged by its turns
            data, gyro_ok = self.vehicle.for_vertical(data)
        m = verify(data, C, B, self.options.max_norm_variation, rotation_cov=self._rotation_cov, gyro_consistent=gyro_ok)
        X = data.mag if C is None else (data.mag - B) @ np.asarray(C).T
        grid = coverage(X, np.zeros(3))["grid_filled_pct"]
        needed = 0.0 if self._offsets or self.vehicle.active else MIN_VERIFY_GRID_PCT  # planar: as asked, or a vehicle
        dip_ok = m["dip_spread_deg"] is None or m["dip_spread_deg"] < self.options.max_dip_spread
        norm_ok = m["norm_half_range_pct"] < self.options.max_norm_variation
        return {"norm_std_pct": m["norm_std_pct"], "norm_half_range_pct": m["norm_half_range_pct"],
                "samples": m["samples"], "dip_deg": m["dip_deg"], "dip_spread_deg": m["dip_spread_deg"],
                "dip_noise_deg": m["dip_noise_deg"], "dip_samples": m["dip_samples"],
                "heading_error_bound_deg": self.vehicle.verification(m, self._rotation_cov) if self.vehicle.active
                else m["heading_error_bound_deg"], "grid_filled_pct": grid,
                "passed": bool(norm_ok and dip_ok and grid >= needed), "vertical": m["vertical"]}

    def _applied(self, now, replies):
        self.applied = True
        self._enter("verify", now)
        self.samples = []
        self._verify_start = now
        return self._wait(Listen(1.0), self._verifying)

    def _verifying(self, now, samples=None, **_):
        """Fresh data for VERIFY_SECONDS, a second at a time so that a front end can show it coming."""
        self._take(samples)
        elapsed = now - self._verify_start
        if elapsed < VERIFY_SECONDS - 0.05 or self._vehicle_verifying(elapsed):   # (a last listen of a few ms
                                                                                 # would not move a virtual clock)
            if len(self.samples) >= 3:
                X = np.array([s[1] for s in self.samples], float)
                self._grow_verify_coverage(X)
            self.progress = max(self.progress, int(PROGRESS["verify"] + 19 * min(1.0, elapsed / VERIFY_SECONDS)))
            self.events.append(("verify", "coverage"))
            return self._wait(Listen(max(0.1, min(1.0, VERIFY_SECONDS - elapsed))), self._verifying)
        return self._verified(now)

    def _grow_verify_coverage(self, X):
        from ..solver.coverage import coverage
        cov = coverage(X, np.zeros(3))
        cov["suggestion"] = "verifying on fresh data: keep turning the device through every orientation"
        self.coverage = cov

    def _verified(self, now, samples=None, **_):
        self._take(samples)
        if len(self.samples) < 20:
            raise Failure("no_stream", "no output to verify the calibration with", NoDeviceError)
        self.verification = self._metrics(self._arrays())
        v = self.verification
        self._vehicle_verified()
        if v["grid_filled_pct"] < MIN_VERIFY_GRID_PCT and not (self._offsets or self.vehicle.active):
            raise Failure("verification_no_motion", "the device hardly moved while verifying ({:.0f} % of the "
                                                    "sphere): keep turning it".format(v["grid_filled_pct"]),
                          NotEnoughDataError)
        if v["dip_spread_deg"] is None and v["vertical"] is not None:
            self.notes.append("verification could not judge the dip angle: the vertical could not be tracked "
                              "({} trusted samples; the gyro {})".format(
                                  v["vertical"]["trusted_samples"], "disagrees with the accelerometer"
                                  if v["vertical"]["gyro_consistent"] is False else "could not be checked"))
        if not v["passed"]:
            raise Failure("verification_failed", "verification failed: " + "; ".join(self._verification_words(v)))
        if not self.options.persist:
            return self._run(self._stream_restores(), lambda now, _r: self._done(now), now)
        self._enter("persist", now)
        self.progress = max(self.progress, PROGRESS["persist"])
        if self.options.confirm:
            return self._wait(Prompt("persist", "Hold the device still, then press Enter to save the calibration "
                                                "to flash (WNV), or type n to keep it only until the next reset."),
                              self._confirmed)
        self._still_since = now
        return self._wait(Listen(1.0), self._still)

    def _verification_words(self, v):
        """What was measured, and what it means, for each test that failed."""
        words = []
        if v["norm_half_range_pct"] >= self.options.max_norm_variation:
            words.append("the norm of the compensated field varies by {:.2f} % (half-range, limit {} %) over {} fresh "
                         "samples: the field is not uniform where the device is (steel nearby) or changed during the "
                         "run (a motor, a heater)".format(v["norm_half_range_pct"], self.options.max_norm_variation,
                                                          v["samples"]))
        if v["dip_spread_deg"] is not None and v["dip_spread_deg"] >= self.options.max_dip_spread:
            words.append("the dip angle spreads by {:.2f} deg net of the vertical's own error ({:.2f} deg; limit {} deg) "
                         "over {} samples: the field's direction against gravity changes with attitude (a rotation the "
                         "calibration left, or a field that is not uniform)".format(
                             v["dip_spread_deg"], v["dip_noise_deg"], self.options.max_dip_spread, v["dip_samples"]))
        return words

    def _confirmed(self, now, answer=None, **_):
        if answer in ("no", "n"):
            self.notes.append("not written to flash, as asked: the calibration lasts until the next reset")
            return self._run(self._stream_restores(), lambda now, _r: self._done(now), now)
        return self._persist(now)

    def _stream_restores(self):
        """Writes that put back the ASCII and binary output settings the run changed to listen (the
        ASCII ones first, so that the link never carries both), before WNV or the end."""
        changed = getattr(self, "_stream_changed", ())
        order = (AsyncDataOutputType, AsyncDataOutputFrequency) + BINARY_OUTPUTS
        return [Write(self.saved[cls], True) for cls in order if cls in changed and cls in self.saved]

    def _done(self, now):
        self._enter("done", now)
        return Done(self.report())

    def _persist(self, now):
        """WNV, once registers 23 and 44 still hold what was applied and verified (a reset in between
        would have reverted them, and WNV would then write the old values as if they were new)."""
        return self._run(self._stream_restores() + [Read(MagCompensation), Read(MagCalControl)],
                         self._still_applied, now)

    def _still_applied(self, now, replies):
        reg23, reg44 = replies[-2:]
        if not same(reg23, self._applied_values[0]) or reg44 != self._applied_values[1]:
            raise Failure("device_reset", "the device reverted its registers after verification (did it reset?): "
                                          "nothing was written to flash", ProtocolError)
        return self._run([Persist()], self._persisted, now)

    def _still(self, now, samples=None, **_):
        rates = [np.linalg.norm(m.values["gyro"]) for m in samples or [] if "gyro" in m.values]
        if rates and max(rates) > STILL_RATE and now - self._still_since < STILL_WAIT_SECONDS:
            self.events.append(("persist", "hold still"))
            return self._wait(Listen(1.0), self._still)
        if rates and max(rates) > STILL_RATE:
            self.notes.append("the device was still moving when the settings were written to flash")
        return self._persist(now)

    def _persisted(self, now, replies):
        self.persisted = True
        self._enter("done", now)
        return Done(self.report())

    # ---- failure and rollback ---------------------------------------------------------------

    def _device_failed(self, now, exc):
        kind = type(exc)
        if isinstance(exc, (PortError, NoDeviceError)):
            reason, kind = "device_lost", PortError   # it answered when the run began: lost mid-run
        elif isinstance(exc, ConfigError):
            reason = "backup_failed"
        else:
            reason = "protocol_error"
        failure = Failure(reason, str(exc), kind)
        failure.port_closed = isinstance(exc, PortError)
        return self._fail(now, failure)

    def _fail(self, now, failure):
        if self.failure is None:
            self.failure = failure
        return self._fail_now(now)

    def _fail_now(self, now):
        self._queue = []
        self._in_run = False
        if not self.written or self.phase in ("rollback", "done") or self.persisted:
            self._enter("done", now)
            return Done(self.report())
        if getattr(self.failure, "port_closed", False):
            self.notes.append("the port failed: the registers could not be restored; run "
                              "`vnhost restore {}` once the device is back".format(self.backup_path))
            self._enter("done", now)
            return Done(self.report())
        self._enter("rollback", now)
        self.applied = False
        current47 = None if self.reset_done else self.saved.get(CalculatedMagCal)
        plan, note = restore_plan(self.saved, self.generation, current47)
        if note:
            self.notes.append(note)
        self._rollback = list(plan)
        self._rollback_errors = []
        return self._rollback_next(now)

    def _rollback_next(self, now):
        if not self._rollback:
            if self._rollback_errors:
                self.notes.append("rollback incomplete ({}); run `vnhost restore {}`".format(
                    "; ".join(self._rollback_errors), self.backup_path))
            else:
                self.restored = True
            self._enter("done", now)
            return Done(self.report())
        value = self._rollback.pop(0)
        self._after = self._rolled_back
        return Write(value, True)

    def _rolled_back(self, now, reply=None, **_):
        if isinstance(reply, VnhostError):
            self._rollback_errors.append(str(reply))
            if isinstance(reply, (PortError, NoDeviceError)):
                self._rollback = []
        return self._rollback_next(now)

    # ---- report ------------------------------------------------------------------------------

    def report(self):
        def solution(pair):
            if pair is None:
                return None
            C, B = pair
            return {"C": np.asarray(C).tolist(), "B": np.asarray(B).tolist()}
        passed = self._passed()
        f = self.failure
        if passed:
            status, reason, message = "passed", None, (
                "dry run: the host fit predicts {:.2f} deg; nothing was written".format(self.predicted)
                if self.options.dry_run else "calibrated: the norm varies by {:.2f} % (half-range){}".format(
                    self.verification["norm_half_range_pct"], ", written to flash" if self.persisted else
                    ", not written to flash"))
        else:
            status = "aborted" if self._abort_requested else "failed"
            reason, message = (f.reason, f.message) if f else ("unknown", "stopped")
        return {
            "status": status, "reason": reason, "message": message,
            "firmware": self.info.firmware if self.info else None,
            "serial_number": self.info.serial_number if self.info else None,
            "source": self.source, "source_reason": self.source_reason,
            "solution": solution(self.solution) if self.applied or (passed and self.options.dry_run) else None,
            "onboard_solution": solution(self.onboard_raw), "host_solution": solution(self.host_raw),
            "host_model": self.host.model if self.host is not None else None,
            "predicted_heading_error_deg": self.predicted if math.isfinite(self.predicted) else None,
            "predictions": {k: round(v, 4) for k, v in self.predictions.items()},
            "alignment": self.alignment,
            "verification": self.verification,
            "reference": self.options.reference.to_json() if self.options.reference is not None else None,
            "envelope": self.vehicle.report(),
            "coverage": {"bins_filled": self.coverage.get("bins_filled", 0),
                         "grid_filled_pct": self.coverage.get("grid_filled_pct", 0.0)},
            "applied": bool(self.applied and passed), "persisted": self.persisted, "dry_run": self.options.dry_run,
            "restored": bool(getattr(self, "restored", False)), "backup": self.backup_path,
            "phase_seconds": {k: round(v, 3) for k, v in self.phase_seconds.items()},
            "notes": list(self.notes),
        }


def implausible(C, B, raw=None):
    """None when a raw-frame solution (Gauss) is a plausible hard and soft iron, else the reason.

    With ``raw`` samples, the radius of the field they compensate to must be plausible too."""
    C, B = np.asarray(C, float), np.asarray(B, float)
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(B))):
        return "not finite"
    det = np.linalg.det(C)
    if not det > 0:
        return "the matrix is singular or mirrors the field"
    cond = np.linalg.cond(C)
    if cond > MAX_CONDITION:
        return "the matrix is ill conditioned ({:.1f})".format(cond)
    unit = C / np.cbrt(det)
    if np.abs(unit - np.eye(3)).max() > MAX_SOFT_IRON_DEVIATION:
        return "the soft iron is implausible (entries far from identity)"
    if np.linalg.norm(B) > MAX_HARD_IRON_G:
        return "the hard iron is implausible ({:.2f} G)".format(np.linalg.norm(B))
    if raw is not None:
        radius = float(np.median(np.linalg.norm((np.asarray(raw) - B) @ C.T, axis=1)))
        if not MIN_RADIUS_G <= radius <= MAX_RADIUS_G:
            return "the compensated field radius {:.3f} G is implausible".format(radius)
    return None
