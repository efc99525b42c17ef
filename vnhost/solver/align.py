"""Alignment with gravity: the rotation that magnetometer data alone cannot see.

A soft iron that is not symmetric, or a magnetometer mounted slightly rotated against the
accelerometer, turns the compensated field without changing its norm. What does change is the
angle between the field and gravity (the dip), which should be the same in every attitude. This
finds the rotation Q that makes ``down . Q u`` constant, u the direction of C (m - B), by
Gauss-Newton on a rotation vector.

The vertical comes from ``vertical.vertical`` (gyro and accelerometer fused, or still moments where
the gyro disagrees with the accelerometer), with a tilt error per sample and its correlation time.
The rotation's covariance propagates those errors as they are: correlated over seconds, so a
minute of hand-held motion holds a few dozen independent looks at the vertical, not thousands.
A rotation is composed only when it stands out of its own uncertainty (SIGNIFICANCE sigmas) and is
plausible (MAX_ROTATION_DEG: a magnetometer mounted a little rotated against the accelerometer, and
the rotation part of a plausible soft iron); a larger one is a fault of the data or the sensor.
Rotation about gravity is invisible when gravity stays along one body axis (planar motion): then
the rotation is reported as not observable, with the reason.
"""

import math

import numpy as np

from ..geometry import rotation_vector, rotation_vector_of
from .vertical import vertical as find_vertical

MIN_SAMPLES = 20
MIN_STILL_MOMENTS = 6            # still moments needed where they alone give the vertical
MIN_CONDITIONING = 1e-2          # smallest over largest eigenvalue of the rotation's information
ITERATIONS = 20
SIGNIFICANCE = 3.0               # a rotation is composed once it is this many sigmas from none
MAX_ROTATION_DEG = 5.0           # misalignment plus the rotation in a plausible soft iron, at most
MAG_DIRECTION_NOISE = 0.002      # radians: the field's direction per sample, at 1 mG in 0.5 G


def dip_angles(C, B, X, down):
    """Angle of the compensated field below the plane normal to ``down``, degrees, per sample."""
    U = (X - B) @ np.asarray(C).T
    U /= np.linalg.norm(U, axis=1)[:, None]
    return np.degrees(np.arcsin(np.clip(np.sum(U * down, axis=1), -1.0, 1.0)))


def align(C, B, samples, vert=None):
    """A dict: ``rotation`` (3x3), ``rotation_deg``, ``observable`` with ``reason``, ``significance``
    (how many sigmas from no rotation), ``compose`` (significant and plausible), ``implausible``,
    ``sigma_deg`` (largest 1-sigma of the rotation), the dip angle and its spread before and after,
    ``samples`` used, ``covariance`` of the rotation vector (rad^2) and ``vertical`` (its summary)."""
    vert = find_vertical(samples) if vert is None else vert
    out = {"samples": 0, "rotation": np.eye(3).tolist(), "rotation_deg": 0.0, "observable": False,
           "reason": "", "covariance": np.zeros((3, 3)).tolist(), "significance": 0.0, "compose": False,
           "implausible": False, "sigma_deg": None, "vertical": vert.to_json(), "notes": list(vert.notes)}
    X, down, sigma, times, weight = _looks(C, B, samples, vert)
    out["samples"] = int(len(X))
    if vert.source == "still moments" and len(X) < MIN_STILL_MOMENTS:
        out["reason"] = ("only {} still moments{}: hold the device still for a second now and then, at "
                         "different attitudes".format(len(X), " (the gyro was not used: " + vert.notes[0] + ")"
                                                      if vert.notes else ""))
        return _dips(out, C, B, X, down, np.eye(3))
    if len(X) < MIN_SAMPLES and vert.source != "still moments":
        out["reason"] = "only {} samples with a known vertical".format(len(X))
        return _dips(out, C, B, X, down, np.eye(3))
    U = (X - B) @ np.asarray(C).T
    U /= np.linalg.norm(U, axis=1)[:, None]
    w = weight / weight.mean()
    Q = np.eye(3)
    for _ in range(ITERATIONS):
        V = U @ Q.T
        r = np.sum(down * V, axis=1)
        r = r - np.average(r, weights=w)
        J = np.cross(V, down)
        J = J - np.average(J, axis=0, weights=w)     # eliminating the unknown constant (sin dip)
        H = (J * w[:, None]).T @ J
        step = np.linalg.lstsq(H, -(J * w[:, None]).T @ r, rcond=None)[0]
        Q = rotation_vector(step) @ Q
        if np.linalg.norm(step) < 1e-12:
            break
    eig, V_eig = np.linalg.eigh(H)
    if not eig[0] > MIN_CONDITIONING * eig[2]:
        axis = V_eig[:, 0]
        k = int(np.argmax(np.abs(axis)))
        out["reason"] = ("the rotation about the sensor's {} axis cannot be seen: gravity stayed along it "
                         "(planar motion); tilt the device as well".format("XYZ"[k]))
        return _dips(out, C, B, X, down, np.eye(3))
    V = U @ Q.T
    # the error of d.v: the tilt error's component along the horizontal field, and the field's noise
    horizontal = np.sqrt(np.maximum(1.0 - np.sum(down * V, axis=1) ** 2, 0.0))
    tilt = sigma * horizontal
    white = MAG_DIRECTION_NOISE * horizontal
    A = J * (w * tilt)[:, None]
    meat = _correlated(A, times, vert.correlation_seconds) + (J * (w * white)[:, None]).T @ (J * (w * white)[:, None])
    Hinv = np.linalg.inv(H)
    cov = Hinv @ meat @ Hinv
    if vert.shared is not None and vert.source != "still moments":
        # the part of the vertical's error all samples share (gravity's direction and the gyro's
        # bias and scale, as fitted) moves the rotation as one: G = H^-1 sum_i w_i J_i (v_i . dd_i/dx)
        sensitivity, shared_cov = vert.shared
        dd = np.einsum("ni,nij->nj", V, sensitivity[vert.trusted])
        G = Hinv @ ((J * w[:, None]).T @ (dd - np.average(dd, axis=0, weights=w)))
        cov = cov + G @ shared_cov @ G.T
    theta = rotation_vector_of(Q)
    significance = float(math.sqrt(max(theta @ np.linalg.solve(cov, theta), 0.0)))
    degrees = math.degrees(float(np.linalg.norm(theta)))
    out.update({
        "rotation": Q.tolist(), "rotation_deg": degrees, "observable": True, "reason": "",
        "covariance": cov.tolist(), "significance": significance,
        "sigma_deg": math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))),
        "implausible": bool(significance >= SIGNIFICANCE and degrees > MAX_ROTATION_DEG),
        "compose": bool(significance >= SIGNIFICANCE and degrees <= MAX_ROTATION_DEG),
    })
    return _dips(out, C, B, X, down, Q)


