"""What the simulator knows and the device cannot: the true parameters and the true remaining error.

For any compensation of the raw field, ``m_out = C (m_raw - B)``, the error is measured over a dense
set of attitudes the simulator chooses, noise-free: the heading computed from the compensated field
(tilt-compensated with the true roll and pitch) against the true heading, worst and RMS, and the
spread of the compensated norm. The attitudes and the heading are the simulator's own (``_attitudes``
and ``azimuth_errors`` below), not the functions vnhost's prediction uses (``geometry``), so that a
mistake shared by both cannot hide. ``effective`` (from the output pipeline, ``pipeline.py``) turns a
register 23/44/47 state into that one compensation; ``final`` judges the registers a device holds.
"""

import math

import numpy as np

from . import envelope_truth
from .pipeline import effective

_ATTITUDES = []


def _attitudes():
    """Body-to-NED rotations over every heading (every 15 deg), pitch within +-80 deg (every 10 deg;
    beyond, heading is undefined) and roll all round (every 20 deg), made on first use."""
    if not _ATTITUDES:
        out = []
        for yaw in np.radians(np.arange(0.0, 360.0, 15.0)):
            for pitch in np.radians(np.arange(-80.0, 80.1, 10.0)):
                for roll in np.radians(np.arange(-180.0, 180.0, 20.0)):
                    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                                              math.cos(roll), math.sin(roll))
                    yaw_m = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                    pitch_m = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
                    roll_m = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
                    out.append(yaw_m @ pitch_m @ roll_m)
        _ATTITUDES.append(np.array(out))
    return _ATTITUDES[0]


def azimuth_errors(out, rotations):
    """Heading errors (degrees) of compensated readings ``out`` (N x 3, body frame) at the true
    attitudes ``rotations``: levelled with the true roll and pitch, the field's horizontal part
    points north exactly when the heading is right, so the error is its azimuth in NED."""
    ned = np.einsum("nij,nj->ni", rotations, np.asarray(out, float))
    return np.degrees(np.arctan2(ned[:, 1], ned[:, 0]))


class Truth:
    """The true state of a ``World``: parameters, and errors of any compensation."""

    def __init__(self, world, motion=None):
        self.world = world
        self.motion = motion          # a vehicle's: its envelope is judged too (``envelope_truth``)

    @property
    def true_solution(self):
        """(C, B) that undo the hard and soft iron exactly: C = S_d^-1, B = H_l."""
        return np.linalg.inv(self.world.soft_iron), self.world.hard_iron.copy()

    def raw_field(self, t=None):
        """Noise-free raw readings at every attitude the truth is judged over, N x 3, at time t (the
        hard iron may drift)."""
        return self.world.iron(np.einsum("nji,j->ni", _attitudes(), self.world.field_ned), t)

    def errors(self, C, B, t=None):
        """Heading error (worst, RMS; degrees) and norm spread (percent) of m_out = C (m_raw - B), at
        time t (the simulator's seconds; the hard iron may drift)."""
        out = (self.raw_field(t) - np.asarray(B, float)) @ np.asarray(C, float).T
        err = azimuth_errors(out, _attitudes())
        norms = np.linalg.norm(out, axis=1)
        median = float(np.median(norms))
        lo, hi = np.percentile(norms, [0.5, 99.5])
        return {
            "heading_error_worst_deg": float(np.max(np.abs(err))),
            "heading_error_rms_deg": float(np.sqrt(np.mean(err ** 2))),
            "norm_std_pct": float(100.0 * np.std(norms) / median),
            "norm_half_range_pct": float(100.0 * (hi - lo) / 2.0 / median),
        }

    def final(self, reg23, reg44, reg47, generation, t=None):
        """The true errors (``errors``) of what the device's output carries with these registers."""
        return self.errors(*effective(reg23, reg44, reg47, generation), t=t)

    def report(self, reg23, reg44, reg47, generation, t=None):
        """JSON-ready: the true parameters, the registers, and the error that remains with them."""
        C_true, B_true = self.true_solution
        C_eff, B_eff = effective(reg23, reg44, reg47, generation)
        out = dict(self.world.describe())
        out.update({
            "true_solution": {"C": C_true.tolist(), "B": B_true.tolist()},
            "registers": {"23": list(reg23), "44": list(reg44), "47": list(reg47)},
            "effective": {"C": C_eff.tolist(), "B": B_eff.tolist()},
        })
        out.update(self.errors(C_eff, B_eff, t))
        out.update(envelope_truth.report(self.world, self.motion, C_eff, B_eff))
        return out

