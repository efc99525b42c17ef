"""The envelope fit: hard and soft iron from a vehicle's turns, valid over the attitudes it takes.

A vehicle turns through every heading but tilts only within a band, so its magnetometer sees the
field from a ring of directions, not the sphere: the norm alone cannot tell the field's vertical
part from the hard and soft iron along the vertical. With the vertical known (``vertical.py``, gyro
and accelerometer) and the local field as a reference (``vnhost.reference``: strength F and dip I),
each sample gives two equations, not one: the norm ``|C (m - B)| = F`` and the vertical component
``down . C (m - B) = F sin I``.

The model is the full one, m_comp = C (m - B) with C any matrix near identity, in twelve
parameters that say what a vehicle's motion can show (``envelope_model``, in a frame levelled to
the mean vertical): the offsets, the soft iron in the plane of the turns, a rotation about the
vertical, and C's column and row along the vertical. Where the field's vertical part hardly
changes (small tilts), C's column along the vertical and B do the same thing. Which of the twelve
the data support is decided by the full fit's own information test (``fit.MAX_DILUTION``): a
parameter's standard deviation over what full-sphere data of the same size and noise (and the same
two equations) would give. Those that fail are held towards the prior (register 23 as found) by
their plausible range, the worst first, the offsets last; the others are fitted freely and absorb
what the held ones leave, so a combination the data do see (the vertical offset traded against the
vertical scale) is still fitted. Every parameter is reported with its dilution and why it was
estimated or held. The accelerometer's lean in turns is fitted and taken out (``without_lean``),
and the gyro is judged by the field's turn (``gyro_agrees``).

The heading error the solution is predicted to leave is computed over the envelope's attitudes
(any heading, roll and pitch within the ranges seen), from the estimated parameters' covariance
and, propagated through the fit, the plausible error of those kept and of the reference itself.
Headings at attitudes outside the envelope are not covered. The vertical's error is correlated over
``correlation_seconds``: the fit counts each sample's share of it once per correlation time, and
a straight's heading held once however long it is held (``heading_looks``).
"""

import copy
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import NotEnoughDataError, RejectedError
from ..geometry import matrix_from_ypr
from .lean import GRAVITY, STRAIGHT_DPS, Lean, fit_lean, rates as course_rates
from .fit import DEFAULT_DIP_DEG, MAX_DILUTION, PREDICTION_SIGMAS, heading_sigma_deg, planar_offsets
from . import envelope_model as model
from .data import Samples
from .stillness import accel_down, turn_rate
from .stillness import GYRO_SCALE_TOLERANCE
from .vertical import vertical as find_vertical

#: the parameters of ``fit.heading_sigma_deg`` the prediction is expressed in (the fit's own: ``envelope_model``)
HEADING_PARAMETERS = ("B_x", "B_y", "B_z", "C_xx", "C_yy", "C_zz", "C_xy", "C_xz", "C_yz", "rot_x", "rot_y", "rot_z")
MIN_SAMPLES = 60
LEAN_ROUNDS = 8                  # the lean of the vertical in turns: fitted and taken out this many times at most
LEAN_TOLERANCE = 0.03            # m/s: ... or until it changes the velocity by less than this,
LEAN_SIGNIFICANCE = 2.0          # ... or by less than this many of the fit's sigmas (noise, not lean)
MAX_SECANT = 5.0                 # the next round's velocity goes at most this far along the last change
MIN_GYRO_TURN_DEG = 90.0         # the gyro is judged against the field's turn once it has turned this far
ENVELOPE_PERCENTILE = 0.5        # the roll and pitch ranges seen: between these percentiles (and 100 - it)
MIN_HALF_RANGE_DEG = 1.0         # an envelope never narrower than this (the grid's roll and pitch)
HEADING_SECTOR_DEG = 30.0        # the vertical's error repeats while the heading is held: a stretch within this of one
                                 # heading is one look at it at most (its bias 30 deg apart agrees to cos 30 = 0.87)
NOT_COVERED = ("headings at roll or pitch outside this envelope are not covered: what is said holds over the "
               "attitudes the vehicle took in this run")


