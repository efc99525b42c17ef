"""Backup -> write -> rollback: the one home of a state-changing run, as a pure stepped machine.

Every run that changes a device's registers (``vnhost calibrate``'s ``machine.Calibration``,
``vnhost apply``'s ``apply.Apply``) is a ``Transaction``: it reads what it will touch
(``backup.BACKED_UP``), has the backup file written, writes, and on any failure, an abort or a
signal writes the backup back (``backup.restore_plan``: register 47 folded into 23 where it can
no longer be written back as it was). It answers each step with an action of ``contract`` and
does no I/O itself; ``runner.Runner`` carries the actions out. Here: the state every transaction
has, the one transition function ``_enter`` (checked against the subclass's table of
``transitions``), the sequencing of actions, the backup phase and the failure path. A subclass says
what ``start`` does after the backup, its table (``TRANSITIONS``), its phases' progress
(``PROGRESS``), ``passed`` and ``report``.

Sequencing: a phase asks for actions with ``_run(actions, step)``; once the last has been answered,
``step(now, got)`` is called, ``got`` (``Got``) holding the replies of the register operations (and
of a ``SaveBackup``) in order, the messages of a ``Listen`` and the answer of a ``Prompt``. Every
step has that one signature and a name; ``_drop_pending`` forgets what was asked (a reboot, error 12).

Words: to *restore* is to write the backed-up values back (the report's ``restored``); the
*rollback* is the phase in which a failed run restores; the journal's *recovery* (``vnhost
recover``) restores for a run that could not, from another process.
"""

from ..errors import ConfigError, Interrupted, JournalError, NoDeviceError, PortError, VnhostError
from ..registers import CalculatedMagCal
from .backup import BACKED_UP, backup_data, restore_plan
from collections import namedtuple

from .contract import Done, Failure, Persist, Read, SaveBackup, Write
from .transitions import check

#: What ``flash_state()`` says of the device's flash after a run.
FLASH_UNTOUCHED, FLASH_WRITTEN, FLASH_RESTORED, FLASH_CHANGED = "untouched", "written", "restored", "changed"


FLASH_NOTE = (": the run had sent WNV, so flash may still hold what it applied until the registers are "
              "restored")
FLASH_RESTORED_NOTE = ("the run had sent WNV (flash may have held what it applied): the old values were "
                       "written to flash again (WNV after the rollback), so a reset brings back the device as found")


#: What a step's actions brought back: ``replies`` (one per register operation or SaveBackup, in
#: order: a value, or the error it raised), ``messages`` (a Listen's), ``answer`` (a Prompt's).
Got = namedtuple("Got", "replies messages answer")


