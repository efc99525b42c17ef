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


def _vectornav_sdk():
    """VectorNav's own SDK (its published source's ``python/`` folder, built), or a skip: another
    package (vectornav-vn200) is importable under the same name, and CI does not build the SDK."""
    try:
        import vectornav
    except ImportError:
        pytest.skip("VectorNav's SDK is not installed (build its python/ folder to run this)")
    if not (hasattr(vectornav, "Sensor") and hasattr(vectornav, "Registers")):
        pytest.skip("`vectornav` here is not VectorNav's SDK (no Sensor, Registers)")
    return vectornav


def test_vectornav_sdk_reads_registers_5_to_7_with_their_serial_port_field():
    """Issue 22: the SDK's readRegister of registers 5-7 sends the optional serial-port field
    (``$VNRRG,06,0``, its ActiveSerial, by default; 1 or 2; ``?``) and parses the field echoed.
    A `vnhost sim` process: the SDK's calls hold the interpreter, so a simulator in a thread of
    this process would never answer them."""
    from test_cli import SimProcess
    vn = _vectornav_sdk()
    system = vn.Registers.System
    with SimProcess("--speed", "1") as sim:
        sensor = vn.Sensor()
        sensor.connect(sim.path, vn.Sensor.BaudRate.Baud115200)
        try:
            baud, ador, adof = system.BaudRate(), system.AsyncOutputType(), system.AsyncOutputFreq()
            for register in (baud, ador, adof):
                sensor.readRegister(register)
            assert (int(baud.baudRate), int(ador.ador), int(adof.adof)) == (115200, 14, 40)
            ports = {}
            for name in ("Serial1", "Serial2", "Poll"):
                register = system.AsyncOutputFreq()
                register.serialPort = getattr(system.AsyncOutputFreq.SerialPort, name)
                sensor.readRegister(register)
                ports[name] = (int(register.adof), register.serialPort.name)
        finally:
            sensor.disconnect()
    assert ports == {"Serial1": (40, "Serial1"), "Serial2": (40, "Serial2"), "Poll": (40, "Serial1")}, ports