@dataclass(frozen=True)
class Envelope:
    roll_deg: float              # half-range of roll seen, about its centre
    pitch_deg: float
    roll_centre_deg: float = 0.0
    pitch_centre_deg: float = 0.0

    def grid(self, fine=False):
        return envelope_grid(self.roll_deg, self.pitch_deg, self.roll_centre_deg, self.pitch_centre_deg,
                             10.0 if fine else 30.0, 5 if fine else 2)

    def max_tilt_deg(self):
        return math.hypot(abs(self.roll_centre_deg) + self.roll_deg, abs(self.pitch_centre_deg) + self.pitch_deg)

    @classmethod
    def from_json(cls, data):
        """The Envelope a report's ``envelope`` (``to_json``) names."""
        return cls(data["roll_deg"], data["pitch_deg"], data["roll_centre_deg"], data["pitch_centre_deg"])

    def to_json(self):
        return {"roll_deg": round(self.roll_deg, 2), "pitch_deg": round(self.pitch_deg, 2),
                "roll_centre_deg": round(self.roll_centre_deg, 2) + 0.0, "pitch_centre_deg": round(self.pitch_centre_deg, 2) + 0.0,
                "headings": "all", "note": NOT_COVERED}


@functools.lru_cache(maxsize=32)
def envelope_grid(roll_deg, pitch_deg, roll_centre_deg=0.0, pitch_centre_deg=0.0, yaw_step=30.0, steps=2):
    """Attitudes (rotations, tilts, yaws) as ``geometry.attitude_grid`` gives them, over an envelope:
    every heading in ``yaw_step`` degrees, roll and pitch at 2 ``steps`` + 1 values across their ranges."""
    rotations, tilts, yaws = [], [], []
    rolls = np.radians(roll_centre_deg + np.linspace(-roll_deg, roll_deg, 2 * steps + 1))
    pitches = np.radians(pitch_centre_deg + np.linspace(-pitch_deg, pitch_deg, 2 * steps + 1))
    for yaw in np.radians(np.arange(0.0, 360.0, yaw_step)):
        for pitch in pitches:
            for roll in rolls:
                rotations.append(matrix_from_ypr(yaw, pitch, roll))
                tilts.append(matrix_from_ypr(0.0, pitch, roll))
                yaws.append(yaw)
    return np.array(rotations), np.array(tilts), np.array(yaws)


def envelope_seen(down):
    """The Envelope of the vertical directions ``down`` (N x 3, sensor frame): roll and pitch ranges."""
    down = np.asarray(down, float)
    roll = np.degrees(np.arctan2(down[:, 1], down[:, 2]))
    pitch = np.degrees(np.arcsin(np.clip(-down[:, 0], -1.0, 1.0)))
    out = []
    for angle in (roll, pitch):
        lo, hi = np.percentile(angle, [ENVELOPE_PERCENTILE, 100.0 - ENVELOPE_PERCENTILE])
        out.append((max((hi - lo) / 2.0, MIN_HALF_RANGE_DEG), (hi + lo) / 2.0))
    return Envelope(float(out[0][0]), float(out[1][0]), float(out[0][1]), float(out[1][1]))


@dataclass
class EnvelopeSolution:
    C: np.ndarray
    B: np.ndarray
    envelope: Envelope
    covariance: np.ndarray               # 12 x 12 of HEADING_PARAMETERS: estimated and kept, reference included
    parameters: dict                     # name -> {"estimated", "dilution", "reason"}
    predicted_heading_error_deg: float   # PREDICTION_SIGMAS sigma, worst attitude of the envelope
    heading_sigma_deg: np.ndarray        # 1 sigma per attitude of envelope.grid()
    noise: float
    samples_used: int
    dip_deg: float
    strength: float
    notes: list = field(default_factory=list)
    velocity: object = field(default_factory=lambda: np.zeros(3))   # a lean.Lean, or m/s in the sensor frame: the lean of turns
    gyro_consistent: object = None       # the gyro judged by the field's turn (None: not judged)

    @property
    def lean(self):
        """The ``lean.Lean`` taken out of the accelerometer (None: the older rounds' velocity, or none)."""
        return self.velocity if isinstance(self.velocity, Lean) else None

    @property
    def complete(self):
        """Every parameter supported by the data (nothing held towards the prior)."""
        return all(p["estimated"] for p in self.parameters.values())

    def rotation_cov(self):
        return self.covariance[9:, 9:]

    def to_json(self):
        return {"C": self.C.tolist(), "B": self.B.tolist(), "envelope": self.envelope.to_json(),
                "parameters": self.parameters, "predicted_heading_error_deg": self.predicted_heading_error_deg,
                "noise": self.noise, "samples_used": self.samples_used, "notes": self.notes}


