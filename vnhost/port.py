"""The transport: the one module of vnhost that imports pyserial (beside the ``vnsim://`` handler).

A *port* is what the user names with ``--port``: a device path, or any pyserial URL (``socket://``,
``rfc2217://``, the simulator's ``vnsim://``). ``Transport.open(port)`` opens it and owns what that
takes: the *serial* (the pyserial object of whichever backend the URL names), the locks, the PID
file and the clock every deadline of the client is measured on. A device path is locked twice: with
a UUCP lock file, as minicom, screen and other serial tools on Linux do (``LCK..ttyUSB0`` in
``/run/lock`` or ``/var/lock``, or ``VNHOST_LOCK_DIR``: the holder's PID as ten ASCII characters
right-aligned and a newline), honoured when another live process holds one (PortBusyError naming
its PID), removed when its process is gone, taken for the time the port is open; and exclusively
with flock (released by the kernel when the process ends), whose holder's PID and command are kept
in a small file so that a second vnhost can say who has the port.

One abstraction, backends behind it (as python-can's ``BusABC``): every pyserial URL handler is a
backend; one that keeps its own time, as the simulator does (reads whose timeouts pass in
simulated seconds), subclasses ``ClockedSerial`` and the transport runs on its ``clock``; every
other runs on the wall clock. pyserial's failures become the vnhost exception family here, opening
(a malformed URL, in pyserial's words "expected a string in the form ...", is a ConfigError, 78; a
port that is not there NoDeviceError; one held PortBusyError) and after (PortError).
"""

import errno
import logging
import os
import stat
import sys
import time

import serial as pyserial

from .errors import ConfigError, NoDeviceError, PortBusyError, PortError
from .files import BY_ID_HINT

if "vnhost.urlhandler" not in pyserial.protocol_handler_packages:
    pyserial.protocol_handler_packages.append("vnhost.urlhandler")

log = logging.getLogger(__name__)

#: Read timeout of an open serial, in seconds: how often the client looks at its clock.
POLL = 0.02


class WallClock:
    """Monotonic wall time: the clock of a real port (a ``ClockedSerial`` brings its own)."""

    virtual = False
    speed = 1.0

    @staticmethod
    def now():
        return time.monotonic()

    @staticmethod
    def sleep(seconds):
        if seconds > 0:
            time.sleep(seconds)


class ClockedSerial(pyserial.SerialBase):
    """The backend hook of a serial that keeps its own time (``vnsim://``): ``clock`` (``now()``,
    ``sleep(seconds)``, ``virtual``) is what its reads' timeouts pass in, so the transport, and the
    client's deadlines with it, run on it."""

    clock = None


def is_path(port):
    """A device path (locked, with a PID file) rather than a URL."""
    return "://" not in port


def pid_file(port):
    """Where the holder of the lock on ``port`` writes its PID: an advisory lock cannot name its owner."""
    base = os.environ.get("XDG_RUNTIME_DIR") or "/tmp"
    name = os.path.realpath(port).strip("/").replace("/", "_")
    return os.path.join(base, "vnhost-{}.pid".format(name))


def holder(port):
    """Who holds the lock on ``port``, as its PID file says: "process 123 (vnhost calibrate)"."""
    try:
        with open(pid_file(port)) as f:
            pid, _, command = f.read().strip().partition(" ")
        os.kill(int(pid), 0)
    except (OSError, ValueError):
        return "another process"
    return "process {} ({})".format(pid, command or "?")


def claim(port):
    """Write our PID beside the lock on ``port``; returns the PID file (None where it cannot be
    written), which ``unclaim`` removes."""
    path = pid_file(port)
    try:
        with open(path, "w") as f:
            f.write("{} {}\n".format(os.getpid(), " ".join(os.path.basename(a) if i == 0 else a
                                                           for i, a in enumerate(sys.argv))))
        return path
    except OSError:
        return None


def unclaim(path):
    """Remove a PID file written by ``claim`` if it still names this process."""
    if path:
        try:
            with open(path) as f:
                mine = f.read().split(" ")[0] == str(os.getpid())
            if mine:
                os.unlink(path)
        except OSError:
            pass


