"""The simulator's register tables, enums and wire formats against the client's: two copies written
apart from the manual, which must agree entry by entry, so that a mistake in either shows."""

import random

import pytest

from vnhost import binary, protocol, registers
from vnhost.registers import HsiMode, HsiOutput
from vnhost.sim import tables, wire

#: Registers the simulator answers for other clients (VectorNav's SDK, vectornav-vn200) that vnhost
#: itself never reads.
SIM_ONLY = {15, 54, 80, 239}

_MODE_NAMES = {HsiMode.OFF: "off", HsiMode.RUN: "run", HsiMode.RESET: "reset"}
_OUTPUT_NAMES = {HsiOutput.OFF: "none", HsiOutput.REGISTER_23: "register 23", HsiOutput.ONBOARD: "onboard"}
_KIND = {"s": "s", "i": "i", "i?": "i", "i8": "i", "f": "f", "v": "f", "q": "f", "m": "f"}
_WIDTH = {"v": 3, "q": 4, "m": 9, "i8": 8}


def test_the_same_registers():
    assert set(tables.REGISTERS) - set(registers.REGISTERS) == SIM_ONLY
    assert set(registers.REGISTERS) <= set(tables.REGISTERS)


@pytest.mark.parametrize("reg", sorted(registers.REGISTERS))
def test_register_field_counts_access_and_kinds(reg):
    client, sim = registers.REGISTERS[reg], tables.REGISTERS[reg]
    assert tables.field_count(sim) == client.field_count(), reg
    assert sim.writable == client.writable, reg
    kinds = [_KIND[kind] for _, kind, _ in client.layout for _ in range(_WIDTH.get(kind, 1))]
    assert list(sim.kinds) == kinds[:len(sim.kinds)], reg


@pytest.mark.parametrize("generation", (1, 2, 3))
def test_register_44_enums(generation):
    assert tables.HSI_MODE[generation] == {
        _MODE_NAMES[m]: wire_value for m, wire_value in registers.HSI_MODE_WIRE[generation].items()}
    assert tables.HSI_OUTPUT[generation] == {
        _OUTPUT_NAMES[o]: wire_value for o, wire_value in registers.HSI_OUTPUT_WIRE[generation].items()}


def test_checksum_choices_of_register_30():
    assert (tables.CHECKSUM_8BIT, tables.CHECKSUM_CRC16) == (
        registers.CommunicationProtocolControl.CHECKSUM_8BIT, registers.CommunicationProtocolControl.CHECKSUM_CRC16)


@pytest.mark.parametrize("version", ("1.1.140.0", "2.1.0.0", "3.1.0.0", "4.0.0.0"))
def test_firmware_generation(version):
    assert tables.firmware_generation(version) == registers.firmware_generation(version)


def test_rates_and_async_types():
    assert tables.BAUD_RATES == protocol.BAUD_RATES
    assert tables.ASYNC_RATES == protocol.ASYNC_RATES
    assert tables.ASYNC_TYPES == protocol.ASYNC_TYPES


def test_async_layouts():
    assert set(wire.ASYNC_LAYOUT) == set(protocol.ASYNC_LAYOUT)
    for header, groups in wire.ASYNC_LAYOUT.items():
        sim = tuple(("mag" if g == "mag_uncomp" else g, wire.GROUPS[g][0]) for g in groups)
        assert sim == protocol.ASYNC_LAYOUT[header], header


@pytest.mark.parametrize("line", [
    # verified strings of the manual (vn100-protocol.md, section 1)
    "$VNRRG,01*72", "$VNRRG,1*42", "$VNRRG,01,VN-100_v4*47", "$VNRRG,03,0100015800*51",
    "$VNRRG,04,2.0.0.0*77", "$VNRRG,05,115200*5D", "$VNWRG,5,9600*60", "$VNRRG,44,0,1,5*6B",
    "$VNWNV*57", "$VNRFS*5F", "$VNRST*4D", "$VNASY,0*4F", "$VNERR,12*72",
    "$VNMAG,+1.0647,-0.2498,+3.0628*40", "$VNRRG,06,1,1*0865", "$VNWRG,75,3,16,01,0721*D415",
])
def test_checksums_of_the_manual(line):
    body, _, tail = line[1:].rpartition("*")
    assert wire.checksum_ok(body.encode(), tail.encode())
    assert wire.frame(body, len(tail) == 4, b"\r\n") == (line + "\r\n").encode()


def test_checksums_agree_with_the_client():
    assert wire.crc16(b"123456789") == 0x31C3
    rng = random.Random(7)
    for n in list(range(40)) + [200, 1000]:
        data = bytes(rng.randrange(256) for _ in range(n))
        assert wire.checksum8(data) == protocol.checksum8(data)
        assert wire.crc16(data) == protocol.crc16(data)


def test_known_bad_checksums_of_the_manual_are_refused():
    for line in ("$VNWRG,06,14*5C", "$VNWRG,05,115200*5D"):
        body, _, tail = line[1:].rpartition("*")
        assert not wire.checksum_ok(body.encode(), tail.encode())


def _client_sizes():
    return [(g, f, size) for g, sizes in sorted(binary.SIZES.items()) for f, size in enumerate(sizes) if size]


@pytest.mark.parametrize("group,field,size", _client_sizes())
def test_binary_field_sizes(group, field, size):
    assert wire.BINARY_SIZES[group][field] == size


def test_binary_fields_and_rate():
    assert wire.BINARY_FIELDS == binary.FIELDS
    assert (wire.IMU_RATE, wire.SYNC) == (binary.IMU_RATE, binary.SYNC)


def test_a_binary_packet_reads_back_with_the_client():
    masks = {0: 0x0539, 2: 0x0002}
    values = {"time_startup": 123456789, "ypr": (1.5, -2.0, 3.25), "quat": (0.0, 0.0, 0.0, 1.0),
              "gyro": (0.125, 0.0, -0.5), "accel": (0.0, 0.5, -9.75), "mag_pres": (0.25, -0.5, 0.125, 25.0, 101.0),
              "mag_uncomp": (0.5, 0.25, -0.125)}
    packet = wire.binary_packet(0x05, masks, values)
    assert len(packet) == wire.binary_length(0x05, masks) == binary.packet_length(0x05, masks)
    decoded = binary.decode(packet)
    assert decoded["ypr"] == values["ypr"] and decoded["mag"] == values["mag_pres"][:3]
    assert decoded["mag_uncomp"] == values["mag_uncomp"] and decoded["time_startup"] == 123456789
