"""The fault matrix: each simulator fault, switched on as the procedure enters each phase.

``run_case(phase, fault)`` runs one calibration against the in-process simulator (virtual time)
with ``fault`` starting when ``phase`` begins, and classifies the outcome:

- ``survived``: passed, the true heading error under 0.5 deg, and persisted;
- ``failed cleanly``: failed or aborted with the output as it was before (for a device that went
  away: once it is back, after ``vnhost restore`` of the backup), and no WNV;
- ``lost``: anything else (which must never happen).

Used by ``tests/test_fault_matrix.py`` and by ``scripts/fault_matrix.py`` (which writes the table
in ``docs/faults.md``).
"""

import tempfile

import numpy as np

from vnhost.device import Device
from vnhost.procedure.machine import Options
from vnhost.procedure.runner import Quiet, Runner, restore_backup
from vnhost.sim.truth import effective

PHASES = ("backup", "check", "prepare", "reset", "collect", "stop", "solve", "apply", "verify", "persist")
TIMED = ("noise_at", "reset_at", "silent_at", "close_at")
RATES = {"corrupt_rate": 0.05, "drop_rate": 0.2, "err_rate": 0.2, "delay_ms": 300.0}
FAULTS = TIMED + tuple(RATES)


def output_map(engine):
    return effective(engine.regs[23], engine.regs[44], engine.regs[47], engine.generation)


def same_output(a, b, tol=2e-5):
    return bool(np.allclose(a[0], b[0], atol=tol) and np.allclose(a[1], b[1], atol=tol))


class Inject(Quiet):
    def __init__(self, engine, phase, fault):
        self.engine, self.phase, self.fault, self.done = engine, phase, fault, False

    def event(self, machine, phase, what):
        if self.done or what != "phase " + self.phase:
            return
        self.done = True
        e = self.engine
        if self.fault in RATES:
            e.options[self.fault] = RATES[self.fault]
        else:
            e._faults.append((e.last_time + 0.01, self.fault))
            e._faults.sort()


def run_case(phase, fault, seed=21, **options):
    url = "vnsim://?speed=max&seed={}".format(seed) + "".join("&{}={}".format(k, v) for k, v in options.items())
    device = Device.open(url)
    engine = device.port.sim
    before = output_map(engine)
    flash_before = {k: list(v) for k, v in engine.flash.items()}
    runner = Runner(device, Options(), tempfile.mkdtemp(), Inject(engine, phase, fault) if fault else None)
    report = runner.run()
    wnv = any(text.startswith("VNWNV") for _, text in engine.received)
    if report["status"] == "passed":
        good = engine.truth_report()["heading_error_worst_deg"] < 0.5 and report["verification"]["passed"]
        outcome = "survived" if good and report["persisted"] else "lost"
        code = 0
    else:
        if engine.closed or engine._silent:      # the device went away: plug it back in, then restore
            engine.closed = engine._silent = False
            engine.options["close_at"] = engine.options["silent_at"] = None
            if report["backup"]:
                restore_backup(device, report["backup"])
        restored = same_output(before, output_map(engine))
        flash_kept = engine.flash == flash_before
        outcome = "failed cleanly" if restored and flash_kept and not wnv else "lost"
        from vnhost.cli import exit_code
        failure = runner.machine.failure
        code = exit_code(failure.kind(failure.message)) if failure else 1
    device.close()
    return {"phase": phase, "fault": fault, "outcome": outcome, "status": report["status"],
            "reason": report["reason"], "exit_code": code, "wnv": wnv}
