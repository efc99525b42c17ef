"""Tests of the independent VN-100 model: framing, protocol answers, physics, truth."""
import math
import re

import numpy as np
import pytest

from .vn100 import IndependentVN100, checksum8, crc16, frame, euler_to_R

VERIFIED = ["$VNRRG,01*72", "$VNRRG,1*42", "$VNRRG,01,VN-100_v4*47", "$VNRRG,01,VN-100S-SMD*7E",
            "$VNRRG,03,0100015800*51", "$VNRRG,04,2.0.0.0*77", "$VNRRG,05,115200*5D",
            "$VNWRG,5,9600*60", "$VNWRG,06,0*6C", "$VNRRG,07,40*5C",
            "$VNRRG,17,+1.0647,-0.2498,+3.0628*66", "$VNRRG,23,1,0,0,0,1,0,0,0,1,0,0,0*73",
            "$VNWRG,23,1,0,0,0,1,0,0,0,1,0,0,0*76", "$VNRRG,44,0,1,5*6B", "$VNWRG,44,2,3,5*6E",
            "$VNRRG,44*73", "$VNRRG,47*70", "$VNRRG,23*72", "$VNWNV*57", "$VNRFS*5F",
            "$VNRST*4D", "$VNASY,0*4F", "$VNASY,1*4E", "$VNERR,03*72", "$VNERR,12*72",
            "$VNMAG,+1.0647,-0.2498,+3.0628*40",
            "$VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,"
            "-09.701,-00.000018,+00.001122,-00.000551*69",
            "$VNYMR,-078.104,+005.642,+023.096,+00.0125,+00.1252,-00.1042,+00.878,-03.762,"
            "-08.854,-00.010387,-00.028062,-00.061305*68"]
LINE = re.compile(rb"\$([^*$]*)\*([0-9A-F]{2,4})\r\n")


def lines(data):
    """Split device output into bodies, checking every checksum or CRC."""
    out = []
    for body, ck in LINE.findall(data):
        want = "%04X" % crc16(body) if len(ck) == 4 else "%02X" % checksum8(body)
        assert ck.decode() == want, body
        out.append(body.decode())
    return out


def replies(data):
    return [s for s in lines(data) if not s.startswith("VNYMR")]


def quiet(options=None):
    """A device with async output off, ready for request/response tests."""
    d = IndependentVN100(options)
    d.receive(b"$VNWRG,06,0*6C\r\n", 0.1)
    d.output(0.2)
    return d


def ask(d, text, t, wait=0.01):
    d.receive(text.encode() + b"\r\n", t)
    return d.output(t + wait)


# ------------------------------------------------------------------ framing
@pytest.mark.parametrize("s", VERIFIED)
def test_manual_examples_checksum(s):
    body, ck = s[1:].split("*")
    assert "%02X" % checksum8(body.encode()) == ck
    assert frame(body) == (s + "\r\n").encode()


def test_crc16():
    assert crc16(b"123456789") == 0x31C3
    for s in ("$VNRRG,06,1,1*0865", "$VNWRG,75,3,16,01,0721*D415"):
        body, ck = s[1:].split("*")
        assert "%04X" % crc16(body.encode()) == ck
        assert frame(body, 3) == (s + "\r\n").encode()


@pytest.mark.parametrize("bad", ["$VNWRG,06,14*5C", "$VNWRG,05,115200*5D", "$VNRRG,01*73"])
def test_manual_bad_checksums_rejected(bad):
    assert ask(quiet(), bad, 1.0) == b"$VNERR,03*72\r\n"


# ------------------------------------------------------------------ protocol
def test_read_identity_registers():
    d = quiet()
    assert lines(ask(d, "$VNRRG,01*72", 1.0)) == ["VNRRG,01,VN-100T-CR"]
    assert lines(ask(d, "$VNRRG,1*42", 1.1)) == ["VNRRG,01,VN-100T-CR"]
    assert lines(ask(d, "$VNRRG,03*XX", 1.2)) == ["VNRRG,03,0100015800"]
    assert lines(ask(d, "$VNRRG,04*XX", 1.3))[0].startswith("VNRRG,04,2.")
    assert ask(d, "$VNRRG,05*XX", 1.4) == b"$VNRRG,05,115200*5D\r\n"
    assert ask(d, "$VNRRG,07*XX", 1.5) == b"$VNRRG,07,40*5C\r\n"
    assert lines(ask(d, "$VNRRG,06*XX", 1.6)) == ["VNRRG,06,0"]
    assert ask(d, "$VNRRG,23*72", 1.7) == b"$VNRRG,23,1,0,0,0,1,0,0,0,1,0,0,0*73\r\n"
    assert lines(ask(d, "$VNRRG,44*73", 1.8)) == ["VNRRG,44,1,3,5"]
    assert lines(ask(d, "$VNRRG,47*70", 1.9)) == ["VNRRG,47,1,0,0,0,1,0,0,0,1,0,0,0"]
    assert lines(ask(d, "$VNRRG,30*XX", 2.0)) == ["VNRRG,30,0,0,0,0,1,0,1"]
    assert lines(ask(d, "$VNRRG,21*XX", 2.1)) == ["VNRRG,21,1,0,1.8,0,0,-9.793746"]


