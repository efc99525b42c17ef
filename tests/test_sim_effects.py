"""The simulator's effects from the literature (issue 21), and a truth that shares nothing with the prediction.

Each effect is an option of the one table (``vnsim://`` query and ``vnhost sim`` flag), seeded
where asked, and derived consistently: the lever arm's acceleration is the second derivative of
the very position it puts the sensor at, a gyro bias's random walk is the same at a time however
it is asked, the magnetometer's lag is its reading of an earlier attitude. The truth judges the
registers the device holds with its own attitudes and heading formula; the Monte Carlo counts a
run that did not pass as a miss.
"""

import math

import numpy as np
import pytest

from vnhost.geometry import attitude_grid, headings, rotation_vector, rotation_vector_of
import montecarlo as mc
from vnhost.sim.device import SimulatedVN100
from vnhost.sim.options import from_url
from vnhost.sim.world import SOFT_IRON_STRETCH, draw_induced_soft_iron


def test_each_effect_is_an_option_given_or_drawn_from_the_seed():
    o = from_url("vnsim://?soft_iron=induced&lever_arm=seed&gyro_axes=seed&gyro_bias_walk=seed&accel_bias=seed"
                 "&accel_scale=seed&mag_delay_ms=seed&hard_iron_drift=seed&peak_rate=72")
    assert o["soft_iron"] == "induced" and o["peak_rate"] == 72.0
    device = SimulatedVN100(dict(o, seed=5))
    w = device.world
    assert 0.1 <= np.linalg.norm(device.motion.lever) <= 0.3
    assert np.abs(w.gyro_axes - np.eye(3)).max() <= 0.01 and np.abs(w.gyro_axes - np.eye(3)).max() > 0
    assert 2e-5 <= w.gyro_bias_walk <= 2e-4 and 0 <= w.mag_delay <= 0.010
    assert np.abs(w.accel_bias).max() <= 0.1 and np.abs(w.accel_scale).max() <= 0.005
    assert 0 < np.linalg.norm(w.hard_iron_drift) <= 1e-3 / 60
    again = SimulatedVN100(dict(o, seed=5)).world
    assert np.array_equal(again.gyro_axes, w.gyro_axes) and np.array_equal(again.soft_iron, w.soft_iron)
    # the irons a seed drew before are what it draws now, with or without the new effects
    plain = SimulatedVN100({"seed": 5}).world
    assert np.array_equal(plain.hard_iron, SimulatedVN100({"seed": 5, "accel_bias": "seed"}).world.hard_iron)
    with pytest.raises(Exception):
        from_url("vnsim://?lever_arm=-1")


def test_induced_soft_iron_turns_as_far_as_it_stretches():
    rng = np.random.default_rng(3)
    angles, stretches = [], []
    for _ in range(300):
        S = draw_induced_soft_iron(rng)
        U, _, Vt = np.linalg.svd(S)
        angles.append(math.degrees(np.linalg.norm(rotation_vector_of(U @ Vt))))
        stretches.append(np.max(np.abs(np.linalg.eigvalsh(0.5 * (S + S.T) - np.eye(3)))))
        assert np.linalg.det(S) > 0
    assert min(stretches) >= SOFT_IRON_STRETCH[0] - 1e-9 and max(stretches) <= SOFT_IRON_STRETCH[1] + 1e-9
    assert np.percentile(angles, 90) > 5.0 and max(angles) > 8.0     # up to about 10 deg, as the issue measured


def test_the_lever_arms_acceleration_is_the_second_derivative_of_its_position():
    device = SimulatedVN100({"seed": 2, "lever_arm": 0.25, "hand_accel": 0.3})
    motion = device.motion
    motion.start_at(0.0)
    h = 0.01
    for t in (3.0, 7.3, 12.1):
        position = [motion.state(x)[3] for x in (t - h, t, t + h)]
        numeric = (position[0] - 2 * position[1] + position[2]) / h ** 2
        assert np.allclose(motion.state(t)[2], numeric, atol=0.02)
    R, omega, _, _ = motion.state(5.0)
    assert np.linalg.norm(motion.state(5.0)[3] - SimulatedVN100({"seed": 2, "hand_accel": 0.3}).motion.state(5.0)[3]
                          - R @ motion.lever) < 1e-9


