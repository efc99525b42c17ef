"""The pure protocol layer: every example string of vn100-protocol.md, framing, numbers, async."""

import pytest
from hypothesis import given, settings, strategies as st

from vnhost.errors import ChecksumError, FramingError, ParseError, ProtocolError
from vnhost.protocol import (CHECKSUM_16, CHECKSUM_8, CHECKSUM_BYPASS, LineSplitter, checksum8, crc16,
                             field_resolution, format_float, frame, parse_async, parse_error_code,
                             parse_float, parse_int, parse_packet)

SPEC_EXAMPLES = [
    "$VNRRG,01*72", "$VNRRG,1*42", "$VNRRG,01,VN-100_v4*47", "$VNRRG,01,VN-100S-SMD*7E",
    "$VNRRG,03,0100015800*51", "$VNRRG,04,2.0.0.0*77", "$VNRRG,05,115200*5D", "$VNWRG,5,9600*60",
    "$VNWRG,06,0*6C", "$VNRRG,07,40*5C", "$VNRRG,17,+1.0647,-0.2498,+3.0628*66",
    "$VNRRG,23,1,0,0,0,1,0,0,0,1,0,0,0*73", "$VNWRG,23,1,0,0,0,1,0,0,0,1,0,0,0*76",
    "$VNRRG,44,0,1,5*6B", "$VNWRG,44,2,3,5*6E", "$VNRRG,44*73", "$VNRRG,47*70", "$VNRRG,23*72",
    "$VNWNV*57", "$VNRFS*5F", "$VNRST*4D", "$VNASY,0*4F", "$VNASY,1*4E", "$VNERR,03*72",
    "$VNERR,12*72", "$VNMAG,+1.0647,-0.2498,+3.0628*40",
    "$VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,"
    "-00.000018,+00.001122,-00.000551*69",
    "$VNYMR,-078.104,+005.642,+023.096,+00.0125,+00.1252,-00.1042,+00.878,-03.762,-08.854,"
    "-00.010387,-00.028062,-00.061305*68",
]
CRC_EXAMPLES = ["$VNRRG,06,1,1*0865", "$VNWRG,75,3,16,01,0721*D415"]
KNOWN_BAD = ["$VNWRG,06,14*5C", "$VNWRG,05,115200*5D"]


@pytest.mark.parametrize("line", SPEC_EXAMPLES)
def test_spec_examples_parse_and_reframe(line):
    packet = parse_packet(line)
    assert packet.checksum == CHECKSUM_8
    assert frame(packet.cmd, packet.fields) == (line + "\r\n").encode()


@pytest.mark.parametrize("line", CRC_EXAMPLES)
def test_crc16_examples(line):
    packet = parse_packet(line)
    assert packet.checksum == CHECKSUM_16
    assert frame(packet.cmd, packet.fields, CHECKSUM_16) == (line + "\r\n").encode()


@pytest.mark.parametrize("line,correct", [("$VNWRG,06,14*5C", "59"), ("$VNWRG,05,115200*5D", "58")])
def test_known_bad_manual_examples_are_rejected(line, correct):
    with pytest.raises(ChecksumError):
        parse_packet(line)
    assert "%02X" % checksum8(line[1:line.index("*")].encode()) == correct


def test_crc16_check_value():
    assert crc16(b"123456789") == 0x31C3


@pytest.mark.parametrize("data", [b"", b"A", b"VNRRG,01", bytes(range(256)), b"x" * 1000])
def test_checksum8_is_xor_of_bytes(data):
    expected = 0
    for b in data:
        expected ^= b
    assert checksum8(data) == expected


def test_checksum_is_zero_padded():
    # body whose XOR is below 0x10 must print two digits
    packet = frame("RRG", ["1", "7"])
    assert packet.endswith(b"*%02X\r\n" % checksum8(b"VNRRG,1,7"))
    assert len(packet.split(b"*")[1].strip()) == 2


@pytest.mark.parametrize("line", ["$VNRRG,44*XX", "$VNRRG,44*xx", "$VNRRG,44*XXXX"])
def test_bypass_is_accepted(line):
    assert parse_packet(line).checksum == CHECKSUM_BYPASS


@pytest.mark.parametrize("line", ["$VNRRG,44", "$VNRRG,44*7", "$VNRRG,44*7G", "$VNRRG,44*123",
                                  "$XXRRG,44*XX", "$VN*XX", "$VNRRG,4\x014*XX", "$VNRRG,\xe94*XX"])
def test_malformed_packets_raise_framing_errors(line):
    with pytest.raises(FramingError):
        parse_packet(line)


def test_splitter_handles_every_line_ending_and_a_second_dollar():
    s = LineSplitter()
    out = s.feed(b"$VNASY,0*4F\r\n$VNASY,1*4E\n$VNWNV*57\r$VNRFS*5F")
    assert out == [b"VNASY,0*4F", b"VNASY,1*4E", b"VNWNV*57"]
    assert s.feed(b"\r\n") == [b"VNRFS*5F"]
    assert s.feed(b"$VNRR$VNRST*4D\r\n") == [b"VNRST*4D"]


