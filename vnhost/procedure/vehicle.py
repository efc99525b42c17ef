"""A vehicle inside the procedure: recognising its motion, when it has shown enough, what to write.

A boat or a car is never tumbled: it turns through every heading while its roll and pitch stay
within a band. ``motion`` measures that from the accelerometer and the gyro (no magnetometer: it
holds whatever the calibration in place is): the tilt's spread about its mean, and how far the
device turned about the vertical each way. A run is a vehicle's once it has turned
``MIN_VEHICLE_TURN_DEG`` with the tilt inside ``VEHICLE_MAX_TILT_DEG`` (a hand-held device leaves
the band within seconds, and once it has, the run is never taken for a vehicle's), and only with a
reference field (``vnhost.reference``): without one, a vehicle's data are refused as planar, as
before. Its completion rule: every heading seen, in turns both ways (``MIN_EACH_WAY_DEG`` each)
or in circles the same way round (``ONE_WAY_DEG``, as the manuals of boats' heading sensors ask:
540 deg without changing direction), and the envelope fit (``solver.envelope``) predicting
``VEHICLE_TARGET_DEG`` over the envelope. The lean of the vertical in one-way turns does not
average out: ``solver.lean`` finds it from what the turn's acceleration does not bias (the gyro's
axis of turning, the straight stretches and stops, the turn's changes), and what of it stays
unknown is in the prediction. On a steady circle the lean and a gyro bias across the vertical
(over the turn rate) lean the vertical alike: only a straight stretch or a stop tells them apart,
and the advice says so (``STRAIGHTEN_SECONDS``); an unattended vehicle that has circled
``STUCK_TURN_DEG`` without it is judged then, not at the time limit. A vehicle's time limit is at
least ``VEHICLE_TIMEOUT_S``, which fits 540 deg at 2 deg/s. A vehicle that goes straight after
its circles is verified on its collection held out (``solver.envelope_holdout``). The on-board
solution is a candidate only where the envelope fit supports every parameter, as the full fit's
test requires of it on a sphere. Pure: no I/O; the machine calls it in a few lines.
"""

import math

import numpy as np

from ..errors import NotEnoughDataError, VnhostError
from ..reference import Reference
from ..solver.align import dip_angles
from ..solver.envelope import HEADING_PARAMETERS, envelope_bound, envelope_seen, fit_envelope, without_lean
from ..solver.fit import heading_sigma_deg
from ..solver.envelope_holdout import BLOCK_TURN_DEG as HELD_OUT_TURN_DEG, held_out as held_out_parts
from ..solver.stillness import accel_down, turn_rate, unit
from .choice import Candidate, predicted
from .contract import Failure

VEHICLE_MAX_TILT_DEG = 30.0     # a vehicle's tilt stays within this of its mean; a hand-held device's does not
MIN_VEHICLE_TURN_DEG = 45.0     # turned this far about the vertical, in all: a vehicle that moves
MIN_HEADINGS_DEG = 360.0        # every heading seen ...
MIN_EACH_WAY_DEG = 180.0        # ... in turns both ways, each at least this far,
ONE_WAY_DEG = 540.0             # ... or this far one way (B&G: 540 deg without changing direction; Raymarine: 720)
STUCK_TURN_DEG = ONE_WAY_DEG + 360.0   # circled one more full circle past that, the lean still what keeps the prediction
                                # past --max-predicted: more of the same circle will not tell it from a gyro bias (an
                                # unattended run is judged now, saying to straighten)
STRAIGHTEN_SECONDS = 20.0       # the advice: straighten up this long (lean.BLOCK_SECONDS: a boat's or car's accelerometer
                                # is correlated over that long, so a shorter straight is hardly one look at the vertical)
STOP_TURN_DEG = ONE_WAY_DEG     # collection ends by this much turning if the prediction is within --max-predicted:
                                # a manual's two circles (720 deg, Raymarine) leave 180 for verification's fresh 90
