"""Benchmark 10: vehicles (issues 15, 23): boats, cars calibrated from their own motion.

A seeded Monte Carlo of whole calibrations, unattended, virtual time, with the local field given:
the simulator's boat (roll +-15 deg at 7 s, pitch +-7 deg at 5 s, the waves' yaw, turns both
ways, 2 m/s) and car (+-5 deg, 3 m/s), and circling one way under way (issue 23): a boat at 3 knots
turning 3 deg/s, a boat at 2 m/s turning 12 deg/s, a car at 3 m/s turning 20 deg/s (circling on
without a straight or a stop, where only the gyro bias's plausible size tells the lean from it), and
the car and the 12 deg/s boat begun from a stop (20 s still first); the car of the
device model written apart from vnhost (``tests/independent/vn100.py``), and, where it is in the
checkout, the vehicles of the literature model (``tests/independent/literature.py``, judged by its
own truth). A refusal is a miss: every percentage counts all runs. For each run, the true heading
error over the envelope the report names (worst and RMS), whether the prediction and verification's
bound cover it, and, on the same samples, what offsets-only calibrations leave over the same
envelope: ArduPilot's and PX4's kind (the hard iron in the plane of the turns, the soft iron and
the vertical offset as they were) and full 3-D offsets with the reference (the vertical offset from
the field's known vertical part too; soft iron identity).

    python bench/vehicles.py [--quick] [--markdown]
    python bench/vehicles.py --scenario car_park [--scenario ...] [--seeds 1-5] [--jobs 2]

``--scenario``: the literature model's vehicle scenarios only (``tests/independent/scenarios.py``), one
line a run: status, prediction, bound, the true worst and RMS over the reported envelope of the
registers the device ends with (its ``final_truth``), whether the bound covers it.

The runs are spread over two processes (each is seeded: the figures do not depend on it).
"""

import math
import multiprocessing

import numpy as np

import common
from vnhost.reference import given
import montecarlo as mc

RUNS = 6                           # per vehicle of the simulator; the independent models get half; --quick: 2
REFERENCE = given(0.5, 60.0)
WORST_TARGET, RMS_TARGET = 1.0, 0.4
KNOT = 0.514444
VEHICLES = (("boat", {"motion": "boat"}), ("car", {"motion": "car"}),
            ("boat 3 kn 3 deg/s one way", {"motion": "boat", "speed_mps": 3 * KNOT, "turn_rate": 3, "turns": "right"}),
            ("boat 2 m/s 12 deg/s one way", {"motion": "boat", "speed_mps": 2.0, "turn_rate": 12, "turns": "left"}),
            ("car 3 m/s 20 deg/s one way", {"motion": "car", "speed_mps": 3.0, "turn_rate": 20, "turns": "right"}),
            # the same circles begun from a stop (parked 20 s: a still moment shows the gyro's bias itself)
            ("car 3 m/s 20 deg/s one way, parked first", {"motion": "car", "speed_mps": 3.0, "turn_rate": 20,
                                                          "turns": "right", "motion_start": 20}),
            ("boat 2 m/s 12 deg/s one way, from rest", {"motion": "boat", "speed_mps": 2.0, "turn_rate": 12,
                                                        "turns": "left", "motion_start": 20}))


class _World:
    """The independent model's iron and field, shaped as the simulator's World for envelope_truth."""

    def __init__(self, engine):
        self.soft_iron, self.hard_iron, self.field_ned = engine.S, engine.H, engine.f_ned


def offsets_only(samples, reference):
    """(planar, 3-D): the two offsets-only calibrations of raw ``samples`` (soft iron identity)."""
    from vnhost.solver.fit import planar_offsets
    from vnhost.solver.vertical import vertical
    C, B = planar_offsets(samples, np.eye(3), np.zeros(3))
    down = vertical(samples, True).down
    d = down.mean(axis=0) / np.linalg.norm(down.mean(axis=0))
    lift = float(np.mean(np.sum((samples.mag - B) * down, axis=1))) - reference.strength_g * math.sin(
        math.radians(reference.dip_deg))
    return (C, B), (C, B + lift * d / float(np.mean(down @ d)))


