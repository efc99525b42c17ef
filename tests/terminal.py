"""A real terminal for tests: vnhost as a subprocess on a pseudo-terminal with a window size.

The child leads a session of its own with the pty as its controlling terminal, so the terminal's
line discipline does what it does for a person: Ctrl-C (``\\x03``) becomes SIGINT for the
foreground process group, a resize (TIOCSWINSZ) sends SIGWINCH. Every wait is bounded.
"""

import fcntl
import os
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _controlling_terminal():
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


class Terminal:
    def __init__(self, args, home, columns=100, rows=40, env=None, command=None):
        self.master, slave = os.openpty()
        self.resize(columns, rows, fd=slave)
        environment = dict(os.environ, HOME=str(home), VNHOST_STATE_DIR=str(home / "state"),
                           XDG_DATA_HOME=str(home / "data"), TERM="xterm", COLUMNS="", LINES="")
        for name in ("COLUMNS", "LINES", "NO_COLOR", "JOURNAL_STREAM", "VNHOST_PORT", "VNHOST_BAUD"):
            environment.pop(name, None)
        environment.update(env or {})
        environment["PYTHONPATH"] = ROOT + os.pathsep + environment.get("PYTHONPATH", "")
        argv = list(command or [sys.executable, "-m", "vnhost"]) + list(args)
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=slave,
                                     stderr=slave, cwd=ROOT, env=environment, close_fds=True,
                                     start_new_session=True, preexec_fn=_controlling_terminal)
        os.close(slave)
        self.output = b""
        self.closed = False

    def resize(self, columns, rows=40, fd=None):
        fcntl.ioctl(self.master if fd is None else fd, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))

    def _pump(self, timeout):
        if self.closed:
            time.sleep(min(timeout, 0.05))
            return
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return
        try:
            chunk = os.read(self.master, 65536)
        except OSError:  # EIO: every slave end closed
            chunk = b""
        if not chunk:
            self.closed = True
        self.output += chunk

    def expect(self, pattern, timeout=60.0, start=0):
        """Wait until ``pattern`` (a regex on bytes) appears after offset ``start``; returns the offset
        just past the match."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while True:
            match = rx.search(self.output, start)
            if match:
                return match.end()
            if time.monotonic() > deadline or (self.closed and self.proc.poll() is not None):
                raise AssertionError("{!r} did not appear within {} s; the terminal showed:\n{}".format(
                    pattern, timeout, self.text[-3000:]))
            self._pump(0.1)

    def send(self, data):
        os.write(self.master, data)

    def wait(self, timeout=30.0):
        """The exit status, reading the terminal meanwhile (a full pty would block the child)."""
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < deadline:
            self._pump(0.05)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
            raise AssertionError("still running after {} s; the terminal showed:\n{}".format(timeout, self.text[-3000:]))
        for _ in range(20):  # what is still in the pty
            if self.closed:
                break
            self._pump(0.05)
        return self.proc.returncode

    @property
    def text(self):
        return self.output.decode("utf-8", "replace")

    def close(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        os.close(self.master)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def screen_lines(text):
    """The pieces the terminal draws on one row: split at newlines and carriage returns, escape
    sequences removed (what is left is what takes columns)."""
    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)
    return [piece for line in plain.split("\n") for piece in line.split("\r")]
