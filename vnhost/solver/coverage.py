"""Where the field has been seen from, taken about the hard-iron estimate (not the origin).

Three views: AN012's 8 bins (octants of the field direction), a finer equal-area grid (10 bands of
equal height in z times 10 sectors in azimuth: 100 cells of equal area, by Archimedes), and the
direction the data lacks most with a suggestion of how to turn the device to fill it. A hard iron
larger than the field would otherwise leave bins that can never fill.
"""

import numpy as np

MIN_SWEEP_DEG = 30.0   # the field must turn this far in the device's frame before data can judge a calibration
GRID_BANDS = 10
GRID_SECTORS = 10
AXES = ("X", "Y", "Z")


def directions(X, centre):
    V = np.asarray(X, dtype=float) - np.asarray(centre, dtype=float)
    n = np.linalg.norm(V, axis=1)
    keep = n > 0
    return V[keep] / n[keep][:, None]


def octant(U):
    """AN012 bin index 0-7 of each direction: bit 0 x<0, bit 1 y<0, bit 2 z<0."""
    return (U[:, 0] < 0).astype(int) + 2 * (U[:, 1] < 0) + 4 * (U[:, 2] < 0)


def grid_cell(U):
    band = np.clip(((U[:, 2] + 1.0) / 2.0 * GRID_BANDS).astype(int), 0, GRID_BANDS - 1)
    phi = np.arctan2(U[:, 1], U[:, 0])
    sector = np.clip(((phi + np.pi) / (2 * np.pi) * GRID_SECTORS).astype(int), 0, GRID_SECTORS - 1)
    return band * GRID_SECTORS + sector


def cell_centre(cell):
    band, sector = divmod(int(cell), GRID_SECTORS)
    z = -1.0 + (band + 0.5) * 2.0 / GRID_BANDS
    phi = -np.pi + (sector + 0.5) * 2 * np.pi / GRID_SECTORS
    r = np.sqrt(max(0.0, 1 - z * z))
    return np.array([r * np.cos(phi), r * np.sin(phi), z])


def coverage(X, centre, min_per_bin=1):
    """A dict: ``bins`` (8 counts), ``bins_filled``, ``grid_filled_pct``, ``gaps_pct``, ``missing`` and
    ``suggestion`` (the direction least seen, and what to do about it)."""
    U = directions(X, centre)
    bins = np.bincount(octant(U), minlength=8) if len(U) else np.zeros(8, int)
    cells = np.bincount(grid_cell(U), minlength=GRID_BANDS * GRID_SECTORS) if len(U) else \
        np.zeros(GRID_BANDS * GRID_SECTORS, int)
    filled = int(np.sum(cells > 0))
    out = {
        "bins": [int(b) for b in bins],
        "bins_filled": int(np.sum(bins >= min_per_bin)),
        "grid_filled_pct": 100.0 * filled / len(cells),
        "gaps_pct": 100.0 * (len(cells) - filled) / len(cells),
    }
    out.update(suggest(U, cells))
    return out


def suggest(U, cells=None):
    """The least-seen direction (a unit vector in the sensor frame) and a sentence for a person."""
    if len(U) == 0:
        return {"missing": None, "suggestion": "no samples yet: turn the device slowly in every direction"}
    if cells is None:
        cells = np.bincount(grid_cell(U), minlength=GRID_BANDS * GRID_SECTORS)
    empty = [c for c in range(len(cells)) if cells[c] == 0]
    if not empty:
        return {"missing": None, "suggestion": "every direction seen; keep turning calmly to add more"}
    # the empty cell farthest from every sample
    centres = np.array([cell_centre(c) for c in empty])
    nearest = np.max(centres @ U.T, axis=1)
    d = centres[int(np.argmin(nearest))]
    return {"missing": [float(v) for v in d], "suggestion": advice(U, d)}


def advice(U, missing):
    """Which way to turn: about an axis perpendicular to the missing direction and the data's mean.
    The missing direction is a cell of the grid, finer than AN012's bins: with every bin filled it is
    still where the field has been seen least, not where it was never seen."""
    k = int(np.argmax(np.abs(missing)))
    sign = "+" if missing[k] > 0 else "-"
    others = [AXES[i] for i in range(3) if i != k]
    return ("the field has been seen least near the sensor's {}{} axis: turn the device about its {} or {} "
            "axis until that axis points along the field (north and down)".format(sign, AXES[k], *others))


PLANAR_SPREAD = 0.06             # std of the directions along the ring's axis: a few degrees of tilt


def plane_axis(U):
    """The axis of the ring the directions lie on (planar motion: a cone about it), or None.

    A ring has almost no spread along its axis and a wide one around it; a cap spreads along its
    axis too."""
    if len(U) < 3:
        return None
    w, V = np.linalg.eigh(np.cov(U.T))
    if w[0] < PLANAR_SPREAD ** 2 and w[1] > 0.3 * w[2]:
        return V[:, 0]
    return None


SWEEP_RESOLUTION = 0.03   # directions in cells of 0.03 (under 2 deg): one of each cell compared, pair by pair
SWEEP_FULL_DEG = 179.0    # two directions this far apart are opposite at that resolution: 180 deg


class Sweep:
    """How far the field's direction has turned in the device's frame: the largest angle between two
    directions seen, each cell of SWEEP_RESOLUTION (the directions rounded) stood for by the first
    direction seen in it, so within a cell's size of exact (SWEEP_FULL_DEG or more is 180: opposite
    directions, and no pair need be compared further). Samples are added as they
    come (``add``) and the angle only grows, so that a live line never goes back and the last one is
    the verdict's (``sweep_deg`` is this on all the samples at once)."""

    CHUNK = 1024
    _SPAN = 2 * int(round(1.0 / SWEEP_RESOLUTION)) + 3     # rounded components, shifted to 0 .. _SPAN - 1

    def __init__(self):
        self.points = np.zeros((0, 3))
        self.keys = np.zeros(0, np.int64)
        self.min_dot = 1.0

    def add(self, X):
        X = np.asarray(X, float).reshape(-1, 3)
        n = np.linalg.norm(X, axis=1)
        X = X[n > 0] / n[n > 0][:, None]
        if not len(X):
            return self
        rounded = np.round(X / SWEEP_RESOLUTION).astype(np.int64)
        shifted = rounded + self._SPAN // 2
        keys, first = np.unique((shifted[:, 0] * self._SPAN + shifted[:, 1]) * self._SPAN + shifted[:, 2],
                                return_index=True)
        fresh = ~np.isin(keys, self.keys)
        self.keys = np.union1d(self.keys, keys[fresh])
        U = X[first[fresh]]     # the first direction seen in each cell of the rounding stands for it
        for start in range(0, len(U), self.CHUNK):
            if self.min_dot <= -1.0:
                break
            chunk = U[start:start + self.CHUNK]
            everything = np.vstack([self.points, U[:start + self.CHUNK]])
            self.min_dot = min(self.min_dot, float(np.min(chunk @ everything.T)))
            if self.min_dot <= -np.cos(np.radians(180.0 - SWEEP_FULL_DEG)):
                self.min_dot = -1.0
        self.points = np.vstack([self.points, U])
        return self

    @property
    def degrees(self):
        return float(np.degrees(np.arccos(np.clip(self.min_dot, -1.0, 1.0))))


def sweep_deg(X):
    """The angle through which the field's direction moved (``Sweep`` of all of ``X``)."""
    return Sweep().add(X).degrees
