"""``vnsim://?profile=fw2&seed=1``: a simulated VN-100 in this process, shaped like a pyserial port.

pyserial finds this module through ``serial.protocol_handler_packages`` (``vnhost.device`` registers
the package), so ``serial.serial_for_url("vnsim://")`` returns a ``Serial`` from here. It implements the
part of pyserial's interface that a client of the device uses: ``read`` with a timeout, ``write``,
``in_waiting``, ``reset_input_buffer``, ``baudrate``, ``close``. Times are simulated seconds on
``vn_clock``, which a client should use for its own deadlines.
"""

import errno

from ..errors import PortError
from ..sim.clock import make_clock
from ..sim.device import SimulatedVN100
from ..sim.options import from_url

#: What the port holds unread before the oldest bytes are lost, like a driver buffer (generous: an
#: accelerated simulator outruns a busy reader quickly).
READ_BUFFER = 1 << 20


class Serial:
    def __init__(self, port=None, baudrate=115200, timeout=None, write_timeout=None, **_ignored):
        self._url = None
        self.baudrate = baudrate
        self.timeout = timeout
        self.write_timeout = write_timeout
        self.is_open = False
        self.sim = None
        self.vn_clock = None
        self.lost_bytes = 0
        self._out = bytearray()
        if port is not None:
            self.port = port
            self.open()

    @property
    def port(self):
        return self._url

    @port.setter
    def port(self, url):
        self._url = url

    @classmethod
    def for_engine(cls, engine, clock):
        """A port on any device engine with the simulator's interface (``receive``, ``output``,
        ``next_event``, ``closed``, ``host_baud``), timed by ``clock``: a device model written
        elsewhere plugs in where the simulator does."""
        port = cls()
        port._url = "vnsim://engine"
        port.sim, port.vn_clock, port.is_open = engine, clock, True
        return port

    def open(self):
        if self.sim is not None:   # the same simulated device, plugged in again
            if not self.sim.plug_in(self.vn_clock.now()):
                raise OSError(errno.ENOENT, "no such device (the simulated cable is pulled)")
            self._out.clear()
            self.is_open = True
            return
        options = from_url(self._url)
        self.vn_clock = make_clock(options["speed"])
        self.sim = SimulatedVN100(options)
        self.is_open = True

    def close(self):
        self.is_open = False

    def _check_open(self):
        if not self.is_open:
            raise PortError("vnsim port is closed")
        if self.sim.closed:
            raise OSError(errno.EIO, "device disconnected (simulated close_at)")

    def _pump(self):
        self.sim.host_baud = self.baudrate
        data = self.sim.output(self.vn_clock.now())
        if self.sim.closed:
            raise OSError(errno.EIO, "device disconnected (simulated close_at)")
        if data:
            self._out += data
            excess = len(self._out) - READ_BUFFER
            if excess > 0:
                del self._out[:excess]
                self.lost_bytes += excess

    def write(self, data):
        self._check_open()
        self._pump()
        self.sim.host_baud = self.baudrate
        self.sim.receive(bytes(data), self.vn_clock.now())
        if self.vn_clock.virtual:  # on virtual time, sending takes its time on the wire
            self.vn_clock.sleep(10.0 * len(data) / (self.baudrate or 115200))
        return len(data)

    def read(self, size=1):
        self._check_open()
        clock = self.vn_clock
        deadline = None if self.timeout is None else clock.now() + self.timeout
        while True:
            self._pump()
            if self._out:
                chunk = bytes(self._out[:size])
                del self._out[:size]
                return chunk
            now = clock.now()
            if deadline is not None and now >= deadline:
                return b""
            wake = self.sim.next_event()
            if deadline is not None:
                wake = min(wake, deadline)
            if wake == float("inf"):
                raise PortError("read without timeout from a vnsim port that will never send")
            clock.sleep(max(wake - now, 0.0) if not clock.virtual else max(wake - now, 1e-9))

    @property
    def in_waiting(self):
        self._check_open()
        self._pump()
        return len(self._out)

    def reset_input_buffer(self):
        self._check_open()
        self._pump()
        self._out.clear()

    def reset_output_buffer(self):
        pass

    def flush(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