def _check_path(port):
    """A device path that names a serial device, or NoDeviceError saying what it names and what to do."""
    if not port.strip():
        raise NoDeviceError("no port named: give the serial device, e.g. /dev/serial/by-id/usb-... ({})".format(
            BY_ID_HINT))
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        raise NoDeviceError("no serial port at {} (unplugged, or another name: {})".format(port, BY_ID_HINT)) from None
    except OSError as exc:
        raise PortError("cannot open {}: {}".format(port, exc.strerror or exc)) from None
    if stat.S_ISDIR(mode):
        raise NoDeviceError("{} is a folder, not a serial port ({})".format(port, BY_ID_HINT))
    if not stat.S_ISCHR(mode):
        raise NoDeviceError("{} is a {}, not a serial port: a serial port is a character device such as "
                            "/dev/ttyUSB0 ({})".format(port, "regular file" if stat.S_ISREG(mode) else "special file",
                                                        BY_ID_HINT))


# ---- UUCP lock files ---------------------------------------------------------------------------

#: Where the UUCP lock files are, in order (the first that exists and can be written is where ours
#: goes); ``VNHOST_LOCK_DIR`` replaces them (tests, and systems that keep them elsewhere).
LOCK_DIRS = ("/run/lock", "/var/lock")


def lock_dirs():
    own = os.environ.get("VNHOST_LOCK_DIR")
    return [own] if own else [d for i, d in enumerate(LOCK_DIRS)
                              if os.path.isdir(d) and os.path.realpath(d) not in
                              [os.path.realpath(e) for e in LOCK_DIRS[:i]]]


def _lock_name(path):
    """LCK..ttyUSB0: the device's name under /dev (a folder in it joined with _: pts_3)."""
    real = os.path.realpath(path)
    name = os.path.relpath(real, "/dev") if real.startswith("/dev/") else os.path.basename(real)
    return "LCK.." + name.replace("/", "_")


def _lock_names(port):
    return sorted({_lock_name(port), "LCK.." + os.path.basename(port)})


