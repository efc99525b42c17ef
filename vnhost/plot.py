"""Pictures of a calibration, as AN012's figures 1 to 4 show it (needs the ``plot`` extra: matplotlib).

One PNG, four panels:

1. the samples as recorded, in 3-D, with the fitted ellipsoid (AN012 figure 1: hard iron moves the
   sphere, soft iron squashes it);
2. the same samples compensated, with the sphere they should lie on (figure 2);
3. the norm of the field against sample number, before and after, with AN012's +-1 % band
   (figures 3 and 4);
4. the coverage map: where the field has been seen from, on the 100-cell equal-area grid, with
   AN012's 8 bins counted.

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
    title = "{} {} {}, serial {}".format(kind, report.get("status"), report.get("time", ""),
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


def _scatter3(ax, X, title, units):
    step = max(1, len(X) // 3000)
    ax.scatter(X[::step, 0], X[::step, 1], X[::step, 2], s=2, c=np.arange(len(X))[::step], cmap="viridis")
    ax.set_title(title, fontsize=9)
    for axis, name in zip("xyz", "XYZ"):
        getattr(ax, "set_{}label".format(axis))("{} ({})".format(name, units), fontsize=7)
    ax.tick_params(labelsize=6)


def draw(path, output, dpi=110):
    """Draw the figure for ``path`` (see the module docstring) into ``output`` (PNG)."""
    from .solver.coverage import GRID_BANDS, GRID_SECTORS, coverage, directions, grid_cell
    from .solver.metrics import compensate
    plt = _pyplot()
    title, samples, C, B, compensated = load(path)
    X = np.asarray(samples.mag, float)
    if len(X) < 3:
        raise NotEnoughDataError("{} has {} samples: nothing to draw".format(path, len(X)))
    Y = X if C is None else compensate(X, C, B)
    radius = float(np.median(np.linalg.norm(Y, axis=1)))
    units = samples.units
    fig = plt.figure(figsize=(11, 8.5))
    fig.suptitle(title, fontsize=11)

    ax = fig.add_subplot(2, 2, 1, projection="3d")
    _scatter3(ax, X, "as output" if compensated else "raw samples and the fitted ellipsoid", units)
    _wire_sphere(ax, np.zeros(3) if C is None else B, radius, None if C is None else C)

    ax = fig.add_subplot(2, 2, 2, projection="3d")
    _scatter3(ax, Y, "compensated, on a sphere of radius {:.4g} {}".format(radius, units), units)
    _wire_sphere(ax, np.zeros(3), radius)

    ax = fig.add_subplot(2, 2, 3)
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

    ax = fig.add_subplot(2, 2, 4)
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
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(output, dpi=dpi)
    plt.close(fig)
    return output