def one(name, options, seed, independent=False):
    """One calibration's row: on vnhost's simulator, or with ``independent`` on the independent model."""
    from vnhost.sim.envelope_truth import envelope_errors
    from vnhost.solver.envelope import Envelope
    calibrate = {"reference": REFERENCE, "timeout": 300}
    if independent == "literature":
        return _literature_row(name, options, seed)
    independent = _independent() if independent else None
    if independent is None:
        run = mc.calibrate_once(dict(options, seed=seed), calibrate_options=calibrate)
        from vnhost.sim.device import SimulatedVN100
        world = SimulatedVN100(dict(options, seed=seed)).world
    else:
        engine_options = dict(options, seed=seed)
        run = mc.calibrate_once(engine=independent(engine_options), truth=lambda C, B: {},
                                calibrate_options=calibrate)
        world = _World(independent(engine_options))
    report = run["report"]
    row = _report_row(name, seed, report)
    e = report.get("envelope")
    if report["solution"] is None or e is None:
        return row
    envelope = Envelope.from_json(e)
    def over(C, B):
        return envelope_errors(world, np.asarray(C), np.asarray(B), envelope)
    true = over(report["solution"]["C"], report["solution"]["B"])
    planar, three = offsets_only(run["collected"], REFERENCE)
    row.update(worst=true["heading_error_worst_deg"], rms=true["heading_error_rms_deg"], roll=e["roll_deg"],
               pitch=e["pitch_deg"], planar=over(*planar)["heading_error_worst_deg"],
               three=over(*three)["heading_error_worst_deg"])
    return row


def _report_row(name, seed, report):
    """What every vehicle row says of its report, whichever model the run was on."""
    return {"vehicle": name, "seed": seed, "status": report["status"], "reason": report["reason"],
            "collect": report["phase_seconds"].get("collect"), "bound": (report["verification"] or {}).get(
                "heading_error_bound_deg"), "predicted": report["predicted_heading_error_deg"]}


def _literature_row(name, options, seed):
    """One calibration of the literature model (``tests/independent/literature.py``, written apart
    from vnhost from the literature), the field given as a user would give it (its strength and dip),
    judged by the model's own truth over the envelope the report names."""
    from vnhost.reference import given
    from vnhost.solver.envelope import Envelope
    from vnhost.sim.envelope_truth import envelope_errors
    engine_class, scenarios = _literature()
    engine = engine_class(dict(scenarios[name]["options"], seed=seed))
    f = engine.dev.f_ned
    F = float(np.linalg.norm(f))
    reference = given(round(F, 3), round(math.degrees(math.asin(f[2] / F)), 1))
    run = mc.calibrate_once(engine=engine, truth=lambda C, B: {}, calibrate_options={"reference": reference,
                                                                                    "timeout": 300})
    report = run["report"]
    row = _report_row(name, seed, report)
    e = report.get("envelope")
    if report["solution"] is None or e is None:
        return row
    keys = ("roll_deg", "pitch_deg", "roll_centre_deg", "pitch_centre_deg")
    true = engine.final_truth({k: e[k] for k in keys})["over_envelope"]     # the registers it ends with
    A, c = engine.dev.raw_model(engine._t)
    world = type("World", (), {"soft_iron": np.asarray(A), "hard_iron": np.asarray(c), "field_ned": np.asarray(f)})
    planar, three = offsets_only(run["collected"], reference)
    over = lambda C, B: envelope_errors(world, np.asarray(C), np.asarray(B), Envelope.from_json(e))
    row.update(worst=true["worst_deg"], rms=true["rms_deg"], roll=e["roll_deg"], pitch=e["pitch_deg"],
               planar=over(*planar)["heading_error_worst_deg"], three=over(*three)["heading_error_worst_deg"])
    return row


def _literature():
    """(LiteratureVN100, SCENARIOS) of the literature model, or None where it is not there."""
    from independent.literature import LiteratureVN100
    from independent.scenarios import SCENARIOS
    return LiteratureVN100, SCENARIOS


LITERATURE = ("boat_3kn", "boat_12dps", "car_park", "boat_both", "car_both")   # the ship's two circles take 24 min


