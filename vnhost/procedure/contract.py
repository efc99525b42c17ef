"""The calibration machine's public contract: the actions it answers with, its ``Options``, ``Failure``.

A host controller that steps ``machine.Calibration`` from its own loop needs only this module's
names (and ``limits`` for the figures): each action says what to do and how to step back with the
result, ``Options`` is validated once, here, when it is made, and a ``Failure`` carries the stable
reason code a report and an exit code are built from.

- ``Read(cls)`` / ``Write(value, verify)`` / ``Persist()``: a register operation for the runner to
  carry out; step with ``reply=`` the value (or the exception it raised);
- ``Listen(seconds)``: collect asynchronous messages for up to that long; step with ``messages=``;
- ``Prompt(key, text)``: ask the operator; step with ``answer=`` ("enter", "yes", "no" or None when
  nobody is there);
- ``SaveBackup(data)``: write the backup file; step with ``reply=`` its path;
- ``Done(report)``: finished; the report says how.
"""

import math
from collections import namedtuple
from dataclasses import dataclass

from ..errors import ConfigError, RejectedError
from .limits import (DEFAULT_MAX_DIP_SPREAD_DEG, DEFAULT_MAX_NORM_VARIATION_PCT, DEFAULT_TIMEOUT_S,
                     MAX_PREDICTED_DEG)
from .transitions import CALIBRATE

Read = namedtuple("Read", "cls")
Write = namedtuple("Write", "value verify")
Persist = namedtuple("Persist", "")
Listen = namedtuple("Listen", "seconds")
Prompt = namedtuple("Prompt", "key text")
SaveBackup = namedtuple("SaveBackup", "data")
Done = namedtuple("Done", "report")

#: The phases, in order (rollback only after a failure; which may follow which: ``transitions.CALIBRATE``),
#: and the progress (percent) each starts at.
PHASES = tuple(phase for phase in CALIBRATE if phase is not None)
PROGRESS = {"identify": 1, "backup": 3, "stream": 5, "prepare": 7, "reset": 9, "collect": 10, "stop": 60,
            "solve": 62, "apply": 70, "verify": 75, "persist": 95, "rollback": 0, "done": 100}

#: What ``Options.source`` may be: which solution may be written.
SOURCES = ("auto", "onboard", "host")


@dataclass
class Options:
    """How a calibration runs. Made valid or refused here (ConfigError), so the machine never
    second-guesses it: ``source`` is taken case-insensitively and must be one of ``SOURCES``."""
    source: str = "auto"                  # onboard | host | auto
    timeout: float = DEFAULT_TIMEOUT_S    # maximum collection seconds
    max_norm_variation: float = DEFAULT_MAX_NORM_VARIATION_PCT  # percent, half-range (AN012)
    max_dip_spread: float = DEFAULT_MAX_DIP_SPREAD_DEG
    converge_rate: int = 5
    persist: bool = True
    dry_run: bool = False
    allow_offsets_only: bool = False
    interactive: bool = False
    confirm: bool = False                 # ask before persisting
    max_predicted: float = MAX_PREDICTED_DEG  # degrees: refuse to write a solution predicted to be worse
    reference: object = None              # vnhost.reference.Reference, the local field: a vehicle's calibration needs it

    def __post_init__(self):
        source = str(self.source).strip().lower()
        if source not in SOURCES:
            raise ConfigError("unknown solution source {!r}: one of {}".format(self.source, ", ".join(SOURCES)))
        self.source = source
        for name in ("timeout", "max_norm_variation", "max_dip_spread", "max_predicted"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
                    and not math.isnan(value)):
                raise ConfigError("{} must be a positive number, not {!r}".format(name, value))
        if self.dry_run and self.source == "onboard":
            raise ConfigError("--dry-run takes the host fit: a dry run resets nothing on board, so there is no "
                              "on-board solution of its own to take (--source auto or host)")


class Failure(Exception):
    """A failure with a stable reason code, the error it is raised as (its class sets the exit code) and a sentence. ``port_closed``: the
    port failed, so nothing can be written back (restoring is left to ``vnhost restore``);
    ``cause``: the device's error it stands for, if any (what ``vnhost apply`` raises again)."""

    def __init__(self, reason, message, error=RejectedError, port_closed=False, cause=None):
        super().__init__(message)
        self.reason, self.message, self.error, self.port_closed, self.cause = reason, message, error, port_closed, cause
