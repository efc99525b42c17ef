"""Benchmark 8: the on-board solution (register 47) against the host's, from the same calibrations.

For each ``tumble`` and ``axes`` run of ``calibration_runs``, the true worst-case heading error of
the on-board solution and of the host fit, both as solutions for the raw field, and of what vnhost
applied. Target: host <= on-board, in every run.

    python bench/onboard_vs_host.py [--quick]
"""

import common
from calibration_runs import MOTIONS, runs, true_worst


def run(quick=False):
    rows = []
    all_runs = runs(quick)
    for motion in MOTIONS:
        mine = [r for r in all_runs if r["motion"] == motion]
        pairs = [(true_worst(r["truth"], r["report"]["host_solution"]),
                  true_worst(r["truth"], r["report"]["onboard_solution"]),
                  true_worst(r["truth"], r["report"]["solution"])) for r in mine]
        pairs = [p for p in pairs if p[0] is not None and p[1] is not None]
        host, onboard, applied = zip(*pairs) if pairs else ((), (), ())
        wins = sum(1 for h, o, _ in pairs if h <= o)
        rows.append(common.Row(
            8, "{} ({} runs)".format(motion, len(pairs)),
            "host {:.2f} deg median, {:.2f} worst; applied {:.2f} worst".format(
                common.median(host), max(host), max(a for a in applied if a is not None)),
            "on-board {:.2f} deg median, {:.2f} worst".format(common.median(onboard), max(onboard)),
            "{:.2f} (median host/on-board)".format(common.median([h / o for h, o, _ in pairs])),
            "host <= on-board per run", wins == len(pairs) and bool(pairs)))
    return rows


if __name__ == "__main__":
    common.main(run)
