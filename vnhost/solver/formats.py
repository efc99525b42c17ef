"""A solution in the conventions of other tools, so that nobody applies a matrix with the wrong sign.

vnhost, like the VN-100's registers 23 and 47, writes m_comp = C (m - B). Side by side:

==========  =============================  ==================================================
format      convention                     how vnhost's C and B map
==========  =============================  ==================================================
vn100       m_comp = C (m - B)             ``$VNWRG,23,C00..C22,B0,B1,B2`` (row-major C, Gauss)
magneto     m_cal = A^-1 (m - b)           A^-1 = C, b = B
px4         m_cal = S (m - offset)         S = C (symmetric: XSCALE.. on the diagonal,
                                           XODIAG = S_xy, YODIAG = S_xz, ZODIAG = S_yz),
                                           offset = B (Gauss)
ardupilot   m_cal = S (m + o)              S = C (symmetric: COMPASS_DIA_*, COMPASS_ODI_X = S_xy,
                                           ODI_Y = S_xz, ODI_Z = S_yz), o = -B in milligauss
matlab      m_cal = (m - b) A, row vectors A = C^T, b = B^T
==========  =============================  ==================================================

PX4 and ArduPilot hold a symmetric matrix only: a solution aligned with gravity (model 12) loses its
rotation there, and ``render`` says so in a comment line.
"""

import json

import numpy as np

from ..errors import RejectedError
from ..files import file_type, misfiled
from ..protocol import format_float, frame

FORMATS = ("json", "vn100", "magneto", "px4", "ardupilot", "matlab")


def _symmetric_note(C, comment):
    asym = float(np.max(np.abs(C - C.T)))
    if asym > 1e-9:
        return ["{} note: this format holds a symmetric matrix; the rotation part of C (up to {:.4f}) "
                "is dropped".format(comment, asym)]
    return []


def render(C, B, units, fmt):
    """The text of a solution in ``fmt`` (one of FORMATS except json)."""
    C = np.asarray(C, float)
    B = np.asarray(B, float)
    S = (C + C.T) / 2
    if fmt == "vn100":
        if units not in ("G", "Gauss"):
            raise ValueError("register 23 takes Gauss; this solution is in {}".format(units))
        fields = ["23"] + [format_float(v) for v in C.ravel()] + [format_float(v) for v in B]
        return frame("WRG", fields).decode("ascii").strip()
    if fmt == "magneto":
        lines = ["# Magneto convention: m_cal = A^-1 (m - b), units {}".format(units),
                 "Combined bias (b):", "  " + "  ".join("%.6f" % v for v in B),
                 "Correction matrix (A^-1):"]
        lines += ["  " + "  ".join("%.6f" % v for v in row) for row in C]
        return "\n".join(lines)
    if fmt == "px4":
        lines = ["# PX4 parameters: m_cal = S (m - offset), offsets in {}".format(units)]
        lines += _symmetric_note(C, "#")
        for axis, value in zip("XYZ", B):
            lines.append("CAL_MAG0_{}OFF {:.6f}".format(axis, value))
        for axis, k in zip("XYZ", range(3)):
            lines.append("CAL_MAG0_{}SCALE {:.6f}".format(axis, S[k, k]))
        for name, (k, l) in zip(("XODIAG", "YODIAG", "ZODIAG"), ((0, 1), (0, 2), (1, 2))):
            lines.append("CAL_MAG0_{} {:.6f}".format(name, S[k, l]))
        return "\n".join(lines)
    if fmt == "ardupilot":
        scale, unit = (1000.0, "mGauss") if units in ("G", "Gauss") else (1.0, units)
        lines = ["# ArduPilot parameters: m_cal = S (m + offsets), offsets in {}".format(unit)]
        lines += _symmetric_note(C, "#")
        for axis, value in zip("XYZ", -B * scale):
            lines.append("COMPASS_OFS_{} {:.3f}".format(axis, value))
        for axis, k in zip("XYZ", range(3)):
            lines.append("COMPASS_DIA_{} {:.6f}".format(axis, S[k, k]))
        for axis, (k, l) in zip("XYZ", ((0, 1), (0, 2), (1, 2))):
            lines.append("COMPASS_ODI_{} {:.6f}".format(axis, S[k, l]))
        return "\n".join(lines)
    if fmt == "matlab":
        A = C.T
        rows = "; ".join(" ".join("%.9g" % v for v in row) for row in A)
        return ("% MATLAB (magcal) convention: m_cal = (m - b) * A, row vectors, units {}\n"
                "A = [{}];\nb = [{}];".format(units, rows, " ".join("%.9g" % v for v in B)))
    raise ValueError("unknown format {!r} (known: {})".format(fmt, ", ".join(FORMATS)))


def load_solution(path):
    """C, B and units from a ``fit -o`` file (or a calibration report's ``solution``). Any other file
    is RejectedError (65), saying what it is and which command takes it (``files.misfiled``)."""
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as exc:
        raise RejectedError("cannot read solution {}: {}".format(path, exc.strerror or exc)) from None
    except ValueError as exc:  # json.JSONDecodeError, or not text
        where = " at line {} column {}".format(exc.lineno, exc.colno) if hasattr(exc, "lineno") else ""
        raise RejectedError("{} is not a solution file: it is not JSON{} (give a file written by vnhost fit -o, "
                            "or a calibration report)".format(path, where)) from None
    if file_type(data) == "report" and isinstance(data.get("solution"), dict):
        data = dict(data["solution"], units=data.get("units", "G"))
    elif file_type(data) != "solution":
        raise RejectedError(misfiled(path, data, "solution"))
    try:
        C = np.array(data["C"], float).reshape(3, 3)
        B = np.array(data["B"], float).reshape(3)
    except (KeyError, TypeError, ValueError):
        raise RejectedError("{} holds no solution: it needs C (3x3) and B (3 numbers), as vnhost fit -o "
                            "writes them".format(path)) from None
    if not (np.all(np.isfinite(C)) and np.all(np.isfinite(B))):
        raise RejectedError("{}: the solution is not finite".format(path))
    return C, B, data.get("units", "unknown")
