"""The PyPI peers the benchmarks compare against, behind one call each (None when not installed).

- magcc (``pip install magcc``, Python 3.11+): ``calibrate_lm(mag, field_strength)``, a geometric
  Levenberg-Marquardt fit (scipy's least_squares) of ``m_cal = A (m - hi)`` with A symmetric; it is
  given the true field strength.
- circuitpython-mag-cal (``pip install circuitpython-mag-cal``): ``Sensor.fit_ellipsoid(mag)``, an
  algebraic least-squares ellipsoid; its ``transform`` maps to a unit sphere about ``centre``.

Both return (B, W) here with the field model W (m - B) of norm R, as calibration.md section 2 writes
it; install them with ``pip install '.[bench]'``.
"""

import warnings

import numpy as np

MISSING = {}


def magcc():
    try:
        from magcc.magcc import calibrate_lm
    except Exception as exc:  # not installed, or its web-server imports fail
        MISSING["magcc"] = type(exc).__name__
        return None

    def solve(X, R):
        hi, si, _, _ = calibrate_lm(np.asarray(X, float), R)
        return np.asarray(hi, float), np.asarray(si, float)
    return solve


def circuitpython():
    try:
        from mag_cal.sensor import Sensor
    except Exception as exc:
        MISSING["circuitpython-mag-cal"] = type(exc).__name__
        return None

    def solve(X, R):
        sensor = Sensor()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sensor.fit_ellipsoid(np.asarray(X, float))
            centre = np.asarray(sensor.centre, dtype=complex)
            W = R * np.asarray(sensor.transform, dtype=complex)
        if np.any(np.abs(centre.imag) > 0) or np.any(np.abs(W.imag) > 1e-12):
            return np.full(3, np.nan), np.full((3, 3), np.nan)   # a complex "ellipsoid": not one
        return centre.real.ravel(), W.real
    return solve