def test_measurement_registers_plausible():
    d = quiet()
    (r17,) = lines(ask(d, "$VNRRG,17*XX", 1.0))
    assert re.fullmatch(r"VNRRG,17(,[+-]\d\.\d{4}){3}", r17)
    for i, (rid, n) in enumerate(((8, 3), (9, 4), (15, 13), (18, 3), (19, 3), (20, 9), (27, 12),
                                  (54, 11), (80, 7), (239, 9), (46, 14))):
        (r,) = lines(ask(d, "$VNRRG,%d*XX" % rid, 1.1 + i / 10))
        assert r.startswith("VNRRG,%02d," % rid) and len(r.split(",")) == n + 2, r
    acc = [float(x) for x in lines(ask(d, "$VNRRG,18*XX", 3.0))[0].split(",")[2:]]
    assert abs(np.linalg.norm(acc) - 9.80665) < 0.1


def test_write_and_read_back_register23_float32():
    d = quiet()
    vals = [1.01, 0.02, -0.03, 0.02, 0.98, 0.01, -0.03, 0.01, 1.0123456789, 0.1, -0.2, 0.05]
    cmd = "VNWRG,23," + ",".join("%.9f" % v for v in vals)
    (r,) = lines(ask(d, "$" + cmd + "*XX", 1.0))
    got = [float(x) for x in r.split(",")[2:]]
    assert r.startswith("VNWRG,23,") and np.allclose(got, vals, rtol=1e-6, atol=1e-7)
    assert lines(ask(d, "$VNRRG,23*72", 1.1))[0].split(",")[2:] == r.split(",")[2:]


def test_errors():
    d = quiet()
    assert ask(d, "$VNRRG,99*XX", 1.0) == b"$VNERR,08*79\r\n"
    assert lines(ask(d, "$VNWRG,07,33*XX", 1.1)) == ["VNERR,07"]
    assert lines(ask(d, "$VNWRG,44,1,3*XX", 1.2)) == ["VNERR,05"]
    assert lines(ask(d, "$VNWRG,44,1,3,5,1*XX", 1.3)) == ["VNERR,06"]
    assert lines(ask(d, "$VNFOO*XX", 1.4)) == ["VNERR,04"]
    assert lines(ask(d, "$VNWRG,47,1,0,0,0,1,0,0,0,1,0,0,0*XX", 1.5)) == ["VNERR,09"]
    assert lines(ask(d, "$VNWRG,44,1,2,5*XX", 1.6)) == ["VNERR,07"]
    d.receive(b"$VNWRG,06,14*XX\r\n", 1.7)
    assert replies(ask(d, "$VNWRG,07,100*XX", 1.7, 0.0006)) == ["VNWRG,06,14", "VNERR,12"]
    assert ask(quiet(), "$VNWRG,07,100*XX", 1.0) != b"$VNERR,12*72\r\n"   # off: no limit
    assert replies(ask(d, "$VNRRG," + "1" * 300 + "*XX", 2.0)) == ["VNERR,02"]


def test_error_mode_silent():
    d = quiet()
    assert lines(ask(d, "$VNWRG,30,0,0,0,0,1,0,0*XX", 1.0)) == ["VNWRG,30,0,0,0,0,1,0,0"]
    assert ask(d, "$VNRRG,99*XX", 1.1) == b""


def test_split_command_and_noise_bytes():
    d = quiet()
    d.receive(b"garbage$VNR", 1.0)
    d.receive(b"RG,0", 1.01)
    d.receive(b"1*72\r", 1.02)
    assert lines(d.output(1.03)) == ["VNRRG,01,VN-100T-CR"]
    d.receive(b"$VNRRG,01\x01*72\r\n$VNRRG,01*72\n", 1.1)   # first packet dropped
    assert lines(d.output(1.2)) == ["VNRRG,01,VN-100T-CR"]
    d.receive(b"$VNRRG,0$VNRRG,04*XX\r\n", 1.3)             # second $ starts over
    assert lines(d.output(1.4))[0].startswith("VNRRG,04,")