def gyro_agrees(samples, centre):
    """Whether the gyro's turn about the vertical is the turn the field shows (None: no gyro, or too
    little turning to judge). A vehicle's vertical hardly turns, so ``vertical.check_gyro`` cannot
    judge its gyro; its heading turns, and the field turns the other way about the vertical."""
    if samples.gyro is None or samples.t is None or len(samples) < MIN_SAMPLES:
        return None
    down = accel_down(samples.accel)
    h = np.asarray(samples.mag, float) - centre
    h -= np.sum(h * down, axis=1)[:, None] * down
    axis = np.mean(down, axis=0)
    e1 = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    field_turn = np.diff(np.unwrap(np.arctan2(h @ e2, h @ e1)))
    gyro_turn = turn_rate(np.asarray(samples.gyro, float)[1:], down[1:]) * np.diff(samples.t)
    if np.sum(np.abs(gyro_turn)) < math.radians(MIN_GYRO_TURN_DEG):
        return None
    scale = -float(field_turn @ gyro_turn) / float(gyro_turn @ gyro_turn)   # the field's turn is the noisier
    return abs(scale - 1.0) <= GYRO_SCALE_TOLERANCE


def without_lean(samples, velocity):
    """The samples with the acceleration of turning taken out of the accelerometer: ``velocity`` a
    ``lean.Lean`` (its course's turns and faster ones), or m/s in the sensor frame (a = w x u with w
    the rate about the vertical: the specific force is a - g)."""
    if velocity is None or (not isinstance(velocity, Lean) and not np.any(velocity)):
        return samples
    accel = np.asarray(samples.accel, float)
    down = accel_down(accel)
    if isinstance(velocity, Lean):
        lean = velocity.accel(samples.t, samples.gyro, down)
    else:
        lean = np.cross(turn_rate(samples.gyro, down)[:, None] * down, velocity)
    return Samples(samples.mag, samples.t, accel - lean, samples.gyro, samples.units)


def _levelled_information(lean, Q):
    """The lean fit's information on the velocity, in the levelled frame's x and y (2 x 2)."""
    if lean is None:
        return None
    A = Q[:2] @ lean.axes.T                   # levelled (x, y) <- the lean's axes
    cov = A @ lean.covariance @ A.T
    return np.linalg.inv(cov + 1e-12 * np.eye(2))


def heading_looks(h, per_look):
    """Per sample (``h``: the field less the offsets, levelled, in time order: its heading), how many
    samples the vertical equation's tilt part counts as one look at the vertical's error: ``per_look``
    (its correlation time), or the whole stretch in which the heading stays within HEADING_SECTOR_DEG
    of where the stretch began, where that is longer.

    What leans the vertical on a vehicle is not all white: part of it follows the tilt and the
    accelerometer (the filter's lag behind a car park's slopes, the lever arm's accelerations, the
    accelerometer's bias), and its error in the vertical equation is that tilt error times the field
    across the vertical, the same for as long as the vehicle holds its heading. Turning, the headings'
    errors turn with the field and cancel in the rotation about the vertical; held at one heading (a
    car driving straight for two minutes after its circles) they do not, and counted once per
    correlation time they pulled that rotation 1.65 deg on the literature model's car (its true
    vertical: 0.01 deg). So a heading held is one look, not minutes of them; the covariance, from the
    same weights, says so. ``_problem`` applies it where the course is straight (``lean.STRAIGHT_DPS``):
    a turn's slow reversal is where the lean is told apart, and holds its heading seconds, not minutes."""
    heading = np.unwrap(np.arctan2(h[:, 1], h[:, 0]))
    width = math.radians(HEADING_SECTOR_DEG)
    out = np.full(len(h), float(per_look))
    begin = 0
    for i in range(1, len(h) + 1):
        if i == len(h) or abs(heading[i] - heading[begin]) >= width:
            out[begin:i] = max(float(per_look), float(i - begin))
            begin = i
    return out


