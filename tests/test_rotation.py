"""Rotations as large as soft iron makes them, judged by the data (issue 21).

Soft iron is induced magnetisation: a strong one turns the field by degrees as well as stretching
it. A rotation is composed when it is significant and the two halves of the run agree with each
other; what disagrees is a fault, said with both estimates; the backstop stands only where no
installation goes. The vertical the rotation and the dip test rest on has the accelerometer's bias
and a hand's lever arm taken out, and the magnetometer's lag is fitted so as not to pass for a
rotation.
"""

import math

import numpy as np
import pytest

from vnhost.geometry import rotation_vector
import montecarlo as mc
from recording import simulate
from vnhost.solver import align as alignment
from vnhost.solver import inertial
from vnhost.solver.data import Samples
from vnhost.solver.fit import fit
from vnhost.solver.metrics import verify


def _soft_iron(deg, axis=(0.3, -0.5, 0.81), stretch=(1.15, 0.9, 1.0)):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    S = rotation_vector(np.radians(deg) * axis) @ np.diag(stretch)
    return ",".join("%.6f" % v for v in S.ravel())


def test_a_rotation_of_twelve_degrees_that_agrees_with_itself_is_composed():
    run = mc.calibrate_once({"seed": 2, "hand_accel": 0.3, "soft_iron": _soft_iron(12.0)})
    report, true = run["report"], run["true"]
    assert report["status"] == "passed", report["message"]
    a = report["alignment"]
    assert a["composed"] and a["consistent"] is True and abs(a["rotation_deg"] - 12.0) < 0.3
    assert len(a["halves"]) == 2 and all(abs(h["rotation_deg"] - 12.0) < 3 * h["sigma_deg"] + 0.3 for h in a["halves"])
    assert true["heading_error_worst_deg"] < 0.5 <= report["verification"]["heading_error_bound_deg"] + 0.5
    assert true["heading_error_worst_deg"] <= report["verification"]["heading_error_bound_deg"]


def test_a_rotation_beyond_the_backstop_is_refused_early_with_what_was_measured():
    run = mc.calibrate_once({"seed": 3, "hand_accel": 0.3, "soft_iron": _soft_iron(30.0)})
    report = run["report"]
    assert report["status"] == "failed" and report["reason"] == "rotation_implausible", report["message"]
    assert "30.0 deg" in report["message"] and "22.0 deg" in report["message"] and not report["applied"]
    assert run["collect_seconds"] < 30 and report["restored"]     # collection.rotation_hopeless, not the limit


def _spliced():
    """Forty seconds whose magnetometer turns by 4 deg more against the accelerometer halfway."""
    first, _ = simulate(40, seed=4, hand_accel=0.3, soft_iron=_soft_iron(2.0, axis=(0, 0, 1), stretch=(1.1, 0.95, 1)))
    second, _ = simulate(40, seed=4, hand_accel=0.3, soft_iron=_soft_iron(6.0, axis=(0, 0, 1), stretch=(1.1, 0.95, 1)))
    mag = np.where((first.t < 20)[:, None], first.mag, second.mag)
    return first, Samples(mag, first.t, first.accel, first.gyro, "G")


def test_halves_that_disagree_are_a_fault_said_with_both_estimates():
    steady, moved = _spliced()
    good = fit(steady).alignment
    assert good["consistent"] is True and good["compose"] and alignment.refusal(good) is None
    bad = fit(moved).alignment
    assert bad["observable"] and bad["consistent"] is False and not bad["compose"]
    first, second = bad["halves"]
    assert abs(first["rotation_deg"] - 2.0) < 0.5 and abs(second["rotation_deg"] - 6.0) < 0.5
    words = alignment.refusal(bad)       # the pure verdict an early refusal can use
    assert "does not agree with itself" in words
    assert "{:.2f} deg".format(first["rotation_deg"]) in words and "{:.2f} deg".format(second["rotation_deg"]) in words
    assert "sigma {:.2f} deg".format(first["sigma_deg"]) in words


