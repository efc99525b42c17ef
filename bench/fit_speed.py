"""How long the host-side fit takes against N, as ratios to the 1,000-sample time (same run).

    python bench/fit_speed.py [N ...]

Prints one line per N: seconds, the ratio to linear scaling from N = 1,000, and the target for
100,000 samples (well under a second). A benchmark, not a test: nothing here fails.
"""

import sys
import time

import numpy as np

from vnhost.solver.data import Samples
from vnhost.solver.fit import fit


def sphere(n, rng):
    U = rng.normal(size=(n, 3))
    U /= np.linalg.norm(U, axis=1)[:, None]
    W = np.array([[1.05, 0.03, -0.02], [0.03, 0.95, 0.01], [-0.02, 0.01, 1.0]])
    return Samples((0.5 * U) @ np.linalg.inv(W).T + [0.1, -0.2, 0.05] + rng.normal(0, 0.001, (n, 3)), units="G")


def timed(samples, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fit(samples)
        best = min(best, time.perf_counter() - start)
    return best


def main(sizes):
    rng = np.random.default_rng(0)
    base = timed(sphere(1000, rng))
    print("%10s %10s %18s" % ("N", "seconds", "vs linear from 1k"))
    for n in sizes:
        t = timed(sphere(n, rng), repeat=3 if n <= 100000 else 1)
        print("%10d %10.4f %18.2f%s" % (n, t, t / (base * n / 1000.0),
                                        "   target: < 0.5 s" if n == 100000 else ""))


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1000, 10000, 100000, 1000000])
