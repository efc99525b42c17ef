"""Where diagnostics go and how they look: stderr, through the standard library's logging.

Three looks, chosen from the environment:

- under systemd (``JOURNAL_STREAM`` names stderr): each line starts with its journald priority,
  ``<3>`` for errors down to ``<7>`` for debug, with no timestamp (journald adds its own) and no
  colour;
- at a terminal: ``vnhost: message``, warnings and errors in colour unless ``NO_COLOR`` is set
  (https://no-color.org) or ``TERM`` is ``dumb``; wrapped to the terminal's width (``width``);
- anywhere else (a pipe, cron's mail): ``vnhost: message``, plain.

The level is INFO (progress lines included); each ``-v`` goes one level more verbose, each ``-q``
one less: ``-q`` keeps warnings and errors, ``-qq`` errors only.
"""

import logging
import os
import sys

from .errors import Interrupted
from .width import columns, wrap

#: syslog priorities as journald reads them from a line's "<N>" prefix (sd-daemon(3))
JOURNAL_PRIORITY = {logging.CRITICAL: 2, logging.ERROR: 3, logging.WARNING: 4, logging.INFO: 6,
                    logging.DEBUG: 7}
COLOUR = {logging.CRITICAL: "\033[1;31m", logging.ERROR: "\033[31m", logging.WARNING: "\033[33m"}
RESET = "\033[0m"
LEAD = "vnhost: "     # every line's start; a wrapped line's continuation lines are indented as far


def under_journald(stream=None):
    """True when ``stream`` (stderr) is the stream systemd connected to the journal."""
    value = os.environ.get("JOURNAL_STREAM", "")
    device, _, inode = value.partition(":")
    if not (device.isdigit() and inode.isdigit()):
        return False
    try:
        st = os.fstat((stream or sys.stderr).fileno())
    except (AttributeError, OSError, ValueError):
        return False
    return (st.st_dev, st.st_ino) == (int(device), int(inode))


def use_colour(stream=None):
    """True when ``stream`` (stderr) is a terminal and neither NO_COLOR nor TERM=dumb says otherwise."""
    stream = stream or sys.stderr
    if "NO_COLOR" in os.environ or os.environ.get("TERM") == "dumb":
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class Formatter(logging.Formatter):
    """One of the three looks of the module docstring: journald priorities, colour, or plain."""

    def __init__(self, journal=False, colour=False, stream=None):
        super().__init__("%(message)s")
        self.journal, self.colour, self.stream = journal, colour, stream or sys.stderr

    def format(self, record):
        text = super().format(record)
        level = max(k for k in JOURNAL_PRIORITY if k <= max(record.levelno, logging.DEBUG))
        prefix = "error: " if record.levelno >= logging.ERROR else (
            "warning: " if record.levelno == logging.WARNING else "")
        if self.journal:
            return "\n".join("<{}>vnhost: {}{}".format(JOURNAL_PRIORITY[level], prefix, line)
                             for line in text.splitlines() or [""])
        width = columns(self.stream)   # wrapped to the terminal's width, under "vnhost: " (width.wrap)
        if width is not None:
            lines = wrap(prefix + text, width - len(LEAD), indent="").split("\n")
            text = "\n".join([lines[0][len(prefix):]] + [" " * len(LEAD) + line for line in lines[1:]])
        if self.colour and level in COLOUR:
            prefix = COLOUR[level] + prefix + RESET
        return LEAD + prefix + text


class Handler(logging.StreamHandler):
    """A stream handler that lets a signal through: the CLI turns SIGTERM into an exception, and
    logging would otherwise swallow one raised while a line is being written."""

    def handleError(self, record):
        if isinstance(sys.exc_info()[1], Interrupted):
            raise sys.exc_info()[1]
        super().handleError(record)


def setup(verbose=0, quiet=0, stream=None):
    """Configure the ``vnhost`` logger for a command-line run; returns the handler."""
    stream = stream or sys.stderr
    handler = Handler(stream)
    handler.setFormatter(Formatter(journal=under_journald(stream), colour=use_colour(stream), stream=stream))
    root = logging.getLogger("vnhost")
    root.handlers[:] = [handler]
    level = logging.INFO - 10 * verbose + 10 * quiet
    root.setLevel(max(logging.DEBUG, min(logging.CRITICAL, level)))
    root.propagate = False
    return handler
