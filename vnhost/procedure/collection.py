"""Collection: when the data say enough, how far along they are, and the coverage shown meanwhile.

Pure pieces the machine's collect phase is made of: the quick host fit run every few seconds, the
coverage that only grows (a person told to fill a bin must never see it empty again), the advice
to hold still when the vertical limits the result, register 47's stability, the completeness shown
as progress and the completion rule ``enough``. Nothing here changes anything it is not given.
"""

import math
from collections import namedtuple

import numpy as np

from ..errors import VnhostError
from ..solver.fit import PREDICTION_SIGMAS
from .limits import (MIN_BINS_HOST, MIN_COLLECT_SECONDS, MIN_HOST_SECONDS, QUICK_FIT_SAMPLES, REG47_STABLE_SECONDS,
                     REG47_TOLERANCE, TARGET_PREDICTED_DEG)

#: host: the solver's Solution or None; predicted: degrees (inf without a fit); refusal: the error a
#: fit was refused with, or None; mags: the samples fitted (the coverage is judged on them).
QuickFit = namedtuple("QuickFit", "host predicted refusal mags")


def quick_fit(data, final=False):
    """The host fit on ``data`` (all of it and robust when ``final``, else an evenly spaced subset
    of at most QUICK_FIT_SAMPLES that keeps each fit quick) and its predicted heading error."""
    from ..solver.fit import fit
    step = 1 if final else max(1, len(data) // QUICK_FIT_SAMPLES)
    everything = len(data)
    if step > 1:
        data = data.subset(np.arange(len(data)) % step == 0)
    try:
        host = fit(data, robust=final)
    except VnhostError as exc:
        return QuickFit(None, math.inf, exc, data.mag)
    sigma = host.heading_sigma(len(data) / max(everything, 1)) if step > 1 else host.heading_sigma_deg
    return QuickFit(host, PREDICTION_SIGMAS * float(np.max(sigma)), None, data.mag)


class Coverage:
    """AN012's 8 bins and the grid's 100 cells seen so far: once seen they stay seen, until ``forget``
    (a reset ridden out, whose samples are gone). ``centre`` is the centre bins are judged about,
    fixed once a host fit with a soft iron (model 9 or more) is trusted."""

    def __init__(self):
        self.bins_seen = np.zeros(8, bool)
        self.cells_seen = np.zeros(100, bool)
        self.centre = None

    def forget(self):
        self.bins_seen[:], self.cells_seen[:], self.centre = False, False, None

    def centre_for(self, host, mags):
        """The centre to judge ``mags`` about, fixing it on the first trusted host fit."""
        from ..solver.ellipsoid import sphere_seed
        if host is not None:
            if self.centre is None and host.model >= 9:
                self.centre = np.array(host.B)
            return host.B if self.centre is None else self.centre
        return sphere_seed(mags)[0] if self.centre is None else self.centre

    def grow(self, mags, centre):
        """The coverage dict of ``mags`` about ``centre``, with every bin and cell ever seen counted."""
        from ..solver.coverage import coverage, directions, grid_cell, octant, suggest
        U = directions(mags, centre)
        if len(U):
            self.bins_seen[np.unique(octant(U))] = True
            self.cells_seen[np.unique(grid_cell(U))] = True
        cov = coverage(mags, centre)
        cov.update(suggest(U, self.cells_seen.astype(int)))   # what is still missing of all that was seen
        cov["bins"] = [max(int(n), 1) if seen else 0 for n, seen in zip(cov["bins"], self.bins_seen)]
        cov["bins_filled"] = int(np.sum(self.bins_seen))
        cov["grid_filled_pct"] = float(np.mean(self.cells_seen) * 100.0)
        return cov


def vertical_limits(host, predicted):
    """The prediction misses the target mostly because of the rotation's (the vertical's) part."""
    if predicted <= TARGET_PREDICTED_DEG:
        return False
    from ..solver.fit import rotation_heading_sigma_deg
    rotation_only = rotation_heading_sigma_deg(host.rotation_cov, host.basis[2])
    return PREDICTION_SIGMAS * float(np.max(rotation_only)) > 0.7 * predicted


def still_advice(host, predicted, interactive, advised):
    """(the suggestion to show instead of the coverage's, or None; whether stillness is now advised):
    at a terminal, hold still when the vertical limits the result, then say when it was enough."""
    vertical = (host.alignment or {}).get("vertical") if host is not None else None
    if interactive and host is not None and vertical and vertical_limits(host, predicted):
        why = ("the gyro disagrees with the accelerometer (scale {:+.2f}), so the vertical comes from still "
               "moments".format(vertical["gyro_scale"]) if vertical.get("gyro_consistent") is False else
               "the vertical limits the result")
        return why + ": hold the device still for a second at this attitude, then turn it to another", True
    if advised and vertical:
        return "enough still moments ({}): keep turning calmly".format(vertical["still_moments"]), advised
    return None, advised


def reg47_stable(history, now):
    """Register 47 has moved less than REG47_TOLERANCE since a reading at least REG47_STABLE_SECONDS
    old (however sparse the readings), and is not the reset value. ``history``: (time, flat values)."""
    older = [i for i, (t, _) in enumerate(history) if t <= now - REG47_STABLE_SECONDS]
    if not older or len(history) - older[-1] < 2:
        return False
    window = np.array([v for _, v in history[older[-1]:]])
    return bool(np.all(np.ptp(window, axis=0) < REG47_TOLERANCE)) and \
        not np.allclose(window[-1], [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0])


def completeness(coverage, predicted, elapsed):
    """How far collection is towards what it needs (bins, time, the predicted error), 0 to 1."""
    bins = min(1.0, coverage.get("bins_filled", 0) / float(MIN_BINS_HOST))
    accuracy = min(1.0, TARGET_PREDICTED_DEG / predicted) if predicted > 0 else 1.0
    seconds = min(1.0, elapsed / MIN_HOST_SECONDS)
    return (bins + accuracy + seconds) / 3.0


def enough(coverage, predicted, elapsed, wait_for_onboard, reg47_history, now):
    """The completion rule: the data say enough for a solution to be written.

    Enough once the host fit predicts a heading error within the target from the information in
    the data, the vertical's error included (so with vigorous hand motion it takes longer: as long
    as honesty needs), after MIN_HOST_SECONDS and with MIN_BINS_HOST of AN012's 8 bins; three turns
    about the axes can leave a bin empty. Every candidate is judged against the host fit, so no
    other can be predicted better before it is. ``wait_for_onboard`` (``--source onboard``) waits
    for register 47 to stop changing with all 8 bins filled (writing it earlier would write a
    moving target)."""
    bins = coverage.get("bins_filled", 0)
    if elapsed < MIN_COLLECT_SECONDS or bins < MIN_BINS_HOST:
        return False
    if wait_for_onboard:
        return bins == 8 and reg47_stable(reg47_history, now)
    return predicted <= TARGET_PREDICTED_DEG and elapsed >= MIN_HOST_SECONDS

