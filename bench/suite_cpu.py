"""What each test of the suite costs, in CPU and in real-time waiting, whatever else the machine runs.

As a pytest plugin it records, around every test (setup, call and teardown), the CPU of the pytest
process (every thread: an in-process simulator's pty server too) and of the child processes it
has waited for (the CLI as a subprocess, ``vnhost sim``, the install script), and the wall time;
the wall time less the CPU is the test's waiting (a real-time pty run holds an xdist worker while it
sleeps). One JSON line per test, appended as each ends, to ``PREFIX.<worker>.jsonl``. A loaded
machine inflates wall times; the CPU figures stay comparable (within some 10-20 % on a crowded
machine: caches and clocks are shared too).

    python -m pytest -q -p suite_cpu [-n 2] [tests...]     # with bench/ on PYTHONPATH; SUITE_CPU=PREFIX
    python bench/suite_cpu.py PREFIX [N] [cpu|wait|wall]   # the top N tests, and per file

A module- or session-scoped fixture is counted in the first test that uses it; a child process is
counted once it has been waited for.
"""

import glob
import json
import os
import resource
import sys
import time


def _cpu():
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


def _path():
    return "{}.{}.jsonl".format(os.environ.get("SUITE_CPU", "suite-cpu"), os.environ.get("PYTEST_XDIST_WORKER", "main"))


try:
    import pytest
except ImportError:        # the report needs no pytest
    pytest = None

if pytest is not None:
    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        own, children = _cpu()
        start = time.monotonic()
        yield
        own_after, children_after = _cpu()
        row = {"id": item.nodeid, "self": own_after - own, "child": children_after - children,
               "wall": time.monotonic() - start}
        with open(_path(), "a") as f:
            f.write(json.dumps(row) + "\n")


def load(prefix):
    rows = {}
    for name in sorted(glob.glob(prefix + ".*.jsonl")):
        with open(name) as f:
            for line in f:
                row = json.loads(line)
                row["cpu"] = row["self"] + row["child"]
                row["wait"] = max(0.0, row["wall"] - row["cpu"])
                rows[row["id"]] = row
    return list(rows.values())


def report(rows, top=25, key="cpu"):
    lines = ["{} tests: CPU {:.1f} s ({:.1f} in pytest, {:.1f} in child processes), waiting {:.1f} s, wall {:.1f} s".format(
        len(rows), sum(r["cpu"] for r in rows), sum(r["self"] for r in rows), sum(r["child"] for r in rows),
        sum(r["wait"] for r in rows), sum(r["wall"] for r in rows)), "{:>7} {:>7} {:>7}  test".format("cpu", "child", "wait")]
    for r in sorted(rows, key=lambda r: -r[key])[:top]:
        lines.append("{:7.1f} {:7.1f} {:7.1f}  {}".format(r["cpu"], r["child"], r["wait"], r["id"]))
    files = {}
    for r in rows:
        total = files.setdefault(r["id"].split("::")[0], [0.0, 0.0, 0])
        total[0] += r["cpu"]
        total[1] += r["wait"]
        total[2] += 1
    lines.append("per file: cpu, wait, tests")
    for name, (cpu, wait, n) in sorted(files.items(), key=lambda kv: -kv[1][0]):
        lines.append("{:7.1f} {:7.1f} {:5d}  {}".format(cpu, wait, n, name))
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(load(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 25,
                 sys.argv[3] if len(sys.argv) > 3 else "cpu"))
