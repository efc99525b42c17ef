"""The serial client against the simulator: one suite, run in-process and over a real pty."""

import os

import pytest

from vnhost.errors import ConfigError, DeviceError, NoDeviceError
from vnhost.protocol import CHECKSUM_16
from vnhost.registers import (REGISTERS, AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal,
                              CommunicationProtocolControl, HsiMode, HsiOutput, MagCalControl,
                              MagCompensation, ModelNumber)
from vnhost.device import LONG_TIMEOUT, Device
from vnhost.sim.device import REBOOT_SECONDS


@pytest.mark.parametrize("profile,firmware,generation", [("fw1", "1.1.140.0", 1), ("fw2", "2.1.0.0", 2),
                                                          ("fw3", "3.1.0.0", 3)])
def test_identify_every_profile(backend, profile, firmware, generation):
    device, _ = backend(profile=profile)
    assert device.info.firmware == firmware
    assert device.generation == generation
    assert device.info.model.startswith("VN-100")
    assert isinstance(device.info.serial_number, int)


@pytest.mark.parametrize("profile", ["fw1", "fw2", "fw3"])
def test_every_known_register_reads_and_decodes(backend, profile):
    device, _ = backend(profile=profile)
    for reg in sorted(REGISTERS):
        value = device.read_register(reg)
        assert type(value).id == reg


def test_write_register_23_verifies_and_keeps_negative_values(backend):
    device, engine = backend()
    value = MagCompensation(((1.01, -0.02, 0.003), (-0.02, 0.98, 0.0), (0.003, 0.0, 1.0)),
                            (-0.01, 0.123456, -0.25))
    readback = device.write_register(value)
    for a, b in zip(value.flat(), readback.flat()):
        assert abs(a - b) < 1e-6
    assert engine.regs[23][9] == pytest.approx(-0.01)


def test_hsimode_reset_is_not_expected_to_read_back(backend):
    device, engine = backend(profile="fw2")
    control = device.read_register(MagCalControl)
    reset = control.replace(device.generation, mode=HsiMode.RESET)
    after = device.write_register(reset)
    assert after.mode(device.generation) is HsiMode.RUN  # fw2 keeps the previous mode
    assert device.read_register(CalculatedMagCal) == CalculatedMagCal()


def test_device_errors_carry_their_code(backend):
    device, _ = backend(profile="fw3")
    with pytest.raises(DeviceError) as info:
        device.transact("RRG", [99])
    assert info.value.code == 8
    with pytest.raises(DeviceError) as info:
        device.transact("WRG", [1, "X"])
    assert info.value.code == 9
    with pytest.raises(DeviceError) as info:
        device.transact("WRG", [44, 1, 1])
    assert info.value.code == 5
    with pytest.raises(DeviceError) as info:
        device.transact("WRG", [44, 1, 1, 5, 7])
    assert info.value.code == 6
    with pytest.raises(DeviceError) as info:
        device.transact("WRG", [44, 1, 2, 5])
    assert info.value.code == 7
    with pytest.raises(DeviceError) as info:
        device.transact("TAR")
    assert info.value.code == 4


def test_client_refuses_to_write_a_read_only_register(backend):
    device, _ = backend()
    with pytest.raises(ConfigError):
        device.write_register(ModelNumber("x"))


def test_async_lines_arrive_and_interleave_with_replies(backend):
    device, _ = backend()
    first = device.read_async(timeout=1.0)
    assert first is not None and first.header == "YMR"
    assert len(first.values["mag"]) == 3
    for _ in range(5):
        device.read_register(MagCompensation)
    messages = [device.read_async(timeout=1.0) for _ in range(3)]
    assert all(m is not None and m.header == "YMR" for m in messages)


def test_async_type_and_rate_follow_registers_6_and_7(backend):
    device, _ = backend()
    device.write_register(AsyncDataOutputType(10))
    device.write_register(AsyncDataOutputFrequency(20))
    device.async_messages.clear()
    kinds = {device.read_async(timeout=1.0).header for _ in range(3)}
    assert kinds == {"MAG"}


