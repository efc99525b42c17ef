"""Benchmark 6: peak memory (maximum resident set) of a full ``vnhost calibrate`` against the simulator.

Against a bare ``python -c "import numpy, serial, click"``: what vnhost adds to the libraries it
cannot do without. Both are child processes measured by the kernel (``wait4``'s ``ru_maxrss``).
Two cases: the simulator inside the calibrating process (``vnsim://``, the quick start: the process
also carries the simulator and numpy.random), and the simulator in a process of its own on a
pseudo-terminal (``vnhost sim``, real time, about a minute: the process is what a real VN-100 on a
serial port would see; skipped with --quick). Target: at most 1.5 times the baseline.

    python bench/memory.py [--quick]
"""

import compileall
import os
import subprocess
import sys
import tempfile

import common

TARGET = 1.5


# A child's peak resident set starts at its parent's size when it is forked, so the command is
# started from a fresh, bare interpreter (a few MiB) rather than from this one (numpy, results).
LAUNCHER = """import os, sys
pid = os.fork()
if pid == 0:
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    os.execvp(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
print(usage.ru_maxrss, os.WEXITSTATUS(status) if os.WIFEXITED(status) else -1)
"""


def peak_kib(command):
    """(peak resident set in KiB, exit code) of ``command``, with bytecode cached as pip leaves it
    (compiling the sources at import would count the compiler's memory too)."""
    env = dict(os.environ, PYTHONPATH=os.path.dirname(common.HERE))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    out = subprocess.run([sys.executable, "-S", "-c", LAUNCHER] + command, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, env=env, text=True, check=True).stdout.split()
    return int(out[0]), int(out[1])


def run(quick=False):
    compileall.compile_dir(os.path.join(os.path.dirname(common.HERE), "vnhost"), quiet=1)  # as pip does
    with tempfile.TemporaryDirectory() as state:
        ours, code = peak_kib([sys.executable, "-m", "vnhost", "calibrate", "--port", "vnsim://?speed=max",
                               "--yes", "--state-dir", state])
    base, _ = peak_kib([sys.executable, "-c", "import numpy, serial, click"])
    rows = [common.Row(6, "calibrate, vnsim:// in-process", "{:.1f} MiB (exit {})".format(ours / 1024.0, code),
                       "import numpy, serial, click {:.1f} MiB".format(base / 1024.0), ours / base,
                       "<= {} x".format(TARGET), ours / base <= TARGET)]
    if not quick:
        env = dict(os.environ, PYTHONPATH=os.path.dirname(common.HERE))
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        sim = subprocess.Popen([sys.executable, "-m", "vnhost", "sim", "--seed", "2"], stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True, env=env)
        try:
            path = sim.stdout.readline().strip()
            with tempfile.TemporaryDirectory() as state:
                pty, code = peak_kib([sys.executable, "-m", "vnhost", "calibrate", "--port", path, "--yes",
                                      "--state-dir", state])
        finally:
            sim.terminate()
            sim.wait(timeout=10)
        rows.append(common.Row(6, "calibrate, vnhost sim on a pty", "{:.1f} MiB (exit {})".format(pty / 1024.0, code),
                               "import numpy, serial, click {:.1f} MiB".format(base / 1024.0), pty / base,
                               "<= {} x".format(TARGET), pty / base <= TARGET))
    return rows


if __name__ == "__main__":
    common.main(run)
