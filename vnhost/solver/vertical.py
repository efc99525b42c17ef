"""The vertical: gravity's direction in the sensor frame through a hand-held motion, and its error.

The accelerometer measures gravity plus the hand's linear acceleration (a few tenths of m/s^2, a
degree or two of apparent tilt, correlated over seconds). The gyro carries the vertical through
the motion; the accelerometer pulls it back with time constant FILTER_SECONDS (STILL_SECONDS while
the device is still). The gyro is integrated exactly (one rotation per sample interval), its bias
and gain matrix (scale and cross-axis) fitted first (gravity is fixed in the world: in the frame the gyro carries, the
accelerometer's direction drifts only by the gyro's errors, so one fit over the whole run finds
them), then run forwards and backwards from that fit's gravity: what is left of a gyro error drifts the two passes in opposite directions, and the
hand's acceleration (power between 0.2 and 2 Hz) lags in one and leads in the other, so their blend
cancels both to first order. Its own error is estimated from the data: the accelerometer's
departure from the vertical, taken to a fixed frame and filtered as the blend filters it.

Before any of that the gyro is checked against the accelerometer: the accelerometer's vertical at
each short window's start, carried through the gyro's rotation over the window (its rates times a
gain), against its vertical at the end. The gain found is 1 for a consistent gyro, -1 for a flipped
sign, 1/57.3 for deg/s reported as rad/s, off by the ratio of two clocks for a wrong time base. An
inconsistent gyro is not used: the vertical then comes from still moments only (accelerometer
alone, averaged while the device is held still). The check and the still moments are
``solver.stillness``; the carrying itself is ``solver.carry``.

``vertical(samples)`` returns a ``Vertical``: the direction per sample, which samples to trust, the
1-sigma tilt error per sample, its correlation time, the gyro check and the still moments.
"""

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .carry import corrected, drift_jacobian as _drift_jacobian, frames as _frames, steps as _steps
from .stillness import (ACCEL_NOISE_FLOOR, STILL_ACCEL, STILL_MIN_SECONDS, accel_down,
                        check_gyro, gyro_diagnosis, runs as _runs, still_mask, still_sigma as _still_sigma,
                        unit as _unit)

FILTER_SECONDS = 8.0            # how slowly the accelerometer corrects the gyro-carried vertical
STILL_SECONDS = 0.5             # ... while the device is still: it snaps to the accelerometer
INTEGRATION_ERROR = 0.01        # drift of the two-sample integration, per |omega|^3 dt^2 (rad/s)
GAP_FACTOR = 5.0                # an interval this many times the usual one is a gap in the data
MIN_STRETCH_SECONDS = 2.0       # a stretch between gaps shorter than this gives no vertical
GYRO_FIT_SECONDS = 8.0          # a stretch shorter than this gives no fit of the gyro's bias and scale
LONG_RUN_SECONDS = 2.0          # blocks of the residual for its long-run variance (the prior's weight)
MIN_BLOCKS = 8
HAC_SECONDS = 2.0               # how far the scores' autocorrelation is summed (Bartlett weights)
GYRO_BIAS_TYPICAL = 0.01        # rad/s: the size of a MEMS gyro's bias ...
GYRO_SCALE_TYPICAL = 0.02       # ... and of its scale error
GYRO_CROSS_TYPICAL = 0.01       # ... and of its cross-axis misalignment (Groves 2013 ch. 4.4: MEMS, up to 1 %)
NPAR = 14                       # gravity's direction (2), the gyro's bias (3) and its gain matrix (9)
GYRO_SHRINK_SIGMAS = 2.0        # a fitted bias or scale within this many sigma of zero is not removed
GYRO_FIT_SIGMAS = 4.0           # a fitted bias or scale is reported only where it stands this far out of its sigma
                                # (twelve components: a 4-sigma excursion of noise in any is a 1-in-1300 event)
MAX_GYRO_BIAS_FIT = 0.05        # rad/s: a fitted bias beyond this is a fault, not a calibration
MAX_GYRO_SCALE_FIT = 0.08       # likewise a scale error


