"""The command-line options that give the local field (``vnhost.reference``): one decorator.

``--field-strength G`` with ``--dip DEG`` (what a World Magnetic Model calculator shows), or
``--location LAT,LON[,ALT]`` (computed offline with WMM2025, the extra ``vnhost[wmm]``); each also
from the environment (``VNHOST_FIELD_STRENGTH``, ``VNHOST_DIP``, ``VNHOST_LOCATION``), so that a
systemd unit's environment file carries them. The decorated command receives one keyword,
``reference`` (a ``Reference`` or None). A value that cannot be Earth's field is a usage error (2);
``--location`` without the extra is a configuration error (78). Imports nothing heavy.
"""

import functools

import click

from ..reference import STRENGTH_RANGE, BadReference, resolve

OPTIONS = (
    click.option("--field-strength", type=float, envvar="VNHOST_FIELD_STRENGTH", default=None, metavar="G",
                 help="The local field's strength in Gauss ({}; a WMM calculator's total intensity, nT / "
                      "100000), with --dip. A vehicle's calibration needs the local field.".format(STRENGTH_RANGE)),
    click.option("--dip", type=float, envvar="VNHOST_DIP", default=None, metavar="DEG",
                 help="The local field's dip (inclination) in degrees, -90 to 90, with --field-strength."),
    click.option("--location", envvar="VNHOST_LOCATION", default=None, metavar="LAT,LON[,ALT]",
                 help="Where the device is (degrees, altitude in metres): the local field from the World Magnetic "
                      "Model 2025, offline (pip install 'vnhost[wmm]')."),
)


def reference_options(command):
    """Add the reference options to a click command; it receives ``reference`` instead."""
    @functools.wraps(command)
    def wrapper(*args, field_strength=None, dip=None, location=None, **kwargs):
        try:
            kwargs["reference"] = resolve(field_strength, dip, location)
        except BadReference as exc:
            raise click.UsageError(str(exc)) from None
        return command(*args, **kwargs)
    for option in reversed(OPTIONS):
        wrapper = option(wrapper)
    return wrapper
