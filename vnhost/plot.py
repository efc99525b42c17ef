"""Pictures of any recording, and of its calibration where there is one (needs the ``plot`` extra: matplotlib).

One PNG, three rows:

1. the samples in 3-D: as recorded, with the fitted ellipsoid (AN012 figure 1: hard iron moves the
   sphere, soft iron squashes it), and compensated, on the sphere they should lie on (figure 2);
2. the raw samples in three projections (X-Y, X-Z, Y-Z), with the ellipsoid's outline where there is
   a fit: a planar drive shows as a circle in one projection and a line in the other two;
3. the norm of the field against time, before and after, with AN012's +-1 % band (figures 3 and 4),
   and the coverage map: where the field has been seen from, on the 100-cell equal-area grid, with
   AN012's 8 bins counted.

Every recording is drawn. Where nothing can be fitted (a planar drive, a device that hardly turned,
a calibration that wrote no solution) the raw rows are drawn all the same and the reason takes the
place of the compensated panel; it also goes to stderr as a warning. A failed calibration's report
is drawn with the candidate it rejected (the host fit or register 47, as its ``source`` says),
marked REJECTED, never as the solution it wrote. A calibration's coverage map is the cells its live
line counted (the report's ``coverage``: the same bins and grid share, shown live, kept and drawn);
a recording's, a check's and an older report's count the samples drawn (an older report's own figure
beside it where it differs). That is when a picture helps most:
the troubleshooting advice is to record and plot.

Read without explanation: the 3-D panels and the projections share their axis limits and mark the
origin (so the offset shows as the distance between the raw cloud and the cross), the colour of a
sample is its time with a colour bar saying so, the coverage map has a legend. A check's samples are
the output as it is (already compensated): its figure has one 3-D panel, not two identical ones.

The input is what ``solver.data.read_recording`` reads: a sample file (fitted here on the host) or
a report kept by ``vnhost calibrate`` or ``vnhost check`` (its samples and the solution it wrote).
"""

import io
import logging
import os
import re
import textwrap
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import ConfigError, NotEnoughDataError, RejectedError
from .files import atomic_write, report_kind
from .solver.coverage import GRID_BANDS, GRID_SECTORS, coverage, directions, grid_cell
from .solver.data import read_recording
from .solver.fit import fit
from .solver.metrics import compensate

log = logging.getLogger(__name__)
PROJECTIONS = ((0, 1), (0, 2), (1, 2))   # X-Y, X-Z, Y-Z
MAX_POINTS = 3000                        # samples drawn per panel (every n-th of a longer recording)


@dataclass
class Drawing:
    """What a figure shows: the samples, the solution (C, B) if there is one, and a sentence about it."""
    title: str
    samples: object                      # a solver.data.Samples
    C: Optional[np.ndarray] = None
    B: Optional[np.ndarray] = None
    compensated: bool = False            # the samples are a check's output, compensated already
    note: str = ""                       # the fit in a few words, or why there is none
    rejected: bool = False               # (C, B) is what a failed calibration judged and did not write
    report_coverage: Optional[dict] = None   # the report's own bins_filled and grid_filled_pct

    @property
    def fitted(self):
        return self.C is not None

    @property
    def centred(self):
        """The compensated samples (Y) lie about the origin: fitted here, or a check's output."""
        return self.fitted or self.compensated


def _pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigError("plots need matplotlib: pip install 'vnhost[plot]'") from None
    return plt


def _host_fit(path, samples):
    name = os.path.basename(path)
    try:
        solution = fit(samples)
    except (RejectedError, NotEnoughDataError) as exc:
        return Drawing(name + " (not fitted)", samples, note="not fitted: {}".format(exc))
    return Drawing(name + " (host fit, model {})".format(solution.model), samples, solution.C, solution.B,
                   note="host fit, model {}".format(solution.model))


