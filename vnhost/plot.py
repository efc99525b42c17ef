"""Pictures of a calibration, as AN012's figures 1 to 4 show it (needs the ``plot`` extra: matplotlib).

One PNG, four panels:

1. the samples as recorded, in 3-D, with the fitted ellipsoid (AN012 figure 1: hard iron moves the
   sphere, soft iron squashes it);
2. the same samples compensated, with the sphere they should lie on (figure 2);
3. the norm of the field against sample number, before and after, with AN012's +-1 % band
   (figures 3 and 4);
4. the coverage map: where the field has been seen from, on the 100-cell equal-area grid, with
   AN012's 8 bins counted.

Read without explanation: both 3-D panels share their axis limits and mark the origin (so the
offset shows as the distance between the raw cloud and the cross), the colour of a sample is its
time with a colour bar saying so, the coverage map has a legend. A check's samples are the output
as it is (already compensated): its figure has one 3-D panel, not two identical ones.

The input is a sample file (fitted here on the host) or a report kept by ``vnhost calibrate`` or
``vnhost check`` (its samples and the solution it wrote; a check's samples are already compensated).
"""

import json
import os

import numpy as np

from .errors import ConfigError, NotEnoughDataError


def _pyplot():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigError("plots need matplotlib: pip install 'vnhost[plot]'") from None
    return plt


def load(path):
    """(title, samples, C, B, compensated) for a sample file or a kept report."""
    from .solver.data import read_samples
    report = None
    if path.endswith(".json"):
        try:
            with open(path) as f:
                report = json.load(f)
        except (OSError, ValueError) as exc:
            raise ConfigError("cannot read {}: {}".format(path, exc)) from None
    if not isinstance(report, dict):
        samples = read_samples(path)
        from .solver.fit import fit
        solution = fit(samples)
        return os.path.basename(path) + " (host fit, model {})".format(solution.model), samples, \
            solution.C, solution.B, False
    if not report.get("samples_file"):
        raise NotEnoughDataError("{} keeps no samples to draw (only reports kept by vnhost calibrate or "
                                 "vnhost check under --state-dir do)".format(path))
    samples = read_samples(os.path.join(os.path.dirname(os.path.abspath(path)), report["samples_file"]))
    kind = report.get("kind", "calibrate")
    title = "{} {}, {}, serial number {}".format(kind, report.get("status"), title_time(report.get("time")),
                                                 report.get("serial_number"))
    if kind == "check":
        return title, samples, None, None, True
    solution = report.get("solution") or report.get("host_solution") or report.get("onboard_solution")
    if not solution:
        raise NotEnoughDataError("{} has no solution to draw".format(path))
    return title, samples, np.array(solution["C"], float), np.array(solution["B"], float), False


def _wire_sphere(ax, centre, radius, W=None, colour="0.6"):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    P = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1) * radius
    if W is not None:  # the ellipsoid C (m - B) on the sphere: m = C^-1 p + B
        P = P @ np.linalg.inv(W).T
    P = P + centre
    ax.plot_wireframe(P[..., 0], P[..., 1], P[..., 2], color=colour, linewidth=0.4)


