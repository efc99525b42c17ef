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

The residuals: ``|C (m - B)| - F`` for every sample and ``down . C (m - B) - F sin I`` for those
with a trusted vertical. Both carry the same magnetometer noise n, as C passes it on (``U . C n`` and
``down . C n``: correlated as the field's dip makes them), and the vertical one the tilt error too,
counted once per correlation time; each sample's pair is whitened by that 2 x 2 covariance. The
covariance depends on C, and the whitening is differentiated with the residuals (Sampson's
distance, the approximated maximum likelihood): weighted at a fixed C, the fit could lower its cost
by turning C where the noise enters, the bias of errors in variables. On a ring of headings at small
tilts, where a combination of the vertical terms hardly changes the fit, that bias reached 5 to 8
of the fit's own sigmas and more than a degree of heading on a device model we did not write.

A vehicle in a turn accelerates towards the turn's centre, and over a turn the accelerometer's
vertical leans with it: ``a = w x u``, w the turn rate about the vertical and u the velocity in the
sensor frame (constant: a vehicle goes where it points, level). Two columns ``u_x``, ``u_y`` (m/s,
levelled: along the vertical u would not lean it, and cannot be seen) take that out of the vertical
equation; they are fitted with the rest, and turns both ways tell them from the calibration (their
sign follows the turn's). Two nuisance columns follow: the reference's strength and dip, whose own
errors are propagated, not fitted. Parameters the information test does not support are held
towards the prior (register 23 as found) by their plausible range (``PRIOR_SIGMA``); the others are
free.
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
    """The whitened residuals and their Jacobian (NAMES, then u, strength and dip) at (C, B).
    ``sigma_n`` is the magnetometer's noise (Gauss, per axis); ``tilt`` the trusted rows' tilt error
    in Gauss (F cos I times the tilt's sigma)."""

    def __init__(self, X, trusted, down, tilt, per_look, F, dip, turn=None):
        self.X, self.trusted, self.down, self.F, self.dip = X, trusted, down, F, dip
        self.tilt, self.per_look = tilt, per_look
        self.turn = np.zeros_like(down) if turn is None else turn   # the turn rate about the vertical (rad/s), trusted rows
        self.u = np.zeros(3)
        self.velocity_information = None   # 2 x 2: the lean fit's on the velocity left (None: VELOCITY_RANGE)
        self.renoise(None, None)

    def vertical_rows(self):
        """How many rows the vertical equation counts for: each sample counted as ``per_look`` says,
        against the fewest per look (a heading held long counts as one look)."""
        look = np.asarray(self.per_look, float) * np.ones(len(self.down))
        return float(np.sum(np.min(look) / look)) if len(look) else 0.0

    def renoise(self, C, B, noise=None):
        """The magnetometer's noise from the norm's residuals at (C, B) (or as given): each residual
        over the gain by which C passes the noise to it."""
        if noise is None and C is not None:
            Z = (self.X - B) @ C.T
            n = np.linalg.norm(Z, axis=1)
            noise = float(np.std((n - self.F) / np.linalg.norm((Z / n[:, None]) @ C, axis=1)))
        self.sigma_n = max(noise, 1e-5) if noise is not None else 1e-3

    def _noise(self, Z, n, C):
        """What whitens each sample's pair at (Z = C (m - B), n = |Z|, C): the noise's gains
        (r1 = gu . n, r2 = gd . n) and the pair's covariance."""
        U, t, s2 = Z / n[:, None], self.trusted, self.sigma_n ** 2
        gu, gd = U @ C, self.down @ C
        a11, a12 = s2 * _dot(gu, gu), s2 * _dot(gu[t], gd)
        k = a12 / a11[t]
        rest = s2 * _dot(gd, gd) + self.tilt ** 2 * self.per_look - a12 * k
        return U, gu, gd, a11, a12, k, rest

    def _whitening_change(self, noise, n, C, dz, dC):
        """The change of (a, k, e) (the whitened pair is a r1 and e (r2 - k r1)) along a parameter
        that changes Z by ``dz`` and C (at ``C``) by ``dC``."""
        U, gu, gd, a11, a12, k, rest = noise
        t, s2 = self.trusted, self.sigma_n ** 2
        dU = (dz - U * _dot(U, dz)[:, None]) / n[:, None]
        dgu, dgd = U @ dC + dU @ C, self.down @ dC
        d11 = 2.0 * s2 * _dot(gu, dgu)
        d12 = s2 * (_dot(dgu[t], gd) + _dot(gu[t], dgd))
        dk = (d12 - k * d11[t]) / a11[t]
        drest = 2.0 * s2 * _dot(gd, dgd) - d12 * k - a12 * dk
        return -0.5 * d11 / a11 ** 1.5, dk, -0.5 * drest / rest ** 1.5

    def _lean(self, V):
        """What turning leans into the vertical equation, per unit of u, for trusted rows ``V`` of Z
        (or of its change): the field across the vertical, crossed with the turn, over g."""
        return np.cross(V - _dot(V, self.down)[:, None] * self.down, self.turn) / GRAVITY

    def jacobian(self, C, B):
        Y = self.X - B
        Z = Y @ C.T
        n = np.sqrt(_dot(Z, Z))
        t, Zv, sI, cI = self.trusted, Z[self.trusted], math.sin(self.dip), math.cos(self.dip)
        lean = self._lean(Zv)
        r1, r2 = n - self.F, _dot(Zv, self.down) + lean @ self.u - self.F * sI
        noise = self._noise(Z, n, C)
        U, a, k, e = noise[0], 1.0 / np.sqrt(noise[3]), noise[5], 1.0 / np.sqrt(noise[6])
        def whiten(j1, j2):
            return np.concatenate([a * j1, e * (j2 - k * j1[t])])
        columns = []
        for name in NAMES:
            dB, dC = direction(name, C)
            dz = Y @ dC.T - C @ dB
            da, dk, de = self._whitening_change(noise, n, C, dz, dC)
            dv = dz[t]
            columns.append(whiten(_dot(U, dz), _dot(self.down, dv) + self._lean(dv) @ self.u) +
                           np.concatenate([da * r1, de * (r2 - k * r1[t]) - e * dk * r1[t]]))
        for j in range(len(MOTION)):
            columns.append(whiten(np.zeros(len(n)), lean[:, j]))
        ones = np.ones(len(Zv))
        columns.append(whiten(-np.ones(len(n)), -sI * ones))
        columns.append(whiten(np.zeros(len(n)), -self.F * cI * ones))
        return whiten(r1, r2), np.column_stack(columns)


def _dot(a, b):
    """Row by row dot products of two N x 3 arrays."""
    return np.einsum("ij,ij->i", a, b)


def _step(problem, C, B, p, delta):
    for name, d in zip(NAMES, delta):
        dB, dC = direction(name, C)
        C, B = C + d * dC, B + d * dB
    problem.u = np.r_[p[len(NAMES):] + delta[len(NAMES):], 0.0]
    return C, B, p + delta


def prior_weight(held):
    """The prior's weights (1 / sigma) on the twelve and the velocity: those ``held`` by PRIOR_SIGMA,
    the others by LOOSE times it, the velocity by VELOCITY_RANGE."""
    return np.concatenate([np.where(held, 1.0, 1.0 / LOOSE) / PRIOR_SIGMA, np.full(len(MOTION), 1.0 / VELOCITY_RANGE)])


def _prior_matrix(held, information):
    """The prior's information on the twelve and the velocity: diagonal for the twelve
    (``prior_weight``), ``information`` (2 x 2, the lean fit's) or VELOCITY_RANGE for the velocity."""
    k = len(NAMES)
    out = np.diag(prior_weight(held) ** 2)
    if information is not None:
        out[k:, k:] = information
    return out


def solve(problem, C, B, held):
    """Levenberg-Marquardt from (C, B) = the prior; the parameters ``held`` (a boolean mask) are
    pulled towards the prior by PRIOR_SIGMA, the others by LOOSE times that; the velocity is fitted too
    (``problem.u``), towards zero by ``problem.velocity_information`` (the lean fit's: the lean it
    found is out of the accelerometer already). Returns (C, B, p: the change from the prior)."""
    k = len(NAMES) + len(MOTION)
    prior = _prior_matrix(held, problem.velocity_information)
    p = np.concatenate([np.zeros(len(NAMES)), problem.u[:len(MOTION)]])
    def cost_of(r, p):
        return float(r @ r) + float(p @ prior @ p)
    r, J = problem.jacobian(C, B)
    cost, lam = cost_of(r, p), 1e-4
    for _ in range(ITERATIONS):
        A = J[:, :k].T @ J[:, :k] + prior
        g = J[:, :k].T @ r + prior @ p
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


def marginal(H, information=None):
    """The information on the twelve and the two nuisance columns with the velocity fitted beside
    them (its columns taken out by the Schur complement; ``information``, the lean fit's, or
    VELOCITY_RANGE as its prior)."""
    k, m = len(NAMES), len(MOTION)
    keep = np.r_[0:k, k + m:H.shape[0]]
    Hmm = H[k:k + m, k:k + m] + (np.eye(m) / VELOCITY_RANGE ** 2 if information is None else information)
    Hkm = H[np.ix_(keep, np.arange(k, k + m))]
    return H[np.ix_(keep, keep)] - Hkm @ np.linalg.solve(Hmm, Hkm.T)


def velocity_sigma(JtJ, held, information=None):
    """The velocity's standard deviation (m/s, each levelled axis) with the twelve fitted beside it,
    from the information ``JtJ`` of every column (``Problem.jacobian``'s)."""
    k, m = len(NAMES), len(MOTION)
    return np.sqrt(np.diag(np.linalg.inv(JtJ[:k + m, :k + m] + _prior_matrix(held, information)))[k:])


def ideal_information(problem, C, rows_n, rows_v):
    """The information full-sphere data of the same size and noise (and the same two equations)
    would give, at C."""
    rotations = attitude_grid()[0]
    unit = np.array([math.cos(problem.dip), 0.0, math.sin(problem.dip)])
    Z = problem.F * np.einsum("aji,j->ai", rotations, unit)
    a = len(Z)
    ideal = Problem(Z @ np.linalg.inv(C).T, np.ones(a, bool), rotations[:, 2, :],
                    np.full(a, float(np.median(problem.tilt))), float(np.min(problem.per_look)), problem.F, problem.dip)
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
    A = H[:k, :k] + np.diag(prior_weight(held)[:k] ** 2)
    inverse = np.linalg.inv(A)
    leak = -inverse @ H[:k, k:]
    return inverse + (leak * np.asarray(reference_sigma) ** 2) @ leak.T


def to_heading_parameters(C_levelled, Q, C_body, heading_names):
    """The linear map from changes of NAMES (levelled frame, at C_levelled) to changes of
    ``heading_names`` (``fit.heading_sigma_deg``'s: B_k, symmetric C_kl, rot_k; sensor frame, at C_body)."""
    def vec(dB, dC):
        return np.concatenate([dB, np.ravel(dC)])
    ours = np.column_stack([vec(Q.T @ dB, Q.T @ dC @ Q) for dB, dC in (direction(n, C_levelled) for n in NAMES)])
    return np.linalg.solve(_heading_basis(C_body, heading_names), ours)


def heading_parameters_of(dB, dC, C_body, heading_names):
    """A change (dB, dC) of B and C (sensor frame, at C_body) in ``heading_names``' parameters."""
    return np.linalg.solve(_heading_basis(C_body, heading_names), np.concatenate([dB, np.ravel(dC)]))


def _heading_basis(C_body, heading_names):
    """12 x 12: the changes of (B, C) (B, then C row by row) of a unit change of each of ``heading_names``."""
    def vec(dB, dC):
        return np.concatenate([dB, np.ravel(dC)])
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
    return np.column_stack(theirs)
