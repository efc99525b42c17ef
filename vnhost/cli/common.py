"""What the command families share: opening the device, the journal, the state directory, JSON out.

Every command that opens a device goes through ``open_device``, which first completes what a killed
vnhost left unfinished on it (``procedure.recovery``), so no command starts on a device half-changed.
Light on purpose (no numpy): every command's ``--help`` imports it.
"""

import json
import logging

import click

from ..device import Device
from ..errors import FileWriteError, VnhostError
from ..files import atomic_write
from ..history import save
from ..procedure.recovery import recover
from .options import from_env

log = logging.getLogger("vnhost")


def to_json(value, indent=2):
    return json.dumps(value, indent=indent)


def write_file(path, text):
    """Write an output file (a report, a fit) whole and synced; a failure is vnhost's error (exit 74)."""
    try:
        atomic_write(path, text)
    except OSError as exc:
        raise FileWriteError("cannot write {}: {}".format(path, exc.strerror or exc)) from None


def keep(state_dir, kind, report, samples):
    """Keep a report in the history; a failure to keep it is a warning, not the command's result."""
    try:
        path = save(state_dir, kind, report, samples)
    except VnhostError as exc:
        log.warning("%s", exc)
        return None
    log.info("report kept in %s", path)
    return path


def open_device(port, baud, state_dir=None):
    """Open and identify the device (a failure to open a port set in the environment names the
    variable), then complete what a killed vnhost left unfinished on it, saying so on stderr, before
    the command does anything else."""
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