def load(path):
    """The Drawing for a sample file (fitted here, if it can be) or a kept report."""
    samples, report = read_recording(path)
    if report is None:
        return _host_fit(path, samples)
    kind = report_kind(report)
    title = "{} {}, {}, serial number {}".format(kind, report.get("status"), title_time(report.get("time")),
                                                 report.get("serial_number"))
    coverage = report.get("coverage") if isinstance(report.get("coverage"), dict) else None
    if kind == "check":
        return Drawing(title, samples, compensated=True, report_coverage=coverage,
                       note="a check's samples are the device's output, compensated by the calibration in "
                            "place: nothing is fitted here")
    written = report.get("solution")
    if written:
        return Drawing(title, samples, np.array(written["C"], float), np.array(written["B"], float),
                       report_coverage=coverage, note="the solution this {} ({})".format(
                           "dry run would write" if report.get("dry_run") else "calibration wrote",
                           report.get("source") or "source unknown"))
    why = report.get("message") or report.get("reason") or "the calibration found no solution"
    source = report.get("source")
    candidate = {"host": report.get("host_solution"), "onboard": report.get("onboard_solution")}.get(source)
    if candidate:
        return Drawing(title, samples, np.array(candidate["C"], float), np.array(candidate["B"], float),
                       rejected=True, report_coverage=coverage,
                       note="REJECTED, not written: the {} this calibration judged: {}".format(
                           REJECTED_NAMES[source], why))
    return Drawing(title, samples, report_coverage=coverage, note="no solution written: {}".format(why))


REJECTED_NAMES = {"host": "host fit", "onboard": "on-board solution (register 47)"}


def title_time(text):
    """A report's UTC time as a person reads it: ``2026-12-16 05:13:03 UTC`` (no microseconds)."""
    match = re.match(r"(\d{4}-\d\d-\d\d)T(\d\d:\d\d:\d\d)", text or "")
    return "{} {} UTC".format(*match.groups()) if match else (text or "")