def _lock_pid(path):
    """The PID a lock file names (ten ASCII characters, or the old binary int), or None."""
    try:
        with open(path, "rb") as f:
            data = f.read(64)
    except OSError:
        return None
    try:
        return int(data.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        return int.from_bytes(data[:4], sys.byteorder) if len(data) == 4 else None


def _running(pid):
    if pid is None or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _process_name(pid):
    try:
        with open("/proc/{}/comm".format(pid)) as f:
            return f.read().strip()
    except OSError:
        return None


def uucp_lock(port):
    """Honour and take the UUCP lock of a device path. Returns the lock file taken (or None where
    no lock folder can be written); PortBusyError when a live process holds it."""
    mine = os.getpid()
    for folder in lock_dirs():
        for name in _lock_names(port):
            path = os.path.join(folder, name)
            if not os.path.lexists(path):
                continue
            pid = _lock_pid(path)
            if pid is None:
                raise PortBusyError("port {} has a lock file vnhost cannot read ({}): another program may hold "
                                    "it; remove the file if none does".format(port, path))
            if pid == mine:
                continue
            if _running(pid):
                what = _process_name(pid)
                raise PortBusyError("port {} is in use by process {}{} (its lock file {})".format(
                    port, pid, " ({})".format(what) if what else "", path))
            try:
                os.unlink(path)
                log.info("removed the stale lock file %s (process %s is gone)", path, pid)
            except OSError as exc:
                log.debug("cannot remove the stale lock file %s: %s", path, exc)
    for folder in lock_dirs():
        path = os.path.join(folder, _lock_name(port))
        taken = _take(path, mine)
        if taken is not None:
            return taken
    return None


def _take(path, pid):
    """Create ``path`` holding ``pid`` atomically (written whole, then linked: never half a lock)."""
    tmp = "{}.{}.tmp".format(path, pid)
    try:
        with open(tmp, "w") as f:
            f.write("%10d\n" % pid)
        os.chmod(tmp, 0o644)
        try:
            os.link(tmp, path)
        except FileExistsError:
            holder_pid = _lock_pid(path)
            if holder_pid != pid and _running(holder_pid):
                raise PortBusyError("port is in use by process {} (its lock file {})".format(holder_pid, path))
            os.replace(tmp, path)    # stale since we looked, or ours
            return path
        return path
    except OSError as exc:
        log.debug("cannot take the lock file %s: %s", path, exc)
        return None
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass


def uucp_unlock(path):
    """Remove a lock file taken by ``uucp_lock`` if it still names this process."""
    if path and _lock_pid(path) == os.getpid():
        try:
            os.unlink(path)
        except OSError:
            pass


#: How pyserial's URL handlers (and ``vnsim://``) begin the message of a malformed URL.
URL_FORM = "expected a string in the form"


def _open_error(port, exc):
    text = str(exc)
    if text.startswith(URL_FORM):
        return ConfigError("cannot open {}: {}".format(port, text))
    said = "could not open port {}: ".format(port)
    if text.lower().startswith(said.lower()):  # pyserial's own prefix: the port is named once
        text = text[len(said):]
    code = getattr(exc, "errno", None)
    if "exclusively lock" in text or code in (errno.EAGAIN, errno.EWOULDBLOCK):
        return PortBusyError("port {} is in use by {}".format(port, holder(port)))
    if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        return NoDeviceError("no serial port at {}: {}".format(port, text))
    if code in (errno.EACCES, errno.EPERM):
        return PortError("permission denied on {} (is the user in the dialout group?)".format(port))
    return PortError("cannot open {}: {}".format(port, text))


class Transport:
    """One open port: ``serial`` (the backend's pyserial object), ``name`` (what it was opened as; None
    when made from a serial), ``clock``, and on a device path its locks and PID file. Reads and writes
    go through it; a backend's failure is PortError."""

    def __init__(self, serial, name=None, clock=None):
        self.serial = serial
        self.name = name
        self.clock = clock or (serial.clock if isinstance(serial, ClockedSerial) else WallClock())
        self._lock_file = self._pid_file = None
        serial.timeout = POLL

    @classmethod
    def open(cls, name, baud=115200, lock=True):
        """Open ``name`` (a path or URL) at ``baud``, locked where it is a device path and ``lock``.
        Failures are vnhost errors."""
        path = is_path(name)
        if path:
            _check_path(name)
        kwargs = {"baudrate": baud, "timeout": POLL}
        locked = path and lock
        if locked:
            kwargs["exclusive"] = True
        lock_file = uucp_lock(name) if locked else None
        try:
            serial = pyserial.serial_for_url(name, **kwargs)
        except ValueError as exc:
            uucp_unlock(lock_file)
            raise ConfigError("cannot open {}: {}".format(name, exc)) from None
        except pyserial.SerialException as exc:
            uucp_unlock(lock_file)
            raise _open_error(name, exc) from None
        except OSError as exc:
            uucp_unlock(lock_file)
            raise PortError("cannot open {}: {}".format(name, exc)) from None
        except (KeyError, IndexError) as exc:
            uucp_unlock(lock_file)
            if path:
                raise
            # pyserial's loop:// formats its own "expected a string in the form" message with the
            # braces of its usage in it, so a bad option comes out as a KeyError: still a bad URL
            raise ConfigError("cannot open {}: its handler could not read the URL's options ({}: {})".format(
                name, type(exc).__name__, exc)) from None
        except BaseException:
            uucp_unlock(lock_file)
            raise
        transport = cls(serial, name)
        if locked:
            transport._lock_file, transport._pid_file = lock_file, claim(name)
        return transport

    def close(self):
        """Close the serial; drop the lock file and the PID file. Never raises for the port's sake."""
        try:
            self.serial.close()
        except OSError:
            pass
        finally:
            uucp_unlock(self._lock_file)
            unclaim(self._pid_file)
            self._lock_file = self._pid_file = None

    def reopen(self, name=None):
        """Close the serial and open it again (a re-plugged cable: a USB adapter that re-enumerated comes
        back under its /dev/serial/by-id name), taking ``name``'s lock again. NoDeviceError while the
        device is not back."""
        name = name or self.name
        locked = bool(name and is_path(name) and getattr(self.serial, "exclusive", False))
        self.close()
        lock_file = uucp_lock(name) if locked else None
        try:
            self.serial.open()
        except OSError as exc:
            uucp_unlock(lock_file)
            raise NoDeviceError("the port did not come back: {}".format(exc)) from None
        if locked:
            self._lock_file, self._pid_file = lock_file, claim(name)
        self.serial.timeout = POLL

    @property
    def baudrate(self):
        return getattr(self.serial, "baudrate", None)

    @baudrate.setter
    def baudrate(self, rate):
        try:
            self.serial.baudrate = rate
        except (ValueError, OSError) as exc:
            raise PortError("cannot set {} baud on the port: {}".format(rate, exc)) from None

    def write(self, data):
        try:
            self.serial.write(data)
        except OSError as exc:
            raise PortError("cannot write to the port: {}".format(exc)) from None

    def read(self, wait):
        """What has arrived; with ``wait``, at least one byte or the serial's timeout (POLL)."""
        try:
            waiting = self.serial.in_waiting
            if waiting or wait:
                return self.serial.read(waiting or 1)
            return b""
        except OSError as exc:
            raise PortError("cannot read from the port (device lost?): {}".format(exc)) from None
