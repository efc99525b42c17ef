"""Register 44's numbers by firmware generation: ``HsiMode`` and ``HsiOutput`` name them by meaning.

Register 44 (Magnetometer Calibration Control) holds wire numbers whose meaning depends on the
firmware generation read from register 4 (AN012's 1.x, the manual's 2.x, the SDK's 3.x). This module
holds the two tables and the lookups both ways; ``MagCalControl`` uses them.
"""

import enum

from ..errors import ConfigError, ParseError


class HsiMode(enum.Enum):
    """What the on-board hard/soft-iron estimator does."""

    OFF = "off"
    RUN = "run"
    RESET = "reset"


class HsiOutput(enum.Enum):
    """Which compensation the magnetic output carries."""

    OFF = "no compensation"
    REGISTER_23 = "register 23 only"
    ONBOARD = "register 23 then on-board (register 47)"


HSI_MODE_WIRE = {
    1: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
    2: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
    3: {HsiMode.OFF: 0, HsiMode.RUN: 1, HsiMode.RESET: 2},
}

# AN012 (1.x) names 0 CAL_OFF and 1 CAL_MANUAL; the manual (2.x) and SDK (3.x) name 1 and 3. The
# numbers read as bit flags (bit 0 register 23, bit 1 on-board), so 3 is taken as on-board on 1.x too.
HSI_OUTPUT_WIRE = {
    1: {HsiOutput.OFF: 0, HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
    2: {HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
    3: {HsiOutput.REGISTER_23: 1, HsiOutput.ONBOARD: 3},
}


def firmware_generation(version):
    """1, 2 or 3 from a firmware version string such as ``2.1.0.0``; ParseError when unreadable."""
    try:
        major = int(str(version).strip().split(".")[0])
    except ValueError:
        raise ParseError("unreadable firmware version {!r}".format(version)) from None
    if major < 1:
        raise ParseError("unknown firmware version {!r}".format(version))
    return min(major, 3)


def _meaning(table, generation, wire):
    for meaning, number in table[generation].items():
        if number == wire:
            return meaning
    return None


def _wire(table, generation, meaning):
    try:
        return table[generation][meaning]
    except KeyError:
        raise ConfigError("firmware {}.x has no setting for {}".format(generation, meaning.value)) from None
