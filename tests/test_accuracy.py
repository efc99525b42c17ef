"""Accuracy that holds on device behaviour vnhost did not choose (issue 12).

The vertical (exact integration, the gyro's bias and scale fitted, the gyro checked against the
accelerometer), rotations composed only when real, every candidate judged by its predicted error,
one observability test for every source, still moments, a verification that measures what it
claims; and a seeded Monte Carlo over the simulator's variants and over the device model written
apart from vnhost (tests/independent), smaller than benchmark 9 but with the same claims.
"""

import math

import numpy as np
import pytest

from vnhost.geometry import rotation_vector_of
from vnhost.procedure.choice import Candidate, choose, heading_differences, predicted
import montecarlo as mc
from recording import simulate
from vnhost.solver import align as alignment
from vnhost.solver.fit import fit
from vnhost.solver.carry import frames as _frames, steps as _steps
from vnhost.solver.stillness import check_gyro
from vnhost.solver.vertical import vertical

from independent.vn100 import IndependentVN100


def _polar(C):
    U, _, Vt = np.linalg.svd(C)
    return U @ Vt


def _true_down(engine, t):
    return np.array([engine.motion.state(x)[0][2] for x in t])


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


# ---- the vertical ---------------------------------------------------------------------------------

@pytest.mark.parametrize("options, expected", [
    ({}, 1.0), ({"gyro_scale": 0.03}, 1.03), ({"gyro_sign": "-1"}, -1.0), ({"gyro_units": "deg"}, math.degrees(1.0)),
])
def test_the_gyro_is_checked_against_the_accelerometer(options, expected):
    samples, _ = simulate(30, seed=2, hand_accel=0.3, **options)
    check = check_gyro(samples.t, samples.accel, samples.gyro)
    assert check.windows >= 8 and check.consistent is (abs(expected - 1.0) < 0.1)
    assert check.scale * expected == pytest.approx(1.0, abs=0.06)
    v = vertical(samples)
    assert v.gyro_consistent is (abs(expected - 1.0) < 0.1)
    if not v.gyro_consistent:
        assert v.source == "still moments" and "disagrees" in v.notes[0]


@pytest.mark.parametrize("rate, limit", [(160, 0.3), (300, 1.0)])
def test_exact_integration_does_not_drift_at_fast_turning(rate, limit):
    samples, engine = simulate(10, seed=1, gyro_noise=0, turn_rate=rate)
    P = _frames(_steps(samples.t, samples.gyro))
    truth = _true_down(engine, samples.t)
    carried = np.einsum("nij,j->ni", P, truth[0])
    exact = np.max(_angle_deg(carried, truth))
    first_order = [truth[0]]                   # down + down x w dt, as the vertical was carried before
    for i in range(1, len(samples.t)):
        w = 0.5 * (samples.gyro[i] + samples.gyro[i - 1]) * (samples.t[i] - samples.t[i - 1])
        d = first_order[-1] + np.cross(first_order[-1], w)
        first_order.append(d / np.linalg.norm(d))
    assert exact < limit and exact < np.max(_angle_deg(np.array(first_order), truth)) / 3


def test_a_gyro_bias_and_scale_are_fitted_and_the_vertical_holds():
    samples, engine = simulate(40, seed=3, hand_accel=0.3, gyro_bias="0.01,-0.006,0.008", gyro_scale=0.03)
    v = vertical(samples)
    assert any("bias" in n for n in v.notes)
    error = _angle_deg(v.down, _true_down(engine, samples.t))
    assert np.sqrt(np.mean(error ** 2)) < 0.5          # 4-5 degrees without the fit
    raw = -samples.accel / np.linalg.norm(samples.accel, axis=1)[:, None]
    assert np.sqrt(np.mean(_angle_deg(raw, _true_down(engine, samples.t)) ** 2)) > 1.0


def test_still_moments_give_the_vertical_when_the_gyro_cannot():
    samples, engine = simulate(45, seed=4, hand_accel=0.3, pauses=5, gyro_sign="-1")
    v = vertical(samples)
    assert v.source == "still moments" and v.still_moments >= 6
    assert np.max(_angle_deg(v.down[v.trusted], _true_down(engine, samples.t)[v.trusted])) < 1.5


# ---- rotations only when real -------------------------------------------------------------------

def _rotation_error(samples, engine, solution):
    C_true, _ = engine.truth.true_solution
    return math.degrees(np.linalg.norm(rotation_vector_of(_polar(C_true @ np.linalg.inv(solution.C)))))


