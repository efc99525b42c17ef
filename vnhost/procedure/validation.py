"""Validation: whether a solution is plausible, and the one pass rule for verification.

``implausible`` judges a raw-frame solution against the limits of ``limits`` (a matrix that mirrors
the field or stretches it past any soft iron, a hard iron past any vehicle's, a compensated radius
not Earth's). ``verdict`` is AN012's norm test and the dip test, the one rule that ``calibrate``'s
verification, its dry run and the health check (``vnhost.check``) all pass or fail by;
``verification`` measures data for it, and ``failed_words`` says what failed, with the figures.
"""

from collections import namedtuple

import numpy as np

from ..solver.coverage import coverage
from ..solver.metrics import compensate, verify
from .limits import (MAX_CONDITION, MAX_HARD_IRON_G, MAX_RADIUS_G, MAX_SOFT_IRON_DEVIATION, MIN_RADIUS_G,
                     MIN_VERIFY_GRID_PCT)

#: norm_ok: the norm's half-range is under its limit; dip_ok: the dip's spread is under its limit, or
#: could not be judged; passed: both.
Verdict = namedtuple("Verdict", "norm_ok dip_ok passed")


def implausible(C, B, raw=None):
    """None when a raw-frame solution (Gauss) is a plausible hard and soft iron, else the reason.

    With ``raw`` samples, the radius of the field they compensate to must be plausible too."""
    C, B = np.asarray(C, float), np.asarray(B, float)
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(B))):
        return "not finite"
    det = np.linalg.det(C)
    if not det > 0:
        return "the matrix is singular or mirrors the field"
    cond = np.linalg.cond(C)
    if cond > MAX_CONDITION:
        return "the matrix is ill conditioned ({:.1f})".format(cond)
    unit = C / np.cbrt(det)
    if np.abs(unit - np.eye(3)).max() > MAX_SOFT_IRON_DEVIATION:
        return "the soft iron is implausible (entries far from identity)"
    if np.linalg.norm(B) > MAX_HARD_IRON_G:
        return "the hard iron is implausible ({:.2f} G)".format(np.linalg.norm(B))
    if raw is not None:
        radius = float(np.median(np.linalg.norm(compensate(raw, C, B), axis=1)))
        if not MIN_RADIUS_G <= radius <= MAX_RADIUS_G:
            return "the compensated field radius {:.3f} G is implausible".format(radius)
    return None


def verdict(metrics, max_norm_variation, max_dip_spread):
    """The pass rule for ``metrics`` (``solver.metrics.verify``'s): the norm's half-range, net of the
    magnetometer's noise, under ``max_norm_variation`` percent, and the dip's spread, where it was
    judged, under ``max_dip_spread``."""
    norm_ok = metrics.get("norm_half_range_net_pct", metrics["norm_half_range_pct"]) < max_norm_variation
    dip_ok = metrics["dip_spread_deg"] is None or metrics["dip_spread_deg"] < max_dip_spread
    return Verdict(bool(norm_ok), bool(dip_ok), bool(norm_ok and dip_ok))


def verification(data, C, B, options, rotation_cov=None, gyro_consistent=None, planar=False, bound=None,
                 accelerometer=None):
    """The report's ``verification`` for ``data`` (after C, B when given): the metrics, the share
    of the sphere covered, and ``passed`` (the verdict, with MIN_VERIFY_GRID_PCT of the sphere
    unless the motion was ``planar``: as asked, or a vehicle's). ``bound(metrics)``: the heading
    bound where it is not the whole sphere's (a vehicle's envelope). ``accelerometer``: the bias and
    lever arm the collection took out of the vertical, taken out of the fresh data's too (a lever arm
    tilts the accelerometer's vertical in step with the turning, which the dip test would count)."""
    m = verify(data, C, B, options.max_norm_variation, rotation_cov=rotation_cov, gyro_consistent=gyro_consistent,
               accelerometer=accelerometer)
    if bound is not None:
        m["heading_error_bound_deg"] = bound(m)
    X = data.mag if C is None else compensate(data.mag, C, B)
    grid = coverage(X, np.zeros(3))["grid_filled_pct"]
    needed = 0.0 if planar else MIN_VERIFY_GRID_PCT
    v = verdict(m, options.max_norm_variation, options.max_dip_spread)
    return reported(m, grid, v.passed and grid >= needed)


def reported(metrics, grid_filled_pct, passed):
    """A verification as reports keep it, one shape for calibrate's and check's: ``metrics``
    (``solver.metrics.verify``'s), the share of the grid the judged samples cover, the verdict."""
    m = metrics
    return {"norm_std_pct": m["norm_std_pct"], "norm_half_range_pct": m["norm_half_range_pct"],
            "norm_half_range_net_pct": m["norm_half_range_net_pct"], "norm_noise_pct": m["norm_noise_pct"],
            "samples": m["samples"], "dip_deg": m["dip_deg"], "dip_spread_deg": m["dip_spread_deg"],
            "dip_noise_deg": m["dip_noise_deg"], "dip_samples": m["dip_samples"],
            "heading_error_bound_deg": m["heading_error_bound_deg"], "grid_filled_pct": grid_filled_pct,
            "passed": bool(passed), "vertical": m["vertical"]}


def failed_words(v, options):
    """What was measured, and what it means, for each test of ``verdict`` that ``v`` failed."""
    judged = verdict(v, options.max_norm_variation, options.max_dip_spread)
    words = []
    if not judged.norm_ok:
        words.append("the norm of the compensated field varies by {:.2f} % (half-range net of the magnetometer's "
                     "noise, {:.2f} % a sample; limit {} %) over {} fresh samples: the field is not uniform where the "
                     "device is (steel nearby) or changed during the run (a motor, a heater)".format(
                         v.get("norm_half_range_net_pct", v["norm_half_range_pct"]), v.get("norm_noise_pct") or 0.0,
                         options.max_norm_variation, v["samples"]))
    if not judged.dip_ok:
        words.append("the dip angle spreads by {:.2f} deg net of the vertical's own error ({:.2f} deg; limit {} deg) "
                     "over {} samples: the field's direction against gravity changes with attitude (a rotation the "
                     "calibration left, or a field that is not uniform)".format(
                         v["dip_spread_deg"], v["dip_noise_deg"], options.max_dip_spread, v["dip_samples"]))
    return words
