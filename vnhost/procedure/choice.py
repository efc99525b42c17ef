"""Which solution to write: the candidates, the heading error each would leave, and the choice.

Every candidate is judged the same way, against the host fit and its uncertainty. The host fit's
heading error at each attitude has a known standard deviation (from the information in the data,
the vertical's error included), so any other solution's error is at most its heading difference
from the host fit plus that: the prediction of a candidate is the worst over attitudes of
``|difference| + PREDICTION_SIGMAS sigma``, which for the host fit itself is its own prediction.
With ``--source auto`` the candidate with the smallest prediction is written, whichever was ready
first; ``onboard`` and ``host`` restrict the choice. ``candidates`` makes them (each validated),
``choose`` picks (the solution and why). Also what the report says of the choice: the
alignment behind it, and why a candidate too uncertain is not written. Pure functions, no I/O.
"""

import math
from collections import namedtuple

import numpy as np

from ..geometry import attitude_grid, headings
from ..solver.align import SIGNIFICANCE, align, left_in
from ..solver.fit import PREDICTION_SIGMAS
from .frames import raw_field
from .validation import implausible

#: source: "host", "onboard", "onboard+gravity" or "host-envelope" (a vehicle's); C, B for the raw
#: field; predicted: degrees; rotation_cov: the mean square error of the rotation left in C (rad^2);
#: why: a sentence.
Candidate = namedtuple("Candidate", "source C B predicted rotation_cov why")

def heading_differences(a, b, dip_deg, grid=None):
    """Heading difference (degrees) between raw-frame solutions ``a`` and ``b`` at each attitude of
    the grid (or of ``grid``: a vehicle's envelope), the field being what ``b`` says it is."""
    Ca, Ba = (np.asarray(x, float) for x in a)
    Cb, Bb = (np.asarray(x, float) for x in b)
    rotations, tilts, _ = attitude_grid() if grid is None else grid
    I = math.radians(dip_deg)
    field = np.einsum("nji,j->ni", rotations, np.array([math.cos(I), 0.0, math.sin(I)]))
    raw = raw_field(field, Cb, Bb)
    d = headings((raw - Ba) @ Ca.T, tilts) - headings(field, tilts)
    return np.degrees(np.abs(np.arctan2(np.sin(d), np.cos(d))))


def predicted(candidate, host, host_sigma_deg, dip_deg, grid=None):
    """The heading error (degrees, 2 sigma, worst attitude) that ``candidate`` (C, B) would leave,
    judged against the host solution (C, B) whose 1-sigma error per attitude is ``host_sigma_deg``."""
    return float(np.max(heading_differences(candidate, host, dip_deg, grid) + PREDICTION_SIGMAS * host_sigma_deg))


def family(source):
    """What ``--source`` calls a candidate's source: its first word ("onboard+gravity" is on board,
    "host-envelope" and "host-offsets" the host's)."""
    return source.replace("+", "-").split("-")[0]


def choose(candidates, source="auto"):
    """(candidate, reason) with the smallest prediction among those ``source`` allows, or (None, why)."""
    allowed = [c for c in candidates if source == "auto" or family(c.source) == source]
    if not allowed:
        return None, "no {} solution".format("" if source == "auto" else source).replace("  ", " ")
    best = min(allowed, key=lambda c: (c.predicted, c.source != "host"))
    others = "; ".join("{} {:.2f} deg".format(c.source, c.predicted) for c in candidates if c is not best)
    if source != "auto":
        reason = "asked for (predicted heading error {:.2f} deg{})".format(best.predicted, "; " + others if others else "")
    elif len(allowed) == 1:
        reason = "the only candidate (predicted heading error {:.2f} deg)".format(best.predicted)
    else:
        reason = "the smallest predicted heading error: {:.2f} deg ({})".format(best.predicted, others)
    if best.why:
        reason += "; " + best.why
    return best, reason


