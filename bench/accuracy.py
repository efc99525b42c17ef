"""Benchmark 1: solver accuracy over seeded draws, against the Cramer-Rao bound and the PyPI peers.

For each coverage (full sphere, AN012's three axes, the upper hemisphere, a +-30 deg band, a
one-sided 0-60 deg band, planar), N = 300 and 3,000 samples and noise of 0.2 % and 1 % of a 0.5 G
field, ``--draws`` seeded draws (200) of the same hard and soft iron. Each draw is fitted by vnhost
(``fit``, model chosen by the data), magcc (``calibrate_lm``, given the true field strength) and
circuitpython-mag-cal (``Sensor.fit_ellipsoid``), on the same samples.

Figures: the RMS error of B (percent of the field) and of C (as W in calibration.md section 2:
scaled to the field, Frobenius norm), over the draws where vnhost returned a solution; the ratio of
vnhost's mean squared error to the Cramer-Rao bound of those very samples (from their Fisher
information; pooled over the parameters); refusals and reduced models; peers' junk (non-finite, or
B off by more than 10 % of the field, or W by more than 0.1). Targets: ratio to the bound <= 1.10
at full coverage and three axes; vnhost's error <= every peer's in every case; where a peer returns
junk, vnhost a reduced model or a reasoned refusal.

    python bench/accuracy.py [--quick] [--draws N]
"""

import math
import multiprocessing
import sys

import numpy as np

import common
import peers

R = 0.5
B_TRUE = np.array([0.1, -0.2, 0.05])
W_TRUE = np.array([[1.05, 0.03, -0.02], [0.03, 0.95, 0.01], [-0.02, 0.01, 1.0]])
COVERAGES = ("full", "axes", "hemisphere", "band30", "oneside60", "planar")
LABEL = {"full": "full sphere", "axes": "three axes", "hemisphere": "hemisphere", "band30": "+-30 deg band",
         "oneside60": "0-60 deg band", "planar": "planar"}
BOUND_TARGET = 1.10
JUNK_B, JUNK_W = 0.10 * R, 0.10


def directions(kind, n, rng):
    if kind == "axes":   # AN012: a revolution about each principal axis, three orthogonal great circles
        k = rng.integers(3, size=n)
        a = rng.uniform(0, 2 * np.pi, n)
        U = np.zeros((n, 3))
        i, j = np.array([1, 0, 0])[k], np.array([2, 2, 1])[k]
        U[np.arange(n), i], U[np.arange(n), j] = np.cos(a), np.sin(a)
        return U
    out = np.zeros((0, 3))
    while len(out) < n:
        V = rng.normal(size=(4 * n, 3))
        V /= np.linalg.norm(V, axis=1)[:, None]
        z = V[:, 2]
        keep = {"full": np.ones(len(V), bool), "hemisphere": z > 0, "band30": np.abs(z) < 0.5,
                "oneside60": (z >= 0) & (z <= math.sin(math.radians(60))), "planar": np.abs(z) < 0.17}[kind]
        out = np.vstack([out, V[keep]])
    return out[:n]


def crb(U):
    """Cramer-Rao variances (per unit noise variance) of (b, W's 6 entries) for these directions."""
    from vnhost.solver.ellipsoid import residuals_and_jacobian
    X = (R * U) @ np.linalg.inv(W_TRUE).T + B_TRUE
    w = np.concatenate([np.diag(W_TRUE), [W_TRUE[0, 1], W_TRUE[0, 2], W_TRUE[1, 2]]])
    _, J = residuals_and_jacobian(9, X, B_TRUE, w, R)
    try:
        return np.diag(np.linalg.inv(J.T @ J))
    except np.linalg.LinAlgError:
        return np.full(9, np.inf)


def entries(W):
    return np.concatenate([np.diag(W), [W[0, 1], W[0, 2], W[1, 2]]])


def one_case(args):
    kind, n, noise_pct, draws = args
    from vnhost.errors import VnhostError
    from vnhost.solver.data import Samples
    from vnhost.solver.fit import fit
    solvers = {"magcc": peers.magcc(), "circuitpython-mag-cal": peers.circuitpython()}
    sigma = noise_pct / 100.0 * R
    rng = np.random.default_rng([COVERAGES.index(kind), n, int(noise_pct * 10)])
    ours, theirs = [], {k: [] for k in solvers}
    bounds, models, refusals, reasons = [], {}, 0, set()
    for _ in range(draws):
        U = directions(kind, n, rng)
        X = (R * U) @ np.linalg.inv(W_TRUE).T + B_TRUE + rng.normal(0, sigma, (n, 3))
        peer = {}
        for name, solve in solvers.items():
            if solve is None:
                continue
            try:
                with np.errstate(all="ignore"):
                    B, W = solve(X, R)
            except Exception:            # a peer that raises returns nothing usable
                B, W = np.full(3, np.nan), np.full((3, 3), np.nan)
            peer[name] = np.concatenate([np.asarray(B, float).ravel() - B_TRUE,
                                         entries(np.asarray(W, float)) - entries(W_TRUE)])
        try:
            solution = fit(Samples(X, units="G"))
        except VnhostError as exc:
            refusals += 1
            reasons.add(str(exc).split(":")[0][:60])
            for name, value in peer.items():
                theirs[name].append((None, value))
            continue
        models[solution.model] = models.get(solution.model, 0) + 1
        W = solution.C * R / solution.radius     # C = W / cbrt(det W), radius = R / cbrt(det W)
        ours.append(np.concatenate([solution.B - B_TRUE, entries(W) - entries(W_TRUE)]))
        bounds.append(crb(U) * sigma ** 2)
        for name, value in peer.items():
            theirs[name].append((len(ours) - 1, value))
    return {"case": (kind, n, noise_pct), "ours": np.array(ours), "bounds": np.array(bounds),
            "theirs": theirs, "models": models, "refusals": refusals, "reasons": sorted(reasons), "draws": draws}