def test_crc16_mode_round_trip(backend):
    device, engine = backend()
    control = device.read_register(CommunicationProtocolControl)
    device.write_register(CommunicationProtocolControl(*control.flat()[:4], 3, control.spi_checksum,
                                                       control.error_mode))
    assert device.checksum == CHECKSUM_16
    assert device.read_register(ModelNumber).model
    assert engine.received[-1][1].startswith("VNRRG")


def test_write_settings_persist_across_reset(backend):
    """WNV keeps what was written: a reset reloads flash, not what was written since; RFS the factory's."""
    device, engine = backend()
    changed = MagCompensation(B=(0.05, 0.0, 0.0))
    device.write_register(changed)
    device.write_settings()
    device.write_register(MagCompensation(B=(0.07, 0.0, 0.0)))
    device.transact("RST", timeout=LONG_TIMEOUT, retries=0)
    device.clock.sleep(REBOOT_SECONDS)
    assert device.read_register(MagCompensation).B[0] == pytest.approx(0.05)
    device.transact("RFS", timeout=LONG_TIMEOUT, retries=0)
    device.clock.sleep(REBOOT_SECONDS)
    assert device.read_register(MagCompensation) == MagCompensation()


def test_queue_is_bounded_and_counts_drops():
    device = Device.open("vnsim://?speed=max", async_queue=5)
    device.clock.sleep(2.0)  # 80 lines at 40 Hz pile up
    device.poll()
    assert len(device.async_messages) == 5
    assert device.async_dropped >= 70
    device.close()


def test_no_such_port():
    with pytest.raises(NoDeviceError):
        Device.open("/dev/does-not-exist-vnhost")


def test_bad_url_option_is_a_config_error():
    with pytest.raises(ConfigError):
        Device.open("vnsim://?colour=blue")


def test_second_client_on_a_locked_pty_is_refused():
    from vnhost.errors import PortBusyError
    from conftest import pty_simulator
    with pty_simulator() as (path, _):
        first = Device.open(path)
        try:
            with pytest.raises(PortBusyError):
                Device.open(path)
        finally:
            first.close()
        Device.open(path).close()  # free again once the first closed


def test_pty_can_be_opened_again_and_again():
    from conftest import pty_simulator
    with pty_simulator() as (path, _):
        for _ in range(5):
            with Device.open(path) as device:
                assert device.read_register(ModelNumber).model


def test_hsi_output_meanings_per_generation():
    c = MagCalControl(1, 3, 5)
    assert c.output(2) is HsiOutput.ONBOARD and c.output(1) is HsiOutput.ONBOARD
    assert MagCalControl(1, 0, 5).output(1) is HsiOutput.OFF
    assert MagCalControl(1, 0, 5).output(2) is None
    with pytest.raises(ConfigError):
        MagCalControl.build(HsiMode.RUN, HsiOutput.OFF, 5, 3)


def test_a_stale_pid_file_never_blocks_and_the_holder_is_named():
    import os
    from conftest import pty_simulator
    from vnhost.port import pid_file
    from vnhost.errors import PortBusyError
    with pty_simulator() as (path, _):
        with open(pid_file(path), "w") as f:
            f.write("999999 vnhost calibrate\n")       # a holder long gone
        with Device.open(path):
            assert open(pid_file(path)).read().startswith(str(os.getpid()))
            with pytest.raises(PortBusyError) as info:
                Device.open(path)
            assert "process {}".format(os.getpid()) in str(info.value)
        assert not os.path.exists(pid_file(path))


def test_the_matcher_sets_late_replies_aside_and_judges_errors_without_a_port():
    from vnhost.matcher import ASYNC, FAILED, MAYBE_LATE, NOTICE, OTHER, REPLY, RESEND, Matcher, request_key
    from vnhost.protocol import frame, parse_packet

    def packet(cmd, *fields):
        return parse_packet(frame(cmd, fields))

    matcher = Matcher(window=1.0)
    key = request_key("RRG", "5")
    reply = packet("RRG", "05", "115200")
    assert matcher.judge(key, reply, 0.0) == (REPLY, None)
    matcher.abandon(key, 1, 0.0)                 # an earlier sending's answer may still come
    assert matcher.judge(key, reply, 0.5) == (MAYBE_LATE, None)
    assert matcher.judge(key, reply, 0.6) == (REPLY, None)
    matcher.abandon(key, 1, 0.0)
    assert matcher.judge(key, reply, 1.5) == (REPLY, None)   # too late to be that one
    assert matcher.judge(key, packet("RRG", "06", "14"), 0.0) == (OTHER, None)
    assert matcher.judge(key, packet("ERR", "08"), 0.0) == (FAILED, 8)
    assert matcher.judge(key, packet("ERR", "03"), 0.0) == (RESEND, 3)
    assert matcher.judge(key, packet("ERR", "0A"), 0.0) == (NOTICE, 10)
    assert matcher.judge(key, packet("YMR", *["0"] * 12), 0.0) == (ASYNC, None)


