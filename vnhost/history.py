"""History: every calibration and check report kept under a state directory, and the trend it shows.

Layout (one directory per sensor, by serial number)::

    STATE_DIR/reports/<serial number>/<UTC time>-calibrate.json   a calibration report
    STATE_DIR/reports/<serial number>/<UTC time>-calibrate.csv    the samples it collected (raw field)
    STATE_DIR/reports/<serial number>/<UTC time>-check.json       a health check report
    STATE_DIR/backups/                                            register backups (vnhost.procedure)

``STATE_DIR`` is ``--state-dir`` (environment ``VNHOST_STATE_DIR``), by default
``$XDG_DATA_HOME/vnhost`` (``~/.local/share/vnhost``); the system unit uses ``/var/lib/vnhost``.

The trend follows, per sensor, the hard iron (a calibration's register 23 offset; a check's residual
offset in the output), the norm's half-range and the heading error bound, and flags drift:

- a calibration that failed or was aborted, with its reason (nothing was written: the previous one holds);
- a calibration whose hard iron moved more than ``DRIFT_HARD_IRON_G`` from the previous one's;
- a check whose residual hard iron is more than ``DRIFT_HARD_IRON_G``;
- a check that found the calibration degraded;
- a heading bound more than ``DRIFT_HEADING_FACTOR`` times the one right after the last calibration
  and above ``DRIFT_HEADING_FLOOR_DEG``.
"""

import datetime
import json
import math
import os
import re

from .errors import ConfigError
from .files import atomic_json

DRIFT_HARD_IRON_G = 0.005       # 5 mG: about 1 deg of heading where the horizontal field is 0.25 G
DRIFT_HEADING_FACTOR = 2.0
DRIFT_HEADING_FLOOR_DEG = 1.0
UNKNOWN_SERIAL = "unknown"
_NAME = re.compile(r"^(\d{8}T\d{6}(?:\.\d+)?Z)-(calibrate|check)\.json$")


def _stamp(now):
    return now.strftime("%Y%m%dT%H%M%S.%fZ")


def _serial_dir(state_dir, serial):
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", str(serial if serial not in (None, "") else UNKNOWN_SERIAL))
    return os.path.join(state_dir, "reports", name)


SAMPLES_NOTE = {"calibrate": "the raw field, as collected by this calibration",
                "check": "the output as it was, compensated by the calibration in place"}


def save(state_dir, kind, report, samples=None, now=None):
    """Keep ``report`` (with ``kind`` and ``time`` added) and, if given, its samples; returns the JSON path."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    folder = _serial_dir(state_dir, report.get("serial_number"))
    base = os.path.join(folder, "{}-{}".format(_stamp(now), kind))
    record = dict(report, kind=kind, time=now.isoformat().replace("+00:00", "Z"))
    try:
        os.makedirs(folder, exist_ok=True)
        if samples is not None and len(samples):
            from .solver.data import write_samples     # (numpy: history is imported by every --help)
            write_samples(base + ".csv", samples, {"serial_number": report.get("serial_number"),
                                                  "samples": SAMPLES_NOTE[kind]})
            record["samples_file"] = os.path.basename(base + ".csv")
        atomic_json(base + ".json", record)   # synced: a power cut leaves the old history or the new
    except OSError as exc:
        raise ConfigError("cannot keep the report in {}: {}".format(folder, exc)) from None
    return base + ".json"


def load(state_dir, serial=None):
    """Every report kept, oldest first: a list of dicts, each with its ``path``."""
    root = os.path.join(state_dir, "reports")
    if not os.path.isdir(root):
        return []
    out = []
    for name in sorted(os.listdir(root)):
        folder = os.path.join(root, name)
        if not os.path.isdir(folder) or (serial is not None and name != os.path.basename(_serial_dir(root, serial))):
            continue
        for file in sorted(os.listdir(folder)):
            if not _NAME.match(file):
                continue
            path = os.path.join(folder, file)
            try:
                with open(path) as f:
                    record = json.load(f)
            except (OSError, ValueError):
                continue  # a damaged file does not hide the rest
            if isinstance(record, dict):
                record["path"] = path
                out.append(record)
    return sorted(out, key=lambda r: (str(r.get("serial_number")), r.get("time", "")))


def _length(v):
    return math.sqrt(sum(x * x for x in v)) if v is not None else None


def row(record):
    """The figures of one report that the trend follows."""
    kind = record.get("kind")
    verification = record.get("verification") or {}
    hard_iron = None
    if kind == "calibrate" and record.get("solution") and record.get("status") == "passed":
        hard_iron = record["solution"]["B"]
    elif kind == "check":
        hard_iron = record.get("residual_hard_iron")
    return {"time": record.get("time"), "kind": kind, "status": record.get("status"), "reason": record.get("reason"),
            "serial_number": record.get("serial_number"), "hard_iron": hard_iron,
            "hard_iron_mG": None if hard_iron is None else 1000.0 * _length(hard_iron),
            "norm_half_range_pct": verification.get("norm_half_range_pct"),
            "heading_error_bound_deg": verification.get("heading_error_bound_deg"),
            "path": record.get("path"), "flags": []}


def trend(records):
    """Rows for ``records`` of one sensor, oldest first, each with its drift ``flags``."""
    rows = [row(r) for r in records]
    last_cal = None
    for r in rows:
        if r["kind"] == "calibrate" and r["status"] != "passed":
            r["flags"].append("calibration {}: {}".format(r["status"] or "of unknown status",
                                                         r["reason"] or "no reason given"))
        elif r["kind"] == "calibrate":
            if last_cal is not None and r["hard_iron"] is not None and last_cal["hard_iron"] is not None:
                moved = _length([a - b for a, b in zip(r["hard_iron"], last_cal["hard_iron"])])
                if moved > DRIFT_HARD_IRON_G:
                    r["flags"].append("hard iron moved {:.1f} mG since the previous calibration".format(1000 * moved))
            last_cal = r
        elif r["kind"] == "check":
            if r["status"] == "degraded":
                r["flags"].append("degraded")
            if r["hard_iron"] is not None and _length(r["hard_iron"]) > DRIFT_HARD_IRON_G:
                r["flags"].append("residual hard iron {:.1f} mG".format(r["hard_iron_mG"]))
            bound, base = r["heading_error_bound_deg"], last_cal and last_cal["heading_error_bound_deg"]
            if bound is not None and base and bound > DRIFT_HEADING_FACTOR * base and bound > DRIFT_HEADING_FLOOR_DEG:
                r["flags"].append("heading bound {:.2f} deg, {:.1f}x the {:.2f} deg after calibration".format(
                    bound, bound / base, base))
    return rows


def by_serial(records):
    """``records`` grouped by serial number (a dict of lists, in their order)."""
    groups = {}
    for r in records:
        groups.setdefault(str(r.get("serial_number") or UNKNOWN_SERIAL), []).append(r)
    return groups
