"""The ``vnhost`` command line: a thin layer over the library. Results on stdout, diagnostics on stderr.

Exit codes, for every command (``EXIT_CODES``; the first matching class wins):

====  ==========================================================================================
0     success
2     usage error
65    data or result rejected (verification failed, a fit refused, a degraded calibration found)
66    not enough data to judge (no motion)
69    no device, or no answer
70    internal error: a bug in vnhost (the device put back first; the traceback at -v)
74    I/O error, or the device lost mid-run
75    port busy
76    protocol error (including a ``$VNERR`` that retries did not clear)
78    bad configuration (an unknown URL option, say)
130   interrupted by SIGINT;  143  interrupted by SIGTERM
====  ==========================================================================================

Commands raise vnhost's errors (``vnhost.errors``); ``main`` is the one place they become exit codes
and a message on stderr, and where a run's metrics (``--metrics-dir``) are written with its code.
The package, one module per command family, each imported only when one of its commands is used
(``lazy.LazyGroup``; a family imports its numpy-using modules in the command's body, so that every
``--help`` stays light):

- ``device``: ``info``, ``register read|write``, ``stream``;
- ``solve``: ``record``, ``fit``, ``verify``, ``plot``;
- ``calibrate``: ``calibrate``, ``apply``, ``restore``, ``recover``;
- ``health``: ``check``, ``history``;
- ``sim``: ``sim`` (the serving itself is ``vnhost.sim.serve``);
- ``options``: the shared options, and the help built from the limits and exit codes they enforce;
- ``common``: opening the device (recovery first), the journal, keeping reports, JSON;
- ``text``: every text printed for a person.
"""

import logging
import signal
import traceback

import click

from .. import __version__
from ..errors import (ConfigError, InternalError, Interrupted, NoDeviceError, NotEnoughDataError, PortBusyError,
                      PortError, ProtocolError, RejectedError, VnhostError, interrupted_text)
from ..logs import setup as setup_logging
from ..width import columns, wrap
from .lazy import LazyGroup

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_INTERNAL = 70
EXIT_CODES = (
    (InternalError, EXIT_INTERNAL),
    (ConfigError, 78),
    (PortBusyError, 75),
    (PortError, 74),
    (NoDeviceError, 69),
    (ProtocolError, 76),
    (RejectedError, 65),
    (NotEnoughDataError, 66),
    (VnhostError, 1),
)
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}

#: command -> ("module:attribute" in this package, its short help: what ``vnhost --help`` shows
#: without importing the module; ``tests/test_cli.py`` holds it equal to the command's own)
COMMANDS = {
    "info": ("device:info", "Identify the device and show its magnetometer calibration registers (23, 44, 47)."),
    "register": ("device:register", "Read or write one register."),
    "stream": ("device:stream", "Print the device's asynchronous output, parsed."),
    "record": ("solve:record", "Record raw samples (no user compensation) while the device is turned; registers "
                               "restored after."),
    "fit": ("solve:fit", "Solve hard and soft iron on the host from recorded samples (any units)."),
    "verify": ("solve:verify", "AN012's check on recorded data: norm spread, dip spread, heading bound."),
    "plot": ("solve:plot", "Draw any recording or a kept report, with the fitted ellipsoid where there is one "
                           "(needs vnhost[plot])."),
    "calibrate": ("calibrate:calibrate", "Calibrate hard and soft iron with the on-board procedure of AN012, made "
                                         "safe."),
    "apply": ("calibrate:apply", "Write a solution (a fit -o file or a calibration report) to register 23; HSIOutput "
                                 "register 23 only."),
    "restore": ("calibrate:restore", "Write the registers of a backup file back (idempotent; verified by read-back)."),
    "recover": ("calibrate:recover", "Complete what a killed vnhost left unfinished (its journal): put the device back "
                                     "as it was."),
    "check": ("health:check", "Measure the calibration in place while the device moves; change nothing."),
    "history": ("health:history", "The trend of hard iron, norm spread and heading bound per sensor, with drift "
                                  "flagged."),
    "sim": ("sim:sim", "Serve a simulated VN-100 on a new pseudo-terminal; print its path first, alone on a line."),
}

log = logging.getLogger("vnhost")


