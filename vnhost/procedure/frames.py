"""The magnetometer's frames: the raw field, and the field after register 23.

The device outputs ``C23 (m - B23)`` of the raw field m, and register 47 (the on-board solution)
then applies to that. A solution the host fits on the output is for the field after register 23;
what is written to register 23 must be for the raw field: ``to_raw`` composes the two, and ``fold``
turns register 47 applied after register 23 into one register 23 value (C23' = C47 C23, B23' = B23
+ C23^-1 B47). ``register23`` builds the register value from (C, B). One home for the three, so
that the machine, the rollback (``backup``) and ``vnhost apply`` (``apply``) agree.
"""

import math

import numpy as np

from ..geometry import compose
from ..registers import MagCompensation
from ..solver.data import Samples


def register23(C, B):
    """The register 23 value for a raw-frame solution (C, B), Gauss."""
    C = np.asarray(C, float)
    return MagCompensation(tuple(tuple(float(v) for v in row) for row in C), tuple(float(v) for v in B))


def to_raw(reg23, C, B):
    """(C, B) for the field after ``reg23`` as one for the raw field (composed)."""
    return compose(np.array(reg23.C), np.array(reg23.B), np.asarray(C), np.asarray(B))


def fold(reg23, reg47):
    """Register 47 applied after register 23, as one register 23 value."""
    return register23(*to_raw(reg23, np.array(reg47.C), np.array(reg47.B)))


def raw_field(mag, C, B):
    """Samples ``mag`` of the output ``C (m - B)`` taken back to the raw field m."""
    return np.asarray(mag, float) @ np.linalg.inv(np.asarray(C, float)).T + np.asarray(B, float)


def raw_samples(data, reg23):
    """``Samples`` of the field after ``reg23`` as samples of the raw field."""
    return Samples(raw_field(data.mag, reg23.C, reg23.B), data.t, data.accel, data.gyro, units="G")


def raw_samples_onboard(data, received, reg23, readings):
    """``Samples`` of an output that carried register 47 as it evolved (a dry run with HSIOutput use
    on-board) as samples of the raw field: each sample, received at ``received[k]``, is undone with
    the reading of register 47 current then. ``readings``: (time, register 47's flat values), in
    time order, the first one at -inf."""
    times = np.array([t for t, _ in readings])
    raw = np.empty_like(data.mag)
    received = np.asarray(received, float)
    for k, (t, flat) in enumerate(readings):
        end = times[k + 1] if k + 1 < len(readings) else math.inf
        pick = (received >= t) & (received < end)
        if np.any(pick):
            C, B = to_raw(reg23, np.array(flat[:9]).reshape(3, 3), np.array(flat[9:]))
            raw[pick] = raw_field(data.mag[pick], C, B)
    return Samples(raw, data.t, data.accel, data.gyro, units="G")
