"""Issue 21's seeded runs, one JSON line each: the literature model's matrix(60) and sphere scenarios,
and the simulator's LITERATURE matrix (virtual time), judged as bench/variants.py and bench/newuser.py
judge them (a refusal is a miss; gyro faults and planar must be refused).

    python bench/lit_runs.py {matrix|scenarios|sim} [--seeds 1-60] [--only NAME,...] [--jobs 1]
    python bench/lit_runs.py summary FILE.jsonl
"""

import argparse
import concurrent.futures
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

MUST_REFUSE = ("gyro_sign", "gyro_deg", "gyro_time_0.9", "gyro_time_1.1", "planar")


def _one(job):
    kind, name, options, target = job
    import montecarlo as mc
    if kind == "sim":
        run = mc.calibrate_once(options)
    else:
        from independent.literature import LiteratureVN100
        run = mc.calibrate_independent(options, LiteratureVN100)
    row = mc.row(name, target, run)
    r = run["report"]
    vert = ((r.get("alignment") or {}).get("vertical") or {})
    row.update({"seed": options.get("seed"), "kind": kind, "must_refuse": name in MUST_REFUSE,
                "exit_reason": r.get("reason"), "gyro_scale": vert.get("gyro_scale"),
                "message": (r.get("message") or "")[:300]})
    return row


def jobs(kind, seeds, only):
    import montecarlo as mc
    if kind == "matrix":
        from independent.scenarios import matrix
        for name, o, target in matrix(max(seeds)):
            if o["seed"] in seeds and (not only or name.split("-")[0] in only):
                yield kind, name, o, target
    elif kind == "scenarios":
        from independent.scenarios import SCENARIOS
        for name, s in SCENARIOS.items():
            if s["kind"] in ("sphere", "planar") and (not only or name in only):
                yield kind, name, dict(s["options"], seed=1), s["target_deg"]
    else:
        for name, o, target, seed in mc.matrix(max(seeds), table=mc.LITERATURE):
            if seed in seeds and (not only or name in only):
                yield kind, name, o, target


def summary(rows):
    n = len(rows)
    def ok(r):
        return r["status"] == "passed" and r["true_worst"] is not None
    judged = [r for r in rows if not r["must_refuse"]]
    refused_right = sum(1 for r in rows if r["must_refuse"] and r["status"] != "passed")
    within = sum(1 for r in judged if ok(r) and r["true_worst"] < r["target"])
    covers = sum(1 for r in judged if ok(r) and r["bound"] is not None and r["bound"] >= r["true_worst"])
    bounds = [r["bound"] for r in judged if ok(r) and r["bound"] is not None]
    alarms = sum(1 for r in judged if r["gyro_consistent"] is False)
    return ("{} runs ({} judged): {} passed, within target {:.0f} %, bound covers {:.0f} %, bound max {:.2f}, "
            "false gyro alarms {}, faults refused {}/{}".format(
                n, len(judged), sum(1 for r in judged if r["status"] == "passed"),
                100.0 * within / max(len(judged), 1), 100.0 * covers / max(len(judged), 1),
                max(bounds) if bounds else math.nan, alarms, refused_right, n - len(judged)))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("kind", choices=("matrix", "scenarios", "sim", "summary"))
    p.add_argument("file", nargs="?")
    p.add_argument("--seeds", default="1-60")
    p.add_argument("--only", default="")
    p.add_argument("--jobs", type=int, default=1)
    a = p.parse_args()
    if a.kind == "summary":
        rows = [json.loads(line) for line in open(a.file)]
        print(summary(rows))
        return
    lo, _, hi = a.seeds.partition("-")
    seeds = set(range(int(lo), int(hi or lo) + 1)) if "," not in a.seeds else {int(s) for s in a.seeds.split(",")}
    only = [s for s in a.only.split(",") if s]
    work = list(jobs(a.kind, seeds, only))
    rows = []
    with concurrent.futures.ProcessPoolExecutor(a.jobs) as pool:
        for row in pool.map(_one, work):
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(summary(rows), file=sys.stderr)


if __name__ == "__main__":
    main()
