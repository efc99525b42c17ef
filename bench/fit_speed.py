"""Benchmark 7: host fit time against N, 1,000 to 1,000,000 samples, against magcc's calibrate_lm.

The same full-sphere data (0.5 G field, 1 mG noise, a fixed hard and soft iron) for both; magcc is
given the true field strength, which favours it. Printed per N: vnhost's time, magcc's, their
ratio, the accuracy of both (error of B), and vnhost's growth against linear scaling from its own
1,000-sample time. Targets: 100,000 samples in at most 0.5 x magcc's time at equal or better
accuracy; growth no worse than linear.

    python bench/fit_speed.py [--quick]
"""

import numpy as np

import common
import peers
from vnhost.solver.data import Samples
from vnhost.solver.fit import fit

R = 0.5
B_TRUE = np.array([0.1, -0.2, 0.05])
W_TRUE = np.array([[1.05, 0.03, -0.02], [0.03, 0.95, 0.01], [-0.02, 0.01, 1.0]])
TARGET_RATIO = 0.5


def sphere(n, rng, noise=0.001):
    U = rng.normal(size=(n, 3))
    U /= np.linalg.norm(U, axis=1)[:, None]
    return (R * U) @ np.linalg.inv(W_TRUE).T + B_TRUE + rng.normal(0, noise, (n, 3))


def run(quick=False):
    rng = np.random.default_rng(0)
    sizes = [1000, 10000, 100000] if quick else [1000, 10000, 100000, 1000000]
    magcc = peers.magcc()
    rows, base = [], None
    for n in sizes:
        X = sphere(n, rng)
        repeat = 1 if n >= 1000000 else (3 if quick else 5)
        ours = common.best_of(lambda: fit(Samples(X, units="G")), repeat)
        err = float(np.linalg.norm(fit(Samples(X, units="G")).B - B_TRUE))
        base = base or ours
        growth = ours / (base * n / 1000.0)
        if magcc is None:
            peer_text, ratio, met = "magcc not installed ({})".format(peers.MISSING["magcc"]), None, None
        else:
            theirs = common.best_of(lambda: magcc(X, R), repeat)
            peer_err = float(np.linalg.norm(magcc(X, R)[0] - B_TRUE))
            peer_text = "magcc {:.3f} s, B error {:.2g} G".format(theirs, peer_err)
            ratio = ours / theirs
            met = (ratio <= TARGET_RATIO and err <= peer_err * 1.0001) if n == 100000 else None
        rows.append(common.Row(7, "fit, N = {:,}".format(n), "{:.3f} s, B error {:.2g} G".format(ours, err),
                               peer_text, ratio, "<= {} x magcc".format(TARGET_RATIO) if n == 100000 else "(context)",
                               met))
        rows.append(common.Row(7, "growth, N = {:,}".format(n), "{:.3f} s".format(ours),
                               "linear from 1,000: {:.3f} s".format(base * n / 1000.0), growth,
                               "<= 1 (no worse than linear)", growth <= 1.0 if n > 1000 else None))
    return rows


if __name__ == "__main__":
    common.main(run)