def _rms(errors):
    """RMS error of B (percent of R) and of W (Frobenius: off-diagonal entries count twice)."""
    if len(errors) == 0:
        return math.nan, math.nan
    e = np.asarray(errors, float)
    b = math.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))) / R * 100
    w = math.sqrt(np.mean(np.sum(e[:, 3:6] ** 2, axis=1) + 2 * np.sum(e[:, 6:] ** 2, axis=1)))
    return b, w


def _junk(e):
    return not np.all(np.isfinite(e)) or np.linalg.norm(e[:3]) > JUNK_B or \
        math.sqrt(np.sum(e[3:6] ** 2) + 2 * np.sum(e[6:] ** 2)) > JUNK_W


def rows_for(result):
    kind, n, noise = result["case"]
    case = "{}, N {}, {} %".format(LABEL[kind], n, noise)
    ours = result["ours"]
    b, w = _rms(ours)
    solved = len(ours)
    model_text = ", ".join("model {} x{}".format(m, c) for m, c in sorted(result["models"].items()))
    figure = "B {:.3f} %, C {:.4f}; {}".format(b, w, model_text) if solved else "refused"
    if result["refusals"]:
        figure += "{}refused {}/{}".format("; " if solved else " ", result["refusals"], result["draws"])
    rows = []
    if kind in ("full", "axes") and solved:
        mse = np.mean(ours ** 2, axis=0)
        bound = np.mean(result["bounds"], axis=0)
        rb = math.sqrt(np.mean(mse[:3] / bound[:3]))
        rw = math.sqrt(np.mean(mse[3:] / bound[3:]))
        rows.append(common.Row(1, case, "B, C RMS error / Cramer-Rao: {:.2f}, {:.2f}".format(rb, rw),
                               "the bound of the same samples", max(rb, rw),
                               "<= {:.2f}".format(BOUND_TARGET), max(rb, rw) <= BOUND_TARGET))
    peer_texts, ratios, met = [], [], True
    for name, pairs in result["theirs"].items():
        if not pairs:
            continue
        paired = [e for k, e in pairs if k is not None]
        junk = sum(1 for _, e in pairs if _junk(e))
        pb, pw = _rms(paired) if paired else (math.nan, math.nan)
        short = "magcc" if name == "magcc" else "cp-mag-cal"
        text = "{} B {:.3f} %, C {:.4f}".format(short, pb, pw) if paired else "{} -".format(short)
        if junk:
            text += " (junk {}/{})".format(junk, len(pairs))
        peer_texts.append(text)
        if paired:
            ratio = max(b / pb if pb > 0 else math.inf, w / pw if pw > 0 else math.inf)
            ratios.append(ratio)
            met = met and (b <= pb * 1.001 and w <= pw * 1.001)
        if junk and result["refusals"] < junk and not any(m < 9 for m in result["models"]):
            met = False   # a peer returned junk where vnhost returned a full model (it should not have)
    if not peer_texts:
        peer_texts = ["peers not installed: pip install '.[bench]'"]
        met = None
    if not solved:
        met = None if met is None else all(p for p in [result["reasons"]])
    rows.append(common.Row(1, case, figure, "; ".join(peer_texts),
                           "{:.2f} (vs best peer)".format(max(ratios)) if ratios else "-",
                           "<= every peer" if solved else "refusal with a reason", met))
    if not solved:
        rows[-1] = rows[-1]._replace(figure="refused {}/{}: {}".format(result["refusals"], result["draws"],
                                                                      "; ".join(result["reasons"])))
    return rows


def run(quick=False, draws=None, jobs=None):
    draws = draws or (20 if quick else 200)
    cases = [(kind, n, noise, draws) for kind in COVERAGES for n in (300, 3000) for noise in (0.2, 1.0)]
    jobs = jobs or min(2, multiprocessing.cpu_count())
    if jobs > 1:
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            results = pool.map(one_case, cases, chunksize=1)
    else:
        results = [one_case(c) for c in cases]
    rows = []
    for result in results:
        rows.extend(rows_for(result))
    return rows


if __name__ == "__main__":
    p = common.parser(__doc__)
    p.add_argument("--draws", type=int, default=None, help="draws per case (default 200; 20 with --quick)")
    p.add_argument("--jobs", type=int, default=None, help="processes (default: up to 2)")
    a = p.parse_args()
    out = run(a.quick, a.draws, a.jobs)
    print(common.markdown(out) if a.markdown else common.table(out))
    sys.exit(0)
