"""Seeded Monte Carlo of whole calibrations over device behaviours that break vnhost's assumptions.

Each run is ``vnhost calibrate`` as a library call (unattended, virtual time, nothing persisted) on
a fresh device: the simulator with one of the VARIANTS (hand acceleration, fast turning, gyro noise,
bias and scale error, a gyro with the wrong sign or in deg/s, sample jitter and USB lumps, both
kinds of on-board estimator, AN012's three revolutions, car-like motion), or any other engine with
the simulator's interface (``receive``, ``output``, ``next_event`` and a truth), such as a device
model written apart from this code. The truth sits beside each report: the true worst and RMS
heading error of the registers the device holds at the end (23, 44 and 47 as its output applies
them, judged by the device model over attitudes it chooses: ``sim.truth``, or an engine's
``final_truth()``), the prediction that ended collection and verification's bound, so that
``summary`` can say how often the bounds held. A run that did not pass is a miss in every share
``summary`` gives. ``LITERATURE`` is the matrix over the literature's effects (``sim.world``'s
draws). ``python bench/variants.py`` prints it.

A harness of the tests and benchmarks, not of the product: it sits beside the tests (``import
montecarlo`` from tests/, and from bench/ scripts, which put tests/ on their path).
"""

import math
import tempfile

import numpy as np

#: name -> (simulator options, heading target in degrees). AN012's three revolutions get 1.0 deg.
VARIANTS = {
    "tumble": ({}, 0.5),
    "hand-0.3": ({"hand_accel": 0.3}, 0.5),
    "hand-1.0": ({"hand_accel": 1.0}, 0.5),
    "fast-160": ({"turn_rate": 160, "hand_accel": 0.3}, 0.5),
    "fast-300": ({"turn_rate": 300, "hand_accel": 0.3}, 0.5),
    "gyro-poor": ({"gyro_noise": 0.01, "gyro_bias": "0.01,-0.006,0.008", "gyro_scale": 0.03,
                   "hand_accel": 0.3}, 0.5),
    "gyro-sign": ({"gyro_sign": "-1", "hand_accel": 0.3, "pauses": 5}, 0.5),
    "gyro-deg": ({"gyro_units": "deg", "hand_accel": 0.3, "pauses": 5}, 0.5),
    "timing": ({"jitter_ms": 3, "burst_ms": 16, "clock_error": 0.01, "hand_accel": 0.3}, 0.5),
    "gravity-estimator": ({"estimator": "gravity", "hand_accel": 0.3}, 0.5),
    "pauses": ({"pauses": 6, "hand_accel": 0.5}, 0.5),
    "axes": ({"motion": "axes", "hand_accel": 0.3}, 1.0),
}
#: The literature's effects (``vnhost.sim.world`` and ``motion``: each drawn from its published range by
#: the seed), alone and together: name -> (simulator options, heading target in degrees).
_EFFECTS = {"soft_iron": "induced", "gyro_axes": "seed", "gyro_bias_walk": "seed", "accel_bias": "seed",
            "accel_scale": "seed", "mag_delay_ms": "seed", "hard_iron_drift": "seed"}
LITERATURE = {
    "lit-induced": ({"soft_iron": "induced", "hand_accel": 0.3}, 0.5),
    "lit-imu": (dict(_EFFECTS, hand_accel=0.3), 0.5),
    "lit-lever": (dict(_EFFECTS, lever_arm="seed", hand_accel=0.3), 0.5),
    "lit-hand-1.0": (dict(_EFFECTS, lever_arm="seed", hand_accel=1.0), 0.5),
    "lit-fast": (dict(_EFFECTS, lever_arm="seed", turn_rate=160, hand_accel=0.3), 0.5),
    "lit-pauses": (dict(_EFFECTS, lever_arm="seed", pauses=6, hand_accel=0.5), 0.5),
    "lit-axes-30": (dict(_EFFECTS, motion="axes", peak_rate=30, hand_accel=0.3), 1.0),
    "lit-axes-72": (dict(_EFFECTS, motion="axes", peak_rate=72, lever_arm="seed", hand_accel=0.3), 1.0),
    "lit-axes-150": (dict(_EFFECTS, motion="axes", peak_rate=150, hand_accel=0.3), 1.0),
    "lit-gravity-estimator": (dict(_EFFECTS, estimator="gravity", lever_arm="seed", hand_accel=0.3), 0.5),
}

#: variants whose gyro disagrees with the accelerometer: the report must say so
INCONSISTENT_GYRO = ("gyro-sign", "gyro-deg")

