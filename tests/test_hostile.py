"""Hostile input: fuzzed protocol lines, register fields and CLI options; signals during rollback;
backups that never overwrite each other."""

import os
import signal
import tempfile

import pytest
from hypothesis import given, settings, strategies as st

from vnhost.cli import main
from vnhost.device import Device
from vnhost.errors import ParseError, ProtocolError
from vnhost.procedure.backup import write_backup
from vnhost.procedure.contract import Options
from vnhost.procedure.runner import Quiet, Runner
from vnhost.protocol import LineSplitter, frame, parse_async, parse_packet
from vnhost.registers import REGISTERS
from vnhost.sim.pipeline import effective

_printable = st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=3000)


@settings(max_examples=200, deadline=None)
@given(st.one_of(_printable, st.binary(max_size=3000).map(lambda b: b.decode("latin-1"))))
def test_any_line_parses_or_raises_a_protocol_error(text):
    for line in LineSplitter().feed(text.encode("latin-1") + b"\r\n"):
        try:
            parse_async(parse_packet(line))
        except ProtocolError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(sorted(REGISTERS)), st.lists(st.text(max_size=12), max_size=30))
def test_register_fields_decode_or_raise_a_parse_error(reg, fields):
    try:
        REGISTERS[reg].decode(fields)
    except ParseError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["RRG", "WRG", "YMR", "MAG"]), st.lists(st.from_regex(r"[+-]?[0-9]{1,4}\.[0-9]{1,6}",
                                                                              fullmatch=True), max_size=12))
def test_valid_lines_round_trip_through_every_truncation(cmd, fields):
    line = frame(cmd, fields)
    assert list(parse_packet(line).fields) == fields
    for cut in range(1, len(line) - 2):
        try:
            parse_packet(line[:cut])
        except ProtocolError:
            continue


_NOT_A_NUMBER = st.one_of(st.text(alphabet="abcxyz!@#,", min_size=1, max_size=8), st.just("nan"),
                          st.just("1e999"), st.just("inf"), st.just(""))
_BAD_NUMBER = st.one_of(_NOT_A_NUMBER, st.just("-5"))       # for options that must be positive

TYPED = [
    (["info", "--port", "vnsim://", "--baud"], _BAD_NUMBER),
    (["stream", "--port", "vnsim://", "--seconds"], _BAD_NUMBER),
    (["record", "--port", "vnsim://", "-o", os.devnull, "--seconds"], _BAD_NUMBER),
    (["calibrate", "--port", "vnsim://", "--timeout"], _BAD_NUMBER),
    (["calibrate", "--port", "vnsim://", "--max-norm-variation"], _BAD_NUMBER),
    (["calibrate", "--port", "vnsim://", "--max-dip-spread"], _BAD_NUMBER),
    (["calibrate", "--port", "vnsim://", "--converge-rate"], st.one_of(_BAD_NUMBER, st.sampled_from(["0", "6", "9"]))),
    (["calibrate", "--port", "vnsim://", "--source"], st.text(min_size=1, max_size=8).filter(
        lambda s: s not in ("auto", "onboard", "host"))),
    (["fit", __file__, "--model"], st.text(min_size=1, max_size=4).filter(lambda s: s not in ("auto", "3", "6", "9", "12"))),
    (["fit", __file__, "--format"], st.text(min_size=1, max_size=8).filter(
        lambda s: s not in ("json", "vn100", "magneto", "px4", "ardupilot", "matlab"))),
    (["fit", __file__, "--dip"], st.one_of(_NOT_A_NUMBER, st.just("91"), st.just("-100"))),
    (["verify", __file__, "--max-norm-variation"], st.one_of(_BAD_NUMBER, st.just("0"))),
]


@pytest.mark.parametrize("args,values", TYPED, ids=[" ".join(a[:1] + a[-1:]) for a, _ in TYPED])
def test_bad_option_values_are_usage_errors(args, values, capsys):
    @settings(max_examples=25, deadline=None)
    @given(values)
    def check(value):
        if value.startswith("-") and value not in ("-5", "-100"):
            return  # another option's name, not a value
        assert main(args + [value]) == 2
    check()


def test_a_second_signal_during_rollback_changes_nothing():
    device = Device.open("vnsim://?speed=max&seed=13")
    engine = device.serial.sim
    before = effective(engine.regs[23], engine.regs[44], engine.regs[47], engine.generation)

    class Twice(Quiet):
        def event(self, machine, phase, what):
            if what in ("phase collect", "phase rollback"):
                runner.signal = signal.SIGINT if what == "phase collect" else signal.SIGTERM
    runner = Runner(device, Options(), tempfile.mkdtemp(), Twice())
    report = runner.run()
    after = effective(engine.regs[23], engine.regs[44], engine.regs[47], engine.generation)
    assert report["status"] == "aborted" and report["restored"]
    import numpy as np
    assert np.allclose(before[0], after[0], atol=2e-5) and np.allclose(before[1], after[1], atol=2e-5)


def test_backups_never_overwrite_each_other(tmp_path):
    data = {"serial_number": 1, "registers": {}}
    paths = {write_backup(str(tmp_path), data) for _ in range(5)}
    assert len(paths) == 5 and all(os.path.exists(p) for p in paths)
    assert not [p for p in os.listdir(str(tmp_path)) if p.endswith(".tmp")]