@dataclass
class Vertical:
    down: np.ndarray                  # N x 3 unit vectors, the downward direction in the sensor frame
    trusted: np.ndarray               # N booleans: samples whose vertical may be used
    sigma: np.ndarray                 # N: 1-sigma tilt error (radians, per axis across the vertical)
    correlation_seconds: float        # how long the tilt error stays correlated
    source: str                       # "gyro+accelerometer" or "still moments"
    gyro_consistent: Optional[bool]   # None: no gyro, or too little turning to judge
    gyro_scale: Optional[float]       # the scale between gyro and accelerometer found (1 when consistent)
    still: np.ndarray                 # N booleans: quasi-static samples
    still_moments: int                # how many separate still moments
    notes: list = field(default_factory=list)
    error: Optional[np.ndarray] = None  # N x 3: the estimated tilt error itself (gyro+accelerometer only)
    shared: Optional[tuple] = None      # (N x 3 x k sensitivity, k x k covariance, NPAR per stretch): the error
                                        # every sample shares, from gravity's direction and the gyro's bias and gains
    gyro_sigma: Optional[float] = None  # the gyro check's 1-sigma on gyro_scale
    moving_since: float = 0.0           # seconds from the record's start to the end of the still moment it began
                                        # with (0: it began moving): the rest before the motion, not a pause in it

    def subset(self, keep):
        """The same vertical at the samples where ``keep`` is true (the magnetometer's outliers
        removed, say: the vertical was found from all of them)."""
        pick = (lambda a: None if a is None else a[keep])
        shared = None if self.shared is None else (self.shared[0][keep], self.shared[1])
        moments = len(_runs(self.still[keep]))
        return Vertical(self.down[keep], self.trusted[keep], self.sigma[keep], self.correlation_seconds, self.source,
                        self.gyro_consistent, self.gyro_scale, self.still[keep], moments, list(self.notes),
                        pick(self.error), shared, self.gyro_sigma, self.moving_since)

    def variance(self, keep):
        """The tilt error's variance (rad^2, per axis across the vertical) at the samples ``keep``:
        each sample's own and the part all share (gravity's direction, the gyro's bias and scale)."""
        variance = self.sigma[keep] ** 2
        if self.shared is not None and self.source != "still moments":
            sensitivity, shared_cov = self.shared
            variance = variance + np.einsum("nij,jk,nik->n", sensitivity[keep], shared_cov, sensitivity[keep]) / 2.0
        return variance

    def to_json(self):
        return {"source": self.source, "gyro_consistent": self.gyro_consistent,
                "gyro_scale": None if self.gyro_scale is None else round(float(self.gyro_scale), 4),
                "gyro_scale_sigma": None if self.gyro_sigma is None else round(float(self.gyro_sigma), 4),
                "still_moments": self.still_moments, "moving_since_seconds": round(float(self.moving_since), 2),
                "trusted_samples": int(np.sum(self.trusted)),
                "tilt_sigma_deg": float(np.degrees(np.median(self.sigma[self.trusted])))
                if np.any(self.trusted) else None}


def _pass(t, raw, steps, gain, reverse=False, initial=None):
    """One complementary-filter pass from ``initial`` (else the first accelerometer direction);
    ``gain`` per sample is the accelerometer's weight."""
    n = len(t)
    out = np.empty((n, 3))
    M = steps.tolist()
    r, gains = raw.tolist(), gain.tolist()
    order = range(n - 1, -1, -1) if reverse else range(n)
    down = None
    for i in order:
        if down is None:
            down = list(initial) if initial is not None else r[i]
        else:
            if reverse:      # down_i = M_i^T down_{i+1}
                m = M[i]
                x, y, z = down
                down = [m[0][0] * x + m[1][0] * y + m[2][0] * z, m[0][1] * x + m[1][1] * y + m[2][1] * z,
                        m[0][2] * x + m[1][2] * y + m[2][2] * z]
            else:
                m = M[i - 1]
                x, y, z = down
                down = [m[0][0] * x + m[0][1] * y + m[0][2] * z, m[1][0] * x + m[1][1] * y + m[1][2] * z,
                        m[2][0] * x + m[2][1] * y + m[2][2] * z]
            a, q = gains[i], r[i]
            down = [(1 - a) * v + a * w for v, w in zip(down, q)]
            norm = math.sqrt(down[0] * down[0] + down[1] * down[1] + down[2] * down[2])
            down = [v / norm for v in down]
        out[i] = down
    return out


