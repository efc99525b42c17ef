"""The ``vnhost`` command line: a thin layer over the library. Results on stdout, diagnostics on stderr.

Exit codes, for every command (``EXIT_CODES``; the first matching class wins):

====  ==========================================================================================
0     success
2     usage error
65    data or result rejected (verification failed, a fit refused, a degraded calibration found)
66    not enough data to judge (no motion)
69    no device, or no answer
74    I/O error, or the device lost mid-run
75    port busy
76    protocol error (including a ``$VNERR`` that retries did not clear)
78    bad configuration (an unknown URL option, say)
130   interrupted by SIGINT;  143  interrupted by SIGTERM
====  ==========================================================================================

Heavy modules (numpy, the simulator) are imported inside the commands that need them, so that
``vnhost --help`` stays fast.
"""

import os
import signal
import sys

import click

from . import __version__
from .clihelp import MAX_SECONDS, PORT_CODES, Number, env_hint, exits, from_env, number_option
from .reference_options import reference_options
from .errors import (ConfigError, Interrupted, NoDeviceError, NoResponseError, NotEnoughDataError,
                     PortBusyError, PortError, ProtocolError, RejectedError, VnhostError,
                     interrupted_text)

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_CODES = (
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

def _json(value, indent=2):
    import json   # here, not at the top: ``vnhost --help`` need not pay for it
    return json.dumps(value, indent=indent)


class _Log:
    """``logging.getLogger("vnhost")``, imported on first use: ``vnhost --help`` needs no logging."""

    def __getattr__(self, name):
        import logging
        return getattr(logging.getLogger("vnhost"), name)


log = _Log()


def exit_code(exc):
    """The exit code for an expected failure."""
    if isinstance(exc, Interrupted):
        return EXIT_SIGNAL.get(exc.signum, 130)
    for cls, code in EXIT_CODES:
        if isinstance(exc, cls):
            return code
    return 1


def _raise_interrupted(signum, _frame):
    raise Interrupted(signum)


def _check_baud(ctx, param, value):
    from .protocol import BAUD_RATES
    if value is not None and value not in BAUD_RATES:
        raise click.BadParameter("{} is not a VN-100 rate ({}){}".format(
            value, ", ".join(map(str, BAUD_RATES)), env_hint(ctx, param)), ctx, param)
    return value


def port_options(func):
    func = click.option("--baud", type=Number(integer=True), envvar="VNHOST_BAUD", callback=_check_baud,
                        help="Baud rate to try first (env VNHOST_BAUD); others are tried after it.")(func)
    func = click.option("--port", "-p", required=True, envvar="VNHOST_PORT", metavar="PORT",
                        help="Serial device or pyserial URL, e.g. /dev/ttyUSB0 or vnsim:// "
                             "(env VNHOST_PORT).")(func)
    return func


def state_dir_option(func):
    return click.option("--state-dir", type=click.Path(file_okay=False), envvar="VNHOST_STATE_DIR", default=None,
                        help="Where reports, their samples and backups are kept (env VNHOST_STATE_DIR; "
                             "default ~/.local/share/vnhost).")(func)


def _state_dir(value):
    from .history import default_state_dir
    return value or default_state_dir()


def _keep(state_dir, kind, report, samples):
    """Keep a report in the history; a failure to keep it is a warning, not the command's result."""
    from .history import save
    try:
        path = save(state_dir, kind, report, samples)
    except VnhostError as exc:
        log.warning("%s", exc)
        return None
    log.info("report kept in %s", path)
    return path


def _open(port, baud, state_dir=None):
    """Open and identify the device (a failure to open a port set in the environment names the
    variable), then complete what a killed vnhost left unfinished on it (``procedure.journal``),
    saying so on stderr, before the command does anything else."""
    from .device import Device
    from .procedure.journal import recover
    try:
        device = Device.open(port, baud=baud)
    except VnhostError as exc:
        ctx = click.get_current_context(silent=True)
        params = {p.name: p for p in (ctx.command.params if ctx else [])}
        envvar = from_env(ctx, params["port"]) if "port" in params else None
        if envvar and exc.args:
            exc.args = ("{} (the port from the environment variable {}={})".format(exc.args[0], envvar, port),) \
                + exc.args[1:]
        raise
    try:
        for line in recover(device, state_dir, port):
            log.warning("%s", line)
    except BaseException:
        device.close()
        raise
    return device


def _journal(state_dir=None):
    from .procedure.journal import Journal
    return Journal(state_dir)


class _Group(click.Group):
    """A group that builds some commands only when they are used: ``sim`` takes its options from
    the simulator's table, which ``vnhost --help`` should not have to import."""

    lazy = {}  # name -> (factory, short help)

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx, name):
        if name in self.lazy and name not in self.commands:
            self.add_command(self.lazy[name][0](), name)
        return super().get_command(ctx, name)

    def format_commands(self, ctx, formatter):
        """Each command's first sentence whole, wrapped to the terminal (never cut mid-sentence)."""
        rows = []
        for name in self.list_commands(ctx):
            if name in self.lazy and name not in self.commands:
                rows.append((name, self.lazy[name][1]))
                continue
            command = self.get_command(ctx, name)
            if command is not None and not getattr(command, "hidden", False):
                rows.append((name, command.get_short_help_str(limit=1000)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vnhost")
@click.option("-v", "--verbose", count=True, help="More diagnostics on stderr (repeat for debug).")
@click.option("-q", "--quiet", count=True, help="Fewer diagnostics on stderr.")
def cli(verbose, quiet):
    """Hard- and soft-iron calibration of a VectorNav VN-100 magnetometer (AN012)."""
    from .logs import setup
    setup(verbose, quiet)


@exits(*PORT_CODES)
@cli.command()
@port_options
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def info(port, baud, as_json):
    """Identify the device and show its magnetometer calibration registers (23, 44, 47)."""
    from .report import device_summary
    with _open(port, baud) as device:
        summary = device_summary(device)
    if as_json:
        click.echo(_json(summary))
    else:
        from .report import format_summary
        click.echo(format_summary(summary, device.generation))


@cli.group()
def register():
    """Read or write one register."""


@exits(*PORT_CODES)
@register.command("read")
@port_options
@click.argument("reg", metavar="ID")
@click.option("--json", "as_json", is_flag=True, help="JSON on stdout.")
def register_read(port, baud, reg, as_json):
    """Read register ID (a number such as 23, or a name such as MagCompensation)."""
    from .registers import register_class
    cls = register_class(reg)
    with _open(port, baud) as device:
        value = device.read_register(cls)
    _print_register(value, as_json)


@exits(*PORT_CODES, e76="protocol error, or a read-back that differs from what was written")
@register.command("write", context_settings={"ignore_unknown_options": True})
@port_options
@click.option("--no-verify", is_flag=True, help="Trust the device's echo; skip the read-back.")
@click.option("--json", "as_json", is_flag=True, help="JSON on stdout.")
@click.argument("reg", metavar="ID")
@click.argument("values", nargs=-1, required=True)
def register_write(port, baud, no_verify, as_json, reg, values):
    """Write VALUES (all fields, in the manual's order) to register ID, then read it back.

    Negative numbers are values, not options: register write 23 1 0 0 0 1 0 0 0 1 -0.01 0 0
    """
    from .errors import ParseError
    from .registers import register_class
    cls = register_class(reg)
    if not cls.writable:
        raise click.BadParameter("register {} ({}) is read-only".format(cls.id, cls.title),
                                 param_hint="ID")
    try:
        value = cls.decode(list(values))
    except ParseError as exc:
        raise click.BadParameter(str(exc), param_hint="VALUES") from None
    with _open(port, baud) as device:
        entry = _journal().begin("register write", device.info, port, {cls: device.read_register(cls)},
                                 device.generation, intent=["register {}".format(cls.id)])
        try:
            result = device.write_register(value, verify=not no_verify)
        except BaseException:
            from .procedure.backup import restore_registers
            restore_registers(device, _entry_registers(entry), device.generation)
            entry.clear()
            raise
        entry.clear()
    _print_register(result, as_json)


def _entry_registers(entry):
    from .procedure.backup import decode_registers
    return decode_registers(entry.data["registers"])


def _print_register(value, as_json):
    cls = type(value)
    if as_json:
        click.echo(_json({"id": cls.id, "name": cls.title, "values": value.to_dict()}))
        return
    click.echo("register {} ({})".format(cls.id, cls.title))
    for key, item in value.to_dict().items():
        click.echo("  {}: {}".format(key, item))


@exits(66, *PORT_CODES, e66="the asynchronous output is off")
@cli.command()
@port_options
@number_option("--seconds", type=Number(0.0), default=None,
              help="Stop after this many seconds (default: until interrupted).")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line.")
def stream(port, baud, seconds, as_json):
    """Print the device's asynchronous output, parsed."""
    from .registers import AsyncDataOutputFrequency, AsyncDataOutputType
    with _open(port, baud) as device:
        ador = device.read_register(AsyncDataOutputType).ador
        rate = device.read_register(AsyncDataOutputFrequency).rate
        if ador == 0 or rate == 0:
            raise NotEnoughDataError("asynchronous output is off (register 6 = {}, register 7 = {})"
                                     .format(ador, rate))
        clock = device.clock
        start = clock.now()
        first_wait = max(2.0, 3.0 / rate)
        count = 0
        while seconds is None or clock.now() - start < seconds:
            remaining = first_wait if seconds is None else max(0.0, seconds - (clock.now() - start))
            message = device.read_async(timeout=min(first_wait, remaining) if count else first_wait)
            if message is None:
                if count == 0 or seconds is None:
                    raise NoResponseError("no asynchronous output for {:.1f} s (register 6 = {}, "
                                          "register 7 = {} Hz)".format(first_wait, ador, rate))
                continue
            count += 1
            _print_async(message, start, as_json)
        if device.async_dropped:
            log.warning("%d asynchronous lines were dropped (reader too slow)", device.async_dropped)


def _print_async(message, start, as_json):
    t = None if message.time is None else round(message.time - start, 4)
    if as_json:
        click.echo(_json({"t": t, "type": message.kind, **{
            k: list(v) if isinstance(v, tuple) else v for k, v in message.values.items()}}, indent=None))
        return
    parts = []
    for key, value in message.values.items():
        if isinstance(value, tuple):
            value = " ".join("%+.4f" % v if isinstance(v, float) else str(v) for v in value)
        parts.append("{}={}".format(key, value))
    click.echo("{:9.3f} VN{} {}".format(t or 0.0, message.kind, " ".join(parts)))


@exits(*PORT_CODES)
@cli.command()
@port_options
@number_option("--seconds", type=Number(1.0, MAX_SECONDS), required=True, help="How long to record, seconds.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, writable=True), required=True,
              help="Sample file to write (vnhost's CSV with # header lines).")
@state_dir_option
def record(port, baud, seconds, output, state_dir):
    """Record raw samples (no user compensation) while the device is turned; registers restored after."""
    from .record import record as take
    from .solver.data import write_samples
    from .ui import Progress, coverage_text
    progress = Progress()
    with _open(port, baud, state_dir) as device:
        def show(elapsed, mags):
            progress.show(elapsed, "recording {:.0f}/{:.0f} s, {} samples, {}".format(
                elapsed, seconds, len(mags), coverage_text(mags)))
        try:
            samples, header = take(device, seconds, show, _journal(state_dir), port)
        finally:
            progress.done()
    write_samples(output, samples, header)
    click.echo("{} samples written to {}".format(len(samples), output))


def _load(path):
    from .solver.data import read_samples
    return read_samples(path)


@exits(65, 78, e65="the fit is refused (planar, too little data): the message says why")
@cli.command()
@click.argument("path", metavar="FILE", type=click.Path(exists=True, dir_okay=False))
@click.option("--model", type=click.Choice(["auto", "3", "6", "9", "12"]), default="auto", show_default=True,
              help="3 offsets only, 6 diagonal, 9 symmetric, 12 aligned with gravity.")
@number_option("--dip", type=Number(-90, 90), default=None,
              help="Dip angle (degrees) for the heading prediction, when the data has no accelerometer.")
@click.option("--format", "fmt", type=click.Choice(["json", "vn100", "magneto", "px4", "ardupilot", "matlab"]),
              default=None, help="Print the solution in another tool's convention.")
@click.option("--json", "as_json", is_flag=True, help="The solution and its metrics as JSON on stdout.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, writable=True), default=None,
              help="Write the solution (JSON) here, for vnhost verify --solution or vnhost apply.")
def fit(path, model, dip, fmt, as_json, output):
    """Solve hard and soft iron on the host from recorded samples (any units)."""
    from .solver.fit import fit as solve
    from .solver.formats import render
    from .solver.metrics import verify
    samples = _load(path)
    if samples.skipped:
        log.warning("%d unreadable or non-finite rows skipped", samples.skipped)
    solution = solve(samples, model=model if model == "auto" else int(model), dip_deg=dip)
    metrics = verify(samples, solution.C, solution.B)
    data = solution.to_json()
    data.update({"norm_std_pct": metrics["norm_std_pct"], "norm_half_range_pct": metrics["norm_half_range_pct"],
                 "heading_error_bound_deg": metrics["heading_error_bound_deg"], "an012_pass": metrics["an012_pass"],
                 "source_file": path})
    if output:
        with open(output, "w") as f:
            f.write(_json(data))
            f.write("\n")
    for note in solution.notes:
        log.warning("%s", note)
    if as_json or fmt == "json":
        click.echo(_json(data))
    elif fmt:
        try:
            click.echo(render(solution.C, solution.B, solution.units, fmt))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    else:
        click.echo(_describe_solution(data))


def _describe_solution(data):
    rows = ["model {} ({}), {} samples used, {} removed".format(
        data["model"], {3: "offsets only", 6: "diagonal", 9: "symmetric", 12: "aligned with gravity"}[data["model"]],
        data["samples_used"], data["removed"]["samples"])]
    rows.append("C = " + "\n    ".join("[" + "  ".join("%+.6f" % v for v in row) + "]" for row in data["C"]))
    rows.append("B = [" + "  ".join("%+.6f" % v for v in data["B"]) + "] " + data["units"])
    rows.append("field radius {:.6g} {}".format(data["radius"], data["units"]))
    rows.append("norm spread after: {:.2f} % (1 sigma), {:.2f} % (half-range): AN012 {}".format(
        data["norm_std_pct"], data["norm_half_range_pct"], "pass" if data["an012_pass"] else "fail"))
    rows.append("predicted heading error: {:.2f} deg (2 sigma, worst attitude)".format(
        data["predicted_heading_error_deg"]))
    if data.get("alignment"):
        a = data["alignment"]
        if a["observable"]:
            rows.append("aligned with gravity: rotation {:.2f} deg, dip {:.2f} deg, dip spread {:.2f} -> {:.2f} deg"
                        .format(a["rotation_deg"], a["dip_deg_after"], a["dip_spread_deg_before"],
                                a["dip_spread_deg_after"]))
    return "\n".join(rows)


@exits(65, 78, e65="the norm varies by more than --max-norm-variation")
@cli.command()
@click.argument("path", metavar="FILE", type=click.Path(exists=True, dir_okay=False))
@click.option("--solution", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Apply this solution (a fit -o file) to the data first.")
@number_option("--max-norm-variation", type=Number(0.0, low_open=True), default=1.0,
              show_default=True, help="AN012's limit on the norm's half-range, percent.")
@click.option("--json", "as_json", is_flag=True, help="JSON on stdout.")
def verify(path, solution, max_norm_variation, as_json):
    """AN012's check on recorded data: norm spread, dip spread, heading bound. Exit 65 when it fails."""
    from .solver.metrics import verify as measure
    samples = _load(path)
    C = B = None
    if solution:
        from .solver.formats import load_solution
        C, B, _ = load_solution(solution)
    result = measure(samples, C, B, max_norm_variation)
    if as_json:
        click.echo(_json(result))
    else:
        click.echo("samples: {}".format(result["samples"]))
        click.echo("norm: median {:.6g}, spread {:.2f} % (1 sigma), {:.2f} % (half-range)".format(
            result["norm_median"], result["norm_std_pct"], result["norm_half_range_pct"]))
        if result["dip_deg"] is not None:
            click.echo("dip: {:.2f} deg, spread {:.2f} deg".format(result["dip_deg"], result["dip_spread_deg"]))
        click.echo("heading error bound: {:.2f} deg".format(result["heading_error_bound_deg"]))
        click.echo("AN012 (norm varies < {} %): {}".format(max_norm_variation,
                                                          "pass" if result["an012_pass"] else "fail"))
    if not result["an012_pass"]:
        raise RejectedError("the norm varies by {:.2f} % (half-range), more than {} %".format(
            result["norm_half_range_pct"], max_norm_variation))


@exits(65, 66, *PORT_CODES, e0="calibrated (or a dry run finished)",
       e65="rejected (verification failed, planar motion...); device restored",
       e66="not enough motion, or a heading too uncertain to write; the device is restored",
       e74="I/O error, or the device lost mid-run (vnhost restore BACKUP)",
       e130="interrupted by SIGINT (Ctrl-C); the device is restored",
       e143="interrupted by SIGTERM; the device is restored")
@cli.command()
@port_options
@click.option("--yes", "-y", is_flag=True, help="Never prompt: persist without asking (cron, systemd).")
@click.option("--json", "as_json", is_flag=True, help="The report as JSON on stdout.")
@click.option("--source", type=click.Choice(["auto", "onboard", "host"]), default="auto", show_default=True,
              help="Which solution is written: the on-board one (register 47), the host fit, or auto.")
@number_option("--timeout", type=Number(10.0, MAX_SECONDS), default=120.0, show_default=True,
              help="Maximum seconds of collection.")
@number_option("--max-norm-variation", type=Number(0.0, low_open=True), default=1.0,
              show_default=True, help="Verification limit on the norm's half-range, percent (AN012: 1).")
@number_option("--max-dip-spread", type=Number(0.0, low_open=True), default=0.5, show_default=True,
              help="Verification limit on the spread of the dip angle, degrees.")
@number_option("--converge-rate", type=Number(1, 5, integer=True), default=5, show_default=True,
              help="On-board estimator rate: 1 slow and accurate .. 5 fast (register 44).")
@number_option("--max-predicted", type=Number(0.0, low_open=True), default=1.5, show_default=True,
              help="Write no solution predicted to leave more heading error than this, degrees (2 sigma, "
                   "worst attitude).")
@click.option("--no-persist", is_flag=True, help="Apply and verify, but do not write to flash (WNV).")
@click.option("--dry-run", is_flag=True, help="Measure, fit on the host and predict; write nothing.")
@click.option("--allow-offsets-only", is_flag=True,
              help="On planar motion, calibrate the hard iron in the plane instead of refusing.")
@click.option("--replug-grace", type=Number(0.0), default=30.0, show_default=True,
              help="Seconds to keep reopening a port that vanished (a re-plugged cable) before giving up.")
@click.option("--backup-dir", type=click.Path(file_okay=False), default=None,
              help="Where backups go (default: STATE_DIR/backups).")
@state_dir_option
@click.option("--report", "report_path", type=click.Path(dir_okay=False, writable=True), default=None,
              help="Also write the JSON report here.")
@reference_options
def calibrate(port, baud, yes, as_json, source, timeout, max_norm_variation, max_dip_spread, converge_rate,
              max_predicted, no_persist, dry_run, allow_offsets_only, replug_grace, backup_dir, state_dir,
              report_path, reference):
    """Calibrate hard and soft iron with the on-board procedure of AN012, made safe.

    Backs up, resets the on-board estimator, collects while the device is turned, validates,
    applies to register 23, verifies on fresh data, and writes to flash; any failure restores the
    registers. At a terminal it prompts and shows coverage; with --yes or no terminal it never asks.
    """
    from .procedure.machine import Options
    from .procedure.runner import Runner
    from .ui import LogUI, TerminalUI
    interactive = not yes and sys.stdin.isatty() and sys.stderr.isatty()
    options = Options(source=source, timeout=timeout, max_norm_variation=max_norm_variation,
                      max_dip_spread=max_dip_spread, converge_rate=converge_rate, persist=not no_persist,
                      dry_run=dry_run, allow_offsets_only=allow_offsets_only, interactive=interactive,
                      confirm=interactive, max_predicted=max_predicted, reference=reference)
    ui = TerminalUI(max_norm_variation=max_norm_variation) if interactive else LogUI()
    state_dir = _state_dir(state_dir)
    backup_dir = backup_dir or os.path.join(state_dir, "backups")
    with _open(port, baud, state_dir) as device:
        runner = Runner(device, options, backup_dir, ui, port=port, journal=_journal(state_dir),
                        replug_grace=replug_grace)
        report = runner.run()
    ui.progress.done()
    if not dry_run:   # a dry run writes nothing, the history included
        _keep(state_dir, "calibrate", report, runner.machine.collected)
    text = _json(report)
    if report_path:
        with open(report_path, "w") as f:
            f.write(text + "\n")
    if as_json:
        click.echo(text)
    else:
        from .summary import describe_report
        click.echo(describe_report(report))
    failure = runner.machine.failure
    if report["status"] != "passed" and failure is not None:
        raise failure.kind(failure.message)


@exits(65, 66, *PORT_CODES, e0="healthy", e65="degraded: recalibrate",
       e66="not enough motion to judge (a parked vehicle)")
@cli.command("check")
@port_options
@number_option("--seconds", type=Number(5.0, MAX_SECONDS), default=60.0, show_default=True,
              help="How long to listen while the device moves.")
@number_option("--max-norm-variation", type=Number(0.0, low_open=True), default=1.0, show_default=True,
              help="Degraded past this half-range of the norm, percent (AN012: 1).")
@number_option("--max-dip-spread", type=Number(0.0, low_open=True), default=0.5, show_default=True,
              help="Degraded past this spread of the dip angle, degrees.")
@click.option("--json", "as_json", is_flag=True, help="The report as JSON on stdout.")
@state_dir_option
@reference_options
def check_command(port, baud, seconds, max_norm_variation, max_dip_spread, as_json, state_dir, reference):
    """Measure the calibration in place while the device moves; change nothing.

    Exit 0 healthy, 65 degraded (recalibrate), 66 not enough motion to judge (a parked vehicle
    is never reported healthy). The report is kept under the state directory for vnhost history.
    """
    from .check import check
    from .ui import Progress
    progress = Progress()
    with _open(port, baud) as device:
        def show(elapsed, mags):
            from .solver.coverage import sweep_deg
            progress.show(elapsed, "checking {:.0f}/{:.0f} s, {} samples, the field turned {:.0f} deg".format(
                elapsed, seconds, len(mags), sweep_deg(mags[-2000:])))
        try:
            report, samples = check(device, seconds, max_norm_variation, max_dip_spread, show, with_samples=True,
                                    reference=reference)
        finally:
            progress.done()
    _keep(_state_dir(state_dir), "check", report, samples)
    if as_json:
        click.echo(_json(report))
    else:
        from .summary import describe_check
        click.echo(describe_check(report))
    if report["status"] == "degraded":
        raise RejectedError(report["message"])
    if report["status"] == "not_enough_motion":
        raise NotEnoughDataError(report["message"])


@exits(78)
@cli.command()
@state_dir_option
@click.option("--serial", default=None, help="Only this sensor (serial number).")
@number_option("--last", type=Number(1, integer=True), default=20, show_default=True,
              help="Show at most this many reports per sensor.")
@click.option("--json", "as_json", is_flag=True, help="The rows as JSON on stdout.")
def history(state_dir, serial, last, as_json):
    """The trend of hard iron, norm spread and heading bound per sensor, with drift flagged."""
    from .history import by_serial, load, trend
    state_dir = _state_dir(state_dir)
    groups = {s: trend(records) for s, records in by_serial(load(state_dir, serial)).items()}
    if as_json:
        click.echo(_json({s: rows[-last:] for s, rows in groups.items()}))
        return
    if not groups and serial is not None and load(state_dir):
        log.warning("no reports of serial number %s under %s (there are reports of %s)", serial, state_dir,
                    ", ".join(sorted({str(s) for s in by_serial(load(state_dir))})))
        return
    if not groups:
        log.warning("no reports kept under %s (vnhost calibrate and vnhost check keep them)", state_dir)
        return
    for s, rows in groups.items():
        flagged = [r for r in rows if r["flags"]]
        click.echo("sensor {}: {} reports, {} flagged".format(s, len(rows), len(flagged)))
        click.echo("  {:<20} {:<9} {:<17} {:>10} {:>8} {:>9}  {}".format(
            "time (UTC)", "kind", "status", "hard iron", "norm", "heading", "drift"))
        for r in rows[-last:]:
            click.echo("  {:<20} {:<9} {:<17} {:>10} {:>8} {:>9}  {}".format(
                (r["time"] or "?")[:19].replace("T", " "), r["kind"], r["status"] or "?",
                "-" if r["hard_iron_mG"] is None else "%.1f mG" % r["hard_iron_mG"],
                "-" if r["norm_half_range_pct"] is None else "%.2f %%" % r["norm_half_range_pct"],
                "-" if r["heading_error_bound_deg"] is None else "%.2f deg" % r["heading_error_bound_deg"],
                "; ".join(r["flags"])))
        if rows[-1]["flags"]:
            click.echo("  latest: {}".format("; ".join(rows[-1]["flags"])))


@exits(65, 66, 78, e65="the host fit of a recording is refused", e66="the file keeps too few samples to draw",
       e78="bad configuration (matplotlib missing: pip install 'vnhost[plot]')")
@cli.command()
@click.argument("path", metavar="FILE_OR_REPORT", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False, writable=True), required=True,
              help="The PNG to write.")
def plot(path, output):
    """Draw AN012's figures 1-4 for a recording or a kept report (needs vnhost[plot]).

    The raw samples in 3-D with the fitted ellipsoid, the compensated samples on their sphere (the
    same axes, the origin marked), the norm before and after with AN012's 1 % band, the coverage.
    """
    from .plot import draw
    draw(path, output)
    click.echo("wrote {}".format(output))


@exits(65, *PORT_CODES, e65="the solution is not in Gauss or not a plausible hard/soft iron")
@cli.command()
@port_options
@click.argument("path", metavar="SOLUTION", type=click.Path(exists=True, dir_okay=False))
@click.option("--persist", is_flag=True, help="Also write the settings to flash (WNV).")
@click.option("--backup-dir", type=click.Path(file_okay=False), default=None,
              help="Where the backup goes (default: STATE_DIR/backups).")
@state_dir_option
def apply(port, baud, path, persist, backup_dir, state_dir):
    """Write a solution (a fit -o file or a calibration report) to register 23; HSIOutput register 23 only."""
    from .procedure.runner import apply_solution, default_backup_dir
    from .solver.formats import load_solution
    C, B, units = load_solution(path)
    if units not in ("G", "Gauss"):
        raise RejectedError("{} is in {}, not Gauss: register 23 takes Gauss (fit a recording made by "
                            "vnhost record)".format(path, units))
    from .procedure.machine import implausible
    problem = implausible(C, B)
    if problem:
        raise RejectedError("{}: the solution is not a plausible hard/soft iron: {}".format(path, problem))
    with _open(port, baud, state_dir) as device:
        backup, notes = apply_solution(device, C, B, backup_dir or default_backup_dir(state_dir), persist, port,
                                       journal=_journal(state_dir))
    click.echo("applied {} to register 23{}; backup: {}".format(path, " and wrote flash" if persist else "", backup))
    for note in notes:
        click.echo("note: " + note)


@exits(*PORT_CODES, e78="not a vnhost backup, or a backup of another serial number")
@cli.command()
@port_options
@click.argument("path", metavar="BACKUP", type=click.Path(exists=True, dir_okay=False))
@click.option("--force", is_flag=True, help="Restore even if the backup is of another serial number.")
@state_dir_option
def restore(port, baud, path, force, state_dir):
    """Write the registers of a backup file back (idempotent; verified by read-back)."""
    from .procedure.runner import restore_backup
    with _open(port, baud, state_dir) as device:
        for line in restore_backup(device, path, force, journal=_journal(state_dir), port=port):
            click.echo(line)


def _sim_default(value):
    """An option's default as it is typed (``0,0,0``, ``off``, ``none``), not as Python prints it."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, (tuple, list)):
        return ",".join("{:g}".format(v) for v in value)
    if isinstance(value, float):
        return "{:g}".format(value)
    return "none" if value is None else str(value)


@cli.command()
@click.option("--port", "-p", envvar="VNHOST_PORT", metavar="PORT", default=None,
              help="Only this device (env VNHOST_PORT); default: the port each unfinished journal names.")
@click.option("--baud", type=int, envvar="VNHOST_BAUD", callback=_check_baud,
              help="Baud rate to try first (env VNHOST_BAUD); others are tried after it.")
@state_dir_option
def recover(port, baud, state_dir):
    """Complete what a killed vnhost left unfinished (its journal): put the device back as it was.

    Every command that opens a device does this first; the systemd units run it on its own before
    their work. Exit 0 also when there was nothing to do."""
    from .procedure.journal import Journal, in_process, recover as complete
    ports = [port] if port else []
    if not port:
        for entry in Journal(state_dir).unfinished():
            if in_process(entry.data.get("port")):
                entry.clear()        # its simulator ended with the process that wrote it
            elif entry.data.get("port") and entry.data["port"] not in ports:
                ports.append(entry.data["port"])
    from .device import Device
    done = 0
    for p in ports:
        with Device.open(p, baud=baud) as device:
            for line in complete(device, state_dir, p):
                click.echo(line)
                done += 1
    if not done:
        click.echo("nothing to recover: no unfinished journal{}".format(" for " + port if port else ""))


def _sim_options(func):
    from .sim.options import OPTIONS
    for option in reversed(OPTIONS):
        choices = getattr(option.parse, "choices", None)
        text = option.help
        if option.name == "speed":  # a pty runs in real time: virtual time works in-process only
            text = "simulated seconds per wall second, a positive number (max, virtual time, works " \
                   "in-process only: vnsim://?speed=max)"
        func = click.option("--" + option.name.replace("_", "-"), option.name, default=None,
                            metavar="|".join(choices) if choices else "VALUE",
                            help="{} (default: {}).".format(text, _sim_default(option.default)))(func)
    return func


SIM_HELP = "Serve a simulated VN-100 on a new pseudo-terminal; print its path first, alone on a line."


def _make_sim():
    @exits(78, e0="stopped by SIGINT or SIGTERM, or the simulated device unplugged (close_at)",
           e78="an unknown or bad option (speed max: in-process only)",
           e130="interrupted before serving", e143="interrupted before serving")
    @click.command("sim", help=SIM_HELP + """

    Times in options are simulated seconds from the start. The simulator serves until SIGINT or
    SIGTERM (exit 0), or until the simulated device is unplugged (close_at).""")
    @_sim_options
    @click.option("--truth-out", type=click.Path(dir_okay=False, writable=True), default=None,
                  help="When stopping, write the true parameters and remaining error here (JSON).")
    def command(truth_out, **options):
        _serve_sim(truth_out, options)
    return command


cli.lazy["sim"] = (_make_sim, SIM_HELP)


def _serve_sim(truth_out, options):
    from .sim.clock import make_clock
    from .sim.device import SimulatedVN100
    from .sim.options import from_mapping
    from .sim.pty import PtyServer
    chosen = from_mapping({k: v for k, v in options.items() if v is not None})
    if chosen["speed"] == "max":
        raise ConfigError("speed=max (virtual time) works in-process only (vnsim://?speed=max); "
                          "a pseudo-terminal runs in real time, at any positive speed")
    clock = make_clock(chosen["speed"])
    engine = SimulatedVN100(chosen)
    server = PtyServer(engine, clock)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        click.echo(server.path)
        sys.stdout.flush()
        log.info("simulated VN-100 (%s) on %s", chosen["profile"], server.path)
        server.serve(lambda: bool(stop))
    finally:
        server.close()
        if truth_out:
            with open(truth_out, "w") as f:
                f.write(_json(engine.truth_report()))
                f.write("\n")


def _ensure_logging():
    if not log.handlers:  # failed before the group's callback ran
        from .logs import setup
        setup()


def main(argv=None):
    """Entry point of the console script: runs the CLI and maps failures to exit codes."""
    signal.signal(signal.SIGTERM, _raise_interrupted)
    try:
        result = cli.main(args=argv, prog_name="vnhost", standalone_mode=False)
    except click.exceptions.Exit as exc:  # click 7 raises it from --version/--help
        return exc.exit_code
    except click.exceptions.Abort:
        _ensure_logging()
        log.error("%s", interrupted_text(signal.SIGINT))
        return EXIT_SIGNAL[signal.SIGINT]
    except click.ClickException as exc:
        exc.show()
        return EXIT_USAGE if isinstance(exc, click.UsageError) else exc.exit_code
    except KeyboardInterrupt:
        _ensure_logging()
        log.error("%s", interrupted_text(signal.SIGINT))
        return EXIT_SIGNAL[signal.SIGINT]
    except VnhostError as exc:
        _ensure_logging()
        log.error("%s", exc)
        return exit_code(exc)
    except BrokenPipeError:
        return EXIT_OK
    return result if isinstance(result, int) else EXIT_OK
