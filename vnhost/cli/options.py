"""The options several commands share, and what the help says, taken from what the CLI enforces.

The limits of numeric options (``Number``, enforced at parsing) and the exit codes each command can
end with are declared once here and shown by ``--help`` from the same values; errors from an option
set in the environment name the variable. ``port_options`` and ``state_dir_option`` are the
``--port``/``--baud`` and ``--state-dir`` of every command that has them; ``--metrics-dir`` and
``metrics_run``, the record of a run's figures that ``cli.main`` writes with the exit code. Light on
purpose: every ``--help`` imports it.
"""

import os
import sys

import click

from .. import files
from ..files import BY_ID_HINT, folder_problem, state_dir
from ..metrics import Run
from ..protocol import BAUD_RATES

#: The longest a check or a recording listens, and a calibration collects: an hour (at 40 Hz,
#: 144 000 samples) is far past what any of them needs and well inside a Pi's memory.
MAX_SECONDS = 3600.0

EXIT_MEANINGS = {
    0: "success",
    2: "usage error",
    65: "data or result rejected",
    66: "not enough data to judge (the device did not move enough)",
    69: "no device, or no answer",
    70: "internal error (a bug in vnhost; the device is put back first)",
    74: "I/O error, or the device lost mid-run",
    75: "port busy (another process holds it)",
    76: "protocol error",
    78: "bad configuration",
    130: "interrupted by SIGINT (Ctrl-C)",
    143: "interrupted by SIGTERM",
}
PORT_CODES = (69, 74, 75, 76, 78)


def exits(*codes, **meanings):
    """Decorator for a click command: its epilog lists ``codes`` (plus 0, 2, 130 and 143) with their
    meanings; ``meanings`` (``e65="degraded"``) says what a code means for this command."""
    every = sorted(set(codes) | {0, 2, 70, 130, 143})

    def decorate(command):
        rows = ["  {:<4} {}".format(code, meanings.get("e%d" % code, EXIT_MEANINGS[code])) for code in every]
        command.epilog = "\b\nExit codes:\n" + "\n".join(rows)
        return command
    return decorate


def _show(number):
    return "{:g}".format(number) if isinstance(number, float) else str(number)


class Number(click.ParamType):
    """A finite number within bounds (click's FloatRange takes inf and nan, and click 7 has no open
    bounds). ``limits()`` is the same rule in words, for the help."""

    name = "number"

    def __init__(self, low=None, high=None, low_open=False, integer=False):
        self.low, self.high, self.low_open, self.integer = low, high, low_open, integer

    def limits(self):
        words = []
        if self.low is not None:
            words.append("{} {}".format("more than" if self.low_open else "at least", _show(self.low)))
        if self.high is not None:
            words.append("at most {}".format(_show(self.high)))
        return ", ".join(words)

    def convert(self, value, param, ctx):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            number = value
        else:
            try:
                number = int(value, 10) if self.integer else float(value)
            except (TypeError, ValueError):
                self.fail("{!r} is not {}{}".format(value, "an integer" if self.integer else "a number",
                                                    env_hint(ctx, param)), param, ctx)
        if number != number or number in (float("inf"), float("-inf")):
            self.fail("{!r} is not a finite number{}".format(value, env_hint(ctx, param)), param, ctx)
        low_bad = self.low is not None and (number < self.low or (self.low_open and number == self.low))
        if low_bad or (self.high is not None and number > self.high):
            self.fail("{} is out of range: {}{}".format(value, self.limits(), env_hint(ctx, param)), param, ctx)
        return number


def number_option(*decls, **kwargs):
    """``click.option`` with a ``Number`` type whose limits are appended to the help text."""
    kind = kwargs["type"]
    limits = kind.limits()
    if limits:
        kwargs["help"] = "{}; {}.".format(kwargs["help"].rstrip("."), limits)
    return click.option(*decls, **kwargs)


def from_env(ctx, param):
    """The environment variable ``param``'s value came from, or None."""
    envvar = getattr(param, "envvar", None)
    if ctx is None or not envvar or envvar not in os.environ:
        return None
    get_source = getattr(ctx, "get_parameter_source", None)
    if get_source is not None:  # click 8
        source = get_source(param.name)
        return envvar if source is not None and source.name == "ENVIRONMENT" else None
    given = [arg for arg in sys.argv[1:] if arg.split("=", 1)[0] in param.opts]
    return None if given else envvar


