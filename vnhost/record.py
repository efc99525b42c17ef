"""Recording raw magnetometer samples from a device, leaving its registers as they were.

For the recording, register 23 is set to identity and HSIOutput to "register 23 only", so that the
samples are the field as the sensor reports it with no user compensation and no on-board solution;
the on-board estimator is stopped (HSIMode off) meanwhile, since it would otherwise go on learning
from a field that register 23 no longer compensates and register 47 would no longer fit the
register 23 put back. The asynchronous output is set to a type that carries the magnetometer and
the accelerometer if it does not already. The recording is a ``procedure.transaction.Transaction``
(``Recording``) stepped by the calibration's runner: everything touched (and register 47) is read
first, the intent journaled (``procedure.journal``) before the first write, and written back
afterwards with the procedure's own rules (register 47 folded into 23 should it have changed all
the same), each verified by read-back; on a failure, Ctrl-C, SIGTERM or a bug the same rollback as
a calibration's, and a killed recording is completed by the next command from its journal.
``collect`` (the listening a health check shares) changes nothing.
"""

import logging

import numpy as np

from .errors import NoResponseError, ProtocolError
from .procedure.backup import restore_plan, same
from .procedure.contract import Failure, Listen, Read, Write
from .procedure.report import not_passed
from .procedure.runner import Runner
from .procedure.streams import ascii_writes
from .procedure.transaction import Transaction
from .procedure.transitions import RECORD
from .protocol import MAG_ACCEL_TYPES
from .registers import (AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal, HsiMode, HsiOutput,
                        MagCalControl, MagCompensation)
from .solver.data import Samples, regular_times

#: What a recording changes, read first (and written back after, or on any failure).
RECORD_BACKED_UP = (MagCompensation, MagCalControl, AsyncDataOutputType, AsyncDataOutputFrequency, CalculatedMagCal)

log = logging.getLogger(__name__)


class Recording(Transaction):
    """The recording as a transaction (stepped by ``procedure.runner.Runner``, journaled like every
    state-changing command): back up, set the raw output, listen for ``seconds``, check that 23 and
    44 still hold what was set, and write everything back; on any failure, a signal or a bug the
    same rollback as a calibration's."""

    TRANSITIONS = RECORD
    PROGRESS = {"backup": 2, "raw": 4, "record": 5, "restore": 98}
    command = "record"
    intent = ("HSIMode off", "register 23 identity", "HSIOutput register 23 only",
              "asynchronous output with the magnetometer")
    rides_out = False
    stream = "ascii"

    def __init__(self, info, seconds, port=None):
        super().__init__(port)
        self.info, self.generation = info, info.generation
        self.seconds = seconds
        self.raw = ()
        self.taken = ([], [], [], [])      # t (the device's), mag, accel, gyro
        self._start = self._heard = None

    def stream_rate(self):
        rate = self.saved.get(AsyncDataOutputFrequency)
        return (rate.rate if rate is not None else 0) or 40

    def passed(self):
        return self.failure is None and self.applied and self.restored and self.abort_requested is None

    def start(self, now):
        self._enter("backup", now)
        return self._run([Read(cls) for cls in RECORD_BACKED_UP], self._backed_up_here, now)

    def _backed_up_here(self, now, got):
        self.saved = dict(zip(RECORD_BACKED_UP, got.replies))
        reg44 = self.saved[MagCalControl]
        ador, rate = self.saved[AsyncDataOutputType], self.saved[AsyncDataOutputFrequency]
        self.raw = (reg44.replace(self.generation, mode=HsiMode.OFF, output=HsiOutput.REGISTER_23),
                    MagCompensation())
        # first 44: the estimator must never see register 23 at identity; VNIMU too: its field is raw here
        writes = [v for v in list(self.raw) + list(ascii_writes(ador, rate, MAG_ACCEL_TYPES))
                  if type(v) not in self.saved or not same(self.saved[type(v)], v)]
        self._enter("raw", now)
        self.written = True
        self.reg47_may_move = True     # the estimator ran until 44 was written: 47 is read before a rollback
        return self._run([Write(v, True) for v in writes], self._raw_set, now)

    def _raw_set(self, now, got):
        self._enter("record", now)
        self._start = self._heard = now
        return self._run([Listen(min(0.5, self.seconds))], self._listened, now)

    def _listened(self, now, got):
        t, mag, accel, gyro = self.taken
        for message in got.messages or []:
            values = message.values
            if "mag" not in values or message.header == "BIN":
                continue
            t.append(message.time)
            mag.append(values["mag"])
            accel.append(values.get("accel", (np.nan,) * 3))
            gyro.append(values.get("gyro", (np.nan,) * 3))
            self._heard = now
        if now - self._heard > 2.0:
            raise Failure("no_stream", "the device stopped sending asynchronous output", NoResponseError)
        elapsed = now - self._start
        self.progress = max(self.progress, int(5 + 90 * min(1.0, elapsed / self.seconds)))
        self.events.append(("record", "progress"))
        if elapsed < self.seconds - 1e-6:
            return self._run([Listen(min(0.5, self.seconds - elapsed))], self._listened, now)
        return self._run([Read(type(v)) for v in self.raw], self._still_raw, now)

    def _still_raw(self, now, got):
        for value, now_held in zip(self.raw, got.replies):
            if not same(now_held, value):
                raise Failure("device_reset", "register {} changed during the recording (did the device reset?): "
                                              "the samples are not all raw; nothing was kept".format(type(value).id),
                              ProtocolError)
        self._enter("restore", now)
        return self._run([Read(CalculatedMagCal)], self._read47_at_end, now)

    def _read47_at_end(self, now, got):
        plan, note = restore_plan(self.saved, self.generation, got.replies[0])
        if note:
            self.notes.append(note)
        return self._run([Write(v, True) for v in plan], self._restored_all, now)

    def _restored_all(self, now, got):
        self.applied = self.restored = True
        return self._done(now)

    def report(self):
        state, reason, message = ("passed", None, "recorded") if self.passed() else not_passed(self)
        return {"status": state, "reason": reason, "message": message, "samples": len(self.taken[0]),
                "restored": self.restored, "flash": self.flash_state(), "notes": list(self.notes)}