def test_the_inbox_cuts_the_stream_and_bounds_the_queue():
    from vnhost.matcher import Inbox
    from vnhost.protocol import frame
    inbox = Inbox(capacity=2)
    stream = b"noise" + frame("RRG", ["01", "VN-100"]) + b"$VNYMR,1*00\r\n" + b"".join(
        frame("MAG", ["0.1", "0.2", "0.3"]) for _ in range(3))
    for i in range(0, len(stream), 7):
        inbox.feed(stream[i:i + 7], now=1.0)
    assert inbox.next_packet().cmd == "RRG" and inbox.malformed == 1
    inbox.drain(now=2.0)
    assert [m.header for m in inbox.messages] == ["MAG", "MAG"] and inbox.dropped == 1
    assert inbox.messages[0].values["mag"] == (0.1, 0.2, 0.3) and inbox.messages[0].time == 2.0


def test_the_pure_layers_do_not_load_pyserial_or_the_client():
    import subprocess
    import sys
    code = ("import sys, vnhost.protocol, vnhost.registers, vnhost.matcher; "
            "from vnhost.registers import DeviceInfo; "
            "assert not {'serial', 'vnhost.device', 'vnhost.port'} & set(sys.modules), sys.modules.keys()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_baud_detection_tells_garbled_answers_from_silence(monkeypatch):
    """Bytes that parse at no rate are a protocol error (a device that answers, at some rate or in some
    form vnhost cannot read), silence at every rate is no device; decided by the error's kind, not its text."""
    from vnhost.errors import NoResponseError, ProtocolError
    with Device.open("vnsim://?speed=max", lock=False) as device:
        monkeypatch.setattr(device, "_set_baud", lambda rate: None)
        monkeypatch.setattr(device, "transact", lambda *a, **k: (_ for _ in ()).throw(
            NoResponseError("no valid reply", garbled=True)))
        with pytest.raises(ProtocolError, match="answers but nothing it sends parses"):
            device.detect_baud()
        monkeypatch.setattr(device, "transact", lambda *a, **k: (_ for _ in ()).throw(NoResponseError("no reply")))
        with pytest.raises(NoResponseError, match="at any baud rate"):
            device.detect_baud()


def test_uucp_lock_files_are_honoured_taken_and_stale_ones_removed(tmp_path, monkeypatch):
    """minicom and screen take LCK..ttyUSB0 in /run/lock; vnhost honours it (75, naming the pid),
    removes one whose process is gone, and takes its own while the port is open (VNHOST_LOCK_DIR
    points into the test's home: the real /run/lock is never touched)."""
    import subprocess
    import sys
    from conftest import pty_simulator
    from vnhost.errors import PortBusyError
    locks = tmp_path / "lock"
    locks.mkdir()
    monkeypatch.setenv("VNHOST_LOCK_DIR", str(locks))
    with pty_simulator(speed=10) as (path, _engine):
        name = "LCK.." + os.path.relpath(os.path.realpath(path), "/dev").replace("/", "_")
        holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        try:
            (locks / name).write_text("%10d\n" % holder.pid)
            with pytest.raises(PortBusyError) as busy:
                Device.open(path)
            assert "process {}".format(holder.pid) in str(busy.value) and name in str(busy.value)
        finally:
            holder.kill()
            holder.wait()
        with Device.open(path) as device:      # the holder is gone: its lock is stale, removed, ours taken
            assert (locks / name).read_text() == "%10d\n" % os.getpid()
            assert device.identify().serial_number
        assert not (locks / name).exists()      # released with the port
