"""Alignment with gravity: the rotation that magnetometer data alone cannot see.

A soft iron that is not symmetric, or a magnetometer mounted slightly rotated against the
accelerometer, turns the compensated field without changing its norm. What does change is the
angle between the field and gravity (the dip), which should be the same in every attitude. This
finds the rotation Q that makes ``down . Q u`` constant, u the direction of C (m - B), by
Gauss-Newton on a rotation vector.

Gravity is ``-a`` only when the device is nearly still: a hand-held motion adds a few tenths of
m/s^2, a degree or two of apparent tilt. Where the gyro was recorded with timestamps, the vertical
is tracked by a complementary filter (the gyro carries it through the motion, the accelerometer
pulls it back with time constant FILTER_SECONDS), run forwards and backwards so it does not lag;
elsewhere only quasi-static samples take part (|a| within QUASI_STATIC_ACCEL of its median, g in
the data's units). Rotation about gravity is invisible when gravity stays along one body axis
(planar motion): then the rotation is reported as not observable, with the reason.
"""

import math

import numpy as np

from ..geometry import rotation_vector

QUASI_STATIC_ACCEL = 0.03        # fraction of g: |a| this close to g counts as still enough
QUASI_STATIC_RATE = 1.0          # rad/s, where the gyro was recorded
FILTER_SECONDS = 8.0             # how slowly the accelerometer corrects the gyro-carried vertical
MIN_SAMPLES = 20
MIN_CONDITIONING = 1e-2          # smallest over largest eigenvalue of the rotation's information
ITERATIONS = 20


def quasi_static(samples):
    a = np.linalg.norm(samples.accel, axis=1)
    g = float(np.median(a))
    keep = np.abs(a - g) <= QUASI_STATIC_ACCEL * g
    if samples.gyro is not None and samples.t is None:
        keep &= np.linalg.norm(samples.gyro, axis=1) <= QUASI_STATIC_RATE
    return keep


def _filtered_down(t, accel, gyro, reverse=False):
    order = range(len(t) - 1, -1, -1) if reverse else range(len(t))
    raw = -accel / np.linalg.norm(accel, axis=1)[:, None]
    out = np.empty_like(raw)
    gap = 5 * float(np.median(np.abs(np.diff(t))))
    down, previous = None, None
    for i in order:
        if down is None or abs(t[i] - t[previous]) > gap:  # start again after a gap in the data
            down = raw[i].copy()
        else:
            dt = t[i] - t[previous]
            # a vector fixed in the world turns against the body's rotation
            down = rotation_vector(-0.5 * (gyro[i] + gyro[previous]) * dt) @ down
            alpha = min(1.0, abs(dt) / FILTER_SECONDS)
            down = (1 - alpha) * down + alpha * raw[i]
            down /= np.linalg.norm(down)
        out[i] = down
        previous = i
    return out


def gravity_directions(samples):
    """The downward direction in the sensor frame for each sample, or None where it is not known."""
    if samples.gyro is not None and samples.t is not None and len(samples.t) > 2 and \
            np.all(np.diff(samples.t) > 0):
        t = samples.t
        forward = _filtered_down(t, samples.accel, samples.gyro)
        backward = _filtered_down(t, samples.accel, samples.gyro, reverse=True)
        # each pass is trusted as far as it has settled: the forward one late, the backward one early
        w_forward = 1.0 - np.exp(-(t - t[0]) / FILTER_SECONDS) + 1e-6
        w_backward = 1.0 - np.exp(-(t[-1] - t) / FILTER_SECONDS) + 1e-6
        down = forward * w_forward[:, None] + backward * w_backward[:, None]
        return down / np.linalg.norm(down, axis=1)[:, None], quasi_static(samples)
    return -samples.accel / np.linalg.norm(samples.accel, axis=1)[:, None], quasi_static(samples)


def dip_angles(C, B, X, down):
    """Angle of the compensated field below the plane normal to ``down``, degrees, per sample."""
    U = (X - B) @ np.asarray(C).T
    U /= np.linalg.norm(U, axis=1)[:, None]
    return np.degrees(np.arcsin(np.clip(np.sum(U * down, axis=1), -1.0, 1.0)))


def align(C, B, samples):
    """A dict: ``rotation`` (3x3), ``rotation_deg``, ``observable`` with ``reason``, the dip angle and
    its spread before and after, ``samples`` used, ``covariance`` of the rotation vector (rad^2)."""
    all_down, keep = gravity_directions(samples)
    X, down = samples.mag[keep], all_down[keep]
    out = {"samples": int(np.sum(keep)), "rotation": np.eye(3).tolist(), "rotation_deg": 0.0,
           "observable": False, "reason": "", "covariance": np.zeros((3, 3)).tolist()}
    if len(X) < MIN_SAMPLES:
        out["reason"] = ("only {} quasi-static samples with gravity: hold the device still for a moment "
                         "now and then while turning it".format(len(X)))
        return _dips(out, C, B, X, down, np.eye(3))
    U = (X - B) @ np.asarray(C).T
    U /= np.linalg.norm(U, axis=1)[:, None]
    Q = np.eye(3)
    for _ in range(ITERATIONS):
        V = U @ Q.T
        r = np.sum(down * V, axis=1)
        r = r - r.mean()
        J = np.cross(V, down)
        J = J - J.mean(axis=0)                # eliminating the unknown constant (sin dip)
        H = J.T @ J
        step = np.linalg.lstsq(H, -J.T @ r, rcond=None)[0]
        Q = rotation_vector(step) @ Q
        if np.linalg.norm(step) < 1e-12:
            break
    w, V_eig = np.linalg.eigh(H)
    if not w[0] > MIN_CONDITIONING * w[2]:
        axis = V_eig[:, 0]
        k = int(np.argmax(np.abs(axis)))
        out["reason"] = ("the rotation about the sensor's {} axis cannot be seen: gravity stayed along it "
                         "(planar motion); tilt the device as well".format("XYZ"[k]))
        return _dips(out, C, B, X, down, np.eye(3))
    residual = np.sum(down * (U @ Q.T), axis=1)
    residual = residual - residual.mean()
    sigma2 = float(np.var(residual)) * len(residual) / max(len(residual) - 4, 1)
    # neighbouring samples share their tilt error (the hand moves slowly): batch means over blocks
    # of a few filter time constants say how much less independent information there is
    if samples.t is not None and len(samples.t) > 1:
        period = float(np.median(np.diff(samples.t))) or 1.0
        block = max(1, int(round(2 * FILTER_SECONDS / period)))
        count = len(residual) // block
        if count >= 5:
            means = residual[:count * block].reshape(count, block).mean(axis=1)
            sigma2 = max(sigma2, block * float(np.var(means)))
    out.update({
        "rotation": Q.tolist(),
        "rotation_deg": math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(Q) - 1) / 2)))),
        "observable": True, "reason": "",
        "covariance": (sigma2 * np.linalg.inv(H)).tolist(),
    })
    return _dips(out, C, B, X, down, Q)


def _dips(out, C, B, X, down, Q):
    if not len(X):
        out.update({"dip_deg_before": None, "dip_spread_deg_before": None, "dip_deg_after": None,
                    "dip_spread_deg_after": None})
        return out
    before = dip_angles(C, B, X, down)
    after = dip_angles(Q @ C, B, X, down)
    out.update({"dip_deg_before": float(np.median(before)), "dip_spread_deg_before": float(np.std(before)),
                "dip_deg_after": float(np.median(after)), "dip_spread_deg_after": float(np.std(after))})
    return out
