"""Full calibrations against the in-process simulator (virtual time), shared by benchmarks 2 and 8.

Each run is ``vnhost calibrate`` as a library call on a fresh simulated VN-100 (profile fw2, the
magnetometer-only on-board estimator, a seeded hard and soft iron), with the simulator's truth
kept beside the report: the raw samples collected, how long collection ran, and the true error of
every solution involved. Computed once per process.
"""

import tempfile

import numpy as np

from vnhost.device import Device
from vnhost.procedure.contract import Options
from vnhost.procedure.runner import Runner

MOTIONS = ("tumble", "axes")
_CACHE = {}


def runs(quick=False):
    seeds = (1, 2) if quick else (1, 2, 3, 4, 5, 6)
    key = (quick,)
    if key not in _CACHE:
        out = []
        with tempfile.TemporaryDirectory() as backups:
            for motion in MOTIONS:
                for seed in seeds:
                    with Device.open("vnsim://?speed=max&seed={}&motion={}".format(seed, motion)) as device:
                        runner = Runner(device, Options(persist=False), backups)
                        report = runner.run()
                        truth = device.serial.sim.truth
                    out.append({"motion": motion, "seed": seed, "report": report, "truth": truth,
                                "collected": runner.machine.collected,
                                "collect_seconds": report["phase_seconds"].get("collect")})
        _CACHE[key] = out
    return _CACHE[key]


def true_worst(truth, solution):
    """True worst-case heading error (degrees) of a {"C", "B"} raw-frame solution, or None."""
    if not solution:
        return None
    return truth.errors(np.array(solution["C"]), np.array(solution["B"]))["heading_error_worst_deg"]