class Transaction:
    """Shared state and mechanics (see the module docstring). Call ``start(now)``, then
    ``step(now, ...)`` with each result."""

    #: phase -> the phases that may follow it (``transitions``); ``_enter`` refuses any other.
    TRANSITIONS = {}
    #: phase -> the progress (percent) it starts at; rollback and done are handled by ``_enter``.
    PROGRESS = {}
    #: the journal's name for the command, and what it intends to do (``journal.Journal.begin``)
    command = None
    intent = ()
    #: whether the runner may ride out a reboot or a re-plug (wait for the device and go on)
    rides_out = True

    def __init__(self, port=None):
        self.port = port
        self.phase = None
        self.progress = 0
        self.phase_seconds = {}
        self._phase_started = None
        self.failure = None
        self.abort_requested = None   # the reason of an abort (a signal), once asked
        self.info = None
        self.generation = None
        self.saved = {}               # register class -> the value backed up
        self.backup_path = None
        self.written = False          # anything written to the device yet
        self.estimator_reset = False  # the on-board estimator was reset (register 47 no longer as backed up)
        self.reg47_may_move = False   # an estimator left running may have moved register 47: read it first
        self.applied = False
        self.applied_values = None    # (register 23, register 44) as applied, to compare before WNV
        self.persisted = False        # WNV answered: flash holds what was applied
        self.wnv_sent = False         # WNV sent, or may have been (asked for, no reply): flash may have changed
        self.flash_restored = False   # the rollback wrote the old values to flash again (a second WNV)
        self.restored = False         # the rollback wrote everything back (flash too, where WNV was sent)
        self.notes = []
        self.events = []              # (phase, text) for a front end to show
        self._pending, self._replies, self._step = [], [], None   # what was asked, answered so far, then what
        self._messages = self._answer = None
        self._restore_left, self._restore_errors = [], []

    # ---- the one transition function ---------------------------------------------------------

    def _enter(self, phase, now):
        check(self.TRANSITIONS, self.phase, phase)
        if self.phase is not None and self._phase_started is not None:
            self.phase_seconds[self.phase] = self.phase_seconds.get(self.phase, 0.0) + now - self._phase_started
        self.phase = phase
        self._phase_started = now
        if phase == "done":
            self.progress = 100 if self.passed() else min(self.progress, 99)
        elif phase != "rollback":
            self.progress = max(self.progress, self.PROGRESS[phase])
        self.events.append((phase, "phase " + phase))

    def passed(self):
        """Whether the run succeeded: applied, with no failure and no abort."""
        return self.failure is None and self.applied and self.abort_requested is None

    def report(self):
        raise NotImplementedError

    # ---- public API --------------------------------------------------------------------------

    def abort(self, now, reason="interrupted", message="interrupted", error=None):
        """Stop at once (a signal, Ctrl-C): roll back whatever was written. Returns the next action,
        or None while a rollback is already under way (it goes on: a second signal changes nothing)."""
        if self.phase in ("rollback", "done"):
            return None
        self.abort_requested = reason
        if self.failure is None:
            self.failure = Failure(reason, message, error or Interrupted)
        return self._fail_now(now)

    def device_rebooted(self, now):
        """The runner saw the device reboot on its own. Returns the next action, or None for the
        runner to step with the silence as an error (what a transaction that rides nothing out does)."""
        return None

    def step(self, now, reply=None, messages=None, answer=None):
        if self.phase == "done":
            return Done(self.report())
        if isinstance(reply, BaseException) and not isinstance(reply, VnhostError):
            raise reply
        action = self._reply_handled(now, reply)
        if action is not None:
            return action
        if isinstance(reply, VnhostError) and self.phase != "rollback":
            return self._device_failed(now, reply)
        self._replies.append(reply)
        self._messages, self._answer = messages, answer
        return self._next(now)

    def _reply_handled(self, now, reply):
        """A subclass's own answer to a reply (an error it can work around), or None."""
        return None

    # ---- sequencing --------------------------------------------------------------------------

    def _run(self, actions, step, now):
        """Do ``actions`` in turn, then call ``step(now, got)`` with what they brought back (``Got``)."""
        self._pending = list(actions)
        self._replies, self._messages, self._answer = [], None, None
        self._step = step
        return self._next(now)

    def _next(self, now):
        if self._pending:
            action = self._pending.pop(0)
            if isinstance(action, Persist):
                self.wnv_sent = True   # from here on flash may hold what was applied, whatever the reply
            return action
        step, got = self._step, Got(self._replies, self._messages, self._answer)
        self._step = None
        try:
            return step(now, got)
        except Failure as failure:
            return self._fail(now, failure)

    def _drop_pending(self):
        """Forget what was asked and not yet answered (the device rebooted, or the phase starts again)."""
        self._pending, self._step = [], None

    def _done(self, now):
        self._enter("done", now)
        return Done(self.report())

    def _ended(self, now, got):
        """The step that ends the run once its last actions are answered."""
        return self._done(now)

    def _persisted(self, now, got):
        self.persisted = True
        return self._done(now)

    def flash_state(self):
        """What the device's flash holds after the run: ``untouched`` (no WNV sent), ``written`` (WNV
        answered after a run that passed), ``restored`` (WNV sent, then the old values written and
        WNV sent again), or ``changed`` (WNV sent, or maybe sent, and not undone: the journal's
        recovery, or ``vnhost restore``, puts it back)."""
        if not self.wnv_sent:
            return FLASH_UNTOUCHED
        if self.flash_restored:
            return FLASH_RESTORED
        return FLASH_WRITTEN if self.persisted and self.failure is None else FLASH_CHANGED

    # ---- backup ------------------------------------------------------------------------------

    def _back_up(self, now):
        self._enter("backup", now)
        return self._run([Read(cls) for cls in BACKED_UP], self._backed_up, now)

    def _backed_up(self, now, got):
        self.saved = {cls: value for cls, value in zip(BACKED_UP, got.replies) if value is not None}
        if not self._backup_file_wanted():
            return self._after_backup(now)
        return self._run([SaveBackup(backup_data(self.info, self.saved, self.port))], self._backup_saved, now)

    def _backup_saved(self, now, got):
        self.backup_path = got.replies[0]
        return self._after_backup(now)

    def _backup_file_wanted(self):
        return True

    def _after_backup(self, now):
        raise NotImplementedError

    # ---- failure and rollback ---------------------------------------------------------------

    def _device_failed(self, now, exc):
        if isinstance(exc, JournalError) and self.phase == "persist" and not self.persisted:
            self.wnv_sent = False   # the journal is written before WNV is sent: it was not sent
        error = type(exc)
        if isinstance(exc, (PortError, NoDeviceError)):
            reason, error = "device_lost", PortError   # it answered when the run began: lost mid-run
        elif isinstance(exc, ConfigError):
            reason = "backup_failed"
        else:
            reason = "protocol_error"
        return self._fail(now, Failure(reason, str(exc), error, port_closed=isinstance(exc, PortError), cause=exc))

    def _fail(self, now, failure):
        if self.failure is None:
            self.failure = failure
        return self._fail_now(now)

    def _fail_now(self, now):
        self._drop_pending()
        if not self.written or self.phase in ("rollback", "done") or self.persisted:
            return self._done(now)
        if self.failure.port_closed:
            self.notes.append("the port failed: the registers could not be restored{}; run "
                              "`vnhost restore {}` once the device is back".format(
                                  FLASH_NOTE if self.wnv_sent else "", self.backup_path))
            return self._done(now)
        self._enter("rollback", now)
        self.applied = False
        if self.reg47_may_move and not self.estimator_reset and CalculatedMagCal in self.saved:
            return self._run([Read(CalculatedMagCal)], self._read47_for_restore, now)
        return self._restore(now, None if self.estimator_reset else self.saved.get(CalculatedMagCal))

    def _read47_for_restore(self, now, got):
        reply = got.replies[0]
        return self._restore(now, None if isinstance(reply, VnhostError) else reply)   # unknown: changed

    def _restore(self, now, current47):
        """The rollback: the backup written back (``backup.restore_plan``), register by register."""
        plan, note = restore_plan(self.saved, self.generation, current47)
        if note:
            self.notes.append(note)
        self._restore_left = list(plan)
        if self.wnv_sent:   # flash may hold what was applied: the old values go to flash as well
            self._restore_left.append(Persist())
        self._restore_errors = []
        return self._restore_next(now)

    def _restore_next(self, now):
        if not self._restore_left:
            if self._restore_errors:
                self.notes.append("rollback incomplete ({}){}; run `vnhost restore {}`".format(
                    "; ".join(self._restore_errors), FLASH_NOTE if self.wnv_sent and not self.flash_restored
                    else "", self.backup_path))
            else:
                self.restored = True
                if self.flash_restored:
                    self.notes.append(FLASH_RESTORED_NOTE)
            return self._done(now)
        value = self._restore_left.pop(0)
        if isinstance(value, Persist):
            if self._restore_errors:   # a flash of half the old values is no better: left to recovery
                return self._restore_next(now)
            return self._run([value], self._old_flash_written, now)
        return self._run([Write(value, True)], self._register_restored, now)

    def _register_restored(self, now, got):
        reply = got.replies[0]
        if isinstance(reply, VnhostError):
            self._restore_errors.append(str(reply))
            if isinstance(reply, (PortError, NoDeviceError)):
                self._restore_left = []
        return self._restore_next(now)

    def _old_flash_written(self, now, got):
        reply = got.replies[0]
        if isinstance(reply, VnhostError):
            self._restore_errors.append("WNV: {}".format(reply))
        else:
            self.flash_restored = True
        return self._restore_next(now)
