"""The simulator against its truth: the estimator, the pipeline, motion and time."""

import math

import numpy as np
import pytest

from simtools import Bench, messages, replies
from vnhost.sim.motion import write_motion_file
from vnhost.sim.vehicles import make_motion
from vnhost.sim.options import AUTO_START_SECONDS
from vnhost.geometry import compose
from vnhost.sim.truth import Truth
from vnhost.geometry import matrix_from_ypr
from vnhost.sim.world import World


def onboard(motion, estimator="magnetometer", seconds=30, rate=5, seed=1, **options):
    bench = Bench(motion=motion, estimator=estimator, seed=seed, **options)
    bench.send("WRG,6,0")
    bench.calibrate_onboard(rate)
    bench.run(seconds, step=0.5)
    return bench, bench.sim.truth_report()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gravity_estimator_reaches_half_a_degree_from_tumble_within_30_s(seed):
    _, truth = onboard("tumble", "gravity", seed=seed)
    assert truth["heading_error_worst_deg"] < 0.5
    assert truth["norm_half_range_pct"] < 0.5


@pytest.mark.parametrize("seed", [1, 2])
def test_magnetometer_only_estimator_leaves_the_rotation_in(seed):
    bench, truth = onboard("tumble", "magnetometer", seed=seed)
    assert truth["norm_half_range_pct"] < 0.5           # the norm looks perfect...
    assert truth["heading_error_worst_deg"] > 2.0       # ...yet headings are off by degrees
    C47 = np.array(bench.sim.regs[47][:9]).reshape(3, 3)
    assert np.allclose(C47, C47.T, atol=1e-9)


def test_gravity_estimator_gives_a_full_matrix():
    bench, _ = onboard("tumble", "gravity")
    C47 = np.array(bench.sim.regs[47][:9]).reshape(3, 3)
    assert np.abs(C47 - C47.T).max() > 1e-3


def stretch_error(bench):
    """How far register 47's symmetric stretch (what the norm can see) is from the truth's."""
    def stretch(C):
        w, V = np.linalg.eigh(C.T @ C)
        P = V @ np.diag(np.sqrt(w)) @ V.T
        return P / np.cbrt(np.linalg.det(P))
    C_true, _ = bench.sim.truth.true_solution
    C47 = np.array(bench.sim.regs[47][:9]).reshape(3, 3)
    return np.abs(stretch(C47) - stretch(C_true)).max()


@pytest.mark.parametrize("estimator", ["magnetometer", "gravity"])
def test_planar_motion_does_not_reach_the_soft_iron(estimator):
    bench, truth = onboard("planar", estimator, seconds=60)
    assert stretch_error(bench) > 0.02
    assert truth["heading_error_worst_deg"] > 2.0
    tumbled, _ = onboard("tumble", estimator, seconds=60)
    assert stretch_error(tumbled) < 0.005


def test_rate_1_is_slower_than_rate_5():
    _, slow = onboard("tumble", "gravity", seconds=20, rate=1)
    _, fast = onboard("tumble", "gravity", seconds=20, rate=5)
    assert slow["heading_error_worst_deg"] > 5 * fast["heading_error_worst_deg"]
    _, settled = onboard("tumble", "gravity", seconds=90, rate=1)
    assert settled["heading_error_worst_deg"] < 0.5


def test_off_freezes_register_47_and_reset_clears_it():
    bench, _ = onboard("tumble", "gravity", seconds=20)
    bench.send("WRG,44,0,3,5")
    frozen = list(bench.sim.regs[47])
    bench.run(30, step=0.5)
    assert bench.sim.regs[47] == frozen
    bench.send("WRG,44,2,3,5")
    assert bench.sim.regs[47] == [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]


def test_known_magnetic_disturbance_pauses_the_estimator():
    bench, _ = onboard("tumble", "gravity", seconds=10)
    bench.send("KMD,1")
    paused = list(bench.sim.regs[47])
    bench.run(20, step=0.5)
    assert bench.sim.regs[47] == paused


