"""``vnsim://`` as pyserial sees it: a ``serial.SerialBase`` whose timeouts pass in simulated time."""

import errno

import pytest
import serial

import vnhost.port  # noqa: F401  (registers vnhost's URL handlers with pyserial)
from vnhost.device import Device
from vnhost.errors import PortError
from vnhost.protocol import frame, parse_packet
from vnhost.urlhandler.protocol_vnsim import Serial


def open_sim(query="", **kwargs):
    kwargs.setdefault("timeout", 1.0)
    return serial.serial_for_url("vnsim://?speed=max" + query, baudrate=115200, **kwargs)


def test_serial_for_url_gives_an_open_serialbase():
    with open_sim() as port:
        assert isinstance(port, serial.SerialBase) and isinstance(port, Serial)
        assert port.is_open and port.port.startswith("vnsim://") and port.baudrate == 115200
        assert port.readable() and port.writable() and not port.seekable()


def test_readline_returns_a_whole_vn100_line():
    with open_sim() as port:
        for _ in range(5):
            line = port.readline()
            assert line.startswith(b"$VNYMR,") and line.endswith(b"\r\n")
            assert len(parse_packet(line).fields) == 12


def test_a_request_is_answered_among_the_async_lines():
    with open_sim() as port:
        port.write(frame("RRG", ["1"]))
        lines = [port.readline() for _ in range(10)]
        replies = [parse_packet(line) for line in lines if line.startswith(b"$VNRRG")]
        assert replies and replies[0].fields[1] == "VN-100T-CR"


def test_read_until_stops_at_the_terminator_or_the_size():
    with open_sim() as port:
        port.readline()
        head = port.read_until(b",")
        assert head == b"$VNYMR,"
        assert len(port.read_until(b"\n", size=10)) == 10
        rest = port.read_until(b"\r\n")
        assert rest.endswith(b"\r\n") and b"$" not in rest
        assert port.read_until(terminator=b",") == b"$VNYMR,"   # pyserial 3.4's name


def test_timeouts_pass_in_simulated_time():
    with open_sim("&silent_at=0.5", timeout=2.0) as port:
        port.clock.sleep(1.0)
        port.reset_input_buffer()
        start = port.clock.now()
        assert port.read(100) == b""
        assert port.clock.now() - start == pytest.approx(2.0, abs=0.05)
        start = port.clock.now()
        assert port.read_until(b"\n") == b"" and port.readline() == b""
        assert port.clock.now() - start == pytest.approx(4.0, abs=0.1)
        port.timeout = 0
        assert port.read(10) == b""
        port.timeout = None
        with pytest.raises(serial.SerialException):
            port.read(1)           # would wait for ever


def test_read_gathers_size_bytes_within_the_timeout():
    with open_sim(timeout=1.0) as port:
        data = port.read(400)
        assert len(data) == 400 and data.count(b"$VNYMR") >= 3


@pytest.mark.parametrize("operation", [
    lambda p: p.read(1), lambda p: p.readline(), lambda p: p.read_until(b"*"), lambda p: p.write(b"$VNRRG,01*XX\r\n"),
    lambda p: p.in_waiting, lambda p: p.reset_input_buffer(), lambda p: p.reset_output_buffer(),
])
def test_a_closed_port_raises_serial_exception(operation):
    port = open_sim()
    port.close()
    assert not port.is_open
    with pytest.raises(serial.SerialException):
        operation(port)


def test_a_pulled_cable_raises_serial_exception_until_it_is_back():
    port = open_sim("&replug_at=1&replug_seconds=2")
    port.read(10)
    port.clock.sleep(1.5)
    with pytest.raises(serial.SerialException) as info:
        port.read(1)
    assert info.value.errno == errno.EIO
    port.close()
    with pytest.raises(serial.SerialException) as info:
        port.open()
    assert info.value.errno == errno.ENOENT
    port.clock.sleep(2.0)
    port.open()
    assert port.readline().startswith(b"$VN")
    port.close()


def test_the_client_turns_serial_exceptions_into_port_errors():
    device = Device.open("vnsim://?speed=max")
    device.serial.close()
    with pytest.raises(PortError):
        device.read_register(1)
    with pytest.raises(PortError):
        device.poll()


def test_for_engine_puts_any_engine_behind_an_open_port():
    from vnhost.sim.clock import VirtualClock
    from vnhost.sim.device import SimulatedVN100
    from vnhost.sim.options import from_url
    engine = SimulatedVN100(from_url("vnsim://?profile=fw3"))
    port = Serial.for_engine(engine, VirtualClock())
    assert isinstance(port, serial.SerialBase) and port.is_open and port.sim is engine
    port.timeout = 1.0
    assert port.readline().startswith(b"$VNYMR")


@pytest.mark.parametrize("query", ["?colour=blue", "?speed=fast", "host?profile=fw2", "?motion=file:/nonexistent"])
def test_a_malformed_url_raises_serial_exception_as_pyserials_handlers_do(query):
    with pytest.raises(serial.SerialException, match=r'^expected a string in the form "vnsim://'):
        serial.serial_for_url("vnsim://" + query)


def test_the_transport_maps_a_malformed_url_to_a_config_error_and_runs_on_the_backends_clock():
    from vnhost.errors import ConfigError
    from vnhost.port import Transport, WallClock
    with pytest.raises(ConfigError, match="unknown simulator option 'colour'"):
        Transport.open("vnsim://?colour=blue")
    with pytest.raises(ConfigError, match=r"^cannot open loop://\?x=1: "):   # pyserial's own handler's KeyError
        Transport.open("loop://?x=1")
    transport = Transport.open("vnsim://?speed=max")
    try:
        assert transport.clock is transport.serial.clock and transport.clock.virtual
        assert transport.name == "vnsim://?speed=max" and transport.baudrate == 115200
        transport.serial.reset_input_buffer()
        start = transport.clock.now()
        reads = [transport.read(wait=True) for _ in range(3)]  # each waits up to POLL, in simulated time
        assert any(reads) and transport.clock.now() - start >= 0.02
    finally:
        transport.close()
    with pytest.raises(PortError):
        transport.read(wait=False)
    assert isinstance(Transport(serial.serial_for_url("loop://")).clock, WallClock)