@pytest.mark.parametrize("options", [{}, {"hand_accel": 1.0}, {"turn_rate": 160, "hand_accel": 0.3},
                                     {"gyro_bias": "0.01,-0.006,0.008", "gyro_scale": 0.03, "hand_accel": 0.3}])
def test_the_rotation_and_its_uncertainty_are_honest(options):
    for seed in (1, 2):
        samples, engine = simulate(30, seed=seed, **options)
        solution = fit(samples)
        a = solution.alignment
        assert a["observable"] and a["compose"] and solution.model == 12
        C_true, _ = engine.truth.true_solution
        error = rotation_vector_of(_polar(C_true @ np.linalg.inv(solution.C)))
        z2 = float(error @ np.linalg.solve(solution.rotation_cov, error))
        assert z2 < 16.3                          # chi-square, 3 degrees of freedom: 99.9 %
        assert math.degrees(np.linalg.norm(error)) < 0.5


def test_a_rotation_within_its_noise_is_not_composed_but_counted():
    # a symmetric soft iron: there is no rotation to find
    samples, engine = simulate(20, seed=5, hand_accel=1.0, soft_iron="1.1,0.04,0,0.04,0.95,0.02,0,0.02,1.0")
    solution = fit(samples)
    a = solution.alignment
    if not a["compose"]:
        assert solution.model == 9 and a["significance"] < alignment.SIGNIFICANCE
        assert any("not composed" in n for n in solution.notes)
    assert engine.truth.errors(solution.C, solution.B)["heading_error_worst_deg"] <= \
        solution.predicted_heading_error_deg


def test_an_implausible_rotation_is_never_applied():
    # a magnetometer 30 degrees off the accelerometer: beyond what soft iron and a sensor askew make
    R = alignment.rotation_vector(np.radians([0.0, 0.0, 30.0]))
    report = mc.calibrate_once({"seed": 6, "soft_iron": ",".join("%.6f" % v for v in R.ravel())},
                               calibrate_options={"timeout": 30})["report"]
    assert report["status"] == "failed" and report["reason"] == "rotation_implausible", report["message"]
    assert "fault of the data or the sensor" in report["message"] and not report["applied"]


# ---- choose by predicted error ------------------------------------------------------------------

def test_the_candidate_with_the_smaller_prediction_is_chosen():
    host = (np.eye(3), np.zeros(3))
    sigma = np.full(len(heading_differences(host, host, 60.0)), 0.1)
    turned = alignment.rotation_vector(np.radians([0.0, 0.0, 1.0]))
    onboard = (turned, np.zeros(3))
    assert predicted(host, host, sigma, 60.0) == pytest.approx(0.2)
    worst = float(np.max(heading_differences(onboard, host, 60.0)))
    assert 1.0 <= worst < 2.5 and predicted(onboard, host, sigma, 60.0) == pytest.approx(worst + 0.2)
    candidates = [Candidate("onboard", *onboard, predicted(onboard, host, sigma, 60.0), None, ""),
                  Candidate("host", *host, 0.2, None, "")]
    best, reason = choose(candidates)
    assert best.source == "host" and "0.20 deg" in reason and "onboard {:.2f}".format(worst + 0.2) in reason
    best, reason = choose(candidates, "onboard")
    assert best.source == "onboard" and reason.startswith("asked for")


def test_the_report_gives_every_prediction_and_why():
    report = mc.calibrate_once({"seed": 7, "hand_accel": 0.3})["report"]
    assert report["status"] == "passed"
    assert set(report["predictions"]) >= {"host", "onboard"}
    assert report["source"] == min(report["predictions"], key=report["predictions"].get)
    assert "predicted heading error" in report["source_reason"]
    assert report["alignment"]["gyro_consistent"] is True


# ---- one observability test for every source ----------------------------------------------------

@pytest.mark.parametrize("source", ["auto", "onboard", "host"])
def test_planar_and_car_like_data_are_refused_before_anything_is_applied(source):
    run = mc.calibrate_once({"seed": 8, "motion": "planar"}, calibrate_options={"source": source, "timeout": 40})
    report = run["report"]
    assert report["status"] == "failed" and not report["applied"]
    assert report["reason"] in ("planar_motion", "host_fit_refused", "onboard_invalid", "not_enough_motion")