class _Progress:
    """The runner's front end for a recording: ``progress(elapsed, mags)`` now and then."""

    def __init__(self, progress):
        self.progress, self.last = progress, None

    def event(self, machine, phase, what):
        if what != "progress" or self.progress is None or not machine.taken[0]:
            return
        t = machine.taken[0]
        if self.last is None or t[-1] - self.last >= 0.5:
            self.last = t[-1]
            self.progress(t[-1] - t[0], machine.taken[1])

    def prompt(self, key, text):
        return None

    def enter_pressed(self):
        return False


def collect(device, seconds, progress=None, binary_rate=None):
    """Read asynchronous messages for ``seconds`` of the device's clock: (t, mag, accel, gyro) arrays.

    The ASCII output's messages, or with ``binary_rate`` (Hz) the binary output's: one stream, never
    both mixed. ``progress(elapsed, mags)`` is called now and then."""
    clock = device.clock
    device.async_messages.clear()
    start = clock.now()
    t, mag, accel, gyro = [], [], [], []
    last_report = start
    while clock.now() - start < seconds:
        message = device.read_async(timeout=2.0)
        if message is None:
            raise NoResponseError("the device stopped sending asynchronous output")
        values = message.values
        if "mag" not in values or (message.header == "BIN") != bool(binary_rate):
            continue
        t.append(message.time)
        mag.append(values["mag"])
        accel.append(values.get("accel", (np.nan,) * 3))
        gyro.append(values.get("gyro", (np.nan,) * 3))
        if progress is not None and clock.now() - last_report >= 0.5:
            last_report = clock.now()
            progress(clock.now() - start, mag)
    return _arrays(t, mag, accel, gyro, rate=binary_rate or device.read_register(AsyncDataOutputFrequency).rate)


def _arrays(t, mag, accel, gyro, rate=None):
    """(t from 0 at the steady rate, mag, accel or None, gyro or None) as arrays."""
    t = [x - t[0] for x in t] if t else []
    t = list(regular_times(t, rate or None))
    accel = np.array(accel, float) if accel else np.zeros((0, 3))
    gyro = np.array(gyro, float) if gyro else np.zeros((0, 3))
    return (np.array(t, float), np.array(mag, float).reshape(-1, 3),
            accel if np.all(np.isfinite(accel)) else None, gyro if np.all(np.isfinite(gyro)) else None)


def record(device, seconds, progress=None, journal=None, port=None):
    """Samples of the raw field for ``seconds``, and the header lines that say how they were taken.
    The device's own error (or the signal's) is raised when the recording did not pass; the registers
    are back as found either way (or the journal says what the next command has to complete)."""
    info = device.info or device.identify()
    machine = Recording(info, seconds, port)
    report = Runner(device, port=port, journal=journal, machine=machine, ui=_Progress(progress)).run()
    if report["status"] != "passed":
        failure = machine.failure
        raise failure.cause if failure.cause is not None else failure.error(failure.message)
    for note in machine.notes:
        log.warning("%s", note)
    t, mag, accel, gyro = _arrays(*machine.taken, rate=machine.saved[AsyncDataOutputFrequency].rate)
    reg23, reg44 = machine.saved[MagCompensation], machine.saved[MagCalControl]
    header = {
        "model": info.model, "firmware": info.firmware, "serial_number": info.serial_number,
        "compensation": "none: register 23 set to identity and HSIOutput to register 23 only for the "
                        "recording, then restored",
        "register_23_before": " ".join("%.6g" % v for v in reg23.flat()),
        "register_44_before": " ".join(str(v) for v in reg44.flat()),
    }
    return Samples(mag, t, accel, gyro, units="G", meta=header), header
