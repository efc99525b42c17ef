"""The envelope fit's model: two equations per sample, twelve parameters, and what the data support.

Everything here is in the *levelled* frame, the sensor frame turned so that the mean vertical is
its z axis (``levelling``): there the parameters mean what a vehicle's motion can and cannot see.

- ``B_x``, ``B_y``, ``B_z``: the offsets (hard iron);
- ``C_xx``, ``C_yy``, ``C_xy``: the soft iron in the plane of the turns (symmetric), seen by the norm
  as the vehicle goes round;
- ``rot_z``: a rotation about the vertical, a heading offset: seen only through the tilts (the
  vertical equation), so a car's small tilts may leave it to the prior;
- ``C_xz``, ``C_yz``, ``C_zz``: C's column along the vertical. With small tilts the field's vertical
  part hardly changes, so this column does what B does: only the tilts tell them apart;
- ``C_zx``, ``C_zy``: C's row along the vertical, seen by the vertical equation as the heading turns.

The residuals, weighted: ``|C (m - B)| - F`` for every sample (the magnetometer's noise) and
``down . C (m - B) - F sin I`` for those with a trusted vertical (the noise, and the tilt error
counted once per correlation time). A vehicle in a turn accelerates towards the turn's centre, and
over a turn the accelerometer's vertical leans with it: ``a = w x u``, w the turn rate about the
vertical and u the velocity in the sensor frame (constant: a vehicle goes where it points, level).
Two columns ``u_x``, ``u_y`` (m/s, levelled: along the vertical u would not lean it, and cannot be
seen) take that out of the vertical equation; they are fitted with
the rest, and turns both ways tell them from the calibration (their sign follows the turn's). Two
nuisance columns follow: the reference's strength and dip, whose own errors are propagated, not
fitted. Parameters the information test does not
support are held towards the prior (register 23 as found) by their plausible range
(``PRIOR_SIGMA``); the others are free.
"""

import math

import numpy as np

from ..errors import RejectedError
from ..geometry import attitude_grid
from .fit import MAX_DILUTION

NAMES = ("B_x", "B_y", "B_z", "C_xx", "C_yy", "C_xy", "rot_z", "C_xz", "C_yz", "C_zz", "C_zx", "C_zy")
MOTION = ("u_x", "u_y")           # the velocity, m/s, in the levelled frame: a vehicle moves level
GRAVITY = 9.80665
VELOCITY_RANGE = 30.0             # m/s: how fast a vehicle may go, as a (loose) prior on u
#: the plausible error of a parameter the data do not support (1 sigma): the plausible hard and soft
#: iron, and a magnetometer mounted up to a few degrees rotated
PRIOR_SIGMA = np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.06, math.radians(2.0), 0.06, 0.06, 0.1, 0.06, 0.06])
ITERATIONS = 30
LOOSE = 10.0                     # the parameters the data support are held too, by ten times their range:
                                 # nothing wanders off along a direction the data hardly see
_E = np.eye(3)


