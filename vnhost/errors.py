"""The exception family of vnhost, rooted in one base class.

Library code raises these and nothing else for expected failures; the CLI alone maps them to exit
codes (see ``vnhost.cli.EXIT_CODES``). Each class names a kind of failure a caller may want to
handle differently, not a place in the code. Every class can be built from its message alone.
"""

import re
import signal


class VnhostError(Exception):
    """Base of every expected vnhost failure."""


class ConfigError(VnhostError):
    """Bad configuration: an unknown URL option, an impossible setting."""


class PortError(VnhostError):
    """The serial port failed: an I/O error, or the device went away mid-run."""


class FileWriteError(PortError):
    """A file vnhost writes (a report, a fit, a recording) could not be written: an I/O error (74)."""


class PortBusyError(PortError):
    """Another process holds the port."""


class NoDeviceError(VnhostError):
    """No device at that port, or nothing answers there."""


class NoResponseError(NoDeviceError):
    """A request went unanswered within its deadline, retries included. ``garbled``: bytes arrived
    but none parsed (a wrong baud rate, most often)."""

    def __init__(self, message, garbled=False):
        super().__init__(message)
        self.garbled = garbled

    def __reduce__(self):
        return type(self), (str(self), self.garbled)


class ProtocolError(VnhostError):
    """Bytes that do not follow the VN-100 ASCII protocol, or an unexpected reply."""


class FramingError(ProtocolError):
    """A line that is not a well-formed ``$VN...*XX`` packet."""


class ChecksumError(FramingError):
    """A packet whose 8-bit checksum or CRC16 does not match its contents."""


class ParseError(ProtocolError):
    """A well-framed packet whose fields cannot be read (wrong count, not a number)."""


class DeviceError(ProtocolError):
    """The device answered ``$VNERR`` and retries did not clear it."""

    MEANINGS = {
        1: "hard fault",
        2: "serial input buffer overflow",
        3: "invalid checksum",
        4: "invalid command",
        5: "not enough parameters",
        6: "too many parameters",
        7: "invalid parameter",
        8: "invalid register",
        9: "unauthorized access",
        10: "watchdog reset",
        11: "output buffer overflow",
        12: "insufficient baud rate",
        255: "error buffer overflow",
    }

    def __init__(self, code, request=""):
        if isinstance(code, str):
            # Built again from its own text, as every class of the family can be (``error(message)``,
            # unpickling): keep the text once and recover the code from it.
            match = re.match(r"device error (\d+)", code)
            self.code, self.request = (int(match.group(1)) if match else None), request
            super().__init__(code)
            return
        self.code = code
        self.request = request
        meaning = self.MEANINGS.get(code, "unknown error")
        where = " in reply to {}".format(request) if request else ""
        super().__init__("device error {} ({}){}".format(code, meaning, where))


class WriteVerifyError(ProtocolError):
    """A register written did not read back as written."""


class RejectedError(VnhostError):
    """Data or a result rejected: a fit refused, a verification failed."""


class NotEnoughDataError(VnhostError):
    """Not enough data to judge (for example, the device did not move)."""


def interrupted_text(signum):
    """The one wording for a run stopped by a signal: "interrupted (SIGINT, Ctrl-C)"."""
    try:
        name = signal.Signals(signum).name
    except (TypeError, ValueError):
        name = "signal {}".format(signum)
    return "interrupted ({})".format(name + ", Ctrl-C" if name == "SIGINT" else name)


class Interrupted(VnhostError):
    """Stopped by a signal; ``signum`` says which (SIGINT unless told). Like every class of the
    family it can be built from its message alone (``Interrupted("stopped")``, ``error(message)``):
    the signal is then read from the text where it names one."""

    def __init__(self, signum=None, message=None):
        if isinstance(signum, str) and message is None:
            message, signum = signum, None
        if signum is None:
            signum = signal.SIGTERM if message and "SIGTERM" in message else signal.SIGINT
        self.signum = signum
        super().__init__(message or interrupted_text(signum))

    def __reduce__(self):
        return type(self), (self.signum, str(self))


class JournalError(ConfigError):
    """The journal could not be written: what it was to record before an action (a write, WNV) was
    not recorded, so the action was not carried out."""


class InternalError(VnhostError):
    """A bug in vnhost (an unexpected exception), reported once the device was put back (exit 70)."""
