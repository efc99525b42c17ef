"""Register values written as a ``transaction.Transaction``: ``vnhost register write``, ``vnhost
restore`` (``restore_backup``), the journal's recovery, record's writes and the put-back after a
bug, stepped by ``runner.Runner``.

One home for backup -> write -> roll back, as for a calibration: read what will be touched (the
state to return to, journaled by the runner before the first write), write what differs (each
verified by read-back), with ``flash`` send WNV after (the runner journals it first), and on any
failure write back what was read, flash too where WNV was sent. What to write may depend on what
was read (``plan``): a restore folds register 47 into 23 when 47 no longer holds the backed-up
solution (``backup.restore_plan``). It rides no reset out: a device that fell silent fails the
command, which leaves the device as found (or the journal to the next command).
"""

from ..registers import CalculatedMagCal
from .backup import restore_plan, same
from .contract import Persist, Read, Write
from .transaction import Got, Transaction
from .transitions import WRITEBACK


class Writeback(Transaction):
    """Write what ``plan(current)`` returns (a list of register values, and a note or None) to the
    device ``info`` identifies, ``current`` being the values of ``reads`` (register classes) read
    first; ``flash``: WNV after. ``command`` and ``intent`` are the journal's."""

    TRANSITIONS = WRITEBACK
    PROGRESS = {"backup": 10, "write": 50, "persist": 90}
    rides_out = False

    def __init__(self, info, reads, plan, command, flash=False, intent=(), verify=True, port=None):
        super().__init__(port)
        self.info, self.generation = info, info.generation
        self.reads, self.plan, self.command, self.flash = tuple(reads), plan, command, flash
        self.intent = tuple(intent) + (("WNV",) if flash else ())
        self.verify = verify
        self.plan_note = None
        self.values = []              # what was written, as read back
        self.wrote = []               # the ids of the registers written

    def start(self, now):
        self._enter("backup", now)
        return self._run([Read(cls) for cls in self.reads], self._read, now)

    def _read(self, now, got):
        self.saved = {cls: value for cls, value in zip(self.reads, got.replies) if value is not None}
        self.reg47_may_move = CalculatedMagCal in self.saved
        planned, self.plan_note = self.plan(self.saved)
        writes = [v for v in planned if type(v) not in self.saved or not same(self.saved[type(v)], v)]
        self._enter("write", now)
        if not writes:
            return self._written(now, Got([], None, None))
        self.written = True
        self.wrote = [type(v).id for v in writes]
        return self._run([Write(v, self.verify) for v in writes], self._written, now)

    def _written(self, now, got):
        self.applied = True
        self.values = list(got.replies)
        self.applied_values = tuple(got.replies)
        if not self.flash:
            return self._done(now)
        self._enter("persist", now)
        return self._run([Persist()], self._persisted, now)

    def report(self):
        from .report import not_passed
        passed = self.passed()
        state, reason, message = ("passed", None, "written") if passed else not_passed(self)
        return {"status": state, "reason": reason, "message": message, "written": list(self.wrote),
                "persisted": self.persisted, "restored": self.restored, "flash": self.flash_state(),
                "note": self.plan_note, "notes": list(self.notes)}


def restoring(info, saved, command, flash=False, port=None, intent=()):
    """A Writeback that puts ``saved`` (class -> value, a backup's or a journal's) back with the
    backup's own rules: register 47 folded into 23 where it no longer holds the backed-up solution."""
    reads = [cls for cls in saved if cls.writable] + ([CalculatedMagCal] if CalculatedMagCal in saved else [])

    def plan(current):
        return restore_plan(saved, info.generation, current.get(CalculatedMagCal))
    return Writeback(info, reads, plan, command, flash, intent, port=port)


def run(device, machine, journal=None, port=None):
    """Run ``machine`` (a Writeback) on ``device``; returns it, its report in ``machine.result``.
    The device's own error is raised again when it did not pass."""
    from .runner import Runner
    runner = Runner(device, port=port, journal=journal, machine=machine)
    machine.result = runner.run()
    failure = machine.failure
    if machine.result["status"] != "passed":
        raise failure.cause if failure.cause is not None else failure.kind(failure.message)
    return machine


def restore_backup(device, path, force=False, journal=None, port=None, flash=None):
    """Write a backup file's registers back (or their folded equivalent). Idempotent: registers that
    already hold the backed-up value are left alone. Flash is written too (WNV) where vnhost wrote
    it since the backup was taken (the journal's record of its WNVs, ``journal.flash_changed_since``),
    or with ``flash`` True; never with ``flash`` False. Returns a list of what was done."""
    from ..errors import ConfigError
    from ..registers import MagCalControl
    from .backup import read_backup
    from .journal import flash_changed_since
    saved, data = read_backup(path)
    info = device.info or device.identify()
    if data.get("serial_number") not in (None, info.serial_number) and not force:
        raise ConfigError("{} is a backup of serial number {}, this device is {} (--force to restore anyway)"
                          .format(path, data.get("serial_number"), info.serial_number))
    since = flash_changed_since(journal.state, info.serial_number, data.get("time")) if journal is not None else None
    wnv = bool(since) if flash is None else flash
    machine = run(device, restoring(info, saved, "restore", flash=wnv, port=port,
                                    intent=["write back the registers of " + path]), journal, port)
    done, note = machine.wrote, machine.plan_note
    folded = None
    if note:
        folded = ("the backup's output used the on-board solution (register 44 HSIOutput {}), and register 47, "
                  "read-only, no longer holds the backed-up one: so the device holds it folded into register 23, "
                  "with HSIOutput 1 (register 23 only), which gives the same output".format(
                      saved[MagCalControl].hsi_output))
    if wnv:
        flash_line = ("flash written too (WNV): {}; a reset now brings back the backup's values".format(
            "vnhost had written flash at {} (`vnhost {}`), after the backup was taken ({})".format(
                since.get("time"), since.get("command"), data.get("time")) if since else "as asked (--flash)"))
    elif journal is None and flash is None:
        flash_line = None   # no state directory: nothing known of vnhost's WNVs, nothing said
    else:
        flash_line = ("flash not written: {}".format(
            "as asked (--no-flash)" if flash is False else
            "vnhost has not written flash on serial number {} since the backup was taken ({}) (--flash writes it "
            "all the same)".format(info.serial_number, data.get("time"))))
    tail = [flash_line] if flash_line else []
    if not done:
        if folded:
            return ["the device's output already matches the backup's, in folded form (nothing written): "
                    + folded] + tail
        return ["the device already matches the backup (no register written)"] + tail
    return ([folded] if folded else []) + ["register {} restored".format(r) for r in done] + tail