def levelling(down):
    """The rotation Q (sensor -> levelled) that takes the mean of ``down`` to +z."""
    d = np.mean(down, axis=0)
    d /= np.linalg.norm(d)
    axis = np.cross(d, _E[2])
    s, c = np.linalg.norm(axis), float(d[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.cross(np.eye(3), axis / s)
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def direction(name, C):
    """(dB, dC) of a unit change of parameter ``name`` at C."""
    dB, dC = np.zeros(3), np.zeros((3, 3))
    if name.startswith("B_"):
        dB["xyz".index(name[2])] = 1.0
    elif name == "rot_z":
        dC = np.cross(_E[2], C.T).T              # [e_z]x C
    else:
        k, l = "xyz".index(name[2]), "xyz".index(name[3])
        dC[k, l] = 1.0
        if name == "C_xy":
            dC[l, k] = 1.0
    return dB, dC


class Problem:
    """The weighted residuals and their Jacobian (NAMES, then strength and dip) at (C, B)."""

    def __init__(self, X, trusted, down, tilt, per_look, F, dip, turn=None):
        self.X, self.trusted, self.down, self.F, self.dip = X, trusted, down, F, dip
        self.tilt, self.per_look = tilt, per_look
        self.turn = np.zeros_like(down) if turn is None else turn   # the turn rate about the vertical (rad/s), trusted rows
        self.u = np.zeros(3)
        self.renoise(None, None)

    def renoise(self, C, B, noise=None):
        """The magnetometer's noise from the norm's residuals at (C, B) (or as given)."""
        if noise is None:
            noise = 1e-3 if C is None else max(float(np.std(np.linalg.norm((self.X - B) @ C.T, axis=1) - self.F)), 1e-5)
        self.sigma_n = noise
        self.sigma_v = np.sqrt(noise ** 2 + self.tilt ** 2 * self.per_look)

    def jacobian(self, C, B):
        Y = self.X - B
        Z = Y @ C.T
        n = np.linalg.norm(Z, axis=1)
        U = Z / n[:, None]
        Zv, sI, cI = Z[self.trusted], math.sin(self.dip), math.cos(self.dip)
        lean = np.cross(Zv - np.sum(Zv * self.down, axis=1)[:, None] * self.down, self.turn) / GRAVITY
        r = np.concatenate([(n - self.F) / self.sigma_n,
                            (np.sum(Zv * self.down, axis=1) + lean @ self.u - self.F * sI) / self.sigma_v])
        columns = []
        for name in NAMES:
            dB, dC = direction(name, C)
            dz = Y @ dC.T - C @ dB
            columns.append(np.concatenate([np.sum(U * dz, axis=1) / self.sigma_n,
                                           np.sum(self.down * dz[self.trusted], axis=1) / self.sigma_v]))
        for k in range(len(MOTION)):
            columns.append(np.concatenate([np.zeros(len(n)), lean[:, k] / self.sigma_v]))
        ones = np.ones(len(Zv))
        columns.append(np.concatenate([-np.ones(len(n)) / self.sigma_n, -sI * ones / self.sigma_v]))
        columns.append(np.concatenate([np.zeros(len(n)), -self.F * cI * ones / self.sigma_v]))
        return r, np.column_stack(columns)


def _step(problem, C, B, p, delta):
    for name, d in zip(NAMES, delta):
        dB, dC = direction(name, C)
        C, B = C + d * dC, B + d * dB
    problem.u = np.r_[p[len(NAMES):] + delta[len(NAMES):], 0.0]
    return C, B, p + delta


def solve(problem, C, B, held):
    """Levenberg-Marquardt from (C, B) = the prior; the parameters ``held`` (a boolean mask) are
    pulled towards the prior by PRIOR_SIGMA, the others by LOOSE times that; the velocity is fitted too
    (``problem.u``). Returns (C, B, p: the change from the prior)."""
    k = len(NAMES) + len(MOTION)
    weight = np.concatenate([np.where(held, 1.0, 1.0 / LOOSE) / PRIOR_SIGMA, np.full(len(MOTION), 1.0 / VELOCITY_RANGE)])
    p = np.concatenate([np.zeros(len(NAMES)), problem.u[:len(MOTION)]])
    def cost_of(r, p):
        return float(r @ r) + float(np.sum((weight * p) ** 2))
    r, J = problem.jacobian(C, B)
    cost, lam = cost_of(r, p), 1e-4
    for _ in range(ITERATIONS):
        A = J[:, :k].T @ J[:, :k] + np.diag(weight ** 2)
        g = J[:, :k].T @ r + weight ** 2 * p
        delta = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
        C2, B2, p2 = _step(problem, C, B, p, delta)
        r2, J2 = problem.jacobian(C2, B2)
        cost2 = cost_of(r2, p2)
        if not cost2 < cost:
            problem.u = np.r_[p[len(NAMES):], 0.0]
        if cost2 < cost:
            done = cost - cost2 < 1e-10 * cost
            C, B, p, r, J, cost, lam = C2, B2, p2, r2, J2, cost2, lam / 10
            if done:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    problem.u = np.r_[p[len(NAMES):], 0.0]
    return C, B, p[:len(NAMES)]


def marginal(H):
    """The information on the twelve and the two nuisance columns with the velocity fitted beside
    them (its columns taken out by the Schur complement; VELOCITY_RANGE as its prior)."""
    k, m = len(NAMES), len(MOTION)
    keep = np.r_[0:k, k + m:H.shape[0]]
    Hmm = H[k:k + m, k:k + m] + np.eye(m) / VELOCITY_RANGE ** 2
    Hkm = H[np.ix_(keep, np.arange(k, k + m))]
    return H[np.ix_(keep, keep)] - Hkm @ np.linalg.solve(Hmm, Hkm.T)


def ideal_information(problem, C, rows_n, rows_v):
    """The information full-sphere data of the same size and noise (and the same two equations)
    would give, at C."""
    rotations = attitude_grid()[0]
    unit = np.array([math.cos(problem.dip), 0.0, math.sin(problem.dip)])
    Z = problem.F * np.einsum("aji,j->ai", rotations, unit)
    a = len(Z)
    ideal = Problem(Z @ np.linalg.inv(C).T, np.ones(a, bool), rotations[:, 2, :],
                    np.full(a, float(np.median(problem.tilt))), problem.per_look, problem.F, problem.dip)
    ideal.renoise(None, None, problem.sigma_n)
    _, J = ideal.jacobian(C, np.zeros(3))
    weights = np.concatenate([np.full(a, rows_n / a), np.full(a, rows_v / a)])
    return marginal((J * weights[:, None]).T @ J)


def _inverse(H):
    try:
        out = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return None
    return out if np.all(np.isfinite(out)) and np.all(np.diag(out) > 0) else None


def select(H, H_ideal, held=None):
    """The information test (``fit.MAX_DILUTION``) on the twelve: (supported mask, dilution of each).

    A parameter's dilution is its standard deviation, the others free, over what full-sphere data
    would give. While one fails, the worst is left to the prior, the offsets last: of a hard iron and
    C's column along the vertical, which the data tell apart only by the tilts, the column (a hard
    iron is what every calibrator fits, and the soft iron's plausible range is the narrower). Those
    ``held`` already are judged as held."""
    k = len(NAMES)
    free = [i for i in range(k) if held is None or not held[i]]
    dilution = np.full(k, math.inf)
    while free:
        index = np.ix_(free, free)
        cov, ideal = _inverse(H[index]), _inverse(H_ideal[index])
        if ideal is None:
            raise RejectedError("the reference leaves a vehicle's hard and soft iron unobservable even from a sphere")
        ratio = np.sqrt(np.diag(cov) / np.diag(ideal)) if cov is not None else np.full(len(free), math.inf)
        dilution[free] = ratio
        if cov is not None and np.max(ratio) <= MAX_DILUTION:
            break
        if cov is None:   # singular: judge by the information alone, against its plausible range
            ratio = 1.0 / np.sqrt(np.maximum(np.diag(H[index]), 1e-300)) / PRIOR_SIGMA[free]
        soft = [j for j, i in enumerate(free) if i >= 3]      # the offsets go last (every calibrator fits them)
        pick = soft if soft else list(range(len(free)))
        free.pop(pick[int(np.argmax(ratio[pick]))])
    supported = np.zeros(k, bool)
    supported[free] = True
    return supported, dilution


def covariance(H, held, reference_sigma):
    """The twelve's covariance: the data and the prior (on those held), and, propagated through the
    fit, the reference's own error (strength in Gauss, dip in radians)."""
    k = len(NAMES)
    A = H[:k, :k] + np.diag(np.where(held, 1.0, 1.0 / LOOSE ** 2) / PRIOR_SIGMA ** 2)
    inverse = np.linalg.inv(A)
    leak = -inverse @ H[:k, k:]
    return inverse + (leak * np.asarray(reference_sigma) ** 2) @ leak.T


def to_heading_parameters(C_levelled, Q, C_body, heading_names):
    """The linear map from changes of NAMES (levelled frame, at C_levelled) to changes of
    ``heading_names`` (``fit.heading_sigma_deg``'s: B_k, symmetric C_kl, rot_k; sensor frame, at C_body)."""
    def vec(dB, dC):
        return np.concatenate([dB, np.ravel(dC)])
    ours = np.column_stack([vec(Q.T @ dB, Q.T @ dC @ Q) for dB, dC in (direction(n, C_levelled) for n in NAMES)])
    theirs = []
    for name in heading_names:
        dB, dC = np.zeros(3), np.zeros((3, 3))
        if name.startswith("B_"):
            dB["xyz".index(name[2])] = 1.0
        elif name.startswith("rot_"):
            dC = np.cross(_E["xyz".index(name[4])], C_body.T).T
        else:
            k, l = "xyz".index(name[2]), "xyz".index(name[3])
            dC[k, l] = dC[l, k] = 1.0
        theirs.append(vec(dB, dC))
    return np.linalg.solve(np.column_stack(theirs), ours)
