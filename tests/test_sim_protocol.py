"""The simulated VN-100's command set, on its own: replies, errors, timing, output formats."""

import numpy as np
import pytest

from vnhost.protocol import frame, parse_async, parse_packet, LineSplitter
from vnhost.sim.device import SimulatedVN100


def exchange(sim, text, now=0.0, until=None):
    """Send one command (framed by vnhost's own framing) and return the packets sent back."""
    sim.receive(frame(*_split(text)), now)
    data = sim.output(now if until is None else until)
    return [parse_packet(line) for line in LineSplitter().feed(data)]


def _split(text):
    parts = text.split(",")
    return parts[0], parts[1:]


def replies(packets):
    return [p for p in packets if p.cmd not in ("YMR", "MAG", "IMU")]


@pytest.fixture
def sim():
    s = SimulatedVN100({"profile": "fw2"})
    s.output(0.0)
    return s


def test_read_pads_ids_and_checksums_are_valid(sim):
    (reply,) = replies(exchange(sim, "RRG,1"))
    assert reply.cmd == "RRG" and reply.fields == ("01", "VN-100T-CR")


def test_unpadded_variant():
    s = SimulatedVN100({"pad_ids": "0"})
    (reply,) = replies(exchange(s, "RRG,01"))
    assert reply.fields[0] == "1"


def test_write_reply_carries_register_after_write(sim):
    (reply,) = replies(exchange(sim, "WRG,23,1,0,0,0,1,0,0,0,1,-0.01,0,0"))
    assert reply.cmd == "WRG" and reply.fields[0] == "23"
    assert float(reply.fields[10]) == -0.01
    assert reply.fields[1] == "+1.000000"


@pytest.mark.parametrize("profile,expected", [("fw1", "+1.000000E+00"), ("fw2", "+1.000000"), ("fw3", "1")])
def test_number_formats_by_profile(profile, expected):
    s = SimulatedVN100({"profile": profile})
    (reply,) = replies(exchange(s, "RRG,23"))
    assert reply.fields[1] == expected


@pytest.mark.parametrize("command,code", [("RRG", 5), ("RRG,1,2", 6), ("RRG,99", 8), ("WRG,1,X", 9),
                                          ("WRG,47,1,0,0,0,1,0,0,0,1,0,0,0", 9), ("WRG,44,1,3", 5),
                                          ("WRG,44,1,3,5,0", 6), ("WRG,44,7,3,5", 7), ("WRG,5,1234", 7),
                                          ("WRG,23,a,0,0,0,1,0,0,0,1,0,0,0", 7), ("FOO", 4),
                                          ("WRG,7,200", 12)])
def test_error_codes(sim, command, code):
    (reply,) = replies(exchange(sim, command))
    assert reply.cmd == "ERR" and int(reply.fields[0]) == code


def test_bad_checksum_is_error_3(sim):
    sim.receive(b"$VNRRG,01*00\r\n", 0.0)
    (reply,) = replies([parse_packet(l) for l in LineSplitter().feed(sim.output(0.0))])
    assert reply.fields == ("03",)


def test_fw3_prints_hex_error_codes():
    s = SimulatedVN100({"profile": "fw3"})
    (reply,) = replies(exchange(s, "WRG,7,200"))
    assert reply.fields == ("0C",)
    (reply,) = replies(exchange(s, "TAR"))
    assert reply.fields == ("04",)


def test_input_overflow_is_error_2(sim):
    sim.receive(b"$VNWRG,23," + b"1," * 200, 0.0)
    (reply,) = replies([parse_packet(l) for l in LineSplitter().feed(sim.output(0.0))])
    assert reply.fields == ("02",)


def test_wnv_answers_after_half_a_second_and_holds_later_replies(sim):
    assert replies(exchange(sim, "WNV", now=1.0)) == []
    sim.receive(frame("RRG", ["1"]), 1.1)
    assert replies([parse_packet(l) for l in LineSplitter().feed(sim.output(1.49))]) == []
    got = replies([parse_packet(l) for l in LineSplitter().feed(sim.output(1.5))])
    assert [p.cmd for p in got] == ["WNV", "RRG"]


def test_reset_is_silent_then_reloads_flash(sim):
    exchange(sim, "WRG,23,1,0,0,0,1,0,0,0,1,0.2,0,0")
    (reply,) = replies(exchange(sim, "RST", now=1.0))
    assert reply.cmd == "RST"
    assert exchange(sim, "RRG,23", now=1.5) == []          # rebooting: input ignored
    assert sim.output(2.4) == b""                          # and no async output
    (reply,) = replies(exchange(sim, "RRG,23", now=2.6))
    assert float(reply.fields[10]) == 0.0                  # the unsaved write is gone


def test_error_mode_0_is_silent_and_2_turns_async_off(sim):
    exchange(sim, "WRG,30,0,0,0,0,1,0,0")
    assert replies(exchange(sim, "RRG,99")) == []
    exchange(sim, "WRG,30,0,0,0,0,1,0,2")
    exchange(sim, "RRG,99")
    assert sim.regs[6] == [0]


