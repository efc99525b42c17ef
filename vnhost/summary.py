"""The text a person reads after a calibration or a check: what happened to the device, then the numbers.

The JSON report is the record; this is its reading. It says in words what the device holds now
(unchanged, calibrated, restored, restored in folded form and why), never prints a bare "passed"
beside a verification that failed, and turns each note into what it means for the person: act, or
nothing to do.
"""

from .procedure.backup import FOLD_NOTE

STILL_MOVING_NOTE = "the device was still moving when the settings were written to flash"


def describe_verification(v):
    """One line of the verification metrics, as calibrate and check print them."""
    return "norm {:.2f} % (1 sigma), {:.2f} % (half-range); dip {} spread {}; heading bound {:.2f} deg".format(
        v["norm_std_pct"], v["norm_half_range_pct"], "-" if v["dip_deg"] is None else "%.2f deg" % v["dip_deg"],
        "-" if v["dip_spread_deg"] is None else "%.2f deg" % v["dip_spread_deg"], v["heading_error_bound_deg"])


def device_outcome(r):
    """What the device holds now, in one sentence."""
    rollback_failed = [n for n in r["notes"] if n.startswith(("rollback incomplete", "the port failed"))]
    if rollback_failed:
        return "NOT restored: " + "; ".join(rollback_failed)
    if r["restored"]:
        text = "restored from the backup {}".format(r["backup"])
        if FOLD_NOTE in r["notes"]:
            text += (" in folded form: the on-board solution it used (register 47) is read-only and the reset "
                     "cleared it, so it was folded into register 23 and HSIOutput set to register 23 only; "
                     "the output is the same as before (vnhost info shows the folded values)")
        else:
            text += ": the output is as it was"
        return text
    if r["status"] == "passed" and r["dry_run"]:
        return "unchanged (a dry run writes nothing)"
    if r["status"] == "passed" and r["applied"]:
        return "calibrated: the solution is in register 23, HSIOutput register 23 only; " + (
            "written to flash, so it survives a reset" if r["persisted"] else
            "NOT written to flash: it lasts until the next reset or power cycle")
    return "unchanged: nothing had been written to it"


def _note(n, r):
    """A note, with what it means for the person."""
    if n == FOLD_NOTE:
        return None  # said in the device line
    if n == STILL_MOVING_NOTE:
        return (n + ": the calibration is saved all the same; WNV while moving may disturb the attitude filter "
                "for a moment, so if the attitude output looks off, power-cycle the sensor (nothing to redo)")
    for prefix, passed, failed in _CONSEQUENCES:
        if n.startswith(prefix):
            said = passed if r["status"] == "passed" else failed
            return n + (" (" + said + ")" if said else "")
    return n


# What a note asks of the person (when the run passed, when it did not); None: the note says it.
_CONSEQUENCES = (
    ("collection ended early by the operator", "nothing to do", "nothing to do: the failure says why"),
    ("collection ended at the time limit", "nothing to do",
     "turn the device through more orientations, or give a longer --timeout"),
    ("dry run: the output carried the on-board solution", "nothing to do: how the dry run saw the raw field",
     None),
    ("not written to flash, as asked", "to keep it, run calibrate again and press Enter at the last prompt",
     None),
)


def _headline(r):
    v = r.get("verification")
    if r["status"] == "passed" and v is not None and not v.get("passed", True):
        # the report's status is another module's business; the text does not call this a pass
        return "status: dry run finished, but the verification it predicts FAILS" if r["dry_run"] else \
            "status: verification FAILED"
    return "status: {}{}".format(r["status"], " ({})".format(r["reason"]) if r["reason"] else "")


def describe_report(r):
    """A calibration report for a person."""
    lines = [_headline(r), r["message"], "device: " + device_outcome(r)]
    if r["source"]:
        lines.append("source: {} ({})".format(r["source"], r["source_reason"]))
    if r.get("envelope"):
        lines.append(describe_envelope(r["envelope"]))
    v = r["verification"]
    if v:
        label = "predicted verification" if v.get("predicted") or r["dry_run"] else "verification"
        lines.append("{}: {}{}".format(label, describe_verification(v), "" if v.get("passed", True) else ": FAILED"))
    if r["solution"]:
        lines.append("register 23: C = {} B = {}".format(
            [[round(x, 6) for x in row] for row in r["solution"]["C"]], [round(x, 6) for x in r["solution"]["B"]]))
    lines.append("applied: {}, persisted: {}, restored: {}, backup: {}".format(
        r["applied"], r["persisted"], r["restored"], r["backup"]))
    lines += ["note: " + n for n in (_note(n, r) for n in r["notes"]) if n]
    return "\n".join(lines)


def describe_envelope(e):
    """A vehicle's envelope, one line: over which attitudes the result holds."""
    return "envelope: roll {:.1f} +- {:.1f} deg, pitch {:.1f} +- {:.1f} deg, every heading; {}".format(
        e["roll_centre_deg"], e["roll_deg"], e["pitch_centre_deg"], e["pitch_deg"], e["note"])


def residual_text(gauss):
    """A residual hard iron in the one unit ``vnhost history`` uses too (mG)."""
    import math
    parts = ["%+.1f" % (1000.0 * x) if round(1000.0 * x, 1) != 0 else "0.0" for x in gauss]
    return "{:.1f} mG [{}] mG".format(1000.0 * math.sqrt(sum(x * x for x in gauss)), "  ".join(parts))


def describe_check(report):
    """A check report for a person."""
    lines = ["status: {}".format(report["status"]), report["message"]]
    v = report["verification"]
    if v:
        lines.append(describe_verification(v))
    if report.get("residual_hard_iron") is not None:
        lines.append("residual hard iron: " + residual_text(report["residual_hard_iron"]))
    if report.get("envelope"):
        lines.append(describe_envelope(report["envelope"]))
    lines.append("samples: {} over {:.0f} s ({}); the field turned {:.0f} deg".format(
        report["samples"], report["seconds"], report["source"], report["sweep_deg"]))
    lines.append("device: unchanged (a check writes nothing)")
    return "\n".join(lines)
