"""Collection: when the data say enough, how far along they are, and the coverage shown meanwhile.

Pure pieces the machine's collect phase is made of: the quick host fit run every few seconds, the
coverage that only grows (a person told to fill a bin must never see it empty again), the advice
to hold still when the vertical limits the result, register 47's stability, the completeness shown
as progress, the completion rule ``enough``, and ``hopeless``: the verdicts that the data show a
run cannot pass however long it collects (each with the reason it fails with and what to do), for
the machine to show at once and an unattended run to stop on. Nothing here changes anything it is
not given.
"""

import math
from collections import namedtuple

import numpy as np

from ..errors import RejectedError, VnhostError
from ..solver.align import MIN_STILL_MOMENTS, refusal
from ..solver.coverage import coverage, directions, grid_cell, octant, suggest
from ..solver.ellipsoid import sphere_seed
from ..solver.fit import PREDICTION_SIGMAS, PlanarMotion, fit, rotation_heading_sigma_deg
from ..solver.stillness import GyroCheck, check_gyro, gyro_diagnosis
from .limits import (GYRO_RECHECK_GROWTH, HELD_DEG, HELD_SECONDS, MIN_BINS_HOST, MIN_COLLECT_SECONDS,
                     MIN_HOST_SECONDS, MOVED_DEG, PLANAR_FOR_GOOD_DEG, QUICK_FIT_SAMPLES, REG47_STABLE_SECONDS,
                     REG47_TOLERANCE, TARGET_PREDICTED_DEG)
from .vehicle import MIN_VEHICLE_TURN_DEG, VEHICLE_MAX_TILT_DEG

#: host: the solver's Solution or None; predicted: degrees (inf without a fit); refusal: the error a
#: fit was refused with, or None; mags: the samples fitted (the coverage is judged on them).
QuickFit = namedtuple("QuickFit", "host predicted refusal mags")


