"""Benchmark 2: simulated seconds of ``tumble`` and ``axes`` motion until the completion rule stops.

Against the oracle: the earliest time at which a host fit of the samples collected so far would
bring the true worst-case heading error (from the simulator's truth) under the target of the
completion rule (0.5 deg); and a fixed budget like PX4's (6 sides x 7 s = 42 s). The true heading
error of what was applied is printed beside it. Target: at most 1.3 x the oracle.

    python bench/time_to_calibrate.py [--quick]
"""

import numpy as np

import common
from calibration_runs import MOTIONS, runs, true_worst
from vnhost.errors import VnhostError
from vnhost.procedure.limits import TARGET_PREDICTED_DEG
from vnhost.solver.fit import fit

PX4_BUDGET_S = 6 * 7.0
TARGET = 1.3
STEP_S = 0.5


def oracle_seconds(run):
    data, truth = run["collected"], run["truth"]
    t = data.t if data.t is not None else np.arange(len(data)) / 40.0
    for end in np.arange(2.0, float(t[-1]) + STEP_S, STEP_S):
        try:
            solution = fit(data.subset(t <= end))
        except VnhostError:
            continue
        if truth.errors(solution.C, solution.B)["heading_error_worst_deg"] < TARGET_PREDICTED_DEG:
            return float(end)
    return None


def run(quick=False):
    rows = []
    all_runs = runs(quick)
    for motion in MOTIONS:
        mine = [r for r in all_runs if r["motion"] == motion]
        ratios, stops, oracles, errors, failed = [], [], [], [], 0
        for r in mine:
            if r["report"]["status"] != "passed":
                failed += 1
                continue
            oracle = oracle_seconds(r)
            stops.append(r["collect_seconds"])
            errors.append(true_worst(r["truth"], r["report"]["solution"]))
            if oracle:
                oracles.append(oracle)
                ratios.append(r["collect_seconds"] / oracle)
        worst = max(ratios) if ratios else None
        rows.append(common.Row(
            2, "{} ({} runs{})".format(motion, len(mine), ", {} failed".format(failed) if failed else ""),
            "stop at {:.1f} s (median), true error {:.2f} deg (worst)".format(common.median(stops), max(errors)),
            "oracle {:.1f} s (median); PX4 budget {:.0f} s = {:.1f} x oracle".format(
                common.median(oracles), PX4_BUDGET_S, PX4_BUDGET_S / common.median(oracles)),
            "{:.2f} (median), {:.2f} (worst)".format(common.median(ratios), worst),
            "<= {} x oracle".format(TARGET), worst is not None and worst <= TARGET and not failed))
    return rows


if __name__ == "__main__":
    common.main(run)
