"""Benchmark 9: whole calibrations over device behaviour vnhost did not choose (issues 12 and 21).

A seeded Monte Carlo (``tests/montecarlo.py``): unattended ``calibrate``, virtual time, over the
simulator's variants (hand acceleration to 1 m/s^2, turning to 300 deg/s, a poor gyro, a gyro with
the wrong sign or in deg/s, sample jitter with USB lumps and a fast clock, both on-board
estimators, AN012's three revolutions, still moments), over the literature's effects on the
simulator (``montecarlo.LITERATURE``: soft iron as induced magnetisation makes it, gyro scale and
cross-axis misalignment, gyro bias random walk, accelerometer bias and scale, a hand's lever arm,
a magnetometer lag, hard-iron drift, AN012's revolutions at 30-150 deg/s), the same behaviours on
the device model written apart from vnhost's code (``tests/independent/vn100.py``) and, where it is
there, the literature model written apart from it (``tests/independent/literature.py``, over its
own seeded matrix). For each: the distribution of the true worst heading error the device's
registers leave at the end (judged by the device model), how often the prediction that ended
collection and verification's bound covered it, the largest bound, every inconsistent gyro
detected, the largest rotation composed, and the collection time against the oracle (the earliest
time a host fit of the samples so far met the target in truth). Every run counts: one that did not
pass is a miss in "within target" and in coverage.

    python bench/variants.py [--quick] [--markdown]
"""

import common
import montecarlo as mc
from vnhost.solver.align import MAX_ROTATION_DEG

RUNS = 60              # per device model; --quick: 12
TIME_TARGET = 1.3      # x the oracle


def _independent():
    from independent.vn100 import IndependentVN100
    return IndependentVN100


def _literature():
    """(LiteratureVN100, its matrix(runs, seed0)), or None where that model is not in the tree."""
    try:
        from independent.literature import LiteratureVN100, matrix
    except ImportError:
        return None
    return LiteratureVN100, matrix


def rows_for(label, rows):
    s = mc.summary(rows)
    inconsistent = [r for r in rows if r["variant"].replace("ind-", "") in mc.INCONSISTENT_GYRO]
    detected = sum(1 for r in inconsistent if r["gyro_consistent"] is False)
    failed = ["{} {}".format(r["variant"], r["reason"]) for r in rows if r["status"] != "passed"]
    done = [r for r in rows if r["status"] == "passed" and r["true_worst"] is not None]
    out = [
        common.Row(9, "{}: {} runs, {} passed{}".format(label, s["runs"], s["passed"],
                                                      " (failed: " + ", ".join(failed) + ")" if failed else ""),
                   "true worst {:.2f} median, {:.2f} p95, {:.2f} max deg".format(
                       s["true_worst_median"], s["true_worst_p95"], s["true_worst_max"]),
                   "target 0.5 deg (axes 1.0); RMS 0.2 (0.4)",
                   "{:.0f} % / {:.0f} %".format(s["within_target_pct"], s["rms_within_pct"]),
                   ">= 95 % within, RMS too", s["within_target_pct"] >= 95 and s["rms_within_pct"] >= 95),
        common.Row(9, "{}: coverage (every run)".format(label),
                   "prediction covers {:.0f} %, bound covers {:.0f} %, bound max {:.2f} deg".format(
                       s["predicted_covers_pct"], s["bound_covers_pct"], s["bound_max"]),
                   "the true error of the same run", "-", ">= 95 %, bound <= 1.5 deg",
                   s["predicted_covers_pct"] >= 95 and s["bound_covers_pct"] >= 95 and s["bound_max"] <= 1.5),
        common.Row(9, "{}: rotations and gyros".format(label),
                   "largest rotation composed {:.2f} deg; inconsistent gyros detected {} of {}".format(
                       s["rotation_composed_max_deg"], detected, len(inconsistent)),
                   "-", "-", "none beyond the backstop ({:.0f} deg); all detected".format(MAX_ROTATION_DEG),
                   s["rotation_composed_max_deg"] <= MAX_ROTATION_DEG and detected == len(inconsistent)),
        common.Row(9, "{}: time to calibrate".format(label),
                   "{:.0f} s median collection".format(common.median([r["collect_seconds"] for r in done])),
                   "oracle of the same target", "{:.2f} (median), {:.2f} (worst)".format(
                       s["time_over_oracle_median"], s["time_over_oracle_max"]),
                   "<= {} x oracle".format(TIME_TARGET), s["time_over_oracle_max"] <= TIME_TARGET),
    ]
    return out


def run(quick=False):
    n = 12 if quick else RUNS
    own = [mc.row(name, target, mc.calibrate_once(options), oracle=True)
           for name, options, target, _ in mc.matrix(n)]
    effects = [mc.row(name, target, mc.calibrate_once(options), oracle=True)
               for name, options, target, _ in mc.matrix(n, table=mc.LITERATURE)]
    model = _independent()
    other = [mc.row(name, target, mc.calibrate_independent(options, model), oracle=True)
             for name, options, target, _ in mc.matrix(n, table=mc.INDEPENDENT)]
    out = rows_for("vnhost sim", own) + rows_for("vnhost sim, the literature's effects", effects) + \
        rows_for("independent model", other)
    literature = _literature()
    if literature is not None:
        engine, matrix = literature
        rows = [mc.row(name, target, mc.calibrate_independent(options, engine), oracle=True)
                for name, options, target in matrix(n)]
        out += rows_for("literature model", rows)
    return out


if __name__ == "__main__":
    common.main(run)
