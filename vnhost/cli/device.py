"""The commands that talk to the device directly: ``info``, ``register read|write``, ``stream``.

Each opens the device, asks or writes what the command says, prints the answer and closes; a
register write is the same journaled transaction as every state-changing command
(``procedure.writeback``): undone on failure, and by the next command if killed.
"""

import click

from ..errors import ConfigError, NoResponseError, NotEnoughDataError, ParseError
from ..registers import (AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal, MagCalControl,
                         MagCompensation, SerialBaudRate, register_class)
from ..procedure.journal import Journal
from .common import log, open_device, to_json
from .options import Number, PORT_CODES, exits, json_option, number_option, port_options, state_dir_option
from ..width import echo
from .text import describe_async, describe_device, describe_register, value_count_text


def _solution(value):
    return None if value is None else {"C": [list(row) for row in value.C], "B": list(value.B)}


def device_summary(device):
    """The JSON of ``vnhost info``: what can be read. A register the device lacks (error 4 or 8)
    reads as null, and identification has said so on stderr; nothing is refused for it."""
    info = device.info or device.identify()
    baud = device.read_optional(SerialBaudRate)
    ador = device.read_optional(AsyncDataOutputType)
    rate = device.read_optional(AsyncDataOutputFrequency)
    control = device.read_optional(MagCalControl)
    return {
        "model": info.model,
        "hardware_revision": info.hardware_revision,
        "serial_number": info.serial_number,
        "firmware": info.firmware,
        "baud": None if baud is None else baud.baud,
        "async_type": None if ador is None else ador.ador,
        "async_rate": None if rate is None else rate.rate,
        "mag_compensation": _solution(device.read_optional(MagCompensation)),
        "mag_cal_control": None if control is None else {
            "hsi_mode": control.hsi_mode, "hsi_output": control.hsi_output,
            "converge_rate": control.converge_rate},
        "calculated_mag_cal": _solution(device.read_optional(CalculatedMagCal)),
    }


@exits(*PORT_CODES)
@click.command()
@port_options
@json_option("One JSON object on stdout.")
@state_dir_option
def info(port, baud, as_json, state_dir):
    """Identify the device and show its magnetometer calibration registers (23, 44, 47).

    Shows what it can read and says what is missing: a register the device lacks reads as None
    (null in JSON), and a warning on stderr names a missing identity register. calibrate, by
    contrast, refuses to start without register 3 (Serial Number)."""
    with open_device(port, baud, state_dir) as device:
        summary = device_summary(device)
    click.echo(to_json(summary)) if as_json else echo(describe_device(summary, device.generation))


@click.group()
def register():
    """Read or write one register."""


@exits(*PORT_CODES)
@register.command("read")
@port_options
@click.argument("reg", metavar="ID")
@json_option("JSON on stdout.")
@state_dir_option
def register_read(port, baud, reg, as_json, state_dir):
    """Read register ID (a number such as 23, or a name such as MagCompensation)."""
    cls = _register_class(reg)
    with open_device(port, baud, state_dir) as device:
        value = device.read_register(cls)
    _print_register(value, as_json)


@exits(*PORT_CODES, e76="protocol error, or a read-back that differs from what was written")
@register.command("write", context_settings={"ignore_unknown_options": True})
@port_options
@click.option("--no-verify", is_flag=True, help="Trust the device's echo; skip the read-back.")
@json_option("JSON on stdout.")
@state_dir_option(writes=True)
@click.argument("reg", metavar="ID")
@click.argument("values", nargs=-1, required=True)
def register_write(port, baud, no_verify, as_json, state_dir, reg, values):
    """Write VALUES (all fields, in the manual's order) to register ID, then read it back.

    Negative numbers are values, not options: register write 23 1 0 0 0 1 0 0 0 1 -0.01 0 0
    """
    cls = _register_class(reg)
    if not cls.writable:
        raise click.BadParameter("register {} ({}) is read-only".format(cls.id, cls.title),
                                 param_hint="ID")
    least, most = cls.field_count()
    if not least <= len(values) <= most:
        raise click.BadParameter(value_count_text(cls, len(values)), param_hint="VALUES")
    try:
        value = cls.decode(list(values))
    except ParseError as exc:
        raise click.BadParameter(str(exc), param_hint="VALUES") from None
    from ..procedure.runner import run_transaction
    from ..procedure.writeback import Writeback
    with open_device(port, baud, state_dir) as device:
        machine = run_transaction(device, Writeback(
            device.info, [cls], lambda current: ([value], None), "register write", verify=not no_verify,
            intent=["register {}".format(cls.id)], port=port), Journal(state_dir), port)
        result = machine.values[0] if machine.values else machine.saved[cls]
    _print_register(result, as_json)


def _register_class(reg):
    """The register ID names: an unknown one is a usage error (2), as any bad argument is."""
    try:
        return register_class(reg)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="ID") from None


def _print_register(value, as_json):
    cls = type(value)
    if as_json:
        click.echo(to_json({"id": cls.id, "name": cls.title, "values": value.to_dict()}))
    else:
        echo(describe_register(cls, value.to_dict()))


@exits(66, *PORT_CODES, e66="the asynchronous output is off")
@click.command()
@port_options
@number_option("--seconds", type=Number(0.0), default=None,
               help="Stop after this many seconds (default: until interrupted).")
@json_option("One JSON object per line.")
@state_dir_option
def stream(port, baud, seconds, as_json, state_dir):
    """Print the device's asynchronous output, parsed."""
    with open_device(port, baud, state_dir) as device:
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
            t = None if message.time is None else round(message.time - start, 4)
            if as_json:
                click.echo(to_json({"t": t, "type": message.header, **{
                    k: list(v) if isinstance(v, tuple) else v for k, v in message.values.items()}}, indent=None))
            else:
                echo(describe_async(message, t))
        if device.async_dropped:
            log.warning("%d asynchronous lines were dropped (reader too slow)", device.async_dropped)
