"""What every benchmark shares: the row it reports, a best-of timer, the printed table.

A benchmark module has ``run(quick=False) -> [Row]`` and ends with ``common.main(run)``, so that it
runs alone (``python bench/protocol_throughput.py``) and from ``bench/run.py`` (all of them, one
table). A row holds the figure, the baseline or peer it is measured against in the same run, their
ratio, the target and whether it is met (None where there is nothing to meet). Benchmarks print;
they never fail.
"""

import argparse
import os
import platform
import sys
import time
from collections import namedtuple

HERE = os.path.dirname(os.path.abspath(__file__))
# vnhost from the clone without installing; the harnesses beside the tests (montecarlo, recording)
sys.path[:0] = [os.path.dirname(HERE), os.path.join(os.path.dirname(HERE), "tests")]

Row = namedtuple("Row", "bench case figure baseline ratio target met")
COLUMNS = ("#", "case", "figure", "baseline or peer (same run)", "ratio", "target", "met")


def best_of(fn, repeat=5):
    """The shortest of ``repeat`` wall-clock timings of ``fn()``, seconds."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def median(values):
    values = sorted(values)
    n = len(values)
    return values[n // 2] if n % 2 else 0.5 * (values[n // 2 - 1] + values[n // 2])


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100.0 * (len(values) - 1))))]


def verdict(met):
    return "-" if met is None else ("yes" if met else "NO")


def cells(row):
    ratio = row.ratio if isinstance(row.ratio, str) else ("-" if row.ratio is None else "{:.2f}".format(row.ratio))
    return (str(row.bench), row.case, row.figure, row.baseline, ratio, row.target, verdict(row.met))


def table(rows):
    data = [COLUMNS] + [cells(r) for r in rows]
    widths = [max(len(d[i]) for d in data) for i in range(len(COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(d, widths)).rstrip() for d in data]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown(rows):
    out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in cells(r)) + " |" for r in rows]
    return "\n".join(out)


def machine():
    """One line about where the figures came from."""
    import numpy
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        cpu = ""
    return "{} ({} cores{}), Python {}, numpy {}".format(
        platform.machine(), os.cpu_count(), ", " + cpu if cpu else "", platform.python_version(), numpy.__version__)


def parser(description):
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="fewer repetitions: a rough figure, fast")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    return p


def main(run, description=None):
    args = parser(description or (run.__module__ and sys.modules[run.__module__].__doc__)).parse_args()
    rows = run(quick=args.quick)
    print(markdown(rows) if args.markdown else table(rows))