def _problem(samples, vert, reference, C0, B_seed, lean, Q=None):
    """(the envelope model's Problem, Q, trusted, the start Cq, Bq) for one fit with a given vertical
    (levelled by ``Q``, or by the vertical's mean)."""
    trusted = vert.trusted & np.isfinite(vert.sigma)
    if np.sum(trusted) < MIN_SAMPLES:
        raise RejectedError("the vertical could not be tracked ({} trusted samples): a vehicle's calibration needs "
                            "it".format(int(np.sum(trusted))))
    F, dip = reference.strength_g, math.radians(reference.dip_deg)
    dt = float(np.median(np.diff(samples.t))) if samples.t is not None and len(samples) > 2 else 0.025
    Q = model.levelling(vert.down[trusted]) if Q is None else Q
    down = vert.down[trusted] @ Q.T
    turn = None
    if samples.gyro is not None:   # the rate about the vertical, for the lean of the vertical in turns
        turn = turn_rate(np.asarray(samples.gyro, float)[trusted] @ Q.T, down)[:, None] * down
    X = np.asarray(samples.mag, float) @ Q.T
    per_look = max(1.0, vert.correlation_seconds / max(dt, 1e-3))
    if samples.gyro is not None and samples.t is not None and len(samples) > 2:   # a straight: its heading held
        straight = np.abs(course_rates(samples.t, samples.gyro, vert.down)[0][trusted]) < math.radians(STRAIGHT_DPS)
        per_look = np.where(straight, heading_looks(X[trusted] - Q @ B_seed, per_look), per_look)
    problem = model.Problem(X, trusted, down, F * math.cos(dip) * vert.sigma[trusted], per_look, F, dip, turn)
    information = problem.velocity_information = _levelled_information(lean, Q)
    Cq, Bq = Q @ C0 @ Q.T, Q @ B_seed
    # the offset along the vertical from the vertical equation, which is linear in it (the norm has a
    # second minimum with the vertical part of the field reversed)
    along = np.linalg.solve(Cq, np.array([0.0, 0.0, 1.0]))
    Bq = Bq + along * (float(np.mean(np.sum(((problem.X[trusted] - Bq) @ Cq.T) * problem.down, axis=1))) -
                       F * math.sin(dip)) / float(np.mean(problem.down @ (Cq @ along)))
    return problem, Q, trusted, Cq, Bq, information


def _fit(samples, vert, reference, C0, B0, B_seed, lean=None):
    """One envelope fit with a given vertical: (C, B, H, held, supported, dilution, Q, trusted,
    problem, whether the lean found is more than noise, the velocity found in the sensor frame), C
    and B in the levelled frame Q."""
    problem, Q, trusted, Cq, Bq, information = _problem(samples, vert, reference, C0, B_seed, lean)
    offsets_only = np.arange(len(model.NAMES)) >= 3
    C, B, _ = model.solve(problem, Cq, Bq, offsets_only)
    held, dilution = np.zeros(len(model.NAMES), bool), np.full(len(model.NAMES), math.inf)
    for _ in range(3):   # once held, a parameter stays held: a degenerate pair is judged where it began
        problem.renoise(C, B)
        _, J = problem.jacobian(C, B)
        JtJ = J.T @ J
        H = model.marginal(JtJ, information)
        supported, judged = model.select(H, model.ideal_information(problem, C, len(problem.X), problem.vertical_rows()),
                                         held)
        dilution = np.where(held, dilution, judged)   # a held parameter's as judged when it was first held
        if np.array_equal(held, ~supported):
            break
        held = ~supported
        C, B, _ = model.solve(problem, Cq, Bq + (Q @ (B0 - B_seed)) * held[:3], held)
    lean = bool(np.any(np.abs(problem.u[:2]) > LEAN_SIGNIFICANCE * model.velocity_sigma(JtJ, held, information)))
    return C, B, H, held, supported, dilution, Q, trusted, problem, lean, Q.T @ problem.u