#: The same behaviours on the device model written apart from vnhost (tests/independent/vn100.py,
#: from the manual's facts only): name -> (its options, heading target in degrees).
INDEPENDENT = {
    "ind-hand-0.3": ({"hand_accel": 0.3}, 0.5),
    "ind-hand-1.0": ({"hand_accel": 1.0}, 0.5),
    "ind-fast-160": ({"turn_rate": 160}, 0.5),
    "ind-fast-300": ({"turn_rate": 300}, 0.5),
    "ind-gyro-poor": ({"gyro_noise": 0.01, "gyro_bias": 0.01, "gyro_scale": 0.03}, 0.5),
    "ind-gyro-sign": ({"gyro_sign": -1, "pauses": 1}, 0.5),
    "ind-gyro-deg": ({"gyro_units": "deg", "pauses": 1}, 0.5),
    "ind-timing": ({"jitter_ms": 3, "burst_ms": 16, "clock_error": 0.01}, 0.5),
    "ind-gravity-estimator": ({"estimator": "gravity"}, 0.5),
    "ind-pauses": ({"pauses": 1, "hand_accel": 0.5}, 0.5),
    "ind-axes": ({"motion": "axes"}, 1.0),
}


def _url(options):
    return "vnsim://?" + "&".join("{}={}".format(k, v) for k, v in sorted(options.items()))


def calibrate_once(options=None, engine=None, truth=None, calibrate_options=None):
    """One unattended calibration, virtual time. ``engine``: a device engine to use instead of the
    simulator; its ``final_truth()`` (when it has one) gives the true errors of the registers it holds
    at the end, else ``truth(C, B)`` those of the report's solution (a raw-frame C, B). Returns a dict:
    ``report``, ``true`` (the true errors the device ends with; None where nothing could judge them),
    ``collected``, ``truth`` (C, B -> true errors), ``collect_seconds``."""
    from vnhost.device import Device
    from vnhost.procedure.contract import Options
    from vnhost.procedure.runner import Runner
    from vnhost.port import Transport
    from vnhost.urlhandler.protocol_vnsim import Serial
    from vnhost.sim.clock import VirtualClock
    opts = dict(calibrate_options or {})
    opts.setdefault("persist", False)
    with tempfile.TemporaryDirectory() as backups:
        if engine is None:
            device = Device.open(_url(dict(options or {}, speed="max")), lock=False)
            sim = device.serial.sim
            truth = (lambda C, B: sim.truth.errors(C, B)) if truth is None else truth
        else:
            device = Device(Transport(Serial.for_engine(engine, VirtualClock())))
            device.connect()
        with device:
            runner = Runner(device, Options(**opts), backups)
            report = runner.run()
    solution = report.get("solution")
    if engine is None:      # the registers the simulated device holds now, judged at this moment
        from vnhost.sim.pipeline import effective
        held = effective(sim.regs[23], sim.regs[44], sim.regs[47], sim.generation)
        true = sim.truth.errors(*held, t=sim.last_time)
        if report.get("envelope"):    # a vehicle's: judged over its envelope too
            held_json = {"C": held[0].tolist(), "B": held[1].tolist()}
            true = dict(true, over_envelope=over_envelope(sim.world, held_json, report["envelope"]))
    elif hasattr(engine, "final_truth"):
        true = engine.final_truth()
    else:
        true = truth(np.array(solution["C"]), np.array(solution["B"])) if solution else None
    return {"report": report, "true": true, "collected": runner.machine.collected, "truth": truth,
            "collect_seconds": report["phase_seconds"].get("collect")}


def over_envelope(world, solution, envelope):
    """The true heading errors of a report's ``solution`` over the report's ``envelope``."""
    from vnhost.solver.envelope import Envelope
    from vnhost.sim.envelope_truth import envelope_errors
    return envelope_errors(world, np.array(solution["C"]), np.array(solution["B"]), Envelope.from_json(envelope))


def matrix(runs, variants=None, seed0=1, table=None):
    """``runs`` (variant name, options, target, seed) spread evenly over the variants of ``table``
    (VARIANTS, or INDEPENDENT)."""
    table = VARIANTS if table is None else table
    names = list(variants or table)
    for k in range(runs):
        name = names[k % len(names)]
        options, target = table[name]
        seed = seed0 + k
        yield name, dict(options, seed=seed), target, seed


