"""Benchmark 4: one register read's round trip over a pseudo-terminal, against ``vnhost sim``.

The simulator runs in its own process at real time with the factory output (VNYMR at 40 Hz); the
same read (register 23) is timed with the asynchronous output on and then paused ($VNASY,0). The
stream costs the client the lines it must read past; the target is a median within 2 ms of the
paused one, with the 99th percentile printed.

    python bench/register_latency.py [--quick]
"""

import os
import subprocess
import sys
import time

import common
from vnhost.device import Device
from vnhost.registers import MagCompensation

TARGET_MS = 2.0


def _times(device, reads):
    out = []
    for _ in range(reads):
        start = time.perf_counter()
        device.read_register(MagCompensation)
        out.append(1000.0 * (time.perf_counter() - start))
        device.async_messages.clear()
    return out


def run(quick=False):
    reads = 100 if quick else 500
    env = dict(os.environ, PYTHONPATH=os.path.dirname(common.HERE))
    sim = subprocess.Popen([sys.executable, "-m", "vnhost", "sim", "--seed", "1"], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        path = sim.stdout.readline().strip()
        with Device.open(path) as device:
            device.read_register(MagCompensation)
            streaming = _times(device, reads)
            device.transact("ASY", [0])     # asynchronous output paused on this port
            time.sleep(0.2)
            device.async_messages.clear()
            paused = _times(device, reads)
            device.transact("ASY", [1])
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    med_s, med_p = common.median(streaming), common.median(paused)
    return [common.Row(4, "read reg 23 over a pty", "median {:.2f} ms, p99 {:.2f} ms (40 Hz VNYMR on)".format(
        med_s, common.percentile(streaming, 99)), "paused: median {:.2f} ms, p99 {:.2f} ms".format(
        med_p, common.percentile(paused, 99)), "{:+.2f} ms".format(med_s - med_p),
        "median within {:.0f} ms".format(TARGET_MS), abs(med_s - med_p) <= TARGET_MS)]


if __name__ == "__main__":
    common.main(run)
