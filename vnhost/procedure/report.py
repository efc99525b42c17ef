"""The calibration report: the JSON a run ends with, built from the machine's state.

Kept apart from the machine so that what a report holds (and its keys, which ``history``, the CLI
and users' scripts read) is in one place: the status and its reason, the device, the solutions
considered and the one written, the predictions, the alignment, the verification, the coverage,
what was applied, persisted or restored, the time in each phase, and the notes.
"""

import math

import numpy as np


def solution_json(pair):
    """{"C": rows, "B": vector} of a (C, B) pair, or None."""
    if pair is None:
        return None
    C, B = pair
    return {"C": np.asarray(C).tolist(), "B": np.asarray(B).tolist()}


def status(machine):
    """(status, reason, message) of a run: passed, or failed/aborted with the first failure's reason."""
    m = machine
    if m.passed():
        return "passed", None, (
            "dry run: the host fit predicts {:.2f} deg; nothing was written".format(m.predicted)
            if m.options.dry_run else "calibrated: the norm varies by {:.2f} % (half-range){}".format(
                m.verification["norm_half_range_pct"], ", written to flash" if m.persisted else
                ", not written to flash"))
    return not_passed(m)


def not_passed(machine):
    """(status, reason, message) of a run that did not pass: failed or aborted, with its first failure's."""
    f = machine.failure
    reason, message = (f.reason, f.message) if f else ("unknown", "stopped")
    return ("aborted" if machine.abort_requested else "failed"), reason, message


def build(machine):
    """The report of ``machine`` (a ``Calibration``) as it stands."""
    m = machine
    passed = m.passed()
    state, reason, message = status(m)
    return {
        "status": state, "reason": reason, "message": message,
        "firmware": m.info.firmware if m.info else None,
        "serial_number": m.info.serial_number if m.info else None,
        "source": m.source, "source_reason": m.source_reason,
        "solution": solution_json(m.solution) if m.applied or (passed and m.options.dry_run) else None,
        "onboard_solution": solution_json(m.onboard_raw), "host_solution": solution_json(m.host_raw),
        "host_model": m.host.model if m.host is not None else None,
        "predicted_heading_error_deg": m.predicted if math.isfinite(m.predicted) else None,
        "predictions": {k: round(v, 4) for k, v in m.predictions.items()},
        "alignment": m.alignment,
        "verification": m.verification,
        "reference": m.options.reference.to_json() if m.options.reference is not None else None,
        "envelope": m.vehicle.report(),
        "coverage": m.seen.figures(),    # collection's, as its live line showed it (verification's is its own)
        "applied": bool(m.applied and passed), "persisted": m.persisted, "dry_run": m.options.dry_run,
        "restored": m.restored, "flash": m.flash_state(), "backup": m.backup_path,
        "phase_seconds": {k: round(v, 3) for k, v in m.phase_seconds.items()},
        "notes": list(dict.fromkeys(m.notes)),    # each once, in the order first said
    }