def test_crc_mode_output_and_input():
    d = quiet()
    assert lines(ask(d, "$VNWRG,30,0,0,0,0,3,0,1*XX", 1.0)) == ["VNWRG,30,0,0,0,0,3,0,1"]
    out = ask(d, "$" + "VNRRG,01*%04X" % crc16(b"VNRRG,01"), 1.1)
    assert re.fullmatch(rb"\$VNRRG,01,VN-100T-CR\*[0-9A-F]{4}\r\n", out)
    assert lines(out) == ["VNRRG,01,VN-100T-CR"]
    assert re.fullmatch(rb"\$VNRRG,05,115200\*[0-9A-F]{4}\r\n", ask(d, "$VNRRG,05*XX", 1.2))


def test_reply_timing_and_async_interleave():
    d = IndependentVN100()
    d.output(1.0)
    d.receive(b"$VNRRG,01*72\r\n", 1.0)
    assert d.next_event() == pytest.approx(1.0005)
    assert lines(d.output(1.0004)) == []
    assert lines(d.output(1.0006)) == ["VNRRG,01,VN-100T-CR"]
    out = lines(d.output(2.0))
    assert len(out) == 40 and all(s.startswith("VNYMR,") and len(s.split(",")) == 13 for s in out)


def test_asy_pause_resume_and_types():
    d = IndependentVN100()
    d.output(1.0)
    assert lines(ask(d, "$VNASY,0*4F", 1.0, 0.0006)) == ["VNASY,0"]
    assert d.output(3.0) == b"" and d.next_event() == math.inf
    assert lines(ask(d, "$VNASY,1*4E", 3.0, 0.0006)) == ["VNASY,1"]
    for i, (ador, head, n) in enumerate(((8, "VNQMR", 13), (13, "VNMAR", 9), (19, "VNIMU", 11),
                                          (14, "VNYMR", 12))):
        ask(d, "$VNWRG,06,%d*XX" % ador, 4.0 + i)
        out = lines(d.output(4.6 + i))
        assert len(out) > 10 and out[-1].startswith(head) and len(out[-1].split(",")) == n + 1


def test_wnv_busy_then_rst_reloads_flash_rfs_factory():
    d = quiet()
    d.receive(b"$VNWRG,07,10*XX\r\n$VNWNV*57\r\n$VNRRG,07*XX\r\n", 1.0)
    assert lines(d.output(1.4)) == ["VNWRG,07,10"]
    assert lines(d.output(1.6)) == ["VNWNV", "VNRRG,07,10"]
    ask(d, "$VNWRG,07,20*XX", 2.0)
    assert lines(ask(d, "$VNRST*4D", 3.0)) == ["VNRST"]
    assert ask(d, "$VNRRG,07*XX", 3.5) == b""                    # rebooting: silence
    assert lines(ask(d, "$VNRRG,07*XX", 5.0)) == ["VNRRG,07,10"]   # reloaded from flash
    assert lines(ask(d, "$VNRFS*5F", 6.0)) == ["VNRFS"]
    d.output(7.6)
    assert replies(ask(d, "$VNRRG,06*XX", 7.6, 0.0006)) == ["VNRRG,06,14"]   # async back on
    d.output(8.0)
    assert replies(ask(d, "$VNRRG,07*XX", 8.0, 0.0006)) == ["VNRRG,07,40"]


def test_bytes_do_not_depend_on_polling():
    opts = {"jitter_ms": 2, "burst_ms": 16, "motion_start": 0.5}
    a, b = IndependentVN100(opts), IndependentVN100(opts)
    cmds = [(0.3, b"$VNRRG,17*XX\r\n"), (1.2, b"$VNWRG,44,2,3,5*6E\r\n"),
            (2.5, b"$VNRRG,47*XX\r\n")]
    out_a = b"".join([(a.receive(c, t) or a.output(t)) for t, c in cmds]) + a.output(4.0)
    out_b, t = b"", 0.0
    for tc, c in cmds:
        while t < tc:
            out_b += b.output(t)
            t = min(b.next_event(), tc)
        b.receive(c, tc)
    out_b += b.output(4.0)
    assert out_a == out_b and len(lines(out_a)) > 100