def _scatter3(ax, X, title, units, when, limits):
    step = max(1, len(X) // 3000)
    points = ax.scatter(X[::step, 0], X[::step, 1], X[::step, 2], s=2, c=when[::step], cmap="viridis")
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
    """The same limits on every axis of every 3-D panel: a cube around all samples and the origin."""
    P = np.vstack([c for c in clouds] + [np.zeros((1, 3))])
    lo, hi = P.min(axis=0), P.max(axis=0)
    middle, half = (lo + hi) / 2, 0.55 * float(np.max(hi - lo))
    return [(m - half, m + half) for m in middle]


def title_time(text):
    """A report's UTC time as a person reads it: ``2026-12-16 05:13:03 UTC`` (no microseconds)."""
    import re
    match = re.match(r"(\d{4}-\d\d-\d\d)T(\d\d:\d\d:\d\d)", text or "")
    return "{} {} UTC".format(*match.groups()) if match else (text or "")


def figure(path):
    """The matplotlib figure for ``path`` (see the module docstring)."""
    from .solver.coverage import GRID_BANDS, GRID_SECTORS, coverage, directions, grid_cell
    from .solver.metrics import compensate
    plt = _pyplot()
    from matplotlib.patches import Patch
    title, samples, C, B, compensated = load(path)
    X = np.asarray(samples.mag, float)
    if len(X) < 3:
        raise NotEnoughDataError("{} has {} samples: nothing to draw".format(path, len(X)))
    Y = X if C is None else compensate(X, C, B)
    radius = float(np.median(np.linalg.norm(Y, axis=1)))
    units = samples.units
    if samples.t is not None and len(samples.t) == len(X):
        when, when_label = np.asarray(samples.t, float) - float(samples.t[0]), "time (s)"
    else:
        when, when_label = np.arange(len(X), dtype=float), "sample number"
    fig = plt.figure(figsize=(11, 8.5))
    fig.suptitle(title, fontsize=11)
    limits = _cube(X, Y)

    if compensated:
        ax = fig.add_subplot(2, 2, 1, projection="3d")
        points = _scatter3(ax, Y, "the output as it is (compensated by the device), on a sphere of radius "
                           "{:.4g} {}".format(radius, units), units, when, limits)
        _wire_sphere(ax, np.zeros(3), radius)
        ax.legend(fontsize=7, loc="upper left")
        fig.colorbar(points, ax=ax, shrink=0.6, pad=0.1).set_label(when_label, fontsize=8)
    else:
        ax = fig.add_subplot(2, 2, 1, projection="3d")
        _scatter3(ax, X, "raw samples and the fitted ellipsoid (centre: hard iron)", units, when, limits)
        _wire_sphere(ax, B, radius, C)
        ax.scatter([B[0]], [B[1]], [B[2]], marker="x", s=60, color="tab:red", depthshade=False,
                   label="hard iron B")
        ax.legend(fontsize=7, loc="upper left")
        ax = fig.add_subplot(2, 2, 2, projection="3d")
        points = _scatter3(ax, Y, "compensated, on a sphere of radius {:.4g} {} about the origin".format(
            radius, units), units, when, limits)
        _wire_sphere(ax, np.zeros(3), radius)
        fig.colorbar(points, ax=ax, shrink=0.6, pad=0.1).set_label(when_label, fontsize=8)

    ax = fig.add_subplot(2, 2, 3 if not compensated else 2)
    index = np.arange(len(X))
    if not compensated:
        before = np.linalg.norm(X, axis=1)
        ax.plot(index, 100 * (before / np.median(before) - 1), lw=0.6, color="tab:red", label="before")
    after = np.linalg.norm(Y, axis=1)
    ax.plot(index, 100 * (after / radius - 1), lw=0.6, color="tab:blue", label="after" if not compensated else "output")
    ax.axhspan(-1, 1, color="tab:green", alpha=0.15, label="AN012: within 1 %")
    ax.set_xlabel("sample number")
    ax.set_ylabel("norm - median (% of median)")
    ax.set_title("the norm of the field", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")

    ax = fig.add_subplot(2, 2, 4 if not compensated else 3)
    U = directions(Y, np.zeros(3))
    counts = np.bincount(grid_cell(U), minlength=GRID_BANDS * GRID_SECTORS).reshape(GRID_BANDS, GRID_SECTORS)
    ax.imshow(counts > 0, origin="lower", extent=(-180, 180, -1, 1), aspect="auto", cmap="Greens", vmin=0, vmax=1.5)
    step = max(1, len(U) // 3000)
    ax.scatter(np.degrees(np.arctan2(U[::step, 1], U[::step, 0])), U[::step, 2], s=1, color="k")
    cov = coverage(Y, np.zeros(3))
    ax.set_title("coverage: bins {}/8, grid {:.0f} % of 100 equal-area cells".format(
        cov["bins_filled"], cov["grid_filled_pct"]), fontsize=9)
    ax.set_xlabel("azimuth of the field in the device frame (deg)")
    ax.set_ylabel("z component of its direction")
    green = plt.get_cmap("Greens")(1 / 1.5)
    ax.legend(handles=[Patch(facecolor=green, label="grid cell seen"),
                       Patch(facecolor=plt.get_cmap("Greens")(0.0), edgecolor="0.6",
                             label="not seen: turn the device there"),
                       plt.Line2D([], [], marker="o", markersize=3, linestyle="", color="k",
                                  label="the field's direction, per sample")],
              fontsize=7, loc="lower left", framealpha=0.85)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig


def draw(path, output, dpi=110):
    """Draw the figure for ``path`` (see the module docstring) into ``output`` (PNG)."""
    plt = _pyplot()
    fig = figure(path)
    try:
        fig.savefig(output, dpi=dpi)
    finally:
        plt.close(fig)
    return output
