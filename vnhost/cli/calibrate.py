"""The commands that change the calibration the device holds: ``calibrate``, ``apply``, ``restore``, ``recover``.

Each backs up (or has a backup) before it writes and leaves the device as found unless it succeeded;
the work is the procedure's (``procedure.runner``, imported when the command runs, since it needs
numpy): these turn options into its arguments and its results into text and exit codes.
"""

import sys

import click

from ..device import Device
from ..errors import RejectedError
from ..files import state_dir as resolve_state_dir
from ..procedure.backup import default_backup_dir
from ..procedure.journal import Journal, in_process
from ..procedure.recovery import recover as complete, restore_backup
from .common import keep, open_device, to_json
from .common import write_file
from .options import (BAUD_HELP, MAX_SECONDS, PORT_CODES, Number, OutputFile, OutputFolder, check_baud, exits,
                      json_option, metrics_dir_option, metrics_run, number_option, port_options, state_dir_option)
from .reference import reference_options
from ..width import echo
from .text import applied_text, describe_report

@exits(65, 66, *PORT_CODES, e0="calibrated (or a dry run finished)",
       e65="rejected (verification failed, planar motion, a gyro that disagrees...); device restored",
       e66="not enough motion, or a heading too uncertain to write; the device is restored",
       e74="I/O error, or the device lost mid-run (vnhost restore BACKUP)",
       e76="protocol error, or a device without register 3 (Serial Number); nothing is written",
       e130="interrupted by SIGINT (Ctrl-C); the device is restored",
       e143="interrupted by SIGTERM; the device is restored")
@click.command()
@port_options
@click.option("--yes", "-y", is_flag=True, help="Never prompt: persist without asking (cron, systemd).")
@json_option("The report as JSON on stdout.")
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
@click.option("--persist/--no-persist", default=True, show_default=True,
              help="Write the verified calibration to flash (WNV), or only apply and verify it (it lasts until the "
                   "next reset).")
@click.option("--dry-run", is_flag=True, help="Measure, fit on the host and predict; write nothing.")
@click.option("--allow-offsets-only", is_flag=True,
              help="On planar motion, calibrate the hard iron in the plane instead of refusing.")
@click.option("--replug-grace", type=Number(0.0), default=30.0, show_default=True,
              help="Seconds to keep reopening a port that vanished (a re-plugged cable) before giving up.")
@click.option("--backup-dir", type=OutputFolder(), default=None,
              help="Where backups go (default: STATE_DIR/backups).")
@state_dir_option(writes=True)
@click.option("--report", "report_path", type=OutputFile(), default=None,
              help="Also write the JSON report here.")
@metrics_dir_option
@reference_options
def calibrate(port, baud, yes, as_json, source, timeout, max_norm_variation, max_dip_spread, converge_rate,
              max_predicted, persist, dry_run, allow_offsets_only, replug_grace, backup_dir, state_dir,
              report_path, metrics_dir, reference):
    """Calibrate hard and soft iron with the on-board procedure of AN012, made safe.

    Backs up, resets the on-board estimator, collects while the device is turned, validates,
    applies to register 23, verifies on fresh data, and writes to flash; any failure restores the
    registers. At a terminal it prompts and shows coverage; with --yes or no terminal it never asks.
    """
    from ..procedure.contract import Options
    from ..procedure.runner import Runner
    from ..ui import LogUI, TerminalUI
    interactive = not yes and sys.stdin.isatty() and sys.stderr.isatty()
    options = Options(source=source, timeout=timeout, max_norm_variation=max_norm_variation,
                      max_dip_spread=max_dip_spread, converge_rate=converge_rate, persist=persist,
                      dry_run=dry_run, allow_offsets_only=allow_offsets_only, interactive=interactive,
                      confirm=interactive, max_predicted=max_predicted, reference=reference)
    ui = TerminalUI(max_norm_variation=max_norm_variation) if interactive else LogUI()
    state_dir = resolve_state_dir(state_dir)
    backup_dir = backup_dir or default_backup_dir(state_dir)
    metrics = metrics_run(None if dry_run else metrics_dir, "calibrate", port)   # a dry run writes nothing
    with open_device(port, baud, state_dir) as device:
        metrics.identified(device.info)
        runner = Runner(device, options, backup_dir, ui, port=port, journal=Journal(state_dir),
                        replug_grace=replug_grace)
        report = runner.run()
    ui.progress.done()
    metrics.measured(report)
    if not dry_run:   # a dry run writes nothing, the history included
        keep(state_dir, "calibrate", report, runner.machine.collected)
    text = to_json(report)
    if report_path:
        write_file(report_path, text + "\n")
    click.echo(text) if as_json else echo(describe_report(report, attended=interactive))
    failure = runner.machine.failure
    if report["status"] != "passed" and failure is not None:
        raise failure.error(failure.message)


