"""Typed register values: decode, encode, field counts, and register 44 by firmware generation."""

import pytest

from vnhost.errors import ConfigError, ParseError
from vnhost.protocol import parse_packet
from vnhost.registers import (REGISTERS, CalculatedMagCal, CommunicationProtocolControl, FirmwareVersion,
                              HsiMode, HsiOutput, MagCalControl, MagCalStatus, MagCompensation,
                              MagneticMeasurements, SerialBaudRate, firmware_generation, register_class)


def fields_of(line):
    return list(parse_packet(line).fields[1:])


def test_spec_replies_decode():
    assert MagneticMeasurements.decode(fields_of("$VNRRG,17,+1.0647,-0.2498,+3.0628*66")).mag == \
        (1.0647, -0.2498, 3.0628)
    reg23 = MagCompensation.decode(fields_of("$VNRRG,23,1,0,0,0,1,0,0,0,1,0,0,0*73"))
    assert reg23 == MagCompensation()
    assert MagCalControl.decode(fields_of("$VNRRG,44,0,1,5*6B")) == MagCalControl(0, 1, 5)
    assert SerialBaudRate.decode(fields_of("$VNRRG,05,115200*5D")).baud == 115200
    assert FirmwareVersion.decode(fields_of("$VNRRG,04,2.0.0.0*77")).generation == 2


def test_matrix_is_row_major_on_the_wire():
    value = MagCompensation(((1, 2, 3), (4, 5, 6), (7, 8, 9)), (10, 11, 12))
    assert [float(f) for f in value.encode()] == list(range(1, 13))
    assert MagCompensation.decode(value.encode()) == value


def test_optional_port_field():
    assert SerialBaudRate.decode(["9600", "1"]) == SerialBaudRate(9600, 1)
    assert SerialBaudRate(9600).encode() == ["9600"]


@pytest.mark.parametrize("cls", sorted((c for c in REGISTERS.values() if not hasattr(c, "from_flat")),
                                        key=lambda c: c.id))   # 75-77 vary in length: tests/test_binary.py
def test_every_register_round_trips_and_checks_its_field_count(cls):
    least, most = cls.field_count()
    sample = ["VN-100" if kind == "s" else "1" for _, kind, _ in cls.layout
              for _ in range({"m": 9, "v": 3, "q": 4, "i8": 8}.get(kind, 1))]
    value = cls.decode(sample)
    assert type(value).id == cls.id
    assert len(cls.decode(value.encode()).flat()) == len(value.flat())
    with pytest.raises(ParseError):
        cls.decode(sample + ["1", "1"])
    if least > 0:
        with pytest.raises(ParseError):
            cls.decode(sample[:least - 1])


def test_numbers_in_any_form():
    value = CalculatedMagCal.decode(["+1.000000E+00", "0", "0", "0", "1.0", "0", "0", "0", "+01.0000",
                                     "-1.5e-02", ".5", "7"])
    assert value.B == (-0.015, 0.5, 7.0)
    with pytest.raises(ParseError):
        CalculatedMagCal.decode(["x"] * 12)


def test_to_dict_is_json_ready():
    d = MagCompensation().to_dict()
    assert d == {"C": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "B": [0.0, 0.0, 0.0]}
    assert MagCalStatus.decode(["1", "2", "0.1", "0", "0", "0"] + ["3"] * 8).to_dict()["bins"] == [3] * 8


@pytest.mark.parametrize("version,gen", [("1.1.140.0", 1), ("2.1.0.0", 2), ("3.1.0.0", 3), ("4.0", 3)])
def test_firmware_generation(version, gen):
    assert firmware_generation(version) == gen


@pytest.mark.parametrize("version", ["", "x.1", "0.9"])
def test_unreadable_firmware(version):
    with pytest.raises(ParseError):
        firmware_generation(version)


def test_register_44_by_meaning_for_each_generation():
    assert MagCalControl.build(HsiMode.RESET, HsiOutput.REGISTER_23, 5, 2) == MagCalControl(2, 1, 5)
    assert MagCalControl.build(HsiMode.OFF, HsiOutput.OFF, 3, 1) == MagCalControl(0, 0, 3)
    assert MagCalControl(1, 3, 5).output(3) is HsiOutput.ONBOARD
    assert MagCalControl(0, 1, 5).mode(3) is HsiMode.OFF
    assert MagCalControl(1, 3, 5).replace(2, output=HsiOutput.REGISTER_23) == MagCalControl(1, 1, 5)


def test_register_lookup():
    assert register_class("23") is MagCompensation
    assert register_class("magcompensation") is MagCompensation
    assert register_class("communication_protocol_control") is CommunicationProtocolControl
    with pytest.raises(ConfigError):
        register_class("99")
