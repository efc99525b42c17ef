"""Drives the pure ``Calibration`` machine with a real (or simulated) ``Device``.

The runner does what the machine asks: register operations through the device, listening to the
asynchronous output, prompts through a front end, the backup file. Signals only set a flag, which
is checked between operations, so a register write is never cut in half; the first SIGINT or
SIGTERM turns into the machine's rollback, later ones are ignored until the rollback is done. The
handler also writes a byte to a self-pipe, whose read end a front end with an ``interrupt_fd``
attribute gets, so that a prompt waiting for a line returns at once (``select`` on both).

``calibrate(device, options)`` is the blocking convenience; a host controller that has its own loop
uses ``Calibration`` directly (see its docstring) and does these few things itself.
"""

import logging
import os
import signal

from ..errors import ConfigError, VnhostError
from .backup import write_backup
from .machine import Calibration, Done, Listen, Options, Persist, Prompt, Read, SaveBackup, Write

log = logging.getLogger(__name__)


def default_backup_dir():
    from ..history import default_state_dir
    return os.path.join(default_state_dir(), "backups")


class Quiet:
    """A front end that shows nothing and answers no prompt (nobody at the keyboard)."""

    def event(self, machine, phase, what):
        pass

    def prompt(self, key, text):
        return None

    def enter_pressed(self):
        return False


class Runner:
    def __init__(self, device, options=None, backup_dir=None, ui=None, port=None):
        self.device = device
        self.machine = Calibration(options or Options(), port=port)
        self.backup_dir = backup_dir or default_backup_dir()
        self.ui = ui or Quiet()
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
        finally:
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
                from ..errors import Interrupted, interrupted_text
                replacement = m.abort(self._now(), "interrupted", interrupted_text(self.signal),
                                      kind=lambda message, s=self.signal: Interrupted(s, message))
                if replacement is not None:
                    action = replacement
                    continue
            kwargs = self._do(action)
            if isinstance(action, Prompt) and self.signal is not None and not aborted:
                continue  # the prompt was cut short: roll back rather than take its answer
            action = m.step(self._now(), **kwargs)
        self._events()
        return action.report

    def _events(self):
        events = self.machine.events
        while self._seen_events < len(events):
            phase, what = events[self._seen_events]
            self._seen_events += 1
            self.ui.event(self.machine, phase, what)

    def _do(self, action):
        d = self.device
        try:
            if isinstance(action, Read):
                return {"reply": d.read_register(action.cls)}
            if isinstance(action, Write):
                value = d.write_register(action.value, verify=action.verify)
                d.async_messages.clear()  # what came before the write is of the old output
                return {"reply": value}
            if isinstance(action, Persist):
                d.write_settings()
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
        except VnhostError as exc:
            return {"reply": exc}
        raise TypeError("unknown action {!r}".format(action))

    def _listen(self, seconds):
        clock = self.device.clock
        deadline = clock.now() + seconds
        messages, answer = [], None
        while clock.now() < deadline and self.signal is None:
            message = self.device.read_async(timeout=min(0.1, max(deadline - clock.now(), 0.0)))
            if message is not None:
                messages.append(message)
            if self.ui.enter_pressed():
                answer = "enter"
                break
        return {"samples": messages, "answer": answer}


def calibrate(device, options=None, backup_dir=None, ui=None, port=None):
    """Run the whole procedure on an open ``Device`` and return the report (a dict)."""
    return Runner(device, options, backup_dir, ui, port).run()


def restore_backup(device, path, force=False):
    """Write a backup file's registers back (or their folded equivalent). Idempotent: registers that
    already hold the backed-up value are left alone. Returns a list of what was done."""
    from ..registers import CalculatedMagCal, MagCalControl
    from .backup import read_backup, restore_plan, same
    saved, data = read_backup(path)
    info = device.info or device.identify()
    if data.get("serial_number") not in (None, info.serial_number) and not force:
        raise ConfigError("{} is a backup of serial number {}, this device is {} (--force to restore anyway)"
                          .format(path, data.get("serial_number"), info.serial_number))
    plan, note = restore_plan(saved, device.generation, device.read_register(CalculatedMagCal))
    done = []
    for value in plan:
        if not same(device.read_register(type(value)), value):
            device.write_register(value)
            done.append("register {} restored".format(type(value).id))
    folded = None
    if note:
        backed = saved[MagCalControl]
        folded = ("the backup's output used the on-board solution (register 44 HSIOutput {}), and register 47, "
                  "read-only, no longer holds the backed-up one: so the device holds it folded into register 23, "
                  "with HSIOutput {} (register 23 only), which gives the same output".format(
                      backed.hsi_output, plan[1].hsi_output))
    if not done:
        if folded:
            return ["the device's output already matches the backup's, in folded form (nothing written): " + folded]
        return ["the device already matches the backup (nothing written)"]
    return ([folded] if folded else []) + done


def apply_solution(device, C, B, backup_dir=None, persist=False, port=None):
    """Write a solution (raw frame, Gauss) to register 23 and set HSIOutput to register 23 only.

    The registers are backed up first; on any failure they are written back. Returns
    (backup path, notes)."""
    import numpy as np
    from ..registers import HsiOutput, MagCalControl, MagCompensation
    from .backup import BACKED_UP, backup_data, restore_plan
    info = device.info or device.identify()
    saved = {cls: device.read_register(cls) for cls in BACKED_UP}
    path = write_backup(backup_dir or default_backup_dir(), backup_data(info, saved, port))
    C = np.asarray(C, float)
    value = MagCompensation(tuple(tuple(float(v) for v in row) for row in C), tuple(float(v) for v in B))
    control = saved[MagCalControl].replace(device.generation, output=HsiOutput.REGISTER_23)
    try:
        device.write_register(value)
        device.write_register(control)
        if persist:
            device.write_settings()
    except BaseException:
        plan, _ = restore_plan(saved, device.generation)
        for old in plan:
            try:
                device.write_register(old)
            except VnhostError:
                log.error("could not restore register %d: run `vnhost restore %s`", type(old).id, path)
        raise
    notes = []
    if saved[MagCalControl].output(device.generation) is HsiOutput.ONBOARD:
        notes.append("HSIOutput was 'use on-board'; it is now register 23 only, so register 47 no longer applies")
    return path, notes