def test_splitter_skips_binary_packets_and_noise():
    binary = bytes([0xFA, 0x01, 0x08, 0x00]) + bytes(range(0, 40)) + b"\x24\x0d\x0a\x99"
    s = LineSplitter()
    lines = s.feed(b"noise" + binary + b"$VNMAG,+1.0647,-0.2498,+3.0628*40\r\n" + binary)
    good = []
    for line in lines:
        try:
            good.append(parse_packet(line))
        except FramingError:
            pass
    assert [p.cmd for p in good] == ["MAG"]
    assert s.skipped_bytes > 0


def test_splitter_bounds_a_line_that_never_ends():
    s = LineSplitter(max_pending=100)
    s.feed(b"$" + b"A" * 1000)
    assert len(s._pending) <= 100


@pytest.mark.parametrize("text,value", [("5", 5.0), ("+1.0647", 1.0647), ("-00.0049", -0.0049),
                                        ("+1.000000E+00", 1.0), ("-1.5e-05", -1.5e-05), (".5", 0.5),
                                        ("  7 ", 7.0), ("3.", 3.0)])
def test_parse_float(text, value):
    assert parse_float(text) == value


@pytest.mark.parametrize("text", ["", "abc", "1,0", "1_000", "0x10", "--1", "1e", "e5"])
def test_parse_float_rejects(text):
    with pytest.raises(ParseError):
        parse_float(text)


def test_parse_float_reads_nan_for_callers_to_check():
    assert parse_float("NaN") != parse_float("NaN")


def test_parse_int():
    assert parse_int("05") == 5
    assert parse_int("+5.000000E+00") == 5
    with pytest.raises(ParseError):
        parse_int("5.5")
    with pytest.raises(ParseError):
        parse_int("nan")


@pytest.mark.parametrize("text,code", [("03", 3), ("3", 3), ("12", 12), ("0C", 12), ("0A", 10),
                                       ("0c", 12), ("255", 255), ("FF", 255)])
def test_error_codes_decimal_and_hex(text, code):
    assert parse_error_code(text) == code


def test_field_resolution():
    assert field_resolution("+1.0647") == pytest.approx(0.00005)
    assert field_resolution("+1.000000E+00") == pytest.approx(0.5e-6)
    assert field_resolution("1.5E-05") == pytest.approx(5e-7)
    assert field_resolution("115200") == 0.5


def test_format_float_is_fixed_point():
    assert format_float(5e-05) == "0.00005000"
    assert format_float(-0.0) == "0.00000000"
    assert "e" not in format_float(1e-9).lower()
    with pytest.raises(ValueError):
        format_float(float("nan"))


def test_parse_async_ymr_sample():
    msg = parse_async(parse_packet(SPEC_EXAMPLES[-2]))
    assert msg.header == "YMR"
    assert msg.values["ypr"] == (100.949, -7.330, 0.715)
    assert msg.values["mag"] == (-0.0049, -0.2449, 0.5397)
    assert msg.values["gyro"][2] == -0.000551


def test_parse_async_strips_count_and_status():
    line = frame("MAG", ["+1.0647", "-0.2498", "+3.0628", "T12345", "S00A0"])
    msg = parse_async(parse_packet(line))
    assert msg.values["mag"] == (1.0647, -0.2498, 3.0628)
    assert msg.values["count"] == "12345" and msg.values["status"] == "00A0"


def test_parse_async_wrong_field_count():
    with pytest.raises(ParseError):
        parse_async(parse_packet(frame("MAG", ["1", "2"])))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_only_raise_protocol_errors(data):
    s = LineSplitter()
    for line in s.feed(data + b"\r\n"):
        try:
            packet = parse_packet(line)
            parse_async(packet)
        except ProtocolError:
            pass


_field = st.text(alphabet="0123456789+-.EABCXYZ", min_size=0, max_size=12)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["RRG", "WRG", "YMR", "MAG", "ERR"]), st.lists(_field, max_size=14),
       st.sampled_from([CHECKSUM_8, CHECKSUM_16]))
def test_frame_parse_round_trip(cmd, fields, kind):
    packet = parse_packet(frame(cmd, fields, kind))
    assert packet.cmd == cmd and list(packet.fields) == fields and packet.checksum == kind


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False))
def test_format_float_round_trips_within_its_resolution(x):
    text = format_float(x)
    assert abs(parse_float(text) - x) <= field_resolution(text) + 1e-12


def test_which_async_types_carry_the_magnetometer():
    from vnhost.protocol import (ASYNC_LAYOUT, ASYNC_TYPES, COMPENSATED_MAG_TYPES, MAG_ACCEL_TYPES,
                                 UNCOMPENSATED_MAG_TYPES, async_types)
    assert MAG_ACCEL_TYPES == {8, 13, 14, 19} == async_types("mag", "accel")
    assert COMPENSATED_MAG_TYPES == {8, 10, 13, 14} and UNCOMPENSATED_MAG_TYPES == {19}
    assert async_types("ypr") == {1, 14}
    for ador in async_types("mag"):
        assert "mag" in dict(ASYNC_LAYOUT[ASYNC_TYPES[ador]])


def test_a_device_error_reads_once_however_it_is_rebuilt():
    import pickle
    from vnhost.errors import DeviceError
    error = DeviceError(8, "$VNRRG,99*7B")
    text = "device error 8 (invalid register) in reply to $VNRRG,99*7B"
    for again in (error, DeviceError(str(error)), pickle.loads(pickle.dumps(error))):
        assert str(again) == text and again.code == 8
