"""``vnsim://?profile=fw2&seed=1``: a simulated VN-100 in this process, as a pyserial port.

pyserial finds this module through ``serial.protocol_handler_packages`` (``vnhost.port`` registers
the package), so ``serial.serial_for_url("vnsim://")`` returns a ``Serial`` from here: a
``serial.SerialBase`` like pyserial's own ``loop://``, with ``read``, ``write``, ``in_waiting``, the
buffer resets, and ``readline`` and ``read_until``. Times are simulated seconds on ``clock``, which
a client should use for its own deadlines: a read's timeout passes in simulated time, and so does
``read_until``'s (the port is a ``port.ClockedSerial``: vnhost's transport runs on that clock). A
malformed URL (an unknown option, a bad value) raises ``SerialException`` as pyserial's own handlers
do, in their words ("expected a string in the form ..."); so does a closed port, and a device
unplugged by the simulator's ``close_at`` and ``replug_at``, until it is back and the port opened
again. ``for_engine`` puts any device engine with the simulator's interface behind such a port.
"""

import errno

from serial.serialutil import SerialException

try:
    from serial.serialutil import PortNotOpenError          # pyserial 3.5
except ImportError:                                          # pyserial 3.4: one shared instance
    from serial.serialutil import portNotOpenError as _NOT_OPEN

    def PortNotOpenError():
        return _NOT_OPEN

from ..errors import ConfigError
from ..port import ClockedSerial
from ..sim.clock import make_clock
from ..sim.device import SimulatedVN100
from ..sim.options import from_url as options_from_url

#: What the port holds unread before the oldest bytes are lost, like a driver buffer (generous: an
#: accelerated simulator outruns a busy reader quickly).
READ_BUFFER = 1 << 20
LF = b"\n"


