"""The client against an independent fake device playing the spec's variants and faults."""

import pytest

from fakes import FakeVN100
from vnhost.device import Device
from vnhost.errors import DeviceError, NoResponseError, ProtocolError
from vnhost.port import Transport
from vnhost.registers import MagCalControl, MagCompensation, ModelNumber


def connect(**variant):
    fake = FakeVN100(**variant)
    device = Device(Transport(fake, clock=fake.clock))
    device.connect()
    return device, fake


@pytest.mark.parametrize("variant", [
    {"pad_ids": False}, {"number": "exp"}, {"number": "int"}, {"line_end": b"\r"}, {"line_end": b"\n"},
    {"crc": True}, {"async_before_reply": True}, {"binary_noise": True}, {"firmware": "3.1.0.0"},
    {"pad_ids": False, "number": "exp", "line_end": b"\r", "async_before_reply": True, "crc": True},
])
def test_identify_and_write_under_every_variant(variant):
    device, fake = connect(**variant)
    assert device.info.model == "VN-100T-CR"
    assert device.info.serial_number == 100015800
    value = MagCompensation(((1.0, 0.01, 0.0), (0.01, 1.0, 0.0), (0.0, 0.0, 1.0)), (-0.05, 0.0, 0.125))
    back = device.write_register(value)
    assert back.B == pytest.approx(value.B, abs=1e-4)
    assert device.read_register(MagCalControl) == MagCalControl(1, 3, 5)


def test_crc_device_gets_crc_requests():
    device, fake = connect(crc=True)
    device.read_register(ModelNumber)
    assert device.checksum == "16"


@pytest.mark.parametrize("hex_errors", [False, True])
def test_error_codes_in_either_base(hex_errors):
    device, fake = connect(hex_errors=hex_errors)
    fake.error_code = 12
    with pytest.raises(DeviceError) as info:
        device.read_register(MagCompensation)
    assert info.value.code == 12


def test_checksum_errors_are_retried_then_reported():
    device, fake = connect()
    fake.error_code = 3
    with pytest.raises(DeviceError) as info:
        device.read_register(MagCompensation)
    assert info.value.code == 3
    assert sum(1 for s in fake.sent_to_device if s == "VNRRG,23") == device.retries + 1


def test_dropped_replies_are_retransmitted():
    device, fake = connect(drop_first=2)
    assert device.read_register(MagCompensation) == MagCompensation()
    assert fake.sent_to_device.count("VNRRG,23") == 3


def test_a_late_reply_is_not_taken_for_the_next_request():
    device, fake = connect()
    fake.late_replies = True  # from now on each reply arrives one request late
    with pytest.raises(NoResponseError):
        device.transact("RRG", [44], retries=0)
    fake.registers[44] = ["0", "1", "5"]
    # the late reply to the first request ("1,3,5") arrives now and must not be taken for this one
    fake.late_replies = False
    reply = device.transact("RRG", [44])
    assert reply.fields[1:] == ("+0.0000", "+1.0000", "+5.0000")


def test_silent_device_is_no_response():
    fake = FakeVN100(silent=True)
    with pytest.raises(NoResponseError):
        Device(Transport(fake, clock=fake.clock)).connect()


def test_garbage_device_is_a_protocol_error():
    fake = FakeVN100(garbage=True)
    with pytest.raises(ProtocolError) as info:
        Device(Transport(fake, clock=fake.clock)).connect()
    assert "parses" in str(info.value)


def test_baud_detection_finds_the_rate_that_answers():
    class WrongBaud(FakeVN100):
        def _command(self, text):
            if self.baudrate == 57600:
                return super()._command(text)
            self._out += b"\xf0\x0f\x81garble\r\n"
    fake = WrongBaud()
    device = Device(Transport(fake, clock=fake.clock))
    device.connect()
    assert fake.baudrate == 57600