def _calibrate_gyro(t, raw, gyro):
    """The gyro with its bias and gain matrix (per-axis scale and cross-axis misalignment) removed,
    and (the twelve fitted, the vertical's sensitivity to the NPAR fitted per sample, their
    covariance, whether any stands out), or None where the data are too short or the fit implausible.

    Gravity is fixed in the world: with the rates integrated from the first sample, down_i = P_i g0
    for one g0. A bias b and a gain error M (the gyro reads (I + M) omega + b) turn that into
    P_i (g0 - [g0]x (S_i b + T_i m)), S and T_jk the running integrals of P^T dt and of P^T's column j
    times omega_k dt, so g0, b and M follow from all the accelerometer's directions at once by
    Gauss-Newton (the hand's acceleration averages out over the record). A MEMS gyro's axes are
    misaligned by up to 1 % of its rate (Groves 2013 ch. 4.4): left in, at 160 deg/s that carries
    the vertical off by a degree and more. A bias and a gain error mimic each other on a steady roll,
    and a rate about one axis says nothing of the gains of the others: a prior of their typical sizes
    keeps what the data cannot see at zero, where it changes nothing anyway."""
    n = len(t)
    if n < 40 or t[-1] - t[0] < GYRO_FIT_SECONDS:
        return gyro, None
    gains = np.full((3, 3), GYRO_CROSS_TYPICAL)
    np.fill_diagonal(gains, GYRO_SCALE_TYPICAL)
    typical = np.concatenate([[GYRO_BIAS_TYPICAL] * 3, gains.reshape(-1)])
    total = np.zeros(NPAR - 2)
    stride = max(1, n // 2000)
    step = float(np.median(np.diff(t)))
    for _ in range(3):
        rates = corrected(gyro, total)
        P = _frames(_steps(t, rates))
        g0 = _unit(np.einsum("nji,nj->i", P, raw)[None, :])[0]
        sensitivity = _drift_jacobian(t, P, rates, g0, typical)
        J = sensitivity[::stride].reshape(-1, NPAR)
        e = (raw[::stride] - np.einsum("nij,j->ni", P[::stride], g0)).reshape(-1)
        JJ, Je = J.T @ J, J.T @ e
        x0 = np.linalg.solve(JJ + 1e-12 * np.trace(JJ) * np.eye(NPAR), Je)
        residual = (e - J @ x0).reshape(-1, 3)
        # neighbouring samples share the hand's push: count independent stretches, not samples
        noise2 = _long_run_variance(residual, max(2, int(round(LONG_RUN_SECONDS / (stride * step)))))
        prior = noise2 * np.diag([0.0, 0.0] + [1.0] * (NPAR - 2))
        x = np.linalg.solve(JJ + prior, Je)
        total = total + x[2:] * typical
    if np.max(np.abs(total[:3])) > MAX_GYRO_BIAS_FIT or np.max(np.abs(total[3:])) > MAX_GYRO_SCALE_FIT:
        return gyro, None
    # the covariance by the sandwich of the scores' own autocorrelation (Bartlett weights out to
    # HAC_SECONDS): a hand's push between 0.2 and 2 Hz barely projects onto regressors as slow as
    # these, and only its correlation with them, not its variance, says how much
    Ainv = np.linalg.inv(JJ + prior)
    scores = np.einsum("nij,ni->nj", J.reshape(-1, 3, NPAR), residual)
    lags = max(1, int(round(HAC_SECONDS / (stride * step))))
    meat = scores.T @ scores
    for k in range(1, min(lags, len(scores) - 1) + 1):
        c = scores[:-k].T @ scores[k:]
        meat += (1.0 - k / (lags + 1.0)) * (c + c.T)
    cov = Ainv @ meat @ Ainv
    # what the data determine is removed, what they do not is left: along each eigenvector of their
    # covariance (sigma^2 = lam, in units of the typical sizes), the fitted bias and gains are removed
    # only where they stand GYRO_SHRINK_SIGMAS (k) out of their own sigma, by 1 - (k sigma / c)^2 past
    # it (twelve components: one of them passes k = 2 by chance in two runs of five, and removed whole
    # it carried its noise into the vertical: the independent model's AN012 revolutions 0.17 -> 0.44
    # deg true), and then shrunk towards zero by the typical sizes themselves (Wiener: 1 / (1 + lam));
    # a perfect gyro is left alone (the fit of its noise went into the vertical: 0.044 -> 0.105 deg
    # RMS on one run), a real bias is taken out; what is left is counted in the covariance at its
    # size. Reported only where it stands GYRO_FIT_SIGMAS out.
    x = total / typical
    lam, V = np.linalg.eigh(cov[2:, 2:])
    c = V.T @ x
    lam = np.maximum(lam, 0.0)
    keep = np.clip(1.0 - GYRO_SHRINK_SIGMAS ** 2 * lam / np.maximum(c * c, 1e-300), 0.0, 1.0) / (1.0 + lam)
    significant = np.abs(c) > GYRO_FIT_SIGMAS * np.sqrt(lam)
    cov[2:, 2:] += (V * ((1.0 - keep) * c) ** 2) @ V.T
    total = (V @ (keep * c)) * typical
    # the filter pulls the vertical towards the accelerometer: of an error in g0, bias or scale only
    # what changes faster than FILTER_SECONDS stays in it (the slow rest is the accelerometer's noise,
    # which _error_estimate counts): in a fixed frame, the high pass 1 - 1 / (1 + (2 pi f tau)^2)
    world = np.einsum("nji,njk->nik", P, sensitivity).reshape(len(P), -1)
    f = np.fft.rfftfreq(2 * len(P), step)
    high = 1.0 - 1.0 / (1.0 + (2 * math.pi * f * FILTER_SECONDS) ** 2)
    world = world - world.mean(axis=0)
    kept = np.fft.irfft(np.fft.rfft(world, 2 * len(P), axis=0) * high[:, None], 2 * len(P), axis=0)[:len(P)]
    sensitivity = np.einsum("nij,njk->nik", P, kept.reshape(len(P), 3, -1))
    return corrected(gyro, total), (tuple(total), sensitivity, cov, bool(np.any(significant)))


def _long_run_variance(residual, block):
    """The variance per sample that the mean of ``residual`` behaves as having (its spectral density at
    zero frequency): ``block`` times the variance of the means of blocks that long, the largest over
    the columns. A hand's push lags and leads, so its correlation has negative lobes that a sum of
    the positive ones would miss; with fewer than MIN_BLOCKS blocks, that sum instead."""
    n = len(residual) // block
    if n < MIN_BLOCKS:
        return float(np.mean(residual ** 2)) * _correlated_samples(residual)
    means = residual[:n * block].reshape(n, block, -1).mean(axis=1)
    return float(np.max(block * np.mean(means ** 2, axis=0)))


def _correlated_samples(residual):
    """How many consecutive rows of ``residual`` make one independent one: 1 + 2 * the sum of the
    autocorrelation while it stays positive, the largest over the columns."""
    n = len(residual)
    out = 1.0
    for x in residual.T:
        x = x - x.mean()
        spectrum = np.fft.rfft(x, 2 * n)
        acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
        if not acf[0] > 0:
            continue
        acf = acf / acf[0]
        stop = np.flatnonzero(acf[1:n // 4] <= 0)
        end = 1 + (int(stop[0]) if len(stop) else n // 4 - 1)
        out = max(out, 1.0 + 2.0 * float(np.sum(acf[1:end])))
    return out


def _error_estimate(residual, frames, dt):
    """The blend's tilt error from the accelerometer's residual: in a fixed frame the complementary
    filter is a low pass of time constant FILTER_SECONDS, and the forward-backward blend keeps its
    real part, 1 / (1 + (2 pi f tau)^2), with no phase."""
    world = np.einsum("nji,nj->ni", frames, residual)
    n = len(world)
    f = np.fft.rfftfreq(2 * n, dt)
    response = 1.0 / (1.0 + (2 * math.pi * f * FILTER_SECONDS) ** 2)
    mean = world.mean(axis=0)
    filtered = np.fft.irfft(np.fft.rfft(world - mean, 2 * n, axis=0) * response[:, None], 2 * n, axis=0)[:n] + mean
    return np.einsum("nij,nj->ni", frames, filtered)


def _smooth(x, width):
    if width <= 1 or len(x) < 2:
        return x
    kernel = np.ones(width) / width
    pad = width // 2
    padded = np.concatenate([np.full(pad, x[0]), x, np.full(width - 1 - pad, x[-1])])
    return np.convolve(padded, kernel, mode="valid")


def vertical(samples, gyro_consistent=None, fit_gyro=True, check=None):
    """The ``Vertical`` of ``samples`` (with accelerometer columns; gyro and times where recorded).
    ``gyro_consistent``: what an earlier check of the same device found, used where these samples
    turned too little for a check of their own. ``fit_gyro=False``: the gyro's bias and gains are
    not fitted (they were removed already, as an earlier and longer record of the same device found
    them: twelve seconds determine a gain matrix poorly). The result's ``gyro_fit`` is the bias and
    gain errors fitted on its longest stretch (``corrected``'s ``total``), or None. ``check``: the
    ``GyroCheck`` already made of this record's gyro, used instead of checking it again (the same
    record with the accelerometer's bias taken out; a quick fit of more of the same run)."""
    accel = np.asarray(samples.accel, float)
    raw = accel_down(accel)
    t = samples.t
    timed = t is not None and len(t) > 2 and bool(np.all(np.diff(t) > 0))
    notes = []
    gyro = samples.gyro if timed else None
    scale, consistent, scale_sigma = None, None, None
    if gyro is not None:
        check = check_gyro(t, accel, gyro) if check is None else check
        scale, scale_sigma = check.scale, check.sigma
        consistent = gyro_consistent if check.consistent is None else check.consistent
        if check.consistent is False:
            notes.append("the gyro disagrees with the accelerometer: the accelerometer saw the vertical turn {:+.3f} "
                         "(+-{:.3f}) times as far as the gyro's rates turn it ({}); the vertical comes from still "
                         "moments only, and no rotation learned from the gyro is used (the device's own attitude "
                         "relies on that gyro: check its configuration)".format(scale, check.sigma,
                                                                                gyro_diagnosis(scale)))
    still = still_mask(t if timed else None, accel, gyro, bool(consistent))
    moments = len(_runs(still)) if timed else int(np.sum(still))
    since = _moving_since(t, still) if timed else 0.0
    if gyro is None or not consistent:
        sigma = np.full(len(raw), math.inf)
        sigma[still] = _still_sigma(raw, still, t if timed else None)
        return Vertical(raw, still.copy(), sigma, STILL_MIN_SECONDS, "still moments", consistent, scale, still,
                        moments, notes, gyro_sigma=scale_sigma, moving_since=since)
    n = len(raw)
    down, error, sigma = np.array(raw), np.zeros((n, 3)), np.full(n, math.inf)
    trusted = np.zeros(n, bool)
    blocks, covs, gyro_fit, longest = [], [], None, 0
    gaps = np.flatnonzero(np.diff(t) > GAP_FACTOR * float(np.median(np.diff(t)))) + 1
    for a, b in zip(np.concatenate([[0], gaps]), np.concatenate([gaps, [n]])):
        # across a gap in the data nothing carries the vertical: each stretch stands alone
        if t[b - 1] - t[a] < MIN_STRETCH_SECONDS:
            continue
        part = slice(a, b)
        calibrated, calibration = _calibrate_gyro(t[part], raw[part], gyro[part]) if fit_gyro else (gyro[part], None)
        if calibration is not None:
            fitted = calibration[0]
            if b - a > longest:
                gyro_fit, longest = [float(v) for v in fitted], b - a
            M = np.reshape(fitted[3:], (3, 3))
            cross = float(np.max(np.abs(M - np.diag(np.diag(M)))))
            if calibration[3] and (np.max(np.abs(fitted[:3])) > GYRO_BIAS_TYPICAL / 2 or
                                   np.max(np.abs(np.diag(M))) > GYRO_SCALE_TYPICAL / 2 or cross > GYRO_CROSS_TYPICAL / 2):
                notes.append("a gyro bias of ({:+.4f}, {:+.4f}, {:+.4f}) rad/s, scale error of ({:+.2%}, {:+.2%}, "
                             "{:+.2%}) and cross-axis misalignment up to {:.2%} were fitted against the accelerometer "
                             "(standing more than {:.0f} sigma out of their own uncertainty) and removed".format(
                                 *(tuple(fitted[:3]) + tuple(np.diag(M)) + (cross, GYRO_FIT_SIGMAS))))
        down[part], error[part], sigma[part] = _fuse(t[part], accel[part], raw[part], calibrated, still[part])
        if calibration is not None:
            blocks.append((a, b, calibration[1]))
            covs.append(calibration[2])
        trusted[part] = True
    if np.any(still & trusted):
        sigma[still & trusted] = np.minimum(sigma[still & trusted], _still_sigma(raw, still & trusted, t))
    shared = None
    if blocks:
        k = NPAR * len(blocks)
        sensitivity = np.zeros((n, 3, k))
        cov = np.zeros((k, k))
        for j, ((a, b, sens), c) in enumerate(zip(blocks, covs)):
            sensitivity[a:b, :, NPAR * j:NPAR * (j + 1)] = sens
            cov[NPAR * j:NPAR * (j + 1), NPAR * j:NPAR * (j + 1)] = c
        shared = (sensitivity, cov)
    out = Vertical(down, trusted, sigma, FILTER_SECONDS, "gyro+accelerometer", consistent, scale, still, moments,
                   notes, error, shared, scale_sigma, since)
    out.gyro_fit = gyro_fit
    return out


def _moving_since(t, still):
    """Seconds from the record's start to the end of the still moment it begins with (0: it begins
    moving): a device lies still until a person picks it up, which says nothing of how often the
    person pauses once turning it. The mask cannot call the first half window still (``still_mask``
    judges the direction's steadiness across a window centred on each sample): a moment that starts
    within STILL_MIN_SECONDS of the record's start is the one it begins with."""
    moments = _runs(still)
    if not moments or t[moments[0][0]] - t[0] > STILL_MIN_SECONDS:
        return 0.0
    return float(t[moments[0][1] - 1] - t[0])


def _fuse(t, accel, raw, gyro, still):
    """(down, estimated error, 1-sigma tilt error) of the forward-backward complementary filter."""
    steps = _steps(t, gyro)
    frames = _frames(steps)
    step = float(np.median(np.diff(t)))
    dt = np.concatenate([[step], np.diff(t)])
    a = np.linalg.norm(accel, axis=1)
    g = float(np.median(a))
    # the accelerometer is trusted less the more it reads off g (the hand pushing), more when still
    tau = np.where(still, STILL_SECONDS, FILTER_SECONDS * (1.0 + (np.abs(a - g) / (STILL_ACCEL * g)) ** 2))
    gain = np.minimum(1.0, dt / tau)
    # gravity is fixed in the world: averaged over the whole record in the integrated frame, the
    # accelerometer gives each pass a start free of the hand's push at its first sample
    g0 = _unit(np.einsum("nji,nj->i", frames, raw)[None, :])[0]
    forward = _pass(t, raw, steps, gain, initial=frames[0] @ g0)
    backward = _pass(t, raw, steps, gain, reverse=True, initial=frames[-1] @ g0)
    down = _unit(forward + backward)
    error = _error_estimate(raw - down, frames, step)
    width = max(1, int(round(FILTER_SECONDS / step)))
    # what integrating at the sample rate leaves (third order in the turn per sample), carried over
    # the filter's time constant; measured against the exact attitude, 0.44 deg in 10 s at 300 deg/s
    integration = INTEGRATION_ERROR * _smooth(np.linalg.norm(gyro, axis=1), width) ** 3 * step ** 2 * FILTER_SECONDS
    sigma = np.sqrt(_smooth(np.sum(error ** 2, axis=1) / 2.0, width) + integration ** 2 + ACCEL_NOISE_FLOOR ** 2)
    return down, error, sigma