def candidates(host, host_raw, onboard_raw, raw_data):
    """(the solutions that may be written, each with the heading error it is predicted to leave;
    the notes that say why any was left out). ``host`` is the solver's Solution, ``host_raw`` and
    ``onboard_raw`` (C, B) for the raw field (``onboard_raw`` None without one), ``raw_data`` the
    raw samples they are validated and aligned on."""
    dip = host.basis[2]      # the dip the host prediction was taken at
    out, notes = [], []
    problem = implausible(*host_raw, raw=raw_data.mag)
    if problem:
        notes.append("the host solution fails validation: " + problem)
    else:
        out.append(Candidate("host", *host_raw, host.predicted_heading_error_deg, host.rotation_cov,
                             "; ".join(n for n in host.notes if "alignment with gravity" in n)))
    notes.extend((host.alignment or {}).get("notes", []))
    if onboard_raw is None:
        return out, notes
    problem = implausible(*onboard_raw, raw=raw_data.mag)
    if problem:
        notes.append("the on-board solution fails validation: " + problem)
        return out, notes
    if host.model < 9:
        notes.append("the on-board solution was not used: the data support only model {} (the soft iron is "
                     "not observable from them)".format(host.model))
        return out, notes
    C, B = onboard_raw
    a = align(C, B, raw_data) if raw_data.accel is not None else None
    out.append(Candidate("onboard", C, B, predicted((C, B), host_raw, host.heading_sigma_deg, dip), left_in(a), ""))
    if a and a["compose"]:
        C2 = np.array(a["rotation"]) @ C
        out.append(Candidate("onboard+gravity", C2, B, predicted((C2, B), host_raw, host.heading_sigma_deg, dip),
                             np.array(a["covariance"]),
                             "the alignment with gravity found a rotation of {:.2f} deg ({:.1f} sigma, at least "
                             "{:.0f}) left in the on-board solution, composed onto it".format(
                                 a["rotation_deg"], a["significance"], SIGNIFICANCE)))
    return out, notes


def alignment_report(aligned, composed):
    """The report's ``alignment``: the rotation found, whether it was composed, and the vertical's
    summary (the gyro check, the still moments), from a solver alignment dict; None without one."""
    if not aligned:
        return None
    vertical = aligned.get("vertical") or {}
    return {"rotation_deg": aligned.get("rotation_deg"), "sigma_deg": aligned.get("sigma_deg"),
            "significance": aligned.get("significance"), "composed": bool(composed),
            "implausible": bool(aligned.get("implausible")), "observable": bool(aligned.get("observable")),
            "consistent": aligned.get("consistent"), "halves": aligned.get("halves") or [],
            "mag_delay_ms": aligned.get("mag_delay_ms"), "accelerometer": aligned.get("accelerometer"),
            "gyro_consistent": vertical.get("gyro_consistent"), "gyro_scale": vertical.get("gyro_scale"),
            "gyro_scale_sigma": vertical.get("gyro_scale_sigma"), "vertical_source": vertical.get("source"), "still_moments": vertical.get("still_moments"),
            "tilt_sigma_deg": vertical.get("tilt_sigma_deg")}


def uncertain(best, alignment, limit):
    """Why ``best`` is not written: its prediction is over ``limit`` degrees, and what limited it."""
    a = alignment or {}
    why = []
    if a.get("gyro_consistent") is False:
        why.append("the gyro disagrees with the accelerometer (it turns the vertical {} times as far), so the "
                   "vertical came from {} still moments only".format(a.get("gyro_scale"), a.get("still_moments")))
    elif a.get("observable") is False:
        why.append("the rotation between magnetometer and vertical could not be seen")
    return ("the best solution ({}) is predicted to leave up to {:.2f} deg of heading error (limit {} deg){}: "
            "nothing was applied; turn the device through more attitudes, holding it still for a second at "
            "six or more of them".format(best.source, best.predicted, limit, "; " + "; ".join(why) if why else ""))
