"""Which output the calibration listens to, and the writes that give it one and put it back.

The asynchronous ASCII output (registers 6 and 7) carries the magnetometer in some of its types
(``protocol.ASYNC_LAYOUT`` says which: ``MAG_ACCEL_TYPES`` and ``COMPENSATED_MAG_TYPES``, which the
machine, ``record`` and ``check`` all take from there; VNIMU's is uncompensated, before registers 23
and 47, so a calibration, which reads the output as compensated, switches it to VNYMR); a binary output (registers 75-77) that
another program set up may carry it instead, and is then listened to as it is. Also the writes a
run makes to its output and undoes before the end. Pure: values in, values out.
"""

from ..binary import carries
from ..protocol import COMPENSATED_MAG_TYPES, MAG_ACCEL_TYPES
from ..registers import BINARY_OUTPUTS, AsyncDataOutputFrequency, AsyncDataOutputType
from .contract import Write

#: What a calibration listens to as it is: the magnetometer with the accelerometer, compensated as the
#: output is (VNIMU's magnetometer is uncompensated, before registers 23 and 47: the run switches it).
LISTENED_TYPES = MAG_ACCEL_TYPES & COMPENSATED_MAG_TYPES

#: The type and rate (Hz) the run sets when the output carries no magnetometer and accelerometer.
STREAM_TYPE = 14   # VNYMR
STREAM_RATE = 40
#: The rate assumed for an output whose rate is not known.
FALLBACK_RATE = 40


def binary_source(saved):
    """The binary output (registers 75-77) that streams the magnetometer and the accelerometer,
    when the ASCII output does not (a device another program set up), else None."""
    if saved[AsyncDataOutputType].ador in LISTENED_TYPES and saved[AsyncDataOutputFrequency].rate:
        return None
    for cls in BINARY_OUTPUTS:
        if cls in saved and carries(saved[cls], "mag", "accel"):
            return saved[cls]
    return None


def stream_writes(saved, binary_paused=False):
    """("ascii" or "binary", the writes): the writes that give the asynchronous output a magnetometer
    and an accelerometer, if needed: none where a binary output streams them (it is read as it is);
    ASCII VNYMR otherwise, with the binary outputs paused first once the link has refused to carry
    both (``binary_paused``: error 12)."""
    if binary_source(saved) is not None:
        return "binary", []
    ador, rate = saved[AsyncDataOutputType], saved[AsyncDataOutputFrequency]
    actions = []
    if binary_paused:
        actions += [Write(saved[cls].off(), True) for cls in BINARY_OUTPUTS if cls in saved and saved[cls].rate()]
    actions += [Write(value, True) for value in ascii_writes(ador, rate, LISTENED_TYPES)]
    return "ascii", actions


def ascii_writes(ador, rate, types):
    """The register values that make the ASCII output (``ador``, ``rate`` as found) one of ``types``
    at a rate: VNYMR at STREAM_RATE where it is another type or off."""
    out = []
    if ador.ador not in types:
        out.append(AsyncDataOutputType(STREAM_TYPE, ador.port))
    if rate.rate == 0:
        out.append(AsyncDataOutputFrequency(STREAM_RATE, rate.port))
    return out


def stream_restores(saved, changed):
    """Writes that put back the ASCII and binary output settings in ``changed`` (register classes)
    as ``saved`` holds them (the ASCII ones first, so that the link never carries both)."""
    order = (AsyncDataOutputType, AsyncDataOutputFrequency) + BINARY_OUTPUTS
    return [Write(saved[cls], True) for cls in order if cls in changed and cls in saved]


def stream_rate(saved, stream):
    """Samples per second of the output listened to."""
    if stream == "binary":
        return binary_source(saved).rate()
    rate = saved.get(AsyncDataOutputFrequency)
    return rate.rate if rate is not None and rate.rate else FALLBACK_RATE


def binary_pausable(saved):
    """Whether a binary output streams beside the ASCII one (what error 12 asks to pause)."""
    return any(saved.get(cls) is not None and saved[cls].rate() for cls in BINARY_OUTPUTS)
