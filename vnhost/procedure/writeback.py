"""Register values written as a ``transaction.Transaction``: ``vnhost register write``, ``vnhost
restore`` and the journal's recovery (``recovery``), record's writes and the put-back after a bug,
stepped by ``runner.Runner`` (``runner.run_transaction``).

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
from .report import not_passed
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