VEHICLE_TIMEOUT_S = 300.0       # a vehicle's time limit at least: 540 deg at 2 deg/s (270 s), and the time to recognise it
SLOW_LEAN_DEG = 0.3             # the lean's uncertainty past this (1 sigma; x tan(60 deg) = 0.5 deg of heading) is advised on
VEHICLE_TARGET_DEG = 1.0        # collection may stop once the envelope fit predicts this (2 sigma, worst attitude)
QUICK_LEAN_ROUNDS = 4           # the fits while collecting take the lean of turns out up to 4 times (the final fit: 8)
TURN_BLOCK_SECONDS = 1.0        # turning each way is summed over blocks this long
VERIFY_TURN_DEG = 90.0          # verification's fresh data turn at least this far ...
VERIFY_MAX_SECONDS = 120.0      # ... within this long,
VERIFY_STRAIGHT_SECONDS = 30.0  # ... unless they turn less than VERIFY_STRAIGHT_TURN_DEG in this long: gone straight
VERIFY_STRAIGHT_TURN_DEG = 10.0 # (a boat's waves yaw its hull +-3 deg, a car's steering +-1): the collection is then
                                # judged held out (``held_out``)
UNREFERENCED_SECONDS = 20.0     # a vehicle's motion without the local field: said at once, collection ends after this
NO_FIELD = ("turning about the vertical only, tilting little (a vehicle's motion): without the local field its hard "
            "and soft iron along the vertical cannot be seen; on a vehicle give --field-strength G --dip DEG (or "
            "--location LAT,LON) to calibrate over its envelope, or --allow-offsets-only for the offsets in the plane "
            "of its turns (a device turned by hand: turn it about its other axes too)")
REFIT_SECONDS = 10.0            # while collecting, the envelope is fitted again after this much more data
RATE_SECONDS = 10.0             # the turn rate the live line shows: over the last this long


def motion(data):
    """{"tilt_deg", "left_deg", "right_deg", "headings_deg"} of ``data`` (Samples with accelerometer,
    gyro and times), or None without them. Left is a turn to port (counter-clockwise seen from above)."""
    if data.accel is None or data.gyro is None or data.t is None or len(data) < 3:
        return None
    down = accel_down(data.accel)
    tilt = np.degrees(np.arccos(np.clip(down @ unit(down.mean(axis=0)), -1.0, 1.0)))
    turn = np.degrees(turn_rate(np.asarray(data.gyro, float)[1:], down[1:]) * np.diff(data.t))
    heading = np.concatenate([[0.0], np.cumsum(turn)])
    # each way in whole seconds, so that the gyro's noise does not add up as turning
    second = np.floor((data.t[1:] - data.t[0]) / TURN_BLOCK_SECONDS).astype(int)
    blocks = np.bincount(second, weights=turn)
    recent = data.t >= data.t[-1] - RATE_SECONDS
    rate = abs(float(np.sum(turn[recent[1:]]))) / max(float(data.t[-1] - data.t[recent][0]), 1e-3)
    return {"tilt_deg": float(np.percentile(tilt, 99)), "right_deg": float(np.sum(blocks[blocks > 0])),
            "left_deg": float(-np.sum(blocks[blocks < 0])), "headings_deg": float(np.ptp(heading)),
            "rate_dps": rate}


def complete(m):
    return bool(m and m["headings_deg"] >= MIN_HEADINGS_DEG and (
        min(m["left_deg"], m["right_deg"]) >= MIN_EACH_WAY_DEG or max(m["left_deg"], m["right_deg"]) >= ONE_WAY_DEG))


def turned(m):
    """(degrees turned, degrees needed) towards the completion rule: the way it turns most, against
    ONE_WAY_DEG, or both ways together against twice MIN_EACH_WAY_DEG, whichever is nearer."""
    one = max(m["left_deg"], m["right_deg"]) / ONE_WAY_DEG
    both = min(m["left_deg"], m["right_deg"]) / MIN_EACH_WAY_DEG
    if both >= one:
        return 2.0 * min(m["left_deg"], m["right_deg"]), 2.0 * MIN_EACH_WAY_DEG
    return max(m["left_deg"], m["right_deg"]), ONE_WAY_DEG


