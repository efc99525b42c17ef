"""Clients written by others, against ``vnhost sim`` on a real pseudo-terminal."""

import binascii
import os
import select
import time

import pytest

from conftest import pty_simulator


def test_vectornav_vn200_driver_polls_the_simulator():
    vectornav = pytest.importorskip("vectornav", reason="vectornav-vn200 needs Python 3.10+")
    with pty_simulator(profile="fw2") as (path, engine):
        with vectornav.VN200(path, timeout=1.0) as vn:
            assert vn.read_model_number() == "VN-100T-CR"
            assert vn.read_firmware_version() == "2.1.0.0"
            assert vn.read_serial_number() == 100015800
            ypr = vn.read_yaw_pitch_roll()
            mag = vn.read_mag()
            accel = vn.read_accel()
        assert set(ypr) == {"yaw", "pitch", "roll"}
        assert 0.2 < sum(v * v for v in mag.values()) ** 0.5 < 1.5
        assert 9.0 < sum(v * v for v in accel.values()) ** 0.5 < 10.6
        commands = [text for _, text in engine.received]
        assert commands[0] == "VNASY,0" and commands[-1] == "VNASY,1"


def _sdk_request(fd, body):
    """As VectorNav's SDK frames it: CRC16 always, and it expects zero-padded ids back."""
    data = body.encode()
    os.write(fd, b"$" + data + b"*%04X\r\n" % binascii.crc_hqx(data, 0))
    deadline = time.monotonic() + 2.0
    buf = b""
    while time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            buf += os.read(fd, 4096)
            for line in buf.split(b"\r\n"):
                if line.startswith(b"$" + data.split(b",")[0] + b","):
                    return line.decode()
    raise AssertionError("no reply to " + body)


def test_crc16_framed_requests_get_zero_padded_replies():
    import tty
    with pty_simulator(profile="fw3") as (path, _):
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            reply = _sdk_request(fd, "VNRRG,5")
            assert reply.startswith("$VNRRG,05,115200*")
            reply = _sdk_request(fd, "VNRRG,1")
            assert reply.startswith("$VNRRG,01,VN-100S-SMD*")
        finally:
            os.close(fd)
