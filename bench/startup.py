"""Benchmark 5: how long ``vnhost --help`` takes to start, against ``python -c "import click, serial"``.

Both as fresh processes, the median of repeated runs, with bytecode cached as pip leaves it. Target: at most 1.3 times the baseline (the CLI
must not pay for numpy or the simulator before it is asked to do anything).

    python bench/startup.py [--quick]
"""

import compileall
import os
import subprocess
import sys
import time

import common

TARGET = 1.3


def _vnhost_command():
    script = os.path.join(os.path.dirname(sys.executable), "vnhost")
    return [script] if os.path.exists(script) else [sys.executable, "-m", "vnhost"]


def timed(command, runs):
    times = []
    env = dict(os.environ, PYTHONPATH=os.path.dirname(common.HERE))
    # as after pip install: bytecode cached (the warm-up runs write it), not compiled at each start
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, env=env)
        times.append(time.perf_counter() - start)
    return common.median(times)


def run(quick=False):
    runs = 5 if quick else 21
    baseline = [sys.executable, "-c", "import click, serial"]
    ours = _vnhost_command() + ["--help"]
    compileall.compile_dir(os.path.join(os.path.dirname(common.HERE), "vnhost"), quiet=1)  # as pip does
    timed(baseline, 2), timed(ours, 2)       # warm the file cache
    t_base, t_ours = timed(baseline, runs), timed(ours, runs)
    return [common.Row(5, "vnhost --help", "{:.0f} ms".format(1000 * t_ours),
                       'python -c "import click, serial" {:.0f} ms'.format(1000 * t_base), t_ours / t_base,
                       "<= {} x".format(TARGET), t_ours / t_base <= TARGET)]


if __name__ == "__main__":
    common.main(run)