class Serial(ClockedSerial):
    """The port of a simulated VN-100: ``sim`` is the device, ``clock`` its clock, ``lost_bytes``
    what overflowed READ_BUFFER unread."""

    def __init__(self, port=None, baudrate=115200, *args, **kwargs):
        self.sim = None
        self.clock = None
        self.lost_bytes = 0
        self._out = bytearray()
        super().__init__(port, baudrate, *args, **kwargs)

    @classmethod
    def for_engine(cls, engine, clock):
        """An open port on any device engine with the simulator's interface (``receive``, ``output``,
        ``next_event``, ``closed``, ``host_baud``; ``plug_in`` to be opened again), timed by
        ``clock``: a device model written elsewhere plugs in where the simulator does."""
        serial = cls()
        serial.port = "vnsim://engine"
        serial.sim, serial.clock = engine, clock
        serial.is_open = True
        return serial

    def open(self):
        if self.is_open:
            raise SerialException("Port is already open.")
        if self.sim is not None:   # the same simulated device, plugged in again
            if not self.sim.plug_in(self.clock.now()):
                raise SerialException(errno.ENOENT, "could not open port {}: no such device (the simulated "
                                      "cable is pulled)".format(self.port))
            self._out.clear()
        else:
            if self._port is None:
                raise SerialException("Port must be configured before it can be used.")
            self.from_url(self._port)
        self._reconfigure_port()
        self.is_open = True

    def from_url(self, url):
        """A new simulated device and its clock, with the options of ``url``; SerialException, in
        pyserial's handlers' words, if they are bad."""
        try:
            options = options_from_url(url)
            sim = SimulatedVN100(options)
        except ConfigError as exc:
            raise SerialException('expected a string in the form "vnsim://[?option=value&...]": {}'.format(exc)) from None
        self.clock, self.sim = make_clock(options["speed"]), sim

    def close(self):
        # Not io.RawIOBase.close(): that would mark the object closed for good, and a port is
        # opened again after a re-plug.
        self.is_open = False

    def _reconfigure_port(self):
        if not isinstance(self._baudrate, int) or not 0 < self._baudrate < 2 ** 32:
            raise ValueError("invalid baudrate: {!r}".format(self._baudrate))

    # ---- the simulated wire --------------------------------------------------------------------

    def _check_open(self):
        if not self.is_open:
            raise PortNotOpenError()
        if self.sim.closed:
            raise _unplugged()

    def _pump(self):
        self.sim.host_baud = self._baudrate
        data = self.sim.output(self.clock.now())
        if self.sim.closed:
            raise _unplugged()
        if data:
            self._out += data
            excess = len(self._out) - READ_BUFFER
            if excess > 0:
                del self._out[:excess]
                self.lost_bytes += excess

    def _deadline(self):
        return None if self._timeout is None else self.clock.now() + self._timeout

    def _wait(self, deadline):
        """Until bytes are there to read (True) or ``deadline``, simulated, has passed (False)."""
        clock = self.clock
        while True:
            self._pump()
            if self._out:
                return True
            now = clock.now()
            if deadline is not None and now >= deadline:
                return False
            wake = self.sim.next_event()
            if deadline is not None:
                wake = min(wake, deadline)
            if wake == float("inf"):
                raise SerialException("a read without timeout from a vnsim port that will never send "
                                      "would block forever")
            clock.sleep(max(wake - now, 1e-9) if clock.virtual else max(wake - now, 0.0))

    def _take(self, count):
        chunk = bytes(self._out[:count])
        del self._out[:count]
        return chunk

    # ---- pyserial's interface ------------------------------------------------------------------

    @property
    def in_waiting(self):
        self._check_open()
        self._pump()
        return len(self._out)

    @property
    def out_waiting(self):
        self._check_open()
        return 0       # what is written reaches the device at once

    def read(self, size=1):
        """Up to ``size`` bytes: all of them, or what came before the timeout."""
        self._check_open()
        deadline = self._deadline()
        data = bytearray()
        while len(data) < size and self._wait(deadline):
            data += self._take(size - len(data))
        return bytes(data)

    def read_until(self, expected=LF, size=None, **legacy):
        """The bytes up to and including ``expected`` (``terminator`` on pyserial 3.4), at most
        ``size``, or what came before the timeout (one timeout in all, as pyserial's)."""
        expected = legacy.pop("terminator", expected)
        if legacy:
            raise TypeError("unexpected keyword arguments: {!r}".format(legacy))
        self._check_open()
        deadline = self._deadline()
        line = bytearray()
        while (size is None or len(line) < size) and self._wait(deadline):
            room = len(self._out) if size is None else min(len(self._out), size - len(line))
            start = max(len(line) - len(expected) + 1, 0)
            line += self._out[:room]
            end = line.find(expected, start)
            if end >= 0:
                room -= len(line) - (end + len(expected))
                del line[end + len(expected):]
            del self._out[:room]
            if end >= 0:
                break
        return bytes(line)

    def write(self, data):
        self._check_open()
        data = bytes(data)
        self._pump()
        self.sim.receive(data, self.clock.now())
        if self.clock.virtual:  # on virtual time, sending takes its time on the wire
            self.clock.sleep(10.0 * len(data) / (self._baudrate or 115200))
        return len(data)

    def reset_input_buffer(self):
        self._check_open()
        self._pump()
        self._out.clear()

    def reset_output_buffer(self):
        self._check_open()

    def flush(self):
        self._check_open()

    # The modem lines mean nothing to the simulator.
    def _update_rts_state(self):
        pass

    def _update_dtr_state(self):
        pass

    def _update_break_state(self):
        pass

    @property
    def cts(self):
        self._check_open()
        return True

    @property
    def dsr(self):
        self._check_open()
        return True

    @property
    def ri(self):
        self._check_open()
        return False

    @property
    def cd(self):
        self._check_open()
        return True


def _unplugged():
    return SerialException(errno.EIO, "device disconnected (the simulated cable was pulled)")