def fit_envelope(samples, reference, prior=None, vert=None, lean_rounds=LEAN_ROUNDS, vert_lean=None):
    """The EnvelopeSolution for ``samples`` (a ``Samples`` with accelerometer, gyro and times) of a
    vehicle's motion, given a ``reference.Reference``; ``prior`` (C, B) is what the data do not
    support is kept from (register 23 as found; identity in its own output frame).

    The lean of the vertical in turns (``envelope_model``: a = w x u) is fitted in the vertical
    equation, then taken out of the accelerometer itself and the vertical found again, a few times:
    the gyro's blend with the accelerometer passes only part of the lean, so one fit sees part of it
    (``lean_rounds`` at most: fewer for a quick look while data come in). ``vert`` given, the vertical
    is that, and ``vert_lean`` the ``lean.Lean`` already out of it (its uncertainty the prior of the
    fit's own lean terms): a held-out fit shares the final fit's (``envelope_holdout``)."""
    if samples.accel is None:
        raise RejectedError("a vehicle's calibration needs the accelerometer (the vertical) beside the magnetometer")
    if len(samples) < MIN_SAMPLES:
        raise NotEnoughDataError("{} samples: at least {} are needed for a vehicle's calibration".format(
            len(samples), MIN_SAMPLES))
    C0, B0 = (np.eye(3), np.zeros(3)) if prior is None else (np.asarray(prior[0], float), np.asarray(prior[1], float))
    _, B_seed = planar_offsets(samples, C0, B0)
    consistent = gyro_agrees(samples, B_seed)
    lean = fit_lean(samples) if vert is None else None
    if lean is not None:   # the lean from what the turn's acceleration does not bias; its uncertainty the prior of the fit's
        used_vertical = find_vertical(without_lean(samples, lean), gyro_consistent=consistent)
        fitted = _fit(samples, used_vertical, reference, C0, B0, B_seed, lean)
        best = (fitted, lean)
    velocity, previous = np.zeros(3), None
    for _ in range(0 if lean is not None else lean_rounds if vert is None and samples.gyro is not None else 1):
        used = vert if vert is not None else find_vertical(without_lean(samples, velocity), gyro_consistent=consistent)
        fitted = _fit(samples, used, reference, C0, B0, B_seed, vert_lean if vert is not None else None)
        step = fitted[-1]                # the lean still seen with ``velocity`` taken out: none at the answer
        if previous is not None and np.linalg.norm(step) >= np.linalg.norm(previous[1]):
            break                        # no nearer: the vertical's own choices change with it (noise, not lean)
        best = (fitted, velocity)
        if np.linalg.norm(step) < LEAN_TOLERANCE or not fitted[-2]:
            break
        following = velocity + step
        if previous is not None:
            # the secant through the last two rounds: each sees a like share of the lean left (the
            # blend's), and a step that turned back has passed the answer
            dv, df = velocity - previous[0], step - previous[1]
            t = -float(previous[1] @ df) / float(df @ df) if df @ df > 0 else 0.0
            if 0.0 < t <= MAX_SECANT:
                following = previous[0] + t * dv
        previous, velocity = (velocity, step), following
    fitted, velocity = best
    C, B, H, held, supported, dilution, Q, trusted, problem, _, _ = fitted
    F = reference.strength_g
    cov = model.covariance(H, held, (reference.strength_sigma * F, math.radians(reference.dip_sigma_deg)))
    C_body, B_body = Q.T @ C @ Q, Q.T @ B
    T = model.to_heading_parameters(C, Q, C_body, HEADING_PARAMETERS)
    cov = T @ cov @ T.T
    if isinstance(velocity, Lean) and velocity.nuisance is not None:   # the quick fits too: else they stop collection on
        # a prediction the final fit then exceeds (literature boat_12dps seed 2: 1.5 quick, 1.51 final, refused)
        cov = cov + _lean_covariance(samples, velocity, used_vertical, reference, C0, B_seed, problem, C, B, held, Q, T)
    envelope = envelope_seen(problem.down @ Q)
    sigma = heading_sigma_deg(HEADING_PARAMETERS, cov, C_body, F, reference.dip_deg, grid=envelope.grid())
    parameters = {}
    for name, ok, d in zip(model.NAMES, supported, dilution):
        words = "{:.1f}".format(d) if math.isfinite(d) else "inf"
        parameters[name] = {"estimated": bool(ok), "dilution": float(d) if math.isfinite(d) else None, "reason": (
            "supported by the data (dilution {}, at most {:g})".format(words, MAX_DILUTION) if ok else
            "held towards register 23 as found: the data support it too little (dilution {}, more than {:g}); turns "
            "at larger roll and pitch would show it".format(words, MAX_DILUTION))}
    kept = [n for n in model.NAMES if not parameters[n]["estimated"]]
    notes = ["held towards register 23 (a vehicle's motion supports them too little): " + ", ".join(kept)] if kept else []
    return EnvelopeSolution(C=C_body, B=B_body, envelope=envelope, covariance=cov, parameters=parameters,
                            predicted_heading_error_deg=PREDICTION_SIGMAS * float(np.max(sigma)),
                            heading_sigma_deg=sigma, noise=problem.sigma_n, samples_used=int(len(samples)),
                            dip_deg=reference.dip_deg, strength=F, notes=notes, velocity=velocity,
                            gyro_consistent=consistent)


