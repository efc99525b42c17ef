"""Drives the pure ``Calibration`` machine with a real (or simulated) ``Device``.

The runner does what the machine asks: register operations through the device, listening to the
asynchronous output, prompts through a front end, the backup file, the journal (before each write
and before WNV: ``procedure.journal``). Signals only set a flag, which is checked after every
action, so a register write is never cut in half and what an action cut short returned (a listen's
partial data, a prompt's answer) is never stepped into the machine: the first SIGINT or SIGTERM
turns into the machine's rollback, later ones are ignored until the rollback is done. The handler
also writes a byte to a self-pipe, whose read end a front end with an ``interrupt_fd`` attribute
gets, so that a prompt waiting for a line returns at once (``select`` on both). An unexpected
exception (a bug) puts the device back first, with the journal's own rules, then is raised as an
``InternalError`` (exit 70) with the traceback in the log (stderr at -v).

``calibrate(device, options)`` is the blocking convenience; a host controller that has its own loop
uses ``Calibration`` directly (see its docstring) and does these few things itself.
"""

import logging
import os
import signal
import traceback

from ..errors import ConfigError, InternalError, Interrupted, NoResponseError, PortError, VnhostError, interrupted_text
from ..registers import MagCalControl
from . import writeback
from .apply import Apply
from .backup import OPTIONAL, default_backup_dir, encode_registers, same, write_backup
from .contract import Done, Listen, Options, Persist, Prompt, Read, SaveBackup, Write
from .journal import flash_written
from .machine import Calibration

log = logging.getLogger(__name__)

#: Seconds (of the device's clock) a device that fell silent has to answer again: a reboot takes 1.25-2.5 s.
REBOOT_GRACE = 6.0
#: Default seconds to keep trying to reopen a port that vanished (a re-plugged USB adapter).
REPLUG_GRACE = 30.0
#: Attempts at one operation across reboots and re-plugs before its error is the machine's to judge.
ATTEMPTS = 3
_REBOOTED = object()   # _do's answer when the device rebooted on its own: the machine re-plans


class Quiet:
    """A front end that shows nothing and answers no prompt (nobody at the keyboard)."""

    def event(self, machine, phase, what):
        pass

    def prompt(self, key, text):
        return None

    def enter_pressed(self):
        return False