def quick_fit(data, final=False, gyro_consistent=None, gyro_check=None):
    """The host fit on ``data`` (all of it and robust when ``final``, else an evenly spaced subset
    of at most QUICK_FIT_SAMPLES that keeps each fit quick) and its predicted heading error.
    ``gyro_consistent``: what an earlier fit's gyro check found (``gyro_verdict``); ``gyro_check``:
    the check to take instead of judging the gyro again (``carried_check``)."""
    step = 1 if final else max(1, len(data) // QUICK_FIT_SAMPLES)
    everything = len(data)
    if step > 1:
        data = data.subset(np.arange(len(data)) % step == 0)
    try:
        host = fit(data, robust=final, gyro_consistent=gyro_consistent, gyro_check=gyro_check)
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
        if host is not None:
            if self.centre is None and host.model >= 9:
                self.centre = np.array(host.B)
            return host.B if self.centre is None else self.centre
        return sphere_seed(mags)[0] if self.centre is None else self.centre

    def grow(self, mags, centre):
        """The coverage dict of ``mags`` about ``centre``, with every bin and cell ever seen counted."""
        U = directions(mags, centre)
        if len(U):
            self.bins_seen[np.unique(octant(U))] = True
            self.cells_seen[np.unique(grid_cell(U))] = True
        cov = coverage(mags, centre)
        cov.update(suggest(U, self.cells_seen.astype(int)))   # what is still missing of all that was seen
        cov["bins"] = [max(int(n), 1) if seen else 0 for n, seen in zip(cov["bins"], self.bins_seen)]
        cov.update(self.figures())
        return cov

    def figures(self):
        """The coverage as the live line shows it and the report keeps it: the bins and the grid's
        share seen, and the grid's cells seen (their indices, for the plot's map)."""
        return {"bins_filled": int(np.sum(self.bins_seen)), "grid_filled_pct": float(np.mean(self.cells_seen) * 100.0),
                "cells_seen": [int(c) for c in np.flatnonzero(self.cells_seen)]}


def gyro_verdict(host, before, data=None):
    """The gyro check's verdict to carry to the next fit: this fit's where it judged (True or False),
    else the one ``before``; with no verdict yet, the check of ``data`` on its own (a host fit may be
    refused while the inertial data already judge the gyro: AN012's first revolutions). The same
    device's gyro judged on the first part of a record stays judged where the whole record cannot
    say: AN012's revolutions held still for most of the time leave the check too few turning windows
    of its length, though the first revolutions judged it."""
    vertical = (host.alignment or {}).get("vertical") if host is not None else None
    found = vertical.get("gyro_consistent") if vertical else None
    if found is None and before is None and data is not None and data.gyro is not None and \
            data.accel is not None and data.t is not None:
        found = check_gyro(data.t, data.accel, data.gyro).consistent
    return before if found is None else found


def carried_check(judged, samples, final):
    """The ``GyroCheck`` a quick fit takes instead of judging the gyro again, or None (judge it):
    ``judged`` is (the last check that found the gyro consistent, the samples it had) or None; it is
    carried until the samples have grown by GYRO_RECHECK_GROWTH, never into the final fit."""
    if final or judged is None or samples >= GYRO_RECHECK_GROWTH * judged[1]:
        return None
    return judged[0]


def judged_check(host, samples):
    """What ``carried_check`` may carry from a fit that judged the gyro itself: (its check, ``samples``)
    where it found the gyro consistent, else None."""
    vertical = (host.alignment or {}).get("vertical") if host is not None else None
    if not vertical or vertical.get("gyro_consistent") is not True or vertical.get("gyro_scale") is None:
        return None
    return GyroCheck(vertical["gyro_scale"], vertical.get("gyro_scale_sigma"), 0, True), samples


def vertical_limits(host, predicted):
    """The prediction misses the target mostly because of the rotation's (the vertical's) part."""
    if predicted <= TARGET_PREDICTED_DEG:
        return False
    rotation_only = rotation_heading_sigma_deg(host.rotation_cov, host.basis[2])
    return PREDICTION_SIGMAS * float(np.max(rotation_only)) > 0.7 * predicted


def still_advice(host, predicted, interactive, advised):
    """(the suggestion to show instead of the coverage's, or None; whether stillness is now advised):
    at a terminal, hold still when the vertical limits the result, then say when it was enough."""
    vertical = (host.alignment or {}).get("vertical") if host is not None else None
    if interactive and host is not None and vertical and vertical_limits(host, predicted):
        scale = vertical.get("gyro_scale")
        why = ("the gyro disagrees with the accelerometer{}, so the vertical comes from still moments".format(
               "" if scale is None else " (scale {:+.2f})".format(scale)) if vertical.get("gyro_consistent") is False else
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



def held_still(t, mag, centre=None, moved_deg=MOVED_DEG):
    """The device has been held for the last HELD_SECONDS: the field's direction about ``centre``
    (the hard iron as fitted; else the raw field's own, which a hard iron only makes turn less)
    stayed within HELD_DEG of where it is, after it had been ``moved_deg`` away from there (0: held,
    whatever came before)."""
    t, mag = np.asarray(t, float), np.asarray(mag, float)
    if len(t) < 3 or t[-1] - t[0] < HELD_SECONDS:
        return False
    centre = np.zeros(3) if centre is None else np.asarray(centre, float)
    U = mag - centre
    U = U / np.maximum(np.linalg.norm(U, axis=1), 1e-12)[:, None]
    recent = t >= t[-1] - HELD_SECONDS
    where = np.mean(U[recent], axis=0)
    where = where / max(float(np.linalg.norm(where)), 1e-12)
    away = np.degrees(np.arccos(np.clip(U @ where, -1.0, 1.0)))
    return bool(np.max(away[recent]) < HELD_DEG and np.max(away) >= moved_deg)


#: What collection knows when it judges whether the run can still pass: the quick fit (``host``, its
#: ``refusal``, ``predicted``), the seconds collected, the run's ``Options`` and its ``VehicleRun``.
Collected = namedtuple("Collected", "host refusal predicted elapsed options vehicle")

#: A verdict that the run cannot pass: the ``Failure`` reason and the error it is raised as (``error``, whose class sets the exit code) it ends
#: with, and the sentence: what was measured and what to do.
Hopeless = namedtuple("Hopeless", "reason message error")


def gyro_hopeless(c):
    """A gyro that disagrees with the accelerometer leaves the vertical to still moments; hopeless when
    even at a generous rate the time limit brings fewer than the alignment with gravity needs: the k
    pauses seen so far, one more as if it were just coming (a device that pauses every 15 s may not
    have paused yet) and the Poisson sigma of k, at the rate of the seconds since the motion began.
    The rest the record began with (the device lying still until picked up: ``moving_since_seconds``) is a
    still moment had, but no sample of how often the person pauses: counted at that rate, one
    rest of half a second kept a run of deg/s rates going to 64 s of 120 (the literature model's arm
    at 25 cm, seed 2) where none paused. Whether more would meet the target is the prediction's to
    say at the time limit: how fast it falls as still moments come is not known well enough to
    refuse on."""
    vertical = (c.host.alignment or {}).get("vertical") if c.host is not None else None
    if not vertical or vertical.get("gyro_consistent") is not False or c.elapsed < MIN_COLLECT_SECONDS:
        return None
    moments = int(vertical.get("still_moments") or 0)
    since = min(float(vertical.get("moving_since_seconds") or 0.0), c.elapsed)
    rest = 1 if since > 0 and moments > 0 else 0
    pauses, moving = moments - rest, c.elapsed - since
    if moving < MIN_COLLECT_SECONDS:
        return None
    at_limit = rest + (pauses + 1 + math.sqrt(pauses)) * (c.options.timeout - since) / moving
    if moments >= MIN_STILL_MOMENTS or at_limit >= MIN_STILL_MOMENTS:
        return None
    scale, sigma = vertical["gyro_scale"], vertical.get("gyro_scale_sigma")
    if scale is None:    # judged by the inertial data alone (collection.gyro_verdict), before any fit measured it
        return None
    return Hopeless("gyro_inconsistent", (
        "the gyro disagrees with the accelerometer: the accelerometer saw the vertical turn {:+.3f}{} times as "
        "far as the gyro's rates turn it ({}), so the vertical can come from still moments only, and {} in "
        "{:.0f} s are too few (about {:.0f} by the {:.0f} s limit; the alignment with gravity needs {}): hold the device still for a second at each of many attitudes, or have the gyro's "
        "output checked (the device's own attitude relies on it); nothing was applied").format(
            scale, "" if sigma is None else " (+-{:.2g})".format(sigma), gyro_diagnosis(scale), moments,
            c.elapsed, at_limit, c.options.timeout, MIN_STILL_MOMENTS), RejectedError)


def planar_hopeless(c):
    """A vehicle's motion (tilt in the band, turning about the vertical) with no local field given is
    planar for good once it has turned more than AN012's one revolution about the vertical
    (PLANAR_FOR_GOOD_DEG): no fit of the sphere comes of it. Never with a reference (a vehicle is then
    calibrated over its envelope) nor with --allow-offsets-only (offsets in the plane are asked for)."""
    m = c.vehicle.motion
    if c.options.reference is not None or c.options.allow_offsets_only or c.host is not None or \
            not isinstance(c.refusal, PlanarMotion) or m is None or c.vehicle.excluded or \
            m["left_deg"] + m["right_deg"] < max(MIN_VEHICLE_TURN_DEG, PLANAR_FOR_GOOD_DEG) or \
            c.elapsed < MIN_COLLECT_SECONDS:
        return None
    return Hopeless("planar_motion", (
        "{}; the motion is a vehicle's (tilt within {:.0f} deg, turned {:.0f} deg about the vertical), which "
        "stays planar: give the local field (--field-strength and --dip, or --location) to calibrate a vehicle "
        "over its envelope, tilt the device through other attitudes, or --allow-offsets-only for the hard iron "
        "in the plane; nothing was applied").format(
            c.refusal, VEHICLE_MAX_TILT_DEG, m["left_deg"] + m["right_deg"]), RejectedError)


def rotation_hopeless(c):
    """The alignment with gravity found a rotation no soft iron makes (``align.refusal``'s backstop,
    the rule the solve refuses by, judged here on the quick fit), once MIN_HOST_SECONDS of data
    stand behind the fit, as for the completion rule: more of the same data does not mend a sensor
    that is wrong. Halves that disagree are left to the solve's robust fit of every sample: on the
    quick fit (every other sample, no outliers removed) they stood 12 sigma apart at 19 s on
    vnhost's simulator, and on three of the literature model's sixty runs late in collection, where
    the whole run's fit agreed with itself."""
    aligned = (c.host.alignment or {}) if c.host is not None else {}
    if c.elapsed < MIN_HOST_SECONDS or not aligned.get("implausible"):
        return None
    fault = refusal(aligned)
    return None if fault is None else Hopeless("rotation_implausible", fault, RejectedError)


#: Each rule: a function of ``Collected`` giving a ``Hopeless`` or None. A new rule of what no data
#: to come can mend goes here, and nowhere else.
HOPELESS_RULES = [gyro_hopeless, planar_hopeless, rotation_hopeless]


def hopeless(c):
    """Every verdict (``Hopeless``) that the data so far show a sphere's run cannot pass, in the order
    of HOPELESS_RULES (a vehicle's run has its own rules: ``judging.Vehicle``)."""
    return [v for v in (rule(c) for rule in HOPELESS_RULES) if v is not None]
