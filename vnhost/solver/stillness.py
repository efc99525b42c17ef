"""Still moments and the gyro check: the two judgements the vertical is built on.

A still moment is a stretch of samples in which the device is held still (the accelerometer's
magnitude near g and its direction steady for STILL_MIN_SECONDS): there the accelerometer alone
gives the vertical, with the scatter inside the moment as its error. The gyro check regresses the
measured turn of the gravity direction over short windows on the gyro's prediction
(``down x omega dt``): the scale is 1 for a consistent gyro, -1 for a flipped sign, 1/57.3 for
deg/s reported as rad/s. ``vertical`` uses both; they are apart because each is a rule of its own
that a reader (and the tests) can take alone.
"""

import math

import numpy as np

STILL_ACCEL = 0.03              # fraction of g: |a| this close to g, ...
STILL_RATE = 0.15               # ... turning slower than this (rad/s, gyro consistent) ...
STILL_TURN_DEG = 3.0            # ... and the accelerometer's direction moving less than this in STILL_MIN_SECONDS
STILL_MIN_SECONDS = 0.6         # a still moment lasts at least this long
GYRO_SCALE_TOLERANCE = 0.1      # |scale - 1| above this: the gyro disagrees with the accelerometer
GYRO_CHECK_TURN_DEG = 12.0      # window over which the turn of the vertical is compared
MIN_CHECK_WINDOWS = 8           # fewer windows than this that turned: the check cannot judge
ACCEL_NOISE_FLOOR = 0.001       # radians of tilt: no vertical is known better than this


def unit(v):
    return v / np.linalg.norm(v, axis=-1)[..., None]


def accel_down(accel):
    """Gravity's direction in the sensor frame at each sample, from the accelerometer alone (unit rows)."""
    return unit(-np.asarray(accel, float))


def turn_rate(gyro, down):
    """The angular rate (rad/s) about the vertical ``down`` at each sample."""
    return np.sum(np.asarray(gyro, float) * down, axis=1)


def runs(mask):
    """(start, end) index pairs of the runs of True in ``mask`` (end exclusive)."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def still_mask(t, accel, gyro=None, gyro_ok=False):
    """Quasi-static samples: |a| near g, the accelerometer's direction steady (and, with a gyro that
    agrees with it, a low rate), for at least STILL_MIN_SECONDS in a row."""
    a = np.linalg.norm(accel, axis=1)
    g = float(np.median(a))
    calm = np.abs(a - g) <= STILL_ACCEL * g
    if gyro is not None and gyro_ok:
        calm &= np.linalg.norm(gyro, axis=1) <= STILL_RATE
    if t is None:
        return calm
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.025
    half = max(1, int(round(STILL_MIN_SECONDS / dt / 2)))
    d = accel_down(accel)
    far = np.ones(len(d), bool)          # the accelerometer turned across the window centred on a sample
    if 2 * half < len(d):
        angle = np.degrees(np.arccos(np.clip(np.sum(d[2 * half:] * d[:-2 * half], axis=1), -1, 1)))
        far[half:len(d) - half] = angle > STILL_TURN_DEG
    calm &= ~far
    out = np.zeros(len(d), bool)
    for start, end in runs(calm):
        if t[end - 1] - t[start] >= STILL_MIN_SECONDS:
            out[start:end] = True
    return out


def check_gyro(t, accel, gyro):
    """(scale, windows): the gain that best maps the gyro's predicted turn of the vertical onto the
    accelerometer's, over windows in which the vertical turned about GYRO_CHECK_TURN_DEG; scale
    None where fewer than MIN_CHECK_WINDOWS windows turned."""
    d = accel_down(accel)
    n = len(d)
    dt = np.diff(t)
    lag = 1
    while lag < n // 4:
        angle = np.degrees(np.arccos(np.clip(np.sum(d[lag:] * d[:-lag], axis=1), -1, 1)))
        if np.median(angle) >= GYRO_CHECK_TURN_DEG:
            break
        lag *= 2
    if lag >= n // 4:
        return None, 0
    # rotation vector over each window by the trapezoid rule, in the frame of its middle
    rot = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * dt[:, None], axis=0)])
    starts = np.arange(0, n - lag, max(1, lag // 2))
    theta = rot[starts + lag] - rot[starts]
    change = d[starts + lag] - d[starts]
    middle = unit(d[starts + lag] + d[starts])
    predicted = np.cross(middle, theta)            # d(down)/dt = down x omega
    turned = np.linalg.norm(change, axis=1) > math.radians(GYRO_CHECK_TURN_DEG) / 3
    if np.sum(turned) < MIN_CHECK_WINDOWS:
        return None, int(np.sum(turned))
    p, c = predicted[turned], change[turned]
    scale = float(np.sum(p * c) / max(np.sum(p * p), 1e-300))
    return scale, int(np.sum(turned))


def still_sigma(raw, still, t):
    """Tilt error of a still sample's accelerometer direction: its scatter within the still moment."""
    if not np.any(still):
        return np.zeros(0)
    out = np.empty(int(np.sum(still)))
    k = 0
    for start, end in (runs(still) if t is not None else [(i, i + 1) for i in np.flatnonzero(still)]):
        seg = raw[start:end]
        spread = float(np.sqrt(np.mean(np.sum((seg - unit(seg.mean(axis=0))) ** 2, axis=1)) / 2)) \
            if len(seg) > 1 else 0.0
        out[k:k + len(seg)] = max(spread, ACCEL_NOISE_FLOOR)
        k += len(seg)
    return out


def gyro_diagnosis(scale):
    if scale < 0:
        return "a flipped sign" if abs(abs(scale) - 1) <= GYRO_SCALE_TOLERANCE else "a flipped sign and wrong scale"
    if abs(scale * math.degrees(1.0) - 1.0) <= 0.15:
        return "rates in deg/s where rad/s are expected"
    return "a wrong scale or time base"