def test_car_like_motion_on_the_independent_model_is_refused():
    run = mc.calibrate_independent({"motion": "car", "seed": 3}, IndependentVN100, calibrate_options={"timeout": 40})
    report = run["report"]
    assert report["status"] == "failed" and not report["applied"] and report["solution"] is None


# ---- an inconsistent gyro -----------------------------------------------------------------------

def test_an_inconsistent_gyro_without_still_moments_is_said_and_nothing_written():
    run = mc.calibrate_once({"seed": 9, "gyro_sign": "-1", "hand_accel": 0.3})
    report = run["report"]
    assert report["status"] == "failed" and report["reason"] == "gyro_inconsistent" and run["collect_seconds"] < 30
    assert report["alignment"]["gyro_consistent"] is False and report["alignment"]["gyro_scale"] < 0
    assert "gyro disagrees" in report["message"] and "flipped sign" in report["message"] and not report["applied"]


def test_the_person_is_asked_for_still_moments_when_the_vertical_limits():
    from vnhost.procedure.contract import Options
    from vnhost.procedure.machine import Calibration
    machine = Calibration(Options(interactive=True))
    samples, _ = simulate(20, seed=10, gyro_units="deg", hand_accel=0.3)
    machine.samples = [(t, m, a, g) for t, m, a, g in zip(samples.t, samples.mag, samples.accel, samples.gyro)]
    machine.saved = {}
    machine._quick_fit(final=True)
    assert "hold the device still" in machine.coverage["suggestion"]


# ---- verification measures what it claims -------------------------------------------------------

def test_fast_turning_does_not_fail_a_good_calibration_and_a_rotation_is_named():
    from vnhost.solver.metrics import verify
    samples, engine = simulate(12, seed=11, turn_rate=300, hand_accel=0.3)
    C, B = engine.truth.true_solution
    good = verify(samples, C, B)
    assert good["dip_spread_deg"] < 0.5 and good["dip_noise_deg"] is not None
    turned = alignment.rotation_vector(np.radians([2.0, 0.0, 0.0])) @ C
    bad = verify(samples, turned, B)
    assert bad["dip_spread_deg"] > 0.5 and bad["norm_half_range_pct"] < 1.0


# ---- Monte Carlo, smaller than benchmark 9 -------------------------------------------------------

OWN = list(mc.matrix(len(mc.VARIANTS)))
THEIRS = [v for v in mc.matrix(len(mc.INDEPENDENT), table=mc.INDEPENDENT)
          if v[0] in ("ind-hand-0.3", "ind-fast-300", "ind-gyro-poor", "ind-gyro-sign", "ind-timing", "ind-axes")]


def _check(name, target, run):
    row = mc.row(name, target, run)
    report = run["report"]
    assert row["status"] == "passed", report["message"]
    assert row["true_worst"] < target and row["true_rms"] < 0.5 * target   # RMS < 0.4 x in 95 %: benchmark 9
    assert row["predicted"] >= row["true_worst"] and row["bound"] >= row["true_worst"]
    assert row["bound"] <= 1.6
    assert not row["rotation_composed"] or row["rotation_deg"] <= alignment.MAX_ROTATION_DEG
    if name.replace("ind-", "") in mc.INCONSISTENT_GYRO:
        assert row["gyro_consistent"] is False


@pytest.mark.parametrize("name, options, target, seed", OWN, ids=[v[0] for v in OWN])
def test_monte_carlo_on_the_simulator(name, options, target, seed):
    _check(name, target, mc.calibrate_once(options))


@pytest.mark.parametrize("name, options, target, seed", THEIRS, ids=[v[0] for v in THEIRS])
def test_monte_carlo_on_the_independent_model(name, options, target, seed):
    _check(name, target, mc.calibrate_independent(options, IndependentVN100))


def test_verification_ends_instead_of_listening_for_no_time():
    # found on the independent model: a listen of a few ms left before VERIFY_SECONDS does not move
    # a virtual clock, and verification asked for it again and again
    from vnhost.procedure.contract import Failure, Listen, Options
    from vnhost.procedure.limits import VERIFY_SECONDS
    from vnhost.procedure.machine import Calibration
    from vnhost.procedure.transaction import Got
    machine = Calibration(Options())
    machine._verify_start = 0.0
    with pytest.raises(Failure):                  # too few samples: it judged, it did not listen again
        machine._verifying(VERIFY_SECONDS - 1e-9, Got([], [], None))
    action = machine._verifying(VERIFY_SECONDS - 0.5, Got([], [], None))
    assert isinstance(action, Listen) and action.seconds >= 0.1