def _lean_covariance(samples, lean, vert, reference, C0, B_seed, problem, C, B, held, Q, T):
    """The covariance (HEADING_PARAMETERS) the lean's and the accelerometer bias's uncertainty
    (``lean.nuisance``) leave in the solution (C, B, levelled by Q, of ``problem``; ``T`` takes
    changes of the fit's parameters to HEADING_PARAMETERS): along each of its principal directions
    (one sigma) the vertical is moved as the accelerometer's change would move it, and the fit's
    linear response to the residuals' change, the same parameters held, is squared and summed. On
    circles one way the lean is constant in the sensor frame, as a tilt of the magnetometer is: the
    magnetometer cannot tell it, only the gyro's axis of turning and the accelerometer's bias can.
    The vertical ``vert`` is moved by the change whole (the gyro's blend passes a change as steady
    as these whole, a faster part in part: this errs large)."""
    values, vectors = np.linalg.eigh(lean.nuisance)
    gyro, accel = np.asarray(samples.gyro, float), accel_down(samples.accel)
    base = lean.accel(samples.t, gyro, accel)
    r0, J = problem.jacobian(C, B)
    k = len(model.NAMES) + len(model.MOTION)
    A = J[:, :k].T @ J[:, :k] + model._prior_matrix(held, problem.velocity_information)
    out = np.zeros((len(HEADING_PARAMETERS), len(HEADING_PARAMETERS)))
    for value, vector in zip(values, vectors.T):
        if value <= 0:
            continue
        moved = lean.perturbed(math.sqrt(value) * vector)
        shifted = copy.copy(vert)
        down = vert.down - (moved.accel(samples.t, gyro, accel) - base) / GRAVITY
        shifted.down = down / np.linalg.norm(down, axis=1)[:, None]
        other = _problem(samples, shifted, reference, C0, B_seed, moved, Q)[0]
        other.u, other.sigma_n = problem.u, problem.sigma_n
        change = -np.linalg.solve(A, J[:, :k].T @ (other.jacobian(C, B)[0] - r0))
        change = T @ change[:len(model.NAMES)]
        out += np.outer(change, change)
    return out


def envelope_bound(norm_half_range_pct, dip_deg, rotation_cov, envelope, reference_dip_deg):
    """Verification's heading bound over an envelope (degrees), from fresh data of a vehicle.

    Three parts, independent, in quadrature: what the norm's ripple allows in the plane of the
    turns (a residual offset e across the field shows as a ripple of e cos(dip) in the norm and
    turns the heading by e / (F cos(dip)): half-range / cos^2(dip)); what the dip measured against
    the reference says of the field's vertical part (an error of the dip by d turns the heading by
    up to d sin(tilt) at the envelope's largest tilt); and the rotation's uncertainty, which neither
    sees, over the envelope's attitudes. ``reference_dip_deg`` None: the dip measured stands for it
    (no dip part)."""
    reference = dip_deg if reference_dip_deg is None else reference_dip_deg
    reference = DEFAULT_DIP_DEG if reference is None else reference
    cos = max(math.cos(math.radians(reference)), 1e-3)
    ripple = math.degrees(norm_half_range_pct / 100.0 / cos ** 2)
    dip = 0.0 if dip_deg is None else abs(dip_deg - reference) * math.sin(math.radians(envelope.max_tilt_deg()))
    rotation = PREDICTION_SIGMAS * float(np.max(heading_sigma_deg(("rot_x", "rot_y", "rot_z"), np.asarray(rotation_cov),
                                                                  np.eye(3), 1.0, reference, grid=envelope.grid())))
    return math.sqrt(ripple ** 2 + dip ** 2 + rotation ** 2)