def calibrate_independent(options, model_class, calibrate_options=None):
    """One calibration on an independent model (``model_class``: tests.independent.vn100's
    ``IndependentVN100``, or its literature model ``LiteratureVN100``), judged by its own truth:
    ``final_truth()`` of the registers it ends with where it has one (kept whole as ``final``), else
    ``heading_errors(C, B)`` of the report's solution; ``truth(C, B)`` (for ``oracle_seconds``) is a
    solution's either way."""
    engine = model_class(options)
    def truth(C, B):
        return as_truth(engine.heading_errors(C, B)) or {}
    run = calibrate_once(engine=engine, truth=truth, calibrate_options=calibrate_options)
    run["final"] = run["true"]
    run["true"] = as_truth(run["true"])
    return run


def as_truth(value):
    """An engine's truth as ``{"heading_error_worst_deg", "heading_error_rms_deg"}``: from (worst, rms)
    as ``IndependentVN100.heading_errors`` gives it, a dict with ``worst_deg`` and ``rms_deg`` as the
    literature model's, or a dict already so named; None stays None."""
    if value is None:
        return None
    if isinstance(value, dict):
        if "heading_error_worst_deg" in value:
            return value
        if "worst_deg" in value:
            return {"heading_error_worst_deg": float(value["worst_deg"]), "heading_error_rms_deg": float(value["rms_deg"])}
        return None
    worst, rms = value
    return {"heading_error_worst_deg": float(worst), "heading_error_rms_deg": float(rms)}


def oracle_seconds(run, target, step=1.0):
    """The earliest collection time after which a host fit of the samples so far would have met
    ``target`` in truth: what an all-knowing completion rule would take."""
    from vnhost.errors import VnhostError
    from vnhost.solver.fit import fit
    data = run["collected"]
    if data is None or data.t is None:
        return None
    t = data.t - data.t[0]
    for end in np.arange(4.0, float(t[-1]) + step, step):
        try:
            solution = fit(data.subset(t <= end))
        except VnhostError:
            continue
        if run["truth"](solution.C, solution.B).get("heading_error_worst_deg", math.inf) < target:
            return float(end)
    return None


def row(name, target, run, oracle=False):
    """What one run shows, flat, for tables and tests."""
    r, true = run["report"], run["true"] or None
    v = r.get("verification") or {}
    out = {"variant": name, "target": target, "status": r["status"], "reason": r["reason"],
           "source": r["source"], "true_worst": true["heading_error_worst_deg"] if true else None,
           "true_rms": true["heading_error_rms_deg"] if true else None,
           "predicted": r.get("predicted_heading_error_deg"), "bound": v.get("heading_error_bound_deg"),
           "rotation_deg": (r.get("alignment") or {}).get("rotation_deg"),
           "rotation_composed": r["source"] in ("onboard+gravity",) or bool((r.get("alignment") or {}).get("composed")),
           "gyro_consistent": (r.get("alignment") or {}).get("gyro_consistent"),
           "collect_seconds": run["collect_seconds"]}
    if oracle and true:
        out["oracle_seconds"] = oracle_seconds(run, target)
    return out


def summary(rows):
    """Distributions over the runs that passed, and shares over every run in ``rows`` (from ``row``):
    a run that did not pass (a refusal included) is a miss in "within target" and in coverage."""
    done = [r for r in rows if r["status"] == "passed" and r["true_worst"] is not None]
    def pct(flags):
        flags = list(flags)
        return 100.0 * sum(flags) / len(flags) if flags else math.nan
    def judged(r):
        return r["status"] == "passed" and r["true_worst"] is not None
    worst = np.array([r["true_worst"] for r in done]) if done else np.array([math.nan])
    ratios = [r["collect_seconds"] / r["oracle_seconds"] for r in done if r.get("oracle_seconds")]
    return {
        "runs": len(rows), "passed": sum(r["status"] == "passed" for r in rows),
        "true_worst_median": float(np.median(worst)), "true_worst_p95": float(np.percentile(worst, 95)),
        "true_worst_max": float(np.max(worst)),
        "within_target_pct": pct(judged(r) and r["true_worst"] < r["target"] for r in rows),
        "rms_within_pct": pct(judged(r) and r["true_rms"] < 0.2 * r["target"] / 0.5 for r in rows),
        "predicted_covers_pct": pct(judged(r) and r["predicted"] is not None and r["predicted"] >= r["true_worst"]
                                    for r in rows),
        "bound_covers_pct": pct(judged(r) and r["bound"] is not None and r["bound"] >= r["true_worst"] for r in rows),
        "bound_max": max((r["bound"] for r in done if r["bound"] is not None), default=math.nan),
        "rotation_composed_max_deg": max((r["rotation_deg"] for r in done if r["rotation_composed"]), default=0.0),
        "time_over_oracle_median": float(np.median(ratios)) if ratios else math.nan,
        "time_over_oracle_max": float(np.max(ratios)) if ratios else math.nan,
    }