def env_hint(ctx, param):
    envvar = from_env(ctx, param)
    return " (from the environment variable {})".format(envvar) if envvar else ""


def check_baud(ctx, param, value):
    """The ``--baud`` callback: one of the VN-100's rates, or unset."""
    if value is not None and value not in BAUD_RATES:
        raise click.BadParameter("{} is not a VN-100 rate ({}){}".format(
            value, ", ".join(map(str, BAUD_RATES)), env_hint(ctx, param)), ctx, param)
    return value


BAUD_HELP = "Baud rate to try first (env VNHOST_BAUD); others are tried after it."


def check_port(ctx, param, value):
    """The ``--port`` callback: something named (an empty name opens nothing)."""
    if value is not None and not value.strip():
        raise click.BadParameter("the port is empty{}: name the serial device, e.g. /dev/serial/by-id/usb-... ({})"
                                 .format(env_hint(ctx, param), BY_ID_HINT), ctx, param)
    return value


def port_options(func):
    """``--port`` (required) and ``--baud``, for a command that opens the device."""
    func = click.option("--baud", type=Number(integer=True), envvar="VNHOST_BAUD", callback=check_baud,
                        help=BAUD_HELP)(func)
    func = click.option("--port", "-p", required=True, envvar="VNHOST_PORT", metavar="PORT", callback=check_port,
                        help="Serial device or pyserial URL, e.g. /dev/ttyUSB0 or vnsim:// "
                             "(env VNHOST_PORT).")(func)
    return func


class _Writable(click.ParamType):
    """A path the command will write: refused at parsing (a usage error, before the device is
    touched or any work done) when it cannot be, as ``problem`` (a function of ``files``) says."""

    problem = None

    def convert(self, value, param, ctx):
        problem = getattr(files, self.problem)(value)
        if problem:
            self.fail(problem + env_hint(ctx, param), param, ctx)
        return value


class OutputFile(_Writable):
    """A file the command will write (``files.output_problem``)."""
    name, problem = "file", "output_problem"


class OutputFolder(_Writable):
    """A folder the command will write in, made if missing (``files.folder_problem``)."""
    name, problem = "folder", "folder_problem"


def _writable_state_dir(ctx, param, value):
    """The state directory of a command that writes in it: checked before anything is done (the
    journal, the backup and the history go there)."""
    resolved = state_dir(value)
    problem = folder_problem(resolved)
    if problem:
        raise click.BadParameter("{}{} (the journal and the backups go there)".format(problem, env_hint(ctx, param)),
                                 ctx, param)
    return value


def state_dir_option(func=None, writes=False):
    """``--state-dir``; with ``writes`` (a command that changes the device), checked writable first."""
    def decorate(f):
        return click.option("--state-dir", type=click.Path(file_okay=False), envvar="VNHOST_STATE_DIR",
                            default=None, callback=_writable_state_dir if writes else None,
                            help="Where the journal, reports, their samples and backups are kept (env "
                                 "VNHOST_STATE_DIR; default ~/.local/share/vnhost).")(f)
    return decorate(func) if func is not None else decorate


def json_option(help_text):
    """``--json``, stored as ``as_json``."""
    return click.option("--json", "as_json", is_flag=True, help=help_text)


def metrics_dir_option(func):
    return click.option("--metrics-dir", type=click.Path(file_okay=False), envvar="VNHOST_METRICS_DIR", default=None,
                        metavar="DIR",
                        help="Also write this run's figures to DIR/vnhost-<serial>.prom for node_exporter's "
                             "textfile collector (env VNHOST_METRICS_DIR; Debian: /var/lib/prometheus/node-exporter)."
                        )(func)


def metrics_run(metrics_dir, command, port):
    """The record of this run's figures (``vnhost.metrics.Run``; does nothing without ``metrics_dir``),
    handed to ``cli.main``, which writes it once the exit code is known, whatever the run ended with."""
    run = Run(metrics_dir, command, port)
    ctx = click.get_current_context(silent=True)
    if ctx is not None and isinstance(ctx.find_root().obj, dict):
        ctx.find_root().obj["metrics"] = run
    return run