def _words(m):
    way = "to the left" if m["left_deg"] > m["right_deg"] else "to the right"
    return "{:.0f} deg {} and {:.0f} deg the other way, {:.0f} deg of heading".format(
        max(m["left_deg"], m["right_deg"]), way, min(m["left_deg"], m["right_deg"]), min(m["headings_deg"], 360.0))


def limiting(solution):
    """The parameter (of ``HEADING_PARAMETERS``) whose own uncertainty leaves the most heading error at
    the envelope's worst attitude, or None without a solution."""
    if solution is None:
        return None
    grid = solution.envelope.grid()
    worst = int(np.argmax(solution.heading_sigma_deg))
    cov = np.asarray(solution.covariance)
    each = [heading_sigma_deg((name,), cov[i:i + 1, i:i + 1], solution.C, solution.strength, solution.dip_deg,
                              grid=grid)[worst] for i, name in enumerate(HEADING_PARAMETERS)]
    return HEADING_PARAMETERS[int(np.argmax(each))]


def _rate_dps(m):
    return m.get("rate_dps", 0.0)


class VehicleRun:
    """What the procedure knows of a vehicle's motion, stepped with the data as they come."""

    def __init__(self, reference=None):
        self.reference = reference
        self.active = False          # a vehicle's motion, with a reference: the envelope fit decides
        self.unreferenced = False    # a vehicle's motion without a reference: said early, refused as planar
        self.excluded = False        # the tilt left the band once: not a vehicle
        self.motion = None
        self.solution = None         # solver.envelope.EnvelopeSolution of the last fit
        self.refusal = None
        self.predicted = math.inf
        self._fitted_at = None       # the time of the last sample the envelope fit saw while collecting

    def observe(self, data, prior, fit=True):
        """New data (all collected so far, in the frame ``prior`` (C, B) is the compensation of);
        ``fit``: fit the envelope too, once the turns are complete."""
        m = motion(data)
        if m is None:
            return
        self.motion = m
        if m["tilt_deg"] > VEHICLE_MAX_TILT_DEG:
            self.excluded, self.active = True, False
        elif not self.excluded and _turned(m):
            self.active, self.unreferenced = self.reference is not None, self.reference is None
        if not (self.active and fit and complete(m)):   # nothing can end collection before the turns are complete
            return
        if self._fitted_at is not None and data.t[-1] - self._fitted_at < REFIT_SECONDS:
            return                                      # a fit of minutes of data is costly: one every REFIT_SECONDS
        self._fitted_at = float(data.t[-1])
        try:
            self.solution, self.refusal = fit_envelope(data, self.reference, prior, lean_rounds=QUICK_LEAN_ROUNDS), None
            self.predicted = self.solution.predicted_heading_error_deg
        except VnhostError as exc:
            self.solution, self.refusal, self.predicted = None, exc, math.inf

    def enough(self, elapsed, min_seconds, max_predicted):
        """Whether collection may end: the turns complete and the prediction at its target, or, circling
        one way, within ``max_predicted`` (--max-predicted) once the vehicle has turned STOP_TURN_DEG:
        a manual's two circles end at 720 deg, and verification needs fresh turns."""
        if not (self.active and complete(self.motion) and elapsed >= min_seconds):
            return False
        m = self.motion
        one_way = min(m["left_deg"], m["right_deg"]) < MIN_EACH_WAY_DEG   # circles: they may end at 720 deg
        return self.predicted <= VEHICLE_TARGET_DEG or (
            one_way and self.predicted <= max_predicted and m["left_deg"] + m["right_deg"] >= STOP_TURN_DEG)

    def time_limit(self, timeout):
        """Collection's time limit: ``timeout`` (--timeout), at least VEHICLE_TIMEOUT_S on a vehicle."""
        return max(timeout, VEHICLE_TIMEOUT_S) if self.active else timeout

    def completeness(self):
        """0 to 1: the turns against what they need, and the prediction against its target."""
        m = self.motion or {"left_deg": 0.0, "right_deg": 0.0}
        done, needed = turned(m)
        return (min(1.0, done / needed) + min(1.0, VEHICLE_TARGET_DEG / self.predicted if self.predicted > 0 else 1.0)) / 2.0

    def _lean(self):
        """The lean fit's ``solver.lean.Lean`` of the last envelope fit, or None."""
        return getattr(self.solution, "lean", None) if self.solution is not None else None

    def lean_uncertain(self):
        """Whether the lean of the turns is what keeps the prediction above its target: on a steady
        circle it is told from a gyro's bias only by the bias's plausible size; a change of turn (a
        straight stretch, a turn the other way) shows it."""
        lean = self._lean()
        return lean is not None and lean.sigma_deg > SLOW_LEAN_DEG and self.predicted > VEHICLE_TARGET_DEG

    def progress_words(self):
        """The live line's: degrees turned against what is needed, and the turn rate."""
        m = self.motion
        if not m:
            return None
        done, needed = turned(m)
        return "turned {:.0f} of {:.0f} deg, {:.1f} deg/s{}".format(
            min(done, needed), needed, _rate_dps(m),
            ", straighten up for {:.0f} s".format(STRAIGHTEN_SECONDS) if self.lean_uncertain() else "")

    def stop_unreferenced(self, elapsed, allow_offsets_only):
        """Whether collection ends now: a vehicle's motion without the local field, which no time
        will make calibratable (unless the offsets in the plane are all that is asked)."""
        return self.unreferenced and not self.excluded and not allow_offsets_only and elapsed >= UNREFERENCED_SECONDS

    def advice(self):
        """What a driver or helmsman can do: keep turning (the same way), slower, and what governs."""
        m = self.motion
        if self.unreferenced:
            return NO_FIELD
        done, needed = turned(m)
        if not complete(m):
            return ("a vehicle's motion: keep turning the same way round, in full circles ({:.0f} of {:.0f} deg "
                    "so far); turns both ways count too".format(min(done, needed), needed))
        if self.lean_uncertain():
            return "a vehicle's motion: " + self._straighten()
        if self.predicted > VEHICLE_TARGET_DEG and (limiting(self.solution) or "").startswith("rot_"):
            return "a vehicle's motion: every heading seen; " + self._tilt_or_turn()
        return ("a vehicle's motion: every heading seen; keep turning: the prediction is {:.2f} deg, collection "
                "ends at {} deg (a solution predicted within --max-predicted is written at the time limit)".format(
                    self.predicted, VEHICLE_TARGET_DEG))

    def solve(self, raw_data, prior, onboard):
        """(the candidates over the envelope, notes), or a Failure: not enough motion, the fit refused.
        The final envelope fit uses every sample, in the raw frame (``prior``: register 23);
        ``onboard``: register 47's solution for the raw field, validated, or None."""
        m = motion(raw_data)
        if not complete(m):
            needed = "{:.0f} deg the same way round or {:.0f} deg each way".format(ONE_WAY_DEG, MIN_EACH_WAY_DEG)
            raise Failure("not_enough_motion", "not enough motion to calibrate a vehicle: it turned {} (every heading "
                          "and {} are needed); nothing was applied".format(_words(m) if m else "nothing", needed),
                          NotEnoughDataError)
        try:
            self.solution = solution = fit_envelope(raw_data, self.reference, prior)
        except VnhostError as exc:
            raise Failure("host_fit_refused", "the vehicle's envelope fit is refused: {}".format(exc)) from None
        self.predicted = solution.predicted_heading_error_deg
        grid = solution.envelope.grid()
        out = [Candidate("host-envelope", solution.C, solution.B, self.predicted, solution.rotation_cov(),
                         "over the envelope seen (roll {:.1f} deg, pitch {:.1f} deg, every heading)".format(
                             solution.envelope.roll_deg, solution.envelope.pitch_deg))]
        notes = []
        if onboard is not None and solution.complete:
            out.append(Candidate("onboard", onboard[0], onboard[1], predicted(onboard, (solution.C, solution.B),
                                 solution.heading_sigma_deg, solution.dip_deg, grid), solution.rotation_cov(), ""))
        elif onboard is not None:
            notes.append("the on-board solution was not used: the vehicle's motion does not support every parameter "
                         "(held towards register 23: {})".format(", ".join(
                             n for n, p in solution.parameters.items() if not p["estimated"])))
        return out, notes + solution.notes

    @staticmethod
    def none_allowed(source, reason, notes):
        """Why nothing is written when ``--source`` allows none of a vehicle's candidates (``notes``: the solve's)."""
        return ("--source {}: {}; on a vehicle the on-board solution is a candidate only where the motion supports "
                "every parameter{}; nothing was applied".format(source, reason, " ({})".format(notes[0]) if notes else ""))

    def uncertain(self, best, limit):
        """Why ``best`` is not written: its prediction over the envelope is over ``limit`` degrees."""
        return ("the vehicle's calibration is predicted to leave up to {:.2f} deg of heading error over its envelope "
                "(--max-predicted {} deg): nothing was applied; {}".format(
                    best.predicted, limit, self._straighten() if self.lean_uncertain() else self._tilt_or_turn()))

    def _tilt_or_turn(self):
        """More of the same turning, or turns at larger roll and pitch: which the limiting parameter needs.
        A rotation between the magnetometer and the vertical shows only through the tilts (on level
        ground every heading sees the field at one dip), so circling longer does not show it."""
        name = limiting(self.solution)
        if name is None or not name.startswith("rot_"):
            return "keep turning for longer, the same way round or both ways"
        envelope = self.solution.envelope
        return ("what limits it is the rotation between the magnetometer and the vertical about the sensor's {} axis "
                "(soft iron's turn, a mount a little askew), which only the tilts show, and the tilts of this run (roll "
                "+-{:.1f} deg, pitch +-{:.1f} deg) show it too little: more of the same turning will not; circle where "
                "the vehicle rolls and pitches more (sloping ground for a car, a swell for a boat)".format(
                    name[-1].upper(), envelope.roll_deg, envelope.pitch_deg))

    def _straighten(self):
        """What tells the lean of a steady circle from a gyro's bias: a straight stretch, a stop."""
        lean = self._lean()
        return ("the lean of the vertical in these turns ({:.1f} +- {:.1f} deg) cannot be told from the gyro's bias on "
                "a steady circle and keeps the prediction at {:.2f} deg (target {} deg): straighten up for {:.0f} s (or "
                "stop for a few seconds), then circle again, or turn the other way for a while (a slower circle "
                "leans less, but the gyro's bias tilts it more: bias over turn rate)".format(
                    lean.lean_deg, lean.sigma_deg, self.predicted, VEHICLE_TARGET_DEG, STRAIGHTEN_SECONDS))

    def stuck(self):
        """Whether circling on will not help: STUCK_TURN_DEG turned the same way, the lean of the turns what
        keeps the prediction past its target, and nothing since the circles began told it apart."""
        m = self.motion
        return bool(self.active and m and max(m["left_deg"], m["right_deg"]) >= STUCK_TURN_DEG and self.lean_uncertain())

    def verification(self, metrics, rotation_cov):
        """Verification's heading bound over the envelope, for the metrics of fresh data."""
        return envelope_bound(metrics["norm_half_range_pct"], metrics["dip_deg"], rotation_cov,
                              self.solution.envelope, self.reference.dip_deg)

    def for_vertical(self, data):
        """(data, gyro verdict) to find the vertical of a vehicle's fresh data with: the lean of its
        turns taken out of the accelerometer, its gyro judged by its turns (``solver.envelope``)."""
        if self.solution is None or data.gyro is None:
            return data, None
        return without_lean(data, self.solution.velocity), self.solution.gyro_consistent

    def verify_turned(self, data):
        """Whether verification's fresh ``data`` have turned far enough (VERIFY_TURN_DEG, both ways together)."""
        m = motion(data)
        return m is not None and m["left_deg"] + m["right_deg"] >= VERIFY_TURN_DEG

    def verify_more(self, turned, elapsed, data=None):
        """Whether verification should go on: the fresh data have not ``turned`` far enough yet, and may
        still: not once they have hardly turned for VERIFY_STRAIGHT_SECONDS (the vehicle has done its
        circles and gone straight: the collection is judged held out instead, ``held_out``)."""
        if turned or elapsed >= VERIFY_MAX_SECONDS:
            return False
        if data is not None and elapsed >= VERIFY_STRAIGHT_SECONDS:
            recent = motion(data.subset(np.asarray(data.t) >= data.t[-1] - VERIFY_STRAIGHT_SECONDS))
            return recent is None or recent["left_deg"] + recent["right_deg"] >= VERIFY_STRAIGHT_TURN_DEG
        return True

    def held_out(self, raw_data, prior):
        """(Samples of the collection's field, each part of its turns compensated by an envelope fit of the
        others, and the report's ``held_out``), or None: verification's data where the fresh did not turn
        (``solver.envelope_holdout``)."""
        if self.solution is None:
            return None
        found = held_out_parts(raw_data, self.reference, prior, self.solution)
        if found is None:
            return None
        part, share, blocks = found
        return part, {"blocks": blocks, "block_turn_deg": HELD_OUT_TURN_DEG, "judged_turn_pct": 100.0 * share}

    def report(self):
        """The report's ``envelope``: None unless the run was a vehicle's."""
        if not self.active or self.solution is None:
            return None
        out = self.solution.envelope.to_json()
        lean = getattr(self.solution, "lean", None)
        out.update({"parameters": self.solution.parameters, "motion": self.motion,
                    "lean": None if lean is None else lean.to_json()})
        return out