def test_the_gyro_carries_its_axes_and_a_bias_that_walks_the_same_however_asked():
    device = SimulatedVN100({"seed": 4, "gyro_axes": "1.01,0.005,0,0,0.99,0,0,0,1", "gyro_bias_walk": 1e-4,
                             "gyro_noise": 0})
    w = device.world
    rng = np.random.default_rng(0)
    forward = [w.gyro_bias_at(t) for t in np.arange(0.0, 100.0, 0.7)]
    fresh = SimulatedVN100({"seed": 4, "gyro_bias_walk": 1e-4}).world
    backward = [fresh.gyro_bias_at(t) for t in np.arange(0.0, 100.0, 0.7)[::-1]][::-1]
    assert np.allclose(forward, backward)
    assert 0 < np.linalg.norm(forward[-1]) < 10 * 1e-4 * math.sqrt(100)
    rate = w.gyro(np.array([1.0, 0.0, 0.0]), rng, t=0.0)
    assert np.allclose(rate, [1.01, 0.0, 0.0]) and np.allclose(w.gyro(np.array([0.0, 1.0, 0.0]), rng, 0.0),
                                                              [0.005, 0.99, 0.0])


def test_the_accelerometer_the_magnetometers_lag_and_the_drifting_hard_iron():
    device = SimulatedVN100({"seed": 6, "accel_bias": "0.05,0,-0.02", "accel_scale": "0.01,0,0", "noise": 0,
                             "mag_delay_ms": 10, "hard_iron_drift": "1e-5,0,0"})
    w, motion = device.world, device.motion
    w.accel_noise = 0.0
    motion.start_at(0.0)
    R = np.eye(3)
    assert np.allclose(w.accel(R, np.random.default_rng(0)), [0.05, 0.0, -9.80665 - 0.02])
    R = rotation_vector([0.0, -math.pi / 2, 0.0])            # x along gravity: its scale shows
    assert w.accel(R, np.random.default_rng(0))[0] == pytest.approx(0.05 - 1.01 * 9.80665, abs=1e-6)
    t = 4.0
    sample = device.sample(t)
    earlier = motion.state(t - 0.010)[0]
    expected = w.iron(w.earth_body(earlier, motion.state(t - 0.010)[3]), t - 0.010)
    assert np.allclose(sample["mag_uncomp"], expected, atol=1e-9)
    C, B = device.truth.true_solution
    assert device.truth.errors(C, B)["heading_error_worst_deg"] < 1e-9
    later = device.truth.errors(C, B, t=600.0)              # 6 mG of drift after ten minutes
    assert later["heading_error_worst_deg"] > 0.5


def test_the_truth_has_its_own_attitudes_and_heading_and_agrees_with_geometry():
    device = SimulatedVN100({"seed": 2})
    C, B = device.truth.true_solution
    turned = rotation_vector(np.radians([0.0, 0.0, 1.0])) @ C
    ours = device.truth.errors(turned, B)
    rotations, tilts, yaws = attitude_grid(yaw_step=15.0, pitch_limit=80.0, pitch_step=10.0, roll_step=20.0)
    raw = device.world.iron(np.einsum("nji,j->ni", rotations, device.world.field_ned))
    theirs = np.degrees(np.angle(np.exp(1j * (headings((raw - B) @ turned.T, tilts) - yaws))))
    assert ours["heading_error_worst_deg"] == pytest.approx(float(np.max(np.abs(theirs))), rel=0.02)
    assert 1.5 < ours["heading_error_worst_deg"] < 2.5


def test_a_run_that_did_not_pass_is_a_miss_and_the_registers_are_judged():
    def row(status, worst, bound, target=0.5):
        return {"variant": "x", "target": target, "status": status, "reason": None, "source": "host",
                "true_worst": worst, "true_rms": worst / 3 if worst is not None else None, "predicted": bound,
                "bound": bound, "rotation_deg": 1.0, "rotation_composed": True, "gyro_consistent": True,
                "collect_seconds": 20.0}
    rows = [row("passed", 0.2, 0.7), row("passed", 0.3, 0.7), row("failed", 0.1, None), row("failed", None, None)]
    s = mc.summary(rows)
    assert s["runs"] == 4 and s["passed"] == 2
    assert s["within_target_pct"] == 50.0 and s["bound_covers_pct"] == 50.0 and s["true_worst_max"] == 0.3
    # a refused run leaves the registers as they were: judged as the device holds them, identity here
    run = mc.calibrate_once({"seed": 3, "motion": "still"}, calibrate_options={"timeout": 20})
    assert run["report"]["status"] == "failed" and run["true"]["heading_error_worst_deg"] > 5.0


@pytest.mark.parametrize("peak", [30.0, 150.0])
def test_an012s_revolutions_peak_at_the_rate_asked(peak):
    motion = SimulatedVN100({"seed": 1, "motion": "axes", "peak_rate": peak}).motion
    motion.start_at(0.0)
    rates = [math.degrees(np.linalg.norm(motion.state(t)[1])) for t in np.arange(0.5, 25.0, 0.1)]   # the first turn
    assert abs(max(rates) - peak) < 0.1 * peak
