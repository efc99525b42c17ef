"""Benchmark 6: peak memory (maximum resident set) of a full ``vnhost calibrate`` against the simulator.

Against a bare ``python -c "import numpy, serial, click"``: what vnhost adds to the libraries it
cannot do without. Both are child processes measured by the kernel (``wait4``'s ``ru_maxrss``).
Target: at most 1.5 times the baseline.

    python bench/memory.py [--quick]
"""

import os
import subprocess
import sys
import tempfile

import common

TARGET = 1.5


def peak_kib(command):
    env = dict(os.environ, PYTHONPATH=os.path.dirname(common.HERE))
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status) if hasattr(os, "waitstatus_to_exitcode") else status
    return usage.ru_maxrss, proc.returncode


def run(quick=False):
    with tempfile.TemporaryDirectory() as state:
        ours, code = peak_kib([sys.executable, "-m", "vnhost", "calibrate", "--port", "vnsim://?speed=max",
                               "--yes", "--state-dir", state])
    base, _ = peak_kib([sys.executable, "-c", "import numpy, serial, click"])
    return [common.Row(6, "calibrate, simulator", "{:.1f} MiB (exit {})".format(ours / 1024.0, code),
                       "import numpy, serial, click {:.1f} MiB".format(base / 1024.0), ours / base,
                       "<= {} x".format(TARGET), ours / base <= TARGET)]


if __name__ == "__main__":
    common.main(run)
