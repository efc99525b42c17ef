"""What a person sees: progress lines, the calibration's prompts in AN012's words, live coverage.

At a terminal one line is rewritten in place; elsewhere a line every few seconds. ``TerminalUI``
and ``LogUI`` are the front ends the calibration runner talks to (``event``, ``prompt``,
``enter_pressed``); a host controller can pass its own. It measures coverage (numpy), so the
commands import it when they run, not for ``--help``.
"""

import logging
import os
import select
import sys

import numpy as np

from .cli.text import describe_hopeless
from .procedure.limits import TARGET_PREDICTED_DEG, VERIFY_SECONDS
from .procedure.vehicle import VEHICLE_TARGET_DEG
from .procedure.collection import Coverage
from .width import columns, wrap

log = logging.getLogger("vnhost")
_INTERRUPTED = object()


class Progress:
    """Progress on stderr: one line rewritten in place at a terminal, else a log line every few
    seconds (so that under systemd it carries its journald priority).

    At a terminal the line is cut to the terminal's width, measured before every rewrite (so a
    resize, SIGWINCH, takes effect at the next one), and never reaches the last column (where a
    terminal wraps). Advice (which way to turn) goes on a line of its own, printed when it changes.
    """

    EVERY = 5.0
    FALLBACK_COLUMNS = 80

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._last = None
        self._drawn = False
        self._advice = None
        self._pending = self._logged = None

    def columns(self):
        return columns(self.stream) or self.FALLBACK_COLUMNS

    def show(self, elapsed, text, advice=None):
        if not log.isEnabledFor(logging.INFO):  # -q
            return
        if self.tty:
            if advice and advice != self._advice:
                self.done()
                self.stream.write(wrap(advice, self.columns() - 1) + "\n")
            self._advice = advice
            self.stream.write("\r" + fit(text, self.columns() - 1) + "\x1b[K")
            self.stream.flush()
            self._drawn = True
        elif self._last is None or elapsed - self._last >= self.EVERY:
            self._last, self._pending, self._logged = elapsed, None, text
            log.info("%s", text + ("; " + advice if advice else ""))
        elif text != self._logged:
            self._pending = text     # shown by ``done``: the last figures are always logged

    def done(self):
        """End the line being rewritten, so that what follows starts on a line of its own; elsewhere,
        log the last line held back, so that the last figures logged are the last measured."""
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
        self._drawn = False
        if self._pending is not None:
            log.info("%s", self._pending)
            self._pending, self._logged = None, self._pending


def fit(text, width):
    """``text`` cut to ``width`` characters, "..." marking the cut."""
    width = max(width, 4)
    return text if len(text) <= width else text[:width - 3].rstrip() + "..."


class LiveCoverage:
    """AN012's bins and the finer grid seen so far, for a recording's live line: once seen they stay
    seen, counted as calibrate's live line counts them (``procedure.collection.Coverage``)."""

    def __init__(self):
        self.seen = Coverage()

    def text(self, mags):
        X = np.asarray(mags, float).reshape(-1, 3)
        centre = self.seen.centre_for(None, X) if len(X) >= 10 else X.mean(axis=0)
        cov = self.seen.grow(X, centre)
        return "bins {}/8, grid {:.0f} %".format(cov["bins_filled"], cov["grid_filled_pct"])