def _every(X):
    return X[::max(1, len(X) // MAX_POINTS)]


def _wire_sphere(ax, centre, radius, W=None, colour="0.6"):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    P = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1) * radius
    if W is not None:  # the ellipsoid C (m - B) on the sphere: m = C^-1 p + B
        P = P @ np.linalg.inv(W).T
    P = P + centre
    ax.plot_wireframe(P[..., 0], P[..., 1], P[..., 2], color=colour, linewidth=0.4)


def _outline(C, B, radius, i, j):
    """The ellipsoid C (m - B) = radius * u seen along the third axis: its outline in the (i, j) plane."""
    A = radius * np.linalg.inv(C)
    M = (A @ A.T)[np.ix_((i, j), (i, j))]
    t = np.linspace(0, 2 * np.pi, 181)
    return B[[i, j]][:, None] + np.linalg.cholesky(M) @ np.vstack([np.cos(t), np.sin(t)])


def _scatter3(ax, X, title, units, when, limits):
    points = ax.scatter(*_every(X).T, s=2, c=_every(when), cmap="viridis")
    ax.scatter([0], [0], [0], marker="+", s=120, color="k", linewidths=1.5, depthshade=False,
               label="origin (0, 0, 0)")
    ax.set_title(title, fontsize=9)
    for axis, name, (lo, hi) in zip("xyz", "XYZ", limits):
        getattr(ax, "set_{}label".format(axis))("{} ({})".format(name, units), fontsize=7)
        getattr(ax, "set_{}lim".format(axis))(lo, hi)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # matplotlib < 3.3
        pass
    ax.tick_params(labelsize=6)
    return points


def _cube(*clouds):
    """The same limits on every axis of every panel: a cube around all samples and the origin."""
    P = np.vstack(list(clouds) + [np.zeros((1, 3))])
    lo, hi = P.min(axis=0), P.max(axis=0)
    middle, half = (lo + hi) / 2, 0.55 * float(np.max(hi - lo))
    return [(m - half, m + half) for m in middle]


def _note(ax, title, text):
    """A panel of words: the fit in a few words, or why there is none."""
    ax.axis("off")
    ax.set_title(title, fontsize=9)
    ax.text(0.02, 0.95, "\n".join(textwrap.wrap(text, 56)), transform=ax.transAxes, va="top", ha="left",
            fontsize=10, color="tab:red" if title.startswith("no fit") else "k",
            bbox=dict(boxstyle="round", facecolor="0.96", edgecolor="0.7"))


def _top_row(fig, grid, d, X, Y, radius, when, when_label, limits):
    units = d.samples.units
    ax = fig.add_subplot(grid[0, 0:3], projection="3d")
    if d.compensated:
        points = _scatter3(ax, Y, "the output as it is (compensated by the device), on a sphere of radius "
                           "{:.4g} {}".format(radius, units), units, when, limits)
        _wire_sphere(ax, np.zeros(3), radius)
    elif d.fitted:
        points = _scatter3(ax, X, "raw samples and the {} ellipsoid (centre: hard iron)".format(
            "rejected" if d.rejected else "fitted"), units, when, limits)
        _wire_sphere(ax, d.B, radius, d.C)
        ax.scatter(*([b] for b in d.B), marker="x", s=60, color="tab:red", depthshade=False, label="hard iron B")
    else:
        points = _scatter3(ax, X, "raw samples (no fit)", units, when, limits)
    ax.legend(fontsize=7, loc="upper left")
    if d.fitted and not d.compensated:
        ax = fig.add_subplot(grid[0, 3:6], projection="3d")
        points = _scatter3(ax, Y, "{}, on a sphere of radius {:.4g} {} about the origin".format(
            "compensated by the REJECTED solution" if d.rejected else "compensated", radius, units),
            units, when, limits)
        _wire_sphere(ax, np.zeros(3), radius)
        after = np.linalg.norm(Y, axis=1) / radius - 1
        ax.text2D(0.0, -0.08, "\n".join(textwrap.wrap("{}; norm after: {:+.2f} % to {:+.2f} % of its median".format(
            d.note, 100 * after.min(), 100 * after.max()), 90)), transform=ax.transAxes, fontsize=7, va="top",
            color="tab:red" if d.rejected else "k")
    else:
        _note(fig.add_subplot(grid[0, 3:6]), "no fit" if not d.compensated else "nothing to fit", d.note)
    fig.colorbar(points, ax=ax, shrink=0.6, pad=0.1).set_label(when_label, fontsize=8)


def _projections(fig, grid, d, X, radius, when, limits):
    units = d.samples.units
    for k, (i, j) in enumerate(PROJECTIONS):
        ax = fig.add_subplot(grid[1, 2 * k:2 * k + 2])
        S = _every(X)
        ax.scatter(S[:, i], S[:, j], s=1, c=_every(when), cmap="viridis")
        ax.plot([0], [0], marker="+", markersize=10, color="k", linestyle="", label="origin")
        if d.fitted and not d.compensated:
            ax.plot(*_outline(d.C, d.B, radius, i, j), color="tab:red", lw=0.8,
                    label="rejected ellipsoid" if d.rejected else "fitted ellipsoid")
            ax.plot([d.B[i]], [d.B[j]], marker="x", color="tab:red", linestyle="", label="hard iron B")
        elif d.compensated:
            t = np.linspace(0, 2 * np.pi, 181)
            ax.plot(radius * np.cos(t), radius * np.sin(t), color="0.5", lw=0.8, label="sphere")
        ax.set_xlim(*limits[i])
        ax.set_ylim(*limits[j])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("{} ({})".format("XYZ"[i], units), fontsize=7)
        ax.set_ylabel("{} ({})".format("XYZ"[j], units), fontsize=7)
        ax.set_title("{} as recorded, seen along {}".format("-".join("XYZ"[n] for n in (i, j)),
                                                             "XYZ"[3 - i - j]), fontsize=9)
        ax.tick_params(labelsize=6)
        if k == 0:
            ax.legend(fontsize=6, loc="upper right", framealpha=0.85)


def _norm(fig, grid, d, X, Y, radius, when, when_label):
    ax = fig.add_subplot(grid[2, 0:3])
    if not d.compensated:
        before = np.linalg.norm(X, axis=1)
        ax.plot(when, 100 * (before / np.median(before) - 1), lw=0.6, color="tab:red", label="before")
    if d.centred:
        ax.plot(when, 100 * (np.linalg.norm(Y, axis=1) / radius - 1), lw=0.6, color="tab:blue",
                label="output" if d.compensated else "after")
    ax.axhspan(-1, 1, color="tab:green", alpha=0.15, label="AN012: within 1 %")
    ax.set_xlabel(when_label)
    ax.set_ylabel("norm - median (% of median)")
    ax.set_title("the norm of the field" + ("" if d.centred else " (before: no fit to compensate with)"),
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper right")


def coverage_map(d, Y):
    """(the directions drawn, the grid's cells seen, the map's title) for the compensated samples ``Y``:
    a calibration report's cells are those its live line counted, anything else's those of ``Y``."""
    centre = np.zeros(3) if d.centred else Y.mean(axis=0)
    U = directions(Y, centre)
    given = d.report_coverage or {}
    if given.get("cells_seen") is not None:
        seen = np.zeros(GRID_BANDS * GRID_SECTORS, bool)
        seen[[c for c in given["cells_seen"] if 0 <= c < len(seen)]] = True
        return U, seen, ("coverage seen while collecting: bins {}/8, grid {:.0f} % of 100 equal-area cells (as "
                         "shown live and in the report)".format(given.get("bins_filled", "?"),
                                                               given.get("grid_filled_pct", 0.0)))
    seen = np.bincount(grid_cell(U), minlength=GRID_BANDS * GRID_SECTORS) > 0
    return U, seen, coverage_title(coverage(Y, centre), len(Y), d)


def _coverage(fig, grid, plt, d, Y):
    from matplotlib.patches import Patch
    ax = fig.add_subplot(grid[2, 3:6])
    U, seen, title = coverage_map(d, Y)
    ax.imshow(seen.reshape(GRID_BANDS, GRID_SECTORS), origin="lower", extent=(-180, 180, -1, 1), aspect="auto",
              cmap="Greens", vmin=0, vmax=1.5)
    S = _every(U)
    ax.scatter(np.degrees(np.arctan2(S[:, 1], S[:, 0])), S[:, 2], s=1, color="k")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("azimuth of the field in the device frame (deg)")
    ax.set_ylabel("z component of its direction")
    cmap = plt.get_cmap("Greens")
    ax.legend(handles=[Patch(facecolor=cmap(1 / 1.5), label="grid cell seen"),
                       Patch(facecolor=cmap(0.0), edgecolor="0.6", label="not seen: turn the device there"),
                       plt.Line2D([], [], marker="o", markersize=3, linestyle="", color="k",
                                  label="the field's direction, per sample")],
              fontsize=7, loc="lower left", framealpha=0.85)


def coverage_title(cov, n, d):
    """The coverage map's title: these samples' bins and grid, and the report's where it differs (a
    report from before reports kept the cells their live line counted)."""
    title = "coverage of these {} samples{}: bins {}/8, grid {:.0f} % of 100 equal-area cells".format(
        n, "" if d.centred else " about their mean", cov["bins_filled"], cov["grid_filled_pct"])
    given = d.report_coverage
    if given and given.get("grid_filled_pct") is not None:
        if round(given["grid_filled_pct"]) == round(cov["grid_filled_pct"]) and \
                given.get("bins_filled") == cov["bins_filled"]:
            return title + ", as the report gives"
        title += "\nthe report's grid_filled_pct {:.0f} % (bins {}/8) is of its last phase's samples".format(
            given["grid_filled_pct"], given.get("bins_filled", "?"))
    return title


def figure(path):
    """The matplotlib figure for ``path`` (see the module docstring)."""
    plt = _pyplot()
    d = load(path)
    X = np.asarray(d.samples.mag, float)
    if len(X) < 3:
        raise NotEnoughDataError("{} has {} samples: nothing to draw".format(path, len(X)))
    if not d.centred or d.rejected:
        log.warning("%s: %s", path, d.note)
    Y = compensate(X, d.C, d.B) if d.fitted else X
    radius = float(np.median(np.linalg.norm(Y, axis=1)))
    if d.samples.t is not None and len(d.samples.t) == len(X):
        when, when_label = np.asarray(d.samples.t, float) - float(d.samples.t[0]), "time (s)"
    else:
        when, when_label = np.arange(len(X), dtype=float), "sample number"
    fig = plt.figure(figsize=(12, 13))
    fig.suptitle(d.title, fontsize=11)
    grid = fig.add_gridspec(3, 6, height_ratios=(1.25, 1, 0.9))
    limits = _cube(X, Y)
    _top_row(fig, grid, d, X, Y, radius, when, when_label, limits)
    _projections(fig, grid, d, X, radius, when, limits)
    _norm(fig, grid, d, X, Y, radius, when, when_label)
    _coverage(fig, grid, plt, d, Y)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig


def draw(path, output, dpi=110):
    """Draw the figure for ``path`` (see the module docstring) into ``output`` (PNG)."""
    plt = _pyplot()
    fig = figure(path)
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    atomic_write(output, buffer.getvalue())   # whole and synced, never half a picture
    return output
