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
    raw = (-accel / np.linalg.norm(accel, axis=1)[:, None]).tolist()
    rates, times = gyro.tolist(), t.tolist()
    out = [None] * len(times)
    gap = 5 * float(np.median(np.abs(np.diff(t))))
    down = previous = None
    for i in order:
        if down is None or abs(times[i] - times[previous]) > gap:  # start again after a gap in the data
            down = list(raw[i])
        else:
            dt = times[i] - times[previous]
            # a vector fixed in the world turns against the body's rotation: d(down)/dt = down x omega
            w = [0.5 * (a + b) * dt for a, b in zip(rates[i], rates[previous])]
            x, y, z = down
            down = [x + y * w[2] - z * w[1], y + z * w[0] - x * w[2], z + x * w[1] - y * w[0]]
            alpha = min(1.0, abs(dt) / FILTER_SECONDS)
            r = raw[i]
            down = [(1 - alpha) * d + alpha * q for d, q in zip(down, r)]
            n = math.sqrt(down[0] ** 2 + down[1] ** 2 + down[2] ** 2)
            down = [d / n for d in down]
        out[i] = down
        previous = i
    return np.array(out)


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
    # neighbouring samples share their tilt error (the hand moves slowly, the filter smooths): the
    # integrated autocorrelation of the residuals says how many samples make one independent one
    sigma2 *= _correlation_time(residual)
    out.update({
        "rotation": Q.tolist(),
        "rotation_deg": math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(Q) - 1) / 2)))),
        "observable": True, "reason": "",
        "covariance": (sigma2 * np.linalg.inv(H)).tolist(),
    })
    return _dips(out, C, B, X, down, Q)


def _correlation_time(r, floor=0.3):
    """1 + 2 * sum of the autocorrelations of ``r`` while they stay above ``floor``."""
    r = np.asarray(r, float) - np.mean(r)
    var = float(r @ r)
    if len(r) < 10 or var <= 0:
        return 1.0
    spectrum = np.fft.rfft(r, 2 * len(r))
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:len(r)] / var
    total = 1.0
    for rho in acf[1:len(r) // 4]:
        if rho < floor:
            break
        total += 2.0 * rho
    return total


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