def test_burst_and_clock_error():
    d = IndependentVN100({"burst_ms": 16})
    times = []
    t = d.next_event()
    while t < 2.0:
        times.append(t)
        d.output(t)
        t = d.next_event()
    assert all(abs(x / 0.016 - round(x / 0.016)) < 1e-6 for x in times)
    fast = IndependentVN100({"clock_error": 0.05})
    assert len(lines(fast.output(20.0))) == pytest.approx(40 * 1.05 * 20, abs=2)


def test_unknown_option():
    with pytest.raises(ValueError):
        IndependentVN100({"no_such_option": 1})


# ------------------------------------------------------------------ physics
def test_level_still_device_readings():
    d = IndependentVN100({"motion": "still"})
    rows = [[float(x) for x in s.split(",")[1:]] for s in lines(d.output(2.0))]
    a = np.mean(rows, axis=0)
    assert np.allclose(a[6:9], [0, 0, -9.80665], atol=0.02)
    assert np.linalg.norm(a[9:12]) < 0.004 and abs(a[1]) < 0.5 and abs(a[2]) < 0.5


def test_accelerometer_is_body_specific_force():
    d = IndependentVN100({"motion_start": 0, "accel_noise": 0, "hand_accel": 0.5})
    rng = np.random.default_rng(0)
    for t in np.arange(0.5, 20, 0.37):
        m = d._measure(t, rng)
        assert np.allclose(m["acc"], m["R"].T @ (m["a_lin"] - [0, 0, 9.80665]), atol=1e-9)
    rms = np.sqrt(np.mean([d._measure(t, rng)["a_lin"] ** 2 for t in np.arange(20, 80, 0.05)]))
    assert 0.3 < rms < 0.7


@pytest.mark.parametrize("motion,rate", [("hand", 60), ("hand", 300), ("axes", 60), ("car", 60)])
def test_gyro_matches_attitude_change(motion, rate):
    d = IndependentVN100({"motion": motion, "turn_rate": rate, "motion_start": 0,
                          "gyro_noise": 0, "gyro_bias": 0, "pauses": 1})
    h, speeds = 1e-3, []
    for t in np.arange(0.2, 40, 0.13):
        R1, R2 = d.motion.state(t - h / 2)[0], d.motion.state(t + h / 2)[0]
        w = d.motion.state(t)[1]
        dR = R1.T @ R2                      # body-frame rotation over h
        v = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * h)
        assert np.allclose(v, w, atol=2e-3 * max(1, np.linalg.norm(w))), (t, v, w)
        speeds.append(np.linalg.norm(w))
    if motion == "hand":
        assert 0.6 * math.radians(rate) < np.mean(speeds) < 1.4 * math.radians(rate)


def ymr_rates(options, seconds=20.0):
    """From async YMR lines: rate from consecutive attitudes, and the reported gyro."""
    d = IndependentVN100(dict(options, motion_start=0, turn_rate=30))
    ask(d, "$VNWRG,07,50*XX", 0.0)
    rows = [[float(x) for x in s.split(",")[1:]] for s in lines(d.output(seconds))
            if s.startswith("VNYMR")]
    rows = np.array(rows)
    Rs = [euler_to_R(*np.radians(r[:3])) for r in rows]
    est = []
    for R1, R2 in zip(Rs[:-1], Rs[1:]):
        dR = R1.T @ R2
        est.append(np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 0.04)
    gyro = (rows[1:, 9:12] + rows[:-1, 9:12]) / 2
    return np.array(est).ravel(), gyro.ravel()


@pytest.mark.parametrize("sign,units,ratio", [(1, "rad", 1.0), (-1, "rad", -1.0),
                                              (1, "deg", 180 / math.pi)])
def test_async_gyro_sign_and_units(sign, units, ratio):
    est, gyro = ymr_rates({"gyro_sign": sign, "gyro_units": units})
    k = np.dot(est, gyro) / np.dot(est, est)
    assert k == pytest.approx(ratio, rel=0.05)
    assert abs(np.corrcoef(est, gyro)[0, 1]) > 0.97