def left_in(aligned):
    """The mean square error (rad^2) of a rotation found but not composed: the estimate's square plus
    its variance. Where none could be measured, ``unmeasured()``."""
    if not aligned or not aligned["observable"]:
        return unmeasured()
    theta = rotation_vector_of(aligned["rotation"])
    return np.array(aligned["covariance"]) + np.outer(theta, theta)


def unmeasured():
    """What nothing measured may hold: a plausible rotation, up to MAX_ROTATION_DEG (3 sigma)."""
    return np.eye(3) * math.radians(MAX_ROTATION_DEG / 3.0) ** 2


def _looks(C, B, samples, vert):
    """The samples the rotation is fitted to: (field, down, tilt sigma, times, weight). Still moments,
    where they alone give the vertical, are averaged to one look each."""
    keep = vert.trusted
    X, down, sigma = samples.mag[keep], vert.down[keep], vert.sigma[keep]
    t = samples.t[keep] if samples.t is not None else np.arange(len(X), dtype=float)
    if vert.source != "still moments" or samples.t is None:
        weight = 1.0 / (sigma ** 2 + MAG_DIRECTION_NOISE ** 2)
        return X, down, sigma, t, weight
    from .vertical import _runs
    looks = []
    for start, end in _runs(vert.still):
        m = samples.mag[start:end].mean(axis=0)
        d = vert.down[start:end].mean(axis=0)
        seconds = max(float(samples.t[end - 1] - samples.t[start]), 0.5)
        looks.append((m, d / np.linalg.norm(d), float(np.max(vert.sigma[start:end])) / math.sqrt(seconds / 0.5),
                      float(samples.t[start])))
    if not looks:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0)
    X, down, sigma, t = (np.array(v) for v in zip(*looks))
    return X, down, sigma, t, 1.0 / (sigma ** 2 + MAG_DIRECTION_NOISE ** 2)


def _correlated(A, t, seconds):
    """sum_ij a_i a_j^T rho(t_i - t_j), rho(x) = (1 + |x|/c) exp(-|x|/c) with c = seconds / 4 (whose
    integral is ``seconds``): errors that stay correlated for about ``seconds``."""
    if len(A) < 2 or seconds <= 0:
        return A.T @ A
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    if not dt > 0 or np.ptp(t) > 3 * dt * len(t):   # far from a regular grid: one look each
        return A.T @ A
    index = np.round((t - t[0]) / dt).astype(int)
    grid = np.zeros((int(index[-1]) + 1, 3))
    np.add.at(grid, index, A)
    c = seconds / 4.0
    half = min(len(grid) - 1, int(8 * c / dt))
    lags = np.arange(-half, half + 1) * dt
    kernel = (1 + np.abs(lags) / c) * np.exp(-np.abs(lags) / c)
    out = np.empty((3, 3))
    for k in range(3):
        smoothed = np.convolve(grid[:, k], kernel)[half:half + len(grid)]
        out[k] = smoothed @ grid
    return 0.5 * (out + out.T)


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