@exits(65, *PORT_CODES, e65="not a solution (it says what the file is), not in Gauss, or not a plausible "
                             "hard/soft iron")
@click.command()
@port_options
@click.argument("path", metavar="SOLUTION", type=click.Path(exists=True, dir_okay=False))
@click.option("--persist/--no-persist", default=False, show_default=True,
              help="Also write the settings to flash (WNV), or keep them in RAM only, until the next reset.")
@click.option("--backup-dir", type=OutputFolder(), default=None,
              help="Where the backup goes (default: STATE_DIR/backups).")
@state_dir_option(writes=True)
def apply(port, baud, path, persist, backup_dir, state_dir):
    """Write a solution (a fit -o file or a calibration report) to register 23; HSIOutput register 23 only."""
    from ..procedure.runner import apply_solution
    from ..procedure.validation import implausible
    from ..solver.formats import load_solution
    C, B, units = load_solution(path)
    if units not in ("G", "Gauss"):
        raise RejectedError("{} is in {}, not Gauss: register 23 takes Gauss (fit a recording made by "
                            "vnhost record)".format(path, units))
    problem = implausible(C, B)
    if problem:
        raise RejectedError("{}: the solution is not a plausible hard/soft iron: {}".format(path, problem))
    with open_device(port, baud, state_dir) as device:
        backup, notes = apply_solution(device, C, B, backup_dir or default_backup_dir(state_dir), persist, port,
                                       journal=Journal(state_dir))
    echo(applied_text(path, persist, backup))
    for note in notes:
        echo("note: " + note)


@exits(65, *PORT_CODES, e65="not a vnhost backup (it says what the file is)",
       e78="a backup of another serial number (--force restores it anyway)")
@click.command()
@port_options
@click.argument("path", metavar="BACKUP", type=click.Path(exists=True, dir_okay=False))
@click.option("--force", is_flag=True, help="Restore even if the backup is of another serial number.")
@click.option("--flash/--no-flash", default=None,
              help="Also write flash (WNV), or never; default: when vnhost wrote flash since the backup was taken.")
@state_dir_option(writes=True)
def restore(port, baud, path, force, flash, state_dir):
    """Write the registers of a backup file back (idempotent; verified by read-back).

    Flash too (WNV) when vnhost wrote it since the backup was taken, so that a reset brings back
    the backup's values as well."""
    with open_device(port, baud, state_dir) as device:
        for line in restore_backup(device, path, force, journal=Journal(state_dir), port=port, flash=flash):
            echo(line)


@exits(*PORT_CODES, e0="the device is as it was (or there was nothing to recover)",
       e78="bad configuration (an unknown URL option, a journal that cannot be written)")
@click.command()
@click.option("--port", "-p", envvar="VNHOST_PORT", metavar="PORT", default=None,
              help="Only this device (env VNHOST_PORT); default: the port each unfinished journal names.")
@click.option("--baud", type=Number(integer=True), envvar="VNHOST_BAUD", callback=check_baud, help=BAUD_HELP)
@state_dir_option
def recover(port, baud, state_dir):
    """Complete what a killed vnhost left unfinished (its journal): put the device back as it was.

    Every command that opens a device does this first; the systemd units run it on its own before
    their work. Exit 0 also when there was nothing to do."""
    ports = [port] if port else []
    if not port:
        for entry in Journal(state_dir).unfinished():
            if in_process(entry.data.get("port")):
                entry.clear()        # its simulator ended with the process that wrote it
            elif entry.data.get("port") and entry.data["port"] not in ports:
                ports.append(entry.data["port"])
    done = 0
    for p in ports:
        with Device.open(p, baud=baud) as device:
            for line in complete(device, state_dir, p):
                echo(line)
                done += 1
    if not done:
        echo("nothing to recover: no unfinished journal{}".format(" for " + port if port else ""))
