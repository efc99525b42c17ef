"""The simulator's truth over a vehicle's envelope: the true heading error at the attitudes it takes.

A calibration from a vehicle's motion claims to hold over an envelope (every heading, roll and pitch
within the ranges seen); the whole sphere's worst case says nothing of it. ``envelope_errors``
measures a compensation, noise-free, over an envelope's attitudes (a finer grid than the one the
prediction uses); ``report`` adds that, for the motion's own envelope, to the truth report.
"""

import numpy as np

from ..geometry import headings
from ..solver.envelope import Envelope
from .vehicles import Vehicle


def heading_errors(raw, tilts, yaws, C, B):
    """(compensated field, heading errors in degrees) of m_out = C (m_raw - B) for noise-free ``raw``
    readings at attitudes with the true ``tilts`` and ``yaws``, by ``geometry.headings`` (an
    envelope's grid gives tilts and yaws; the whole sphere's truth is ``truth.azimuth_errors``)."""
    out = (np.asarray(raw, float) - np.asarray(B, float)) @ np.asarray(C, float).T
    return out, np.degrees(np.angle(np.exp(1j * (headings(out, tilts) - yaws))))


def envelope_errors(world, C, B, envelope):
    """Worst and RMS heading error (degrees) of m_out = C (m_raw - B) over ``envelope``'s attitudes
    (a ``solver.envelope.Envelope``), tilt-compensated with the true roll and pitch. ``world``: what has
    ``soft_iron``, ``hard_iron`` and ``field_ned`` (the simulator's World, or another model's shaped so)."""
    rotations, tilts, yaws = envelope.grid(fine=True)
    raw = np.einsum("nji,j->ni", rotations, world.field_ned) @ world.soft_iron.T + world.hard_iron
    degrees = np.abs(heading_errors(raw, tilts, yaws, C, B)[1])
    return {"heading_error_worst_deg": float(degrees.max()), "heading_error_rms_deg": float(np.sqrt(np.mean(degrees ** 2))),
            "envelope": envelope.to_json()}


def motion_envelope(motion):
    """The Envelope a vehicle's motion takes (its tones' amplitudes and the roll of its turns), or
    None for other motions."""
    if not isinstance(motion, Vehicle):
        return None
    roll, pitch, roll_centre, pitch_centre = (float(np.degrees(a)) for a in motion.tilt_range())
    return Envelope(max(roll, 1.0), max(pitch, 1.0), roll_centre, pitch_centre)


def report(world, motion, C, B):
    """{"over_envelope": ...} for the truth report: the errors over a vehicle's envelope (empty otherwise)."""
    envelope = None if motion is None else motion_envelope(motion)
    return {} if envelope is None else {"over_envelope": envelope_errors(world, C, B, envelope)}