class Runner:
    def __init__(self, device, options=None, backup_dir=None, ui=None, port=None, journal=None,
                 replug_grace=REPLUG_GRACE, machine=None):
        self.device = device
        self.replug_grace = replug_grace
        self._written = {}            # register class -> the value last written and read back
        # a calibration unless told: any transaction.Transaction (``apply.Apply``) runs the same way
        self.machine = machine or Calibration(options or Options(), port=port)
        self.backup_dir = backup_dir or default_backup_dir()
        self.ui = ui or Quiet()
        self.port = port
        self.journal = journal        # a journal.Journal: the intent is recorded before the first write
        self.entry = None
        self.signal = None
        self._seen_events = 0
        self._wake = None

    def _on_signal(self, signum, _frame):
        if self.signal is None:
            self.signal = signum
        if self._wake is not None:
            try:
                os.write(self._wake[1], b"!")
            except OSError:  # full or closed: the flag is what counts
                pass

    def run(self):
        """Run to the end; returns the report. Installs SIGINT/SIGTERM handlers for the duration."""
        previous = {}
        for signum in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[signum] = signal.signal(signum, self._on_signal)
            except ValueError:  # not the main thread: the caller handles signals
                pass
        if previous:
            self._wake = os.pipe()
            os.set_blocking(self._wake[1], False)
            if hasattr(self.ui, "interrupt_fd"):
                self.ui.interrupt_fd = self._wake[0]
        try:
            return self._loop()
        except Exception as exc:   # a bug: the device first, then the error (exit 70)
            if isinstance(exc, VnhostError):
                raise
            raise self._put_back_after(exc) from exc
        finally:
            if self.entry is not None:
                self.entry.release()   # not cleared: the next command recovers from it
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            if self._wake is not None:
                if getattr(self.ui, "interrupt_fd", None) == self._wake[0]:
                    self.ui.interrupt_fd = None
                for fd in self._wake:
                    os.close(fd)
                self._wake = None

    def _now(self):
        return self.device.clock.now()

    def _loop(self):
        m = self.machine
        action = m.start(self._now())
        aborted = False
        while not isinstance(action, Done):
            self._events()
            if self.signal is not None and not aborted:
                aborted = True
                replacement = m.abort(self._now(), "interrupted", interrupted_text(self.signal),
                                      error=lambda message, s=self.signal: Interrupted(s, message))
                if replacement is not None:
                    action = replacement
                    continue
            kwargs = self._do(action)
            if self.signal is not None and not aborted:
                continue  # cut short (a listen's partial data, a prompt's answer): roll back instead
            if kwargs is _REBOOTED:
                replacement = m.device_rebooted(self._now())
                if replacement is not None:
                    self._written = {}
                    action = replacement
                    continue
                kwargs = {"reply": NoResponseError("the device rebooted on its own")}
            action = m.step(self._now(), **kwargs)
        self._events()
        self._journal_done(action.report)
        return action.report

    def _events(self):
        events = self.machine.events
        while self._seen_events < len(events):
            phase, what = events[self._seen_events]
            self._seen_events += 1
            self.ui.event(self.machine, phase, what)

    # ---- the journal ---------------------------------------------------------------------------

    def _journal_before(self, action):
        """Record what ``action`` is about to do, before it is done (JournalError: it is not done)."""
        m = self.machine
        if self.journal is None:
            return
        rollback = m.phase == "rollback"
        if self.entry is None and isinstance(action, (Write, Persist)) and not rollback:
            self.entry = self.journal.begin(m.command, m.info, self.port, m.saved, m.generation, m.backup_path,
                                            intent=list(m.intent))
        if self.entry is None:
            return
        if rollback:   # best effort: a journal that fails never stops a rollback
            try:
                self._journal_rollback(action)
            except VnhostError as exc:
                log.warning("%s", exc)
            return
        if isinstance(action, Persist):
            flash_written(self.journal.state, m.info, m.command, m.backup_path)
            applied = {type(v): v for v in m.applied_values or ()}
            self.entry.update(phase="persist", wnv=True, applied=encode_registers(applied) or None)

    def _journal_rollback(self, action):
        if isinstance(action, (Write, Persist)) and self.entry.data.get("phase") != "rollback":
            self.entry.update(phase="rollback")   # no longer "finished" should the device hold what was applied
        if isinstance(action, Persist):
            m = self.machine
            flash_written(self.journal.state, m.info, m.command, m.backup_path)

    def _journal_done(self, report):
        if self.entry is None:
            return
        if report["status"] == "passed" or report["restored"] or not self.machine.written:
            self.entry.clear()
            self.entry = None
        else:
            log.warning("the device could not be put back; the next vnhost command on it (or `vnhost recover`) "
                        "completes the rollback from %s", self.entry.path)

    def _put_back_after(self, exc):
        """After an unexpected exception: the device put back as the journal would (the registers
        backed up, flash too where WNV was sent), the entry cleared; returns the InternalError."""
        m = self.machine
        log.debug("%s", "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())
        what = "{}: {}".format(type(exc).__name__, exc)
        if not m.written or not m.saved:
            return InternalError("an unexpected error in vnhost ({}); nothing had been written to the device "
                                 "(the traceback is shown with -v)".format(what))
        try:
            if m.wnv_sent and self.journal is not None:
                flash_written(self.journal.state, m.info, m.command, m.backup_path)
            run_transaction(self.device, writeback.restoring(m.info, m.saved, m.command, flash=m.wnv_sent,
                                                             port=self.port))
        except VnhostError as again:
            where = self.entry.path if self.entry is not None else m.backup_path
            return InternalError("an unexpected error in vnhost ({}), and the device could not be put back ({}): "
                                 "the next vnhost command on it completes that from {} (the traceback is shown "
                                 "with -v)".format(what, again, where))
        if self.entry is not None:
            self.entry.clear()
            self.entry = None
        return InternalError("an unexpected error in vnhost ({}); the device was put back as found{} (the "
                             "traceback is shown with -v)".format(what, ", flash too" if m.wnv_sent else ""))

    def _do(self, action, attempt=1):
        d = self.device
        try:
            self._journal_before(action)
            if isinstance(action, Read):
                if action.cls in OPTIONAL:   # a register this model may lack: None, not a failure
                    return {"reply": d.read_optional(action.cls)}
                return {"reply": d.read_register(action.cls)}
            if isinstance(action, Write):
                value = d.write_register(action.value, verify=action.verify)
                d.async_messages.clear()  # what came before the write is of the old output
                self._written[type(value)] = value
                return {"reply": value}
            if isinstance(action, Persist):
                d.write_settings()
                if self.entry is not None and self.machine.phase != "rollback":
                    try:
                        self.entry.update(persisted=True)
                    except VnhostError as exc:   # the entry says WNV was asked for: recovery sees it done
                        log.warning("%s", exc)
                return {"reply": True}
            if isinstance(action, SaveBackup):
                try:
                    return {"reply": write_backup(self.backup_dir, action.data)}
                except OSError as exc:
                    return {"reply": ConfigError("cannot write the backup in {}: {}".format(self.backup_dir, exc))}
            if isinstance(action, Listen):
                return self._listen(action.seconds)
            if isinstance(action, Prompt):
                return {"answer": self.ui.prompt(action.key, action.text)}
        except (NoResponseError, PortError) as exc:
            rides_out = self.machine.rides_out and not isinstance(action, (SaveBackup, Prompt))
            seen = self._ride_out(exc) if attempt < ATTEMPTS and rides_out else None
            if seen == "rebooted":
                return _REBOOTED
            if seen == "back":
                return self._do(action, attempt + 1)
            return {"reply": exc}
        except VnhostError as exc:
            return {"reply": exc}
        raise TypeError("unknown action {!r}".format(action))

    # ---- reboots and re-plugs -----------------------------------------------------------------

    def _ride_out(self, exc):
        """After a silence or a vanished port: "rebooted" when the device is back with its registers
        reverted (a reboot, or a re-plug that cut its power), "back" when it is back as it was, None
        when it did not come back (or another device did)."""
        try:
            if isinstance(exc, PortError):
                if not self._replugged(exc):
                    return None
            elif not self._answers_again():
                return None
            return "rebooted" if self._reverted() else "back"
        except VnhostError as again:
            log.debug("the device did not come back: %s", again)
            return None

    def _answers_again(self):
        d = self.device
        deadline = d.clock.now() + REBOOT_GRACE
        while True:
            try:
                d.transact("RRG", [1], retries=0)
                return True
            except NoResponseError:
                if d.clock.now() >= deadline:
                    return False

    def _replugged(self, exc):
        d, m = self.device, self.machine
        path = self.port or d.port
        if not path or self.replug_grace <= 0 or m.info is None:
            return False
        log.warning("the port failed (%s); trying to open %s again for %.0f s", exc, path, self.replug_grace)
        deadline = d.clock.now() + self.replug_grace
        while True:
            try:
                info = d.reopen(path)
                break
            except VnhostError as again:
                if d.clock.now() >= deadline or self.signal is not None:   # Ctrl-C does not wait it out
                    log.error("%s did not come back within %.0f s: %s", path, self.replug_grace, again)
                    return False
                d.clock.sleep(0.5)
        if info.serial_number != m.info.serial_number:
            log.error("a different device (serial number %s, not %s) came back on %s: not touching it",
                      info.serial_number, m.info.serial_number, path)
            d.close()
            return False
        log.warning("%s is back (serial number %s)", path, info.serial_number)
        d.async_messages.clear()
        m.notes.append("the port vanished and came back (the same serial number {})".format(info.serial_number))
        return True

    def _reverted(self):
        """A register written in this run no longer reads back what was written."""
        for cls, value in self._written.items():
            if cls is MagCalControl and value.hsi_mode == 2:
                continue
            if not same(self.device.read_register(cls), value):
                log.warning("register %d no longer holds what was written: the device rebooted", cls.id)
                return True
        return False



    def _listen(self, seconds):
        clock = self.device.clock
        deadline = clock.now() + seconds
        gap = max(1.0, 3.0 / self.machine.stream_rate())
        messages, answer = [], None
        last = clock.now()
        while clock.now() < deadline and self.signal is None:
            message = self.device.read_async(timeout=min(0.1, max(deadline - clock.now(), 0.0)))
            if message is not None:
                if (message.header == "BIN") == (self.machine.stream == "binary"):   # one stream, not two
                    messages.append(message)
                last = clock.now()
            elif clock.now() - last > gap and self.machine.phase != "rollback":
                # the stream paused: a reboot (about 1.5 s of silence, then flash values) or a hiccup
                seen = self._ride_out(NoResponseError("the stream stopped"))
                if seen == "rebooted":
                    return _REBOOTED
                if seen is None:
                    break
                last = clock.now()
            if self.ui.enter_pressed():
                answer = "enter"
                break
        return {"messages": messages, "answer": answer}


def calibrate(device, options=None, backup_dir=None, ui=None, port=None, journal=None):
    """Run the whole procedure on an open ``Device`` and return the report (a dict). With ``journal``
    (``journal.Journal(state_dir)``) a later process recovers the device if this one dies."""
    return Runner(device, options, backup_dir, ui, port, journal=journal).run()


def apply_solution(device, C, B, backup_dir=None, persist=False, port=None, journal=None):
    """Write a solution (raw frame, Gauss) to register 23 and set HSIOutput to register 23 only.

    The registers are backed up first (the procedure's backup) and the intent journaled; on any
    failure they are written back with the procedure's rules (``apply.Apply``, a transaction like a
    calibration), and the device's error is raised. Returns (backup path, notes)."""
    info = device.info or device.identify()
    runner = Runner(device, backup_dir=backup_dir, port=port, journal=journal,
                    machine=Apply(C, B, info, persist, port))
    report = runner.run()
    failure = runner.machine.failure
    if report["status"] != "passed":
        raise failure.cause if failure.cause is not None else failure.error(failure.message)
    return report["backup"], report["notes"]


def run_transaction(device, machine, journal=None, port=None):
    """Run ``machine`` (a ``writeback.Writeback``) on ``device``; returns it, its report in ``machine.result``.
    The device's own error is raised again when it did not pass."""
    runner = Runner(device, port=port, journal=journal, machine=machine)
    machine.result = runner.run()
    failure = machine.failure
    if machine.result["status"] != "passed":
        raise failure.cause if failure.cause is not None else failure.error(failure.message)
    return machine