def test_async_rate_and_type(sim):
    data = sim.output(1.0)
    lines = [parse_packet(l) for l in LineSplitter().feed(data)]
    assert len(lines) == 40 and all(p.cmd == "YMR" for p in lines)
    exchange(sim, "WRG,6,19", now=1.0)
    exchange(sim, "WRG,7,10", now=1.0)
    lines = [parse_packet(l) for l in LineSplitter().feed(sim.output(2.0))]
    assert len(lines) == 10 and {p.cmd for p in lines} == {"IMU"}


def test_asy_pauses_output(sim):
    exchange(sim, "ASY,0", now=0.0)
    assert sim.output(1.0) == b""
    exchange(sim, "ASY,1", now=1.0)
    assert sim.output(1.2) != b""


def test_register_30_appends_count_and_status(sim):
    exchange(sim, "WRG,30,1,1,0,0,1,0,1", now=0.0)
    (line,) = [parse_packet(l) for l in LineSplitter().feed(sim.output(0.025))]
    message = parse_async(line)
    assert "count" in message.values and message.values["status"] == "0000"


def test_crc16_output_when_register_30_asks(sim):
    exchange(sim, "WRG,30,0,0,0,0,3,0,1")
    (reply,) = replies(exchange(sim, "RRG,1"))
    assert reply.checksum == "16"


def test_pipeline_register_23_then_47():
    s = SimulatedVN100({"profile": "fw2"})
    raw = np.array([0.3, -0.1, 0.4])
    s.regs[23] = [2, 0, 0, 0, 1, 0, 0, 0, 1, 0.1, 0, 0]
    s.regs[47] = [1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.1, 0]
    s.regs[44] = [0, 3, 5]
    after23, out = s.compensate(raw)
    assert after23 == pytest.approx([0.4, -0.1, 0.4])
    assert out == pytest.approx([0.4, -0.2, 0.4])
    s.regs[44] = [0, 1, 5]
    assert s.compensate(raw)[1] == pytest.approx([0.4, -0.1, 0.4])


def test_fw1_cal_off_means_no_compensation():
    s = SimulatedVN100({"profile": "fw1"})
    s.regs[23] = [2, 0, 0, 0, 1, 0, 0, 0, 1, 0.1, 0, 0]
    s.regs[44] = [0, 0, 5]
    raw = np.array([0.3, -0.1, 0.4])
    assert s.compensate(raw)[1] == pytest.approx(raw)


def test_hsi_reset_read_back_follows_profile():
    for profile, before, after in (("fw1", 0, 1), ("fw2", 0, 0), ("fw3", 0, 0)):
        s = SimulatedVN100({"profile": profile})
        output = s.regs[44][1]
        exchange(s, "WRG,44,{},{},5".format(before, output))
        (reply,) = replies(exchange(s, "WRG,44,2,{},5".format(output)))
        assert int(reply.fields[1]) == after, profile


def test_same_seed_same_bytes():
    def run(seed):
        s = SimulatedVN100({"seed": seed})
        s.receive(frame("RRG", ["17"]), 0.3)
        return s.output(2.0)
    assert run(4) == run(4)
    assert run(4) != run(5)


def test_the_truth_measures_the_compensation_the_output_carries():
    from vnhost.sim.pipeline import effective
    rng = np.random.default_rng(3)
    for profile, outputs in (("fw1", (0, 1, 3)), ("fw2", (1, 3)), ("fw3", (1, 3))):
        s = SimulatedVN100({"profile": profile})
        for output in outputs:
            s.regs[23] = list(np.eye(3).ravel() + rng.normal(0, 0.1, 9)) + list(rng.normal(0, 0.1, 3))
            s.regs[47] = list(np.eye(3).ravel() + rng.normal(0, 0.1, 9)) + list(rng.normal(0, 0.1, 3))
            s.regs[44] = [0, output, 5]
            raw = rng.normal(0, 0.5, 3)
            C, B = effective(s.regs[23], s.regs[44], s.regs[47], s.generation)
            assert s.compensate(raw)[1] == pytest.approx(C @ (raw - B)), (profile, output)


def test_registers_5_to_7_take_the_optional_serial_port_field_and_echo_it(sim):
    """Issue 22: the SDK reads ``$VNRRG,06,1`` (or ``?``, the active port) and writes with the port."""
    def ask(text):
        (reply,) = replies(exchange(sim, text, 1.0, 1.01))
        return reply.cmd, reply.fields
    assert ask("RRG,06,1") == ("RRG", ("06", "14", "1"))
    assert ask("RRG,06,?") == ("RRG", ("06", "14", "1"))          # the host is on port 1
    assert ask("RRG,07,2") == ("RRG", ("07", "40", "2"))
    assert ask("WRG,07,20,2") == ("WRG", ("07", "20", "2"))       # port 2's, apart from port 1's
    assert ask("RRG,07") == ("RRG", ("07", "40"))
    assert ask("RRG,07,2") == ("RRG", ("07", "20", "2"))
    assert ask("WRG,06,19,1") == ("WRG", ("06", "19", "1"))
    assert sim.regs[6] == [19]
    assert ask("RRG,05,2") == ("RRG", ("05", "115200", "2"))
    assert ask("RRG,23,1") == ("ERR", ("06",))                    # only 5-7 have the field
    assert ask("RRG,06,3") == ("ERR", ("07",))
