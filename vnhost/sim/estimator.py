"""The simulated VN-100's on-board hard/soft-iron estimator (what register 47 shows).

A genuine estimator, never fed the truth. It takes the field after register 23, keeps samples that
point at least MIN_SEPARATION_DEG away from the last one kept (so a still device adds nothing), up to a
capacity set by ConvergeRate, fits an ellipsoid to them twice a second and moves register 47 towards
each fit with a time constant also set by ConvergeRate: rate 5 settles within 15-20 s of good motion,
rate 1 in 60-90 s, with more samples behind it.

The fit is algebraic, regularised towards a sphere around the data's mean so that directions the
motion never visits stay near that guess instead of diverging: planar motion leaves the soft iron
along the vertical unestimated, as the real one does. From magnetometer data alone C is symmetric;
with ``use_gravity`` the estimator also turns C so that the angle between the field and gravity is
the same in every attitude, making C a full matrix. Gravity comes from the device's own attitude
filter (gyro and accelerometer fused), which knows the vertical to a fraction of a degree even while
a hand shakes the device; the caller passes that direction in.
"""

import math

import numpy as np

from ..geometry import rotation_vector

TICK = 0.05                       # the estimator's own sample period, seconds
FIT_INTERVAL = 0.5                # seconds between fits
MIN_SEPARATION_DEG = 5.0          # a new sample must point this far from the last one kept
MIN_SAMPLES = 25                  # before the first fit
CAPACITY = {1: 640, 2: 480, 3: 340, 4: 240, 5: 160}
SETTLE_SECONDS = {1: 14.0, 2: 10.0, 3: 7.0, 4: 4.5, 5: 2.5}
PRIOR_WEIGHT = 1e-6               # ridge towards the sphere guess, relative to the data's information


class OnboardEstimator:
    def __init__(self, use_gravity=False):
        self.use_gravity = use_gravity
        self.reset()

    def reset(self, C=None, B=None):
        """Forget every sample. HSIMode 2 starts from identity and zero; a reboot from what flash held."""
        self.C = np.eye(3) if C is None else np.array(C, dtype=float)
        self.B = np.zeros(3) if B is None else np.array(B, dtype=float)
        self.mags, self.downs = [], []
        self.bins = [0] * 8
        self.last_bin = 0
        self.residual = 0.0
        self._last_dir = None
        self._fit_centre = None
        self._next_fit = None

    def step(self, t, mag, down, converge_rate):
        """Offer one sample at time t: the field after register 23, and the attitude filter's idea of
        the downward direction in the body frame (a unit vector)."""
        mag = np.asarray(mag, dtype=float)
        centre = self._fit_centre if self._fit_centre is not None else np.zeros(3)
        v = mag - centre
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            return
        direction = v / n
        if self._last_dir is None or \
                math.degrees(math.acos(max(-1.0, min(1.0, float(direction @ self._last_dir))))) >= MIN_SEPARATION_DEG:
            self._keep(mag, down, direction, CAPACITY[converge_rate])
        if self._next_fit is None:
            self._next_fit = t + FIT_INTERVAL
        if t >= self._next_fit:
            self._next_fit = t + FIT_INTERVAL
            self._update(converge_rate)

    def _keep(self, mag, down, direction, capacity):
        self._last_dir = direction
        self.mags.append(mag)
        self.downs.append(np.asarray(down, dtype=float))
        if len(self.mags) > capacity:
            del self.mags[0], self.downs[0]
        self.last_bin = int(direction[0] < 0) + 2 * int(direction[1] < 0) + 4 * int(direction[2] < 0)
        self.bins[self.last_bin] = min(255, self.bins[self.last_bin] + 1)

    def _update(self, converge_rate):
        if len(self.mags) < MIN_SAMPLES:
            return
        fit = self._fit_ellipsoid(np.array(self.mags))
        if fit is None:
            return
        C, B = fit
        if self.use_gravity:
            C = self._align_with_gravity(C, B) @ C
        alpha = 1.0 - math.exp(-FIT_INTERVAL / SETTLE_SECONDS[converge_rate])
        self.C = self.C + alpha * (C - self.C)
        self.B = self.B + alpha * (B - self.B)
        self._fit_centre = B
        norms = np.linalg.norm((np.array(self.mags) - B) @ C.T, axis=1)
        self.residual = float(np.sqrt(np.mean((norms - np.mean(norms)) ** 2)))

    @staticmethod
    def _fit_ellipsoid(X):
        """(C symmetric with det 1, B) of the ellipsoid through X, or None if the fit is not one."""
        c0 = X.mean(axis=0)
        r0 = float(np.sqrt(np.mean(np.sum((X - c0) ** 2, axis=1))))
        if r0 <= 0:
            return None
        Y = (X - c0) / r0
        y1, y2, y3 = Y[:, 0], Y[:, 1], Y[:, 2]
        D = np.column_stack([y1 * y1, y2 * y2, y3 * y3, 2 * y1 * y2, 2 * y1 * y3, 2 * y2 * y3,
                             2 * y1, 2 * y2, 2 * y3])
        prior = np.array([1.0, 1.0, 1.0, 0, 0, 0, 0, 0, 0])
        N = D.T @ D
        lam = PRIOR_WEIGHT * np.trace(N)
        v = np.linalg.solve(N + lam * np.eye(9), D.T @ np.ones(len(Y)) + lam * prior)
        A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
        try:
            centre = -np.linalg.solve(A, v[6:9])
        except np.linalg.LinAlgError:
            return None
        k = 1.0 + centre @ A @ centre
        if not k > 0:
            return None
        A = A / k
        w, V = np.linalg.eigh(A)
        if not np.all(w > 0) or not np.all(np.isfinite(w)):
            return None
        root = V @ np.diag(np.sqrt(w)) @ V.T
        root /= np.cbrt(np.linalg.det(root))
        return root, centre * r0 + c0

    def _align_with_gravity(self, C, B):
        """The rotation Q that makes the angle between Q C (m - B) and gravity the same everywhere."""
        U = (np.array(self.mags) - B) @ C.T
        U /= np.linalg.norm(U, axis=1)[:, None]
        G = np.array(self.downs)
        Q = np.eye(3)
        for _ in range(10):
            V = U @ Q.T
            s = float(np.mean(np.sum(G * V, axis=1)))
            r = np.sum(G * V, axis=1) - s
            J = np.column_stack([np.cross(V, G), -np.ones(len(V))])
            N = J.T @ J
            step = np.linalg.solve(N + 1e-6 * np.trace(N) * np.eye(4), -J.T @ r)
            Q = rotation_vector(step[:3]) @ Q
            if np.linalg.norm(step[:3]) < 1e-9:
                break
        return Q
