"""``vnhost apply``: a given solution written to register 23, as a ``transaction.Transaction``.

The same backup, journal and rollback as a calibration (one home for backup -> write ->
rollback): back up, write the solution (raw frame, Gauss) to register 23 and HSIOutput "register
23 only" (HSIMode as found), with ``persist`` send WNV; on any failure write the backup back.
Unlike a calibration it rides no reset out: a device that fell silent fails the command, which
leaves the output as found. Stepped by ``runner.Runner`` like the calibration machine.
"""

from ..registers import HsiMode, HsiOutput, MagCalControl
from .contract import Persist, Write
from .frames import register23
from .report import not_passed, solution_json
from .transaction import Transaction
from .transitions import APPLY

ONBOARD_NOTE = "HSIOutput was 'use on-board'; it is now register 23 only, so register 47 no longer applies"


class Apply(Transaction):
    """Write (C, B) to the device ``info`` (a DeviceInfo) identifies; ``persist``: WNV after."""

    TRANSITIONS = APPLY
    PROGRESS = {"backup": 10, "apply": 50, "persist": 90}
    command = "apply"
    rides_out = False

    def __init__(self, C, B, info, persist=False, port=None):
        super().__init__(port)
        self.info, self.generation = info, info.generation
        self.solution = (C, B)
        self.persist = persist
        self.intent = ("the solution to register 23", "HSIOutput register 23 only") + (("WNV",) if persist else ())

    def start(self, now):
        return self._back_up(now)

    def _after_backup(self, now):
        self._enter("apply", now)
        value = register23(*self.solution)
        control = self.saved[MagCalControl].replace(self.generation, output=HsiOutput.REGISTER_23)
        self.written = True
        self.reg47_may_move = control.mode(self.generation) is HsiMode.RUN   # it learns from the new 23
        self.applied_values = (value, control)
        return self._run([Write(value, True), Write(control, True)], self._applied, now)

    def _applied(self, now, got):
        self.applied = True
        if self.saved[MagCalControl].output(self.generation) is HsiOutput.ONBOARD:
            self.notes.append(ONBOARD_NOTE)
        if not self.persist:
            return self._done(now)
        self._enter("persist", now)
        return self._run([Persist()], self._persisted, now)

    def report(self):
        passed = self.passed()
        state, reason, message = ("passed", None, "applied") if passed else not_passed(self)
        return {"status": state, "reason": reason, "message": message,
                "solution": solution_json(self.solution), "applied": passed, "persisted": self.persisted,
                "restored": self.restored, "flash": self.flash_state(), "backup": self.backup_path, "notes": list(self.notes)}
