"""What a person sees: progress lines, the calibration's prompts in AN012's words, live coverage.

At a terminal one line is rewritten in place; elsewhere a line every few seconds. ``TerminalUI``
and ``LogUI`` are the front ends the calibration runner talks to (``event``, ``prompt``,
``enter_pressed``); a host controller can pass its own.
"""

import logging
import sys

log = logging.getLogger("vnhost")


class Progress:
    """Progress on stderr: one line rewritten in place at a terminal, else a log line every few
    seconds (so that under systemd it carries its journald priority)."""

    EVERY = 5.0

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._last = None
        self._width = 0

    def show(self, elapsed, text):
        if not log.isEnabledFor(logging.INFO):  # -q
            return
        if self.tty:
            line = text.ljust(self._width)
            self._width = len(text)
            self.stream.write("\r" + line)
            self.stream.flush()
        elif self._last is None or elapsed - self._last >= self.EVERY:
            self._last = elapsed
            log.info("%s", text)

    def done(self):
        """End the line being rewritten, so that what follows starts on a line of its own."""
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
        self._width = 0


def coverage_text(mags):
    import numpy as np
    from .solver.coverage import coverage
    from .solver.ellipsoid import sphere_seed
    X = np.asarray(mags, float)
    centre = sphere_seed(X)[0] if len(X) >= 10 else X.mean(axis=0)
    cov = coverage(X, centre)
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

    def __init__(self, stream=None, stdin=None, max_norm_variation=1.0):
        self.stream = stream or sys.stderr
        self.stdin = stdin or sys.stdin
        self.progress = Progress(self.stream)
        self.max_norm_variation = max_norm_variation
        self._said = set()

    def _say(self, text):
        self.progress.done()
        self.stream.write(text + "\n")
        self.stream.flush()

    def event(self, machine, phase, what):
        if what == "phase backup" and machine.info:
            i = machine.info
            self._say("Connected: {} firmware {}, serial number {}.".format(i.model, i.firmware, i.serial_number))
        elif what == "phase check" and machine.backup_path:
            ids = [str(cls.id) for cls in machine.saved]
            self._say("Registers {} and {} backed up to {}.".format(", ".join(ids[:-1]), ids[-1], machine.backup_path))
        elif what == "rotate":
            self._say(self.WORDS["rotate"])
        elif what == "coverage":
            self.progress.show(0, live_line(machine))
        elif what == "phase verify":
            self._say(self.WORDS["verify"].format(self.max_norm_variation))
        elif what == "hold still" and what not in self._said:
            self._said.add(what)
            self._say(self.WORDS["hold still"])
        elif what == "phase rollback":
            self._say(self.WORDS["rollback"])

    def prompt(self, key, text):
        self._say(text)
        line = self.stdin.readline()
        if not line:
            return None
        return "no" if line.strip().lower().startswith("n") else "enter"

    def enter_pressed(self):
        import select
        try:
            ready, _, _ = select.select([self.stdin], [], [], 0)
        except (ValueError, OSError):
            return False
        if ready:
            self.stdin.readline()
            return True
        return False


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
            self.progress.show(len(machine.samples) / 40.0, live_line(machine))

    def prompt(self, key, text):
        return None

    def enter_pressed(self):
        return False


def live_line(machine):
    from .procedure.machine import TARGET_PREDICTED_DEG
    cov = machine.coverage
    bins = "".join("#" if b else "." for b in cov.get("bins", [0] * 8))
    predicted = machine.predicted
    text = "bins [{}] {}/8, grid {:.0f} %, predicted heading error {}, progress {} %".format(
        bins, cov.get("bins_filled", 0), cov.get("grid_filled_pct", 0.0),
        "{:.2f} deg".format(predicted) if predicted != float("inf") else "-", machine.progress)
    if cov.get("bins_filled", 0) < 8 or predicted > TARGET_PREDICTED_DEG:
        text += "; " + cov.get("suggestion", "turn the device slowly in every direction")
    return text