def _turned(m):
    return m["left_deg"] + m["right_deg"] >= MIN_VEHICLE_TURN_DEG


def check_vehicle(samples, reference=None):
    """For the health check: (samples, gyro verdict, envelope, bound). On a vehicle's motion (tilts in
    the band, turning) the samples to judge its output by have the lean of its turns taken out of
    the accelerometer and its gyro judged by its turns (an envelope fit of the output as it is finds
    both; without a reference, the field's own median strength and dip stand in); ``envelope`` is
    the report's, ``bound`` a function of the verification metrics giving the heading bound over it.
    Other motion: (samples, None, None, None)."""
    m = motion(samples)
    if m is None or m["tilt_deg"] > VEHICLE_MAX_TILT_DEG or not _turned(m):
        return samples, None, None, None
    if reference is None:
        X = np.asarray(samples.mag, float)
        reference = Reference(float(np.median(np.linalg.norm(X, axis=1))),
                              float(np.median(dip_angles(np.eye(3), np.zeros(3), X, accel_down(samples.accel)))),
                              "measured")
        dip = None
    else:
        dip = reference.dip_deg
    try:
        solution = fit_envelope(samples, reference)
    except VnhostError:   # judged as it is, over the envelope it shows
        solution = None
    judged = samples if solution is None else without_lean(samples, solution.velocity)
    envelope = envelope_seen(accel_down(judged.accel))
    def bound(metrics):
        return envelope_bound(metrics["norm_half_range_pct"], metrics["dip_deg"], np.zeros((3, 3)), envelope, dip)
    out = envelope.to_json()
    out["motion"] = motion(judged)
    return judged, None if solution is None else solution.gyro_consistent, out, bound
