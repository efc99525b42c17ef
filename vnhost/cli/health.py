"""The health of a calibration over time: ``check`` measures it in place, ``history`` shows its trend.

A check changes nothing on the device and keeps its report under the state directory, where
``history`` finds it beside the calibrations' reports. The check itself needs numpy, so it is
imported when the command runs; ``history`` needs none.
"""


import click

from ..errors import NotEnoughDataError, RejectedError
from ..history import by_serial, load, trend
from ..files import state_dir as resolve_state_dir
from .common import keep, log, open_device, to_json
from .options import (MAX_SECONDS, PORT_CODES, Number, exits, json_option, metrics_dir_option, metrics_run,
                      number_option, port_options, state_dir_option)
from .reference import reference_options
from ..width import echo
from .text import describe_check, describe_trend


@exits(65, 66, *PORT_CODES, e0="healthy", e65="degraded: recalibrate",
       e66="not enough motion to judge (a parked vehicle)")
@click.command("check")
@port_options
@number_option("--seconds", type=Number(5.0, MAX_SECONDS), default=60.0, show_default=True,
               help="How long to listen while the device moves.")
@number_option("--max-norm-variation", type=Number(0.0, low_open=True), default=1.0, show_default=True,
               help="Degraded past this half-range of the norm, percent (AN012: 1).")
@number_option("--max-dip-spread", type=Number(0.0, low_open=True), default=0.5, show_default=True,
               help="Degraded past this spread of the dip angle, degrees.")
@json_option("The report as JSON on stdout.")
@state_dir_option
@metrics_dir_option
@reference_options
def check(port, baud, seconds, max_norm_variation, max_dip_spread, as_json, state_dir, metrics_dir, reference):
    """Measure the calibration in place while the device moves; change nothing.

    Exit 0 healthy, 65 degraded (recalibrate), 66 not enough motion to judge (a parked vehicle
    is never reported healthy). The report is kept under the state directory for vnhost history.
    """
    from ..check import check as measure
    from ..solver.coverage import Sweep
    from ..ui import Progress
    progress = Progress()
    sweep, taken = Sweep(), [0]   # the angle only grows, and its last value is the verdict's
    metrics = metrics_run(metrics_dir, "check", port)
    state_dir = resolve_state_dir(state_dir)
    with open_device(port, baud, state_dir) as device:
        metrics.identified(device.info)
        def show(elapsed, mags):
            sweep.add(mags[taken[0]:])
            taken[0] = len(mags)
            progress.show(elapsed, "checking {:.0f}/{:.0f} s, {} samples, the field turned {:.0f} deg".format(
                elapsed, seconds, len(mags), sweep.degrees))
        try:
            report, samples = measure(device, seconds, max_norm_variation, max_dip_spread, show, with_samples=True,
                                      reference=reference)
        finally:
            progress.done()
    metrics.measured(report)
    keep(state_dir, "check", report, samples)
    click.echo(to_json(report)) if as_json else echo(describe_check(report))
    if report["status"] == "degraded":
        raise RejectedError(report["message"])
    if report["status"] == "not_enough_motion":
        raise NotEnoughDataError(report["message"])


@exits(78)
@click.command()
@state_dir_option
@click.option("--serial", default=None, help="Only this sensor (serial number).")
@number_option("--last", type=Number(1, integer=True), default=20, show_default=True,
               help="Show at most this many reports per sensor.")
@json_option("The rows as JSON on stdout.")
def history(state_dir, serial, last, as_json):
    """The trend of hard iron, norm spread and heading bound per sensor, with drift flagged.

    Failed and aborted calibrations are flagged too, with their reason.
    """
    state_dir = resolve_state_dir(state_dir)
    groups = {s: trend(records) for s, records in by_serial(load(state_dir, serial)).items()}
    if as_json:
        click.echo(to_json({s: rows[-last:] for s, rows in groups.items()}))
        return
    if not groups and serial is not None and load(state_dir):
        log.warning("no reports of serial number %s under %s (there are reports of %s)", serial, state_dir,
                    ", ".join(sorted({str(s) for s in by_serial(load(state_dir))})))
        return
    if not groups:
        log.warning("no reports kept under %s (vnhost calibrate and vnhost check keep them)", state_dir)
        return
    for s, rows in groups.items():
        echo(describe_trend(s, rows, last))