class TerminalUI:
    """The calibration at a terminal: AN012's steps as prompts, live coverage, Enter and Ctrl-C."""

    WORDS = {
        "rotate": "With a calm motion rotate the device around its principal axes, such that as many "
                  "orientations as possible is reached; continue for at least a complete revolution about "
                  "every axis. Press Enter to finish early, Ctrl-C to abort (the registers are restored).",
        "verify": "Keep turning the device: verifying the result on fresh data (AN012: the norm must vary "
                  "by less than {} %).",
        "hold still": "Hold the device still: about to write the settings to flash.",
        "rollback": "Restoring the registers as they were...",
    }

    interrupt_fd = None   # set by the runner: readable once a signal arrived

    def __init__(self, stream=None, stdin=None, max_norm_variation=1.0):
        self.stream = stream or sys.stderr
        self.stdin = stdin or sys.stdin
        self.progress = Progress(self.stream)
        self.max_norm_variation = max_norm_variation
        self._said = set()

    def _say(self, text):
        self.progress.done()
        self.stream.write(wrap(text, self.progress.columns() - 1) + "\n")
        self.stream.flush()

    def event(self, machine, phase, what):
        if what == "phase backup" and machine.info:
            i = machine.info
            self._say("Connected: {} firmware {}, serial number {}.".format(i.model, i.firmware, i.serial_number))
        elif what == "phase stream" and machine.backup_path:
            ids = [str(cls.id) for cls in machine.saved]
            self._say("Registers {} and {} backed up to {}.".format(", ".join(ids[:-1]), ids[-1], machine.backup_path))
        elif what == "rotate":
            self._say(self.WORDS["rotate"])
        elif what == "coverage":
            self.progress.show(0, *live_line(machine, phase))
        elif what == "hopeless" and machine.verdicts:
            self._say(describe_hopeless(machine.verdicts[0], True))
        elif what == "phase verify":
            self._say(self.WORDS["verify"].format(self.max_norm_variation))
        elif what == "hold still" and what not in self._said:
            self._said.add(what)
            self._say(self.WORDS["hold still"])
        elif what == "phase rollback":
            self._say(self.WORDS["rollback"])

    def prompt(self, key, text):
        """Wait for a line, or for a signal (the runner's self-pipe, ``interrupt_fd``): None then."""
        self._say(text)
        line = self._read_line(None)
        if line is _INTERRUPTED:
            self.stream.write("\n")  # past the terminal's "^C"
            return None
        if not line:
            return None
        return "no" if line.strip().lower().startswith(b"n") else "enter"

    def enter_pressed(self):
        line = self._read_line(0)
        return line is not None and line is not _INTERRUPTED

    def _read_line(self, timeout):
        """What the terminal gives in one read (a line, in canonical mode; b"" at the end of input),
        ``_INTERRUPTED`` once a signal arrived, None when nothing came within ``timeout`` (None: no
        limit)."""
        try:
            fd = self.stdin.fileno()
        except (AttributeError, ValueError, OSError):
            return None if timeout == 0 else (self.stdin.readline() or "").encode()
        watched = [fd] + ([self.interrupt_fd] if self.interrupt_fd is not None else [])
        try:
            ready, _, _ = select.select(watched, [], [], timeout)
        except (ValueError, OSError):
            return None
        if self.interrupt_fd is not None and self.interrupt_fd in ready:
            return _INTERRUPTED
        if fd not in ready:
            return None
        try:
            return os.read(fd, 4096)
        except OSError:
            return b""


class LogUI:
    """Nobody at the keyboard (or --yes): no prompts; the phases as log lines, coverage as a line
    rewritten at a terminal or a log line every few seconds elsewhere (-q: none)."""

    def __init__(self):
        self.progress = Progress(sys.stderr)

    def event(self, machine, phase, what):
        if what.startswith("phase "):
            self.progress.done()
            log.info("%s (%d %%)", what, machine.progress)
        elif what == "coverage":
            self.progress.show(len(machine.samples) / 40.0, *live_line(machine, phase))
        elif what == "hopeless" and machine.verdicts:
            self.progress.done()
            log.warning("%s", describe_hopeless(machine.verdicts[0], False))

    def prompt(self, key, text):
        return None

    def enter_pressed(self):
        return False


def live_line(machine, phase=None):
    """The live line while collecting, and the advice (None once there is nothing to advise).
    ``phase``: the phase the event came from (the machine may have moved on since)."""
    cov = machine.coverage
    if (phase or machine.phase) == "verify":   # fresh data: its own coverage, not the bins collection filled
        return ("verifying on fresh data: {:.0f} of {:.0f} s, grid {:.0f} %, progress {} %".format(
            len(machine.samples) / float(machine.stream_rate()), VERIFY_SECONDS, cov.get("grid_filled_pct", 0.0),
            machine.progress), "Next: " + cov.get("suggestion", "keep turning the device"))
    bins = "".join("#" if b else "." for b in cov.get("bins", [0] * 8))
    predicted = machine.predicted
    vehicle = getattr(machine, "vehicle", None)
    if vehicle is not None and vehicle.active:   # a vehicle's: degrees turned against what is needed, its rate
        return ("vehicle: {}, predicted heading error {} (target {} deg), progress {} %".format(
            vehicle.progress_words(), "{:.2f} deg".format(predicted) if predicted != float("inf") else "-",
            VEHICLE_TARGET_DEG, machine.progress), "Next: " + cov.get("suggestion", "keep turning"))
    text = "bins [{}] {}/8, grid {:.0f} %, predicted heading error {}, progress {} %".format(
        bins, cov.get("bins_filled", 0), cov.get("grid_filled_pct", 0.0),
        "{:.2f} deg".format(predicted) if predicted != float("inf") else "-", machine.progress)
    advice = None
    if cov.get("bins_filled", 0) < 8 or predicted > TARGET_PREDICTED_DEG:
        advice = "Next: " + cov.get("suggestion", "turn the device slowly in every direction")
    return text, advice