def test_estimator_runs_after_a_non_identity_register_23_and_the_pipeline_composes():
    bench = Bench(motion="tumble", estimator="gravity", seed=4)
    C_true, B_true = bench.sim.truth.true_solution
    # a register 23 that undoes half the hard iron and none of the soft iron
    half = B_true / 2
    bench.send("WRG,23,1.05,0,0,0,0.95,0,0,0,1,{:.6f},{:.6f},{:.6f}".format(*half))
    bench.send("WRG,6,0")
    bench.calibrate_onboard(5)
    bench.run(30, step=0.5)
    truth = bench.sim.truth_report()
    assert truth["heading_error_worst_deg"] < 0.5
    C23, B23 = np.diag([1.05, 0.95, 1.0]), half
    r47 = bench.sim.regs[47]
    C_eff, B_eff = compose(C23, B23, np.array(r47[:9]).reshape(3, 3), r47[9:])
    assert np.allclose(truth["effective"]["C"], C_eff)
    assert np.allclose(B_eff, B_true, atol=2e-3)
    # HSIOutput 1: register 23 only; the on-board solution is not applied
    bench.send("WRG,44,0,1,5")
    assert bench.sim.truth_report()["heading_error_worst_deg"] > 2.0


def test_imu_output_is_after_register_23_and_before_register_47():
    bench, _ = onboard("tumble", "gravity", seconds=20)
    bench.send("WRG,6,19")
    bench.send("WRG,7,40")
    imu = messages(bench.run(21), "IMU")
    bench.send("WRG,6,10")
    mag = messages(bench.run(22), "MAG")
    imu_norms = [np.linalg.norm(m.values["mag"]) for m in imu]
    mag_norms = [np.linalg.norm(m.values["mag"]) for m in mag]
    assert np.std(imu_norms) / np.mean(imu_norms) > 5 * np.std(mag_norms) / np.mean(mag_norms)


def test_every_async_type_follows_the_same_motion():
    bench = Bench(motion="tumble", motion_start="0", seed=2, noise="0")
    bench.send("WRG,44,0,1,5")  # output: register 23 (identity) only
    ymr = messages(bench.run(10))
    world = bench.sim.world
    for a, b in zip(ymr[:-1], ymr[1:]):
        R = matrix_from_ypr(*np.radians(a.values["ypr"]))
        gravity_body = R.T @ np.array([0, 0, -9.80665])
        assert np.linalg.norm(np.array(a.values["accel"]) - gravity_body) < 0.6  # hand-held jiggle
        raw = world.soft_iron @ (R.T @ world.field_ned) + world.hard_iron
        assert np.allclose(a.values["mag"], raw, atol=3e-4)   # printed to 4 decimals
        R2 = matrix_from_ypr(*np.radians(b.values["ypr"]))
        W = R.T @ (R2 - R) / 0.025
        rate = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2
        assert np.linalg.norm(rate - np.array(a.values["gyro"])) < 0.1


def test_hand_held_acceleration_is_a_few_tenths():
    bench = Bench(motion="tumble", motion_start="0", seed=2)
    ymr = messages(bench.run(20))
    norms = [np.linalg.norm(m.values["accel"]) for m in ymr]
    spread = max(abs(n - 9.80665) for n in norms)
    assert 0.1 < spread < 1.0


def test_motion_starts_at_the_reset():
    bench = Bench(motion="tumble", seed=1, motion_start="reset")
    early = messages(bench.run(10))
    yaws = [m.values["ypr"][0] for m in early]
    assert max(yaws) - min(yaws) < 15          # held, swaying a little
    bench.calibrate_onboard()
    later = messages(bench.run(20))
    yaws = [m.values["ypr"][0] for m in later]
    assert max(yaws) - min(yaws) > 90


def test_motion_starts_by_default_at_the_reset_or_soon_after_the_first_command():
    told = Bench(motion="tumble", seed=1)
    told.send("RRG,1", at=1.0)
    told.run(2.0)
    told.calibrate_onboard()                     # told to turn before the delay is up: turns from then
    yaws = [m.values["ypr"][0] for m in messages(told.run(2.0 + 20))]
    assert max(yaws) - min(yaws) > 90
    assert told.sim.motion.start == 2.0
    untold = Bench(motion="tumble", seed=1)      # a check, a recording: nobody resets the estimator
    untold.run(8.0)
    assert untold.sim.motion.start is None       # no host yet: held still
    untold.send("RRG,1")
    early = messages(untold.run(8.0 + AUTO_START_SECONDS - 0.1))
    assert max(m.values["ypr"][0] for m in early) - min(m.values["ypr"][0] for m in early) < 15
    later = messages(untold.run(8.0 + AUTO_START_SECONDS + 20))
    assert max(m.values["ypr"][0] for m in later) - min(m.values["ypr"][0] for m in later) > 90
    assert untold.sim.motion.start == 8.0 + AUTO_START_SECONDS


