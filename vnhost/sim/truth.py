"""What the simulator knows and the device cannot: the true parameters and the true remaining error.

For any compensation of the raw field, ``m_out = C (m_raw - B)``, the error is measured over a dense
set of attitudes, noise-free: the heading computed from the compensated field (tilt-compensated
with the true roll and pitch) against the true heading, worst and RMS, and the spread of the
compensated norm. ``effective`` (from the output pipeline, ``pipeline.py``) turns a register
23/44/47 state into that one compensation.
"""

import numpy as np

from ..geometry import attitude_grid, headings
from . import envelope_truth
from .pipeline import effective


def _grid():
    """The attitudes errors are measured over (rotations, tilts, yaws), made on first use."""
    return attitude_grid(yaw_step=15.0, pitch_limit=80.0, pitch_step=10.0, roll_step=20.0)


def heading_errors(raw, tilts, yaws, C, B):
    """(compensated field, heading errors in degrees) of m_out = C (m_raw - B) for noise-free ``raw``
    readings at attitudes with the true ``tilts`` and ``yaws`` (tilt-compensated with the true roll
    and pitch)."""
    out = (np.asarray(raw, float) - np.asarray(B, float)) @ np.asarray(C, float).T
    return out, np.degrees(np.angle(np.exp(1j * (headings(out, tilts) - yaws))))


class Truth:
    """The true state of a ``World``: parameters, and errors of any compensation."""

    def __init__(self, world, motion=None):
        self.world = world
        self.motion = motion          # a vehicle's: its envelope is judged too (``envelope_truth``)

    @property
    def true_solution(self):
        """(C, B) that undo the hard and soft iron exactly: C = S_d^-1, B = H_l."""
        return np.linalg.inv(self.world.soft_iron), self.world.hard_iron.copy()

    def raw_field(self):
        """Noise-free raw readings at every attitude of the grid, N x 3."""
        return self.world.iron(np.einsum("nji,j->ni", _grid()[0], self.world.field_ned))

    def errors(self, C, B):
        """Heading error (worst, RMS; degrees) and norm spread (percent) of m_out = C (m_raw - B)."""
        _, tilts, yaws = _grid()
        out, err = heading_errors(self.raw_field(), tilts, yaws, C, B)
        norms = np.linalg.norm(out, axis=1)
        median = float(np.median(norms))
        lo, hi = np.percentile(norms, [0.5, 99.5])
        return {
            "heading_error_worst_deg": float(np.max(np.abs(err))),
            "heading_error_rms_deg": float(np.sqrt(np.mean(err ** 2))),
            "norm_std_pct": float(100.0 * np.std(norms) / median),
            "norm_half_range_pct": float(100.0 * (hi - lo) / 2.0 / median),
        }

    def report(self, reg23, reg44, reg47, generation):
        """JSON-ready: the true parameters, the registers, and the error that remains with them."""
        C_true, B_true = self.true_solution
        C_eff, B_eff = effective(reg23, reg44, reg47, generation)
        out = dict(self.world.describe())
        out.update({
            "true_solution": {"C": C_true.tolist(), "B": B_true.tolist()},
            "registers": {"23": list(reg23), "44": list(reg44), "47": list(reg47)},
            "effective": {"C": C_eff.tolist(), "B": B_eff.tolist()},
        })
        out.update(self.errors(C_eff, B_eff))
        out.update(envelope_truth.report(self.world, self.motion, C_eff, B_eff))
        return out

