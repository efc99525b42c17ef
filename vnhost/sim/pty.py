"""Serve a simulated VN-100 on a real pseudo-terminal, for any serial client (``vnhost sim``).

The slave side is made raw at once and held open by the server for its whole life, so clients may
open and close it again and again without the master seeing a hang-up. Output that no client reads
is dropped once the slave's input queue holds more than ``BACKLOG`` bytes, as a UART would lose it.

Given a ``link``, the server is reached through a symlink naming the pty, as a USB adapter is through
its ``/dev/serial/by-id`` name: an unplugged device (``close_at``, ``replug_at``) then closes its pty
and removes the link, and once it is plugged in again (``replug_seconds`` later, or told to) it comes
back on a new pty under the same link, as a re-plugged adapter comes back on a new tty.
"""

import fcntl
import os
import select
import struct
import termios
import tty

BACKLOG = 4096
MAX_STEP = 0.25       # simulated seconds of work per turn of the serving loop, at most
_TIOCINQ = getattr(termios, "TIOCINQ", getattr(termios, "FIONREAD", 0x541B))
_SPEEDS = {getattr(termios, "B%d" % rate): rate
           for rate in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
           if hasattr(termios, "B%d" % rate)}


class PtyServer:
    """The device ``engine`` (``SimulatedVN100``) on a new pseudo-terminal, timed by ``clock``."""

    def __init__(self, engine, clock, link=None):
        self.engine = engine
        self.clock = clock
        self.link = link
        self.dropped_bytes = 0
        self._open()

    def _open(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        os.set_blocking(self.slave, False)
        self.path = os.ttyname(self.slave)
        if self.link:
            temporary = self.link + ".new"
            if os.path.lexists(temporary):
                os.unlink(temporary)
            os.symlink(self.path, temporary)
            os.replace(temporary, self.link)
            self.path = self.link

    def serve(self, should_stop):
        """Run until ``should_stop()`` is true (checked at least every 0.2 s of wall time) or the
        simulated device is unplugged (``close_at``): then both sides of the pty are closed."""
        while not should_stop():
            now = self._now()
            self.engine.host_baud = self._host_baud()
            self._send(self.engine.output(now))
            if self.engine.closed:
                self.close()
                if not self.link or not self._plugged_in_again(should_stop):
                    return
                continue
            wait = (self.engine.next_event() - self.clock.now()) / self.clock.speed
            wait = 0.0 if now < self.clock.now() - MAX_STEP / 2 else min(max(wait, 0.0), 0.2)   # behind: catch up
            try:
                readable, _, _ = select.select([self.master], [], [], wait)
            except InterruptedError:
                continue
            if readable:
                data = self._read()
                if data:
                    self.engine.receive(data, self._now())

    def _now(self):
        """The simulated time to serve up to: the clock's, but never more than ``MAX_STEP`` past the
        device's own, so that a starved process (a loaded machine) catches up in short turns, each
        followed by its signals and input, instead of one turn that grows longer than it serves."""
        return min(self.clock.now(), max(self.engine.last_time, 0.0) + MAX_STEP)

    def _plugged_in_again(self, should_stop):
        """Wait, unplugged, until the device is plugged in again (True) or told to stop (False)."""
        while not should_stop():
            if self.engine.plug_in(self.clock.now()):
                self._open()
                return True
            self.clock.sleep(0.05 * self.clock.speed)
        return False

    def _host_baud(self):
        """The rate the client set on the port (termios is shared by every open of the slave)."""
        try:
            speed = termios.tcgetattr(self.slave)[5]
        except termios.error:
            return None
        return _SPEEDS.get(speed, 0)  # 0: a rate termios cannot name (a custom one), so not a match

    def _read(self):
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no slave open (cannot happen while we hold ours); try again later
            return b""

    def _send(self, data):
        if not data:
            return
        self._trim_backlog()
        try:
            written = os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            written = 0
        except OSError:
            written = 0
        self.dropped_bytes += len(data) - written

    def _trim_backlog(self):
        try:
            queued = struct.unpack("i", fcntl.ioctl(self.slave, _TIOCINQ, b"\0\0\0\0"))[0]
        except OSError:
            return
        if queued > BACKLOG:
            try:
                self.dropped_bytes += len(os.read(self.slave, queued - BACKLOG // 2))
            except OSError:
                pass

    def close(self):
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self.slave = -1
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)