def test_motion_can_start_at_a_set_time():
    bench = Bench(motion="planar", motion_start="5")
    ymr = messages(bench.run(4.9))
    assert max(m.values["ypr"][0] for m in ymr) - min(m.values["ypr"][0] for m in ymr) < 1
    ymr = messages(bench.run(12))
    assert max(m.values["ypr"][0] for m in ymr) - min(m.values["ypr"][0] for m in ymr) > 60


@pytest.mark.parametrize("name", ["tumble", "axes", "planar", "hemisphere", "still"])
def test_motions_are_calm(name):
    motion = make_motion(name, start=0.0)
    rates = [np.linalg.norm(motion.state(t)[1]) for t in np.arange(0, 60, 0.1)]
    assert math.degrees(max(rates)) < 100


def test_axes_turns_about_each_principal_axis_in_turn():
    motion = make_motion("axes", start=0.0)
    for start, axis in ((0.0, 0), (9.0, 1), (18.0, 2)):
        rate = np.abs(motion.state(start + 4.0)[1])
        # the body rate is mostly about one axis (the hand's sway adds a little)
        assert np.argmax(rate) == axis and rate[axis] > 0.5


def test_file_motion_replays_quaternions(tmp_path):
    path = str(tmp_path / "m.txt")
    write_motion_file(path, make_motion("tumble"), 20)
    replay = make_motion("file:" + path, start=0.0)
    original = make_motion("tumble", start=0.0)
    for t in (0.0, 3.3, 12.1):
        a = replay.pose(t)
        b = original.pose(t)
        assert np.allclose(a, b, atol=2e-2)


def test_truth_errors():
    rng = np.random.default_rng(0)
    world = World(hard_iron=(0.1, -0.2, 0.05), soft_iron=np.eye(3) + rng.uniform(-0.1, 0.1, (3, 3)))
    truth = Truth(world)
    C, B = truth.true_solution
    assert truth.errors(C, B)["heading_error_worst_deg"] < 1e-9
    assert truth.errors(3 * C, B)["norm_half_range_pct"] < 1e-9
    off = truth.errors(C, B + np.array([0.005, 0, 0]))
    assert 0.5 < off["heading_error_worst_deg"] < 5
    assert off["norm_half_range_pct"] == pytest.approx(100 * 0.005 / 0.5, rel=0.3)


def test_disturbances_move_the_field():
    still = Bench(motion="still", noise="0", dc_bias="0.05", dc_period="2")
    mags = [m.values["mag"] for m in messages(still.run(4.5))]
    assert np.ptp(np.array(mags), axis=0).max() > 0.04
    rippled = Bench(motion="still", noise="0", ac_ripple="0.01")
    mags = [m.values["mag"] for m in messages(rippled.run(2))]
    assert np.ptp(np.array(mags), axis=0).max() > 0.01
    steel = Bench(motion="tumble", motion_start="0", noise="0", gradient="2", hard_iron="0,0,0",
                  soft_iron="1,0,0,0,1,0,0,0,1")
    norms = [np.linalg.norm(m.values["mag"]) for m in messages(steel.run(5))]
    assert np.ptp(norms) > 0.01


def test_given_world_options():
    bench = Bench(motion="still", noise="0", field="0.3", dip="0", hard_iron="0.1,0,0",
                  soft_iron="1,0,0,0,1,0,0,0,1")
    (message,) = messages(bench.run(0.01))
    assert np.linalg.norm(np.array(message.values["mag"]) - [0.1, 0, 0]) == pytest.approx(0.3, abs=1e-4)
    truth = bench.sim.truth_report()
    assert truth["hard_iron"] == [0.1, 0.0, 0.0] and truth["dip_deg"] == 0.0


def test_seeded_world_is_realistic():
    for seed in range(20):
        world = Bench(seed=seed).sim.world
        assert np.abs(world.hard_iron).max() <= 0.25
        assert np.abs(world.soft_iron - np.eye(3)).max() < 0.25
        assert np.abs(world.soft_iron - world.soft_iron.T).max() > 1e-3


def test_register_46_bins_fill_on_fw2_and_stay_zero_on_fw3():
    for profile, filled in (("fw2", True), ("fw3", False)):
        bench = Bench(profile=profile, motion="tumble")
        bench.send("WRG,6,0")
        bench.calibrate_onboard()
        bench.run(20, step=0.5)
        bench.send("RRG,46")
        (reply,) = replies(bench.run(20.1))
        bins = [int(v) for v in reply.fields[-8:]]
        assert (sum(1 for b in bins if b > 0) == 8) is filled