# ------------------------------------------------------------------ truth and estimator
def test_truth_true_vs_identity():
    d = IndependentVN100({"seed": 3})
    tr = d.truth()
    C, B = np.array(tr["true_solution"]["C"]), np.array(tr["true_solution"]["B"])
    worst, rms = tr["heading_errors"](C, B)
    assert worst < 1e-6 and rms < 1e-6
    assert tr["heading_error_worst_deg"] > 10 and tr["norm_half_range_pct"] > 5
    assert np.allclose(tr["effective"]["C"], np.eye(3))
    # a symmetric fit misses the rotation part of the soft iron
    U, s, Vt = np.linalg.svd(C)
    P = Vt.T @ np.diag(s) @ Vt
    assert d.heading_errors(P, B)[0] > 0.3
    ask(d, "$VNWRG,23," + ",".join("%.9f" % v for v in list(C.ravel()) + list(B)) + "*XX", 1.0)
    ask(d, "$VNWRG,44,0,1,5*XX", 1.1)
    tr = d.truth()
    assert tr["heading_error_worst_deg"] < 1e-3 and tr["norm_half_range_pct"] < 1e-3


@pytest.mark.parametrize("estimator", ["magnetometer", "gravity"])
def test_onboard_estimator_converges(estimator):
    d = quiet({"estimator": estimator, "seed": 2})
    ask(d, "$VNWRG,44,2,3,5*6E", 1.0)
    d.output(80.0)
    tr = d.truth()
    C47, B47 = np.array(tr["register47"]["C"]), np.array(tr["register47"]["B"])
    Ct, Bt = np.array(tr["true_solution"]["C"]), np.array(tr["true_solution"]["B"])
    assert np.allclose(B47, Bt, atol=0.01)
    U, s, Vt = np.linalg.svd(Ct)
    P = Vt.T @ np.diag(s) @ Vt
    P /= np.cbrt(np.linalg.det(P))
    if estimator == "magnetometer":
        assert np.allclose(C47, C47.T, atol=1e-4) and np.allclose(C47, P, atol=0.03)
    else:
        assert tr["heading_error_worst_deg"] < 1.0
    assert tr["norm_half_range_pct"] < 1.0


def test_hsi_reset_clears_and_off_freezes():
    d = quiet({"motion_start": 0})
    d.output(40.0)
    c40 = lines(ask(d, "$VNRRG,47*70", 40.0))[0]
    assert c40 != "VNRRG,47,1,0,0,0,1,0,0,0,1,0,0,0"
    ask(d, "$VNWRG,44,0,3,5*XX", 40.1)
    d.output(50.0)
    assert lines(ask(d, "$VNRRG,47*70", 50.0))[0] == c40
    assert lines(ask(d, "$VNWRG,44,2,3,5*6E", 50.1)) == ["VNWRG,44,1,3,5"]
    assert lines(ask(d, "$VNRRG,47*70", 50.2))[0] == "VNRRG,47,1,0,0,0,1,0,0,0,1,0,0,0"


def test_motion_waits_for_hsi_reset():
    d = quiet({"motion": "hand"})
    r0 = d.truth()["attitude"]
    d.output(10.0)
    assert d.truth()["attitude"] == r0 and d.truth()["motion_started"] is None
    ask(d, "$VNWRG,44,2,3,5*6E", 10.0)
    d.output(12.0)
    assert d.truth()["motion_started"] == 10.0 and d.truth()["attitude"] != r0


def test_baud_change_reply_first_then_host_must_follow():
    d = quiet()
    d.host_baud = 115200
    assert ask(d, "$VNWRG,5,9600*60", 1.0) == b"$VNWRG,05,9600*" + b"%02X" % checksum8(
        b"VNWRG,05,9600") + b"\r\n"
    assert ask(d, "$VNRRG,05*XX", 1.1) == b""          # wrong baud: not understood
    d.host_baud = 9600
    assert lines(ask(d, "$VNRRG,05*XX", 1.2)) == ["VNRRG,05,9600"]


def test_pipeline_23_then_47():
    d = quiet({"motion_start": 0, "seed": 5})
    ask(d, "$VNWRG,23,1.1,0,0,0,0.9,0,0,0,1,0.01,0.02,0.03*XX", 0.5)
    d.output(60.0)
    tr = d.truth()
    C23, B23 = np.diag([1.1, 0.9, 1.0]), np.array([0.01, 0.02, 0.03])
    C47, B47 = np.array(tr["register47"]["C"]), np.array(tr["register47"]["B"])
    assert np.allclose(tr["effective"]["C"], C47 @ C23)
    assert np.allclose(tr["effective"]["B"], B23 + np.linalg.solve(C23, B47))
    r54, r17 = lines(ask(d, "$VNRRG,54*XX\r\n$VNRRG,17*XX", 60.0))   # same internal sample
    raw, mag = [[float(x) for x in r.split(",")[2:5]] for r in (r54, r17)]
    want = C47 @ (C23 @ (np.array(raw) - B23) - B47)
    assert np.allclose(mag, want, atol=2e-4)