def test_a_lagging_magnetometer_does_not_pass_for_a_rotation():
    # 8 ms of lag at a tumble's rates turned the field by half a degree: 1.4 deg of heading error before
    run = mc.calibrate_once({"seed": 1, "hand_accel": 0.3, "mag_delay_ms": 8})
    report = run["report"]
    assert report["status"] == "passed", report["message"]
    assert abs(report["alignment"]["mag_delay_ms"] - 8.0) < 2.0
    assert run["true"]["heading_error_worst_deg"] < 0.5


def test_the_lever_arm_is_out_of_the_vertical_the_dip_test_judges():
    # a device turned 25 cm from the wrist: its acceleration tilts the accelerometer's vertical in step
    # with the turning, and verification counted that as a dip spreading (0.22-0.49 deg with the true solution)
    collected, engine = simulate(42, seed=1, hand_accel=0.3, lever_arm=0.25)
    early, fresh = collected.subset(collected.t < 30), collected.subset(collected.t >= 30)
    vert = inertial.vertical(early)
    found = vert.accelerometer
    assert found is not None
    assert np.linalg.norm(np.array(found["lever_arm"]) - engine.motion.lever) < 0.06
    C, B = engine.truth.true_solution
    plain = verify(fresh, C, B)
    known = verify(fresh, C, B, accelerometer=found)
    assert plain["dip_spread_deg"] > 0.2 and known["dip_spread_deg"] < 0.05


def test_an_accelerometer_bias_is_out_of_the_vertical():
    samples, engine = simulate(30, seed=2, hand_accel=0.3, accel_bias="0.1,-0.1,0.08")
    truth = np.array([engine.motion.state(x)[0][2] for x in samples.t])
    def error(v):
        return float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(np.sum(v.down * truth, axis=1), -1, 1)) ** 2))))
    from vnhost.solver.vertical import vertical as plain
    corrected = inertial.vertical(samples)
    assert np.allclose(corrected.accelerometer["bias"], [0.1, -0.1, 0.08], atol=0.06)
    assert error(corrected) < 0.6 * error(plain(samples))


def test_a_wrong_gyro_makes_up_no_lever_arm():
    samples, _ = simulate(20, seed=3, hand_accel=0.3, gyro_sign="-1")
    assert inertial.vertical(samples).accelerometer is None


def test_the_backstop_and_the_unmeasured_rotation_say_where_they_come_from():
    assert alignment.MAX_ROTATION_DEG >= 20.0            # strong soft iron and a sensor askew reach 10-15 deg
    assert alignment.unmeasured()[0, 0] == pytest.approx(math.radians(alignment.UNMEASURED_ROTATION_DEG / 3) ** 2)


def test_the_halves_difference_leaves_out_the_error_both_halves_share():
    # one gyro fit for the whole record moves both halves' rotations: what both move alike does not
    # separate them, and a frame that moved by half a degree halfway is then seen (its chi-square was
    # 5.6 with the shared part counted twice in the difference, under the 16.3 a fault needs)
    first, _ = simulate(40, seed=4, hand_accel=0.3, soft_iron=_soft_iron(2.0, axis=(0, 0, 1), stretch=(1.1, 0.95, 1)))
    second, _ = simulate(40, seed=4, hand_accel=0.3, soft_iron=_soft_iron(2.5, axis=(0, 0, 1), stretch=(1.1, 0.95, 1)))
    moved = Samples(np.where((first.t < 20)[:, None], first.mag, second.mag), first.t, first.accel, first.gyro, "G")
    assert fit(first).alignment["consistent"] is True
    assert fit(moved).alignment["consistent"] is False
    S = np.diag([1.0, 2.0])
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    part = {"own": np.eye(3) * 1e-6, "shared": (G, S), "lag_gain": None}
    assert np.allclose(alignment._difference_cov(part, dict(part)), 2e-6 * np.eye(3))
    other = dict(part, shared=(2 * G, S))
    assert np.allclose(alignment._difference_cov(part, other), 2e-6 * np.eye(3) + G @ S @ G.T)