def rows_for(label, rows):
    """The table's rows for one vehicle; a refusal is a miss (counted in every percentage's runs)."""
    done = [r for r in rows if "worst" in r]
    failed = ["seed {} {}".format(r["seed"], r["reason"]) for r in rows if r["status"] != "passed"]
    if not done:
        return [common.Row(10, "{}: {} runs, none passed ({})".format(label, len(rows), ", ".join(failed)),
                           "-", "-", "-", "-", False)]
    worst = [r["worst"] for r in done]
    rms = [r["rms"] for r in done]
    def pct(flags):
        return 100.0 * sum(flags) / len(rows)
    within = pct(r["worst"] < WORST_TARGET and r["rms"] < RMS_TARGET for r in done)
    covers = pct(r["bound"] is not None and r["bound"] >= r["worst"] for r in done)
    predicted = pct(r["predicted"] is not None and r["predicted"] >= r["worst"] for r in done)
    planar = [r["planar"] for r in done]
    three = [r["three"] for r in done]
    return [
        common.Row(10, "{}: {} runs, {} passed{}; envelope roll {:.1f}, pitch {:.1f} deg (median)".format(
            label, len(rows), len(done), " (failed: " + ", ".join(failed) + ")" if failed else "",
            common.median([r["roll"] for r in done]), common.median([r["pitch"] for r in done])),
            "over the envelope: worst {:.2f} median, {:.2f} p95, {:.2f} max; RMS {:.2f} median, {:.2f} max deg".format(
                common.median(worst), common.percentile(worst, 95), max(worst), common.median(rms), max(rms)),
            "offsets in the plane (ArduPilot, PX4): worst {:.2f} median, {:.2f} max; 3-D offsets with the "
            "reference: {:.2f} median, {:.2f} max".format(common.median(planar), max(planar), common.median(three),
                                                           max(three)),
            "{:.1f} x".format(common.median(planar) / max(common.median(worst), 1e-9)),
            "worst < {} and RMS < {} deg in >= 95 % of runs".format(WORST_TARGET, RMS_TARGET), within >= 95),
        common.Row(10, "{}: coverage, time".format(label),
                   "bound covers {:.0f} %, prediction covers {:.0f} %; bound {:.2f} median; collection {:.0f} s "
                   "median".format(covers, predicted, common.median([r["bound"] for r in done]),
                                   common.median([r["collect"] for r in done])),
                   "the true worst over the envelope, same run", "-", "bound covers >= 95 %", covers >= 95),
    ]


def _independent():
    from independent.vn100 import IndependentVN100
    return IndependentVN100


def _one(job):
    return one(*job)


def run(quick=False):
    n = 2 if quick else RUNS
    groups = [("vnhost sim, " + name, [(name, options, seed, False) for seed in range(1, n + 1)])
              for name, options in VEHICLES]
    groups.append(("independent model, car", [("car", {"motion": "car"}, seed, True)
                                              for seed in range(1, max(1, n // 2) + 1)]))
    try:
        _literature()
        groups += [("literature model, " + name, [(name, {}, seed, "literature") for seed in range(1, max(1, n // 2) + 1)])
                   for name in LITERATURE]
    except ImportError:   # the literature model is not in this checkout
        pass
    with multiprocessing.Pool(2) as pool:
        rows = pool.map(_one, [job for _, jobs in groups for job in jobs], chunksize=1)
    out, start = [], 0
    for label, jobs in groups:
        out += rows_for(label, rows[start:start + len(jobs)])
        start += len(jobs)
    return out


def scenario_runs(argv):
    """``--scenario NAME ... [--seeds 1-5] [--jobs N]``: one line per literature run, then a summary."""
    import argparse
    p = argparse.ArgumentParser()
    p.add_argument("--scenario", action="append", required=True)
    p.add_argument("--seeds", default="1-3")
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args(argv)
    lo, _, hi = a.seeds.partition("-")
    jobs = [(name, {}, seed, "literature") for name in a.scenario for seed in range(int(lo), int(hi or lo) + 1)]
    fmt = lambda x: "-" if x is None else "{:.2f}".format(x)
    good = 0
    with multiprocessing.Pool(a.jobs) as pool:
        for r in pool.imap(_one, jobs):
            ok = (r["status"] == "passed" and r["worst"] < WORST_TARGET and r["rms"] < RMS_TARGET
                  and r["bound"] >= r["worst"])
            good += ok
            print("{:<11} seed {}  {:<20} predicted {:>5}  bound {:>5}  true worst {:>5}  RMS {:>5}  collect {:>4} s  {}".format(
                r["vehicle"], r["seed"], r["status"] if r["status"] == "passed" else r["reason"], fmt(r["predicted"]),
                fmt(r["bound"]), fmt(r.get("worst")), fmt(r.get("rms")), "%.0f" % (r["collect"] or 0),
                "ok" if ok else "MISS"), flush=True)
    print("{} of {} within target (worst < {}, RMS < {} deg) and covered".format(good, len(jobs), WORST_TARGET,
                                                                                 RMS_TARGET))


if __name__ == "__main__":
    import sys
    if "--scenario" in sys.argv:
        scenario_runs(sys.argv[1:])
    else:
        common.main(run)