def exit_code(exc):
    """The exit code for an expected failure."""
    if isinstance(exc, Interrupted):
        return EXIT_SIGNAL.get(exc.signum, 130)
    for cls, code in EXIT_CODES:
        if isinstance(exc, cls):
            return code
    return 1


VERBOSE_HELP = "More diagnostics on stderr (repeat for debug)."
QUIET_HELP = "Fewer diagnostics on stderr."


def _more_verbosity(ctx, param, value):
    """``-v``/``-q`` given after the command: added to the group's, and the logging set up again."""
    if value:
        counts = ctx.find_root().params
        counts[param.name] = counts.get(param.name, 0) + value
        setup_logging(counts.get("verbose", 0), counts.get("quiet", 0))


def verbosity_options(command):
    """Give ``command`` (and a group's subcommands) the group's ``-v`` and ``-q``, so that
    ``vnhost check -q`` means what ``vnhost -q check`` does."""
    for sub in getattr(command, "commands", {}).values():
        verbosity_options(sub)
    names = {p.name for p in command.params}
    for decls, name, text in ((("-v", "--verbose"), "verbose", VERBOSE_HELP), (("-q", "--quiet"), "quiet", QUIET_HELP)):
        if name not in names:
            command.params.append(click.Option(decls, count=True, expose_value=False, is_eager=True,
                                               callback=_more_verbosity, help=text))
    return command


class PipeClosed(Exception):
    """stdout's reader went away (``vnhost stream --json | head -1``): not an error, as for any Unix tool.
    Raised past click, which would otherwise exit 1 for it."""


class Group(LazyGroup):
    """The ``vnhost`` group: a broken pipe on stdout ends the command quietly (``main`` returns 0)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except BrokenPipeError:
            raise PipeClosed() from None


def _pipe_closed():
    """Point stdout at /dev/null, so that the interpreter's last flush finds no broken pipe either."""
    import os
    import sys
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
    return EXIT_OK


@click.group(cls=Group, lazy_commands=COMMANDS, on_load=verbosity_options,
             context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vnhost")
@click.option("-v", "--verbose", count=True, help=VERBOSE_HELP)
@click.option("-q", "--quiet", count=True, help=QUIET_HELP)
def cli(verbose, quiet):
    """Hard- and soft-iron calibration of a VectorNav VN-100 magnetometer (AN012)."""
    setup_logging(verbose, quiet)


def _raise_interrupted(signum, _frame):
    raise Interrupted(signum)


def _error(text, code):
    if not log.handlers:  # failed before the group's callback ran
        setup_logging()
    log.error("%s", text)
    return code


def main(argv=None):
    """Entry point of the console script: runs the CLI and maps failures to exit codes. A command's
    metrics (``--metrics-dir``, ``options.metrics_run``) are written here, with the exit code, whatever
    the run ended with (an unexpected exception too: exit 1 and its traceback)."""
    signal.signal(signal.SIGTERM, _raise_interrupted)
    outcome = {}
    code = 1
    try:
        code = _run(argv, outcome)
        return code
    finally:
        if "metrics" in outcome:
            outcome["metrics"].publish(code)


def _run(argv, outcome):
    try:
        result = cli.main(args=argv, prog_name="vnhost", standalone_mode=False, obj=outcome)
    except click.exceptions.Exit as exc:  # click 7 raises it from --version/--help
        return exc.exit_code
    except (click.exceptions.Abort, KeyboardInterrupt):
        return _error(interrupted_text(signal.SIGINT), EXIT_SIGNAL[signal.SIGINT])
    except click.ClickException as exc:
        import io
        import sys
        shown = io.StringIO()
        exc.show(file=shown)       # click's usage and "Error: ...", wrapped as every printed line (width)
        sys.stderr.write(wrap(shown.getvalue().rstrip("\n"), columns(sys.stderr)) + "\n")
        return EXIT_USAGE if isinstance(exc, click.UsageError) else exc.exit_code
    except VnhostError as exc:
        return _error(exc, exit_code(exc))
    except (BrokenPipeError, PipeClosed):
        return _pipe_closed()
    except Exception as exc:   # a bug: the device was put back where a transaction was under way
        if not log.handlers:
            setup_logging()
        log.debug("%s", "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())
        return _error("an unexpected error in vnhost ({}: {}); the traceback is shown with -v".format(
            type(exc).__name__, exc), EXIT_INTERNAL)
    return result if isinstance(result, int) else EXIT_OK
