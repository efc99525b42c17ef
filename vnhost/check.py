"""Health check: how good is the calibration in place, judged from the output while the device moves.

Nothing is written: the check reads registers 23, 44 and 47 for the record, then listens to the
magnetometer as the device outputs it (compensated by whatever calibration is in place) and measures
it with the verification metrics of ``vnhost.solver.metrics``: the norm's spread, the dip angle's
spread, the heading error those allow. With the ASCII output off, a binary output (registers 75-77)
that carries the compensated magnetometer is listened to instead; where neither carries it, the
check polls register 20 (a read changes nothing either).

The verdict, in this order:

- ``not_enough_motion``: the field direction, in the device's frame, moved through less than
  ``MIN_SWEEP_DEG`` (a parked vehicle). A still device has a flat norm whatever its calibration, so
  this is never reported as healthy;
- ``degraded``: the norm's half-range or the dip's spread is past its limit (the one pass rule of
  ``procedure.validation.verdict``, which calibrate's verification uses too);
- ``healthy`` otherwise.

With enough coverage the residual hard iron (the centre of a sphere through the compensated output)
is reported too, and as a percentage of the field (``residual_hard_iron_pct``; both null where not
computed): it is what drift looks like, and ``vnhost history`` follows it.
"""

import numpy as np

from .binary import carries
from .errors import NoResponseError
from .procedure.limits import DEFAULT_MAX_DIP_SPREAD_DEG, DEFAULT_MAX_NORM_VARIATION_PCT
from .procedure.validation import reported, verdict
from .procedure.vehicle import check_vehicle
from .protocol import COMPENSATED_MAG_TYPES
from .record import collect
from .registers import (BINARY_OUTPUTS, AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal,
                        MagAccelRates, MagCalControl, MagCompensation)
from .solver.coverage import MIN_SWEEP_DEG, coverage, sweep_deg
from .solver.data import Samples
from .solver.ellipsoid import sphere_seed
from .solver.metrics import verify

MIN_SAMPLES = 50             # samples needed, besides MIN_SWEEP_DEG of turning, to judge
MIN_RESIDUAL_GRID_PCT = 15.0  # coverage of the 100-cell grid for a sphere fit of the residual hard iron
POLL_INTERVAL = 0.02         # seconds between reads of register 20 when polling


def judge(samples, max_norm_variation=DEFAULT_MAX_NORM_VARIATION_PCT, max_dip_spread=DEFAULT_MAX_DIP_SPREAD_DEG,
          gyro_consistent=None, bound=None):
    """The check's verdict and figures for ``samples`` of the compensated output (a dict). ``bound``:
    the heading bound of the metrics, where not the whole sphere's (a vehicle's envelope)."""
    X = np.asarray(samples.mag, float)
    out = {"samples": int(len(X)), "sweep_deg": sweep_deg(X), "verification": None, "coverage": None,
           "residual_hard_iron": None, "residual_hard_iron_pct": None,
           "limits": {"max_norm_variation_pct": max_norm_variation, "max_dip_spread_deg": max_dip_spread,
                      "min_sweep_deg": MIN_SWEEP_DEG}}
    if len(X) < MIN_SAMPLES or out["sweep_deg"] < MIN_SWEEP_DEG:
        out.update(status="not_enough_motion", message=(
            "not enough motion to judge the calibration: the field turned {:.1f} deg in the device's frame "
            "over {} samples (at least {:.0f} deg and {} samples are needed); turn or drive the device "
            "during the check".format(out["sweep_deg"], len(X), MIN_SWEEP_DEG, MIN_SAMPLES)))
        return out
    m = verify(samples, max_norm_variation=max_norm_variation, gyro_consistent=gyro_consistent)
    if bound is not None:
        m["heading_error_bound_deg"] = bound(m)
    cov = coverage(X, np.zeros(3))
    judged = verdict(m, max_norm_variation, max_dip_spread)
    out["verification"] = reported(m, cov["grid_filled_pct"], judged.passed)     # the shape calibrate's has
    out["coverage"] = {"bins_filled": cov["bins_filled"], "grid_filled_pct": cov["grid_filled_pct"]}
    if cov["grid_filled_pct"] >= MIN_RESIDUAL_GRID_PCT:
        centre = sphere_seed(X)[0]
        out["residual_hard_iron"] = [float(v) for v in centre]
        out["residual_hard_iron_pct"] = 100.0 * float(np.linalg.norm(centre)) / max(1e-12, m["norm_median"])
    problems = []
    if not judged.norm_ok:
        problems.append("the norm varies by {:.2f} % (half-range net of the magnetometer's noise), limit {} %".format(
            m["norm_half_range_net_pct"], max_norm_variation))
    if not judged.dip_ok:
        problems.append("the dip angle spreads by {:.2f} deg, limit {} deg".format(m["dip_spread_deg"], max_dip_spread))
    if problems:
        out.update(status="degraded", message="the calibration has degraded: " + "; ".join(problems) +
                   " (heading error up to {:.1f} deg); recalibrate".format(m["heading_error_bound_deg"]))
    else:
        out.update(status="healthy", message="healthy: the norm varies by {:.2f} % (half-range), heading error "
                   "bound {:.2f} deg".format(m["norm_half_range_pct"], m["heading_error_bound_deg"]))
    return out


def listen(device, seconds, progress=None):
    """Samples of the output as it is, for ``seconds`` of the device's clock; nothing is written."""
    ador = device.read_register(AsyncDataOutputType).ador
    rate = device.read_register(AsyncDataOutputFrequency).rate
    if ador in COMPENSATED_MAG_TYPES and rate:
        t, mag, accel, gyro = collect(device, seconds, progress)
        return Samples(mag, t, accel, gyro, units="G"), "asynchronous output (register 6 = {}, {} Hz)".format(ador, rate)
    if not (ador and rate):   # ASCII off: a binary output (registers 75-77) may carry the compensated field
        for cls in BINARY_OUTPUTS:
            value = device.read_optional(cls)
            if value is not None and carries(value, "mag"):
                t, mag, accel, gyro = collect(device, seconds, progress, binary_rate=value.rate())
                return Samples(mag, t, accel, gyro, units="G"), "binary output (register {}, {:.0f} Hz)".format(
                    cls.id, value.rate())
    return _poll(device, seconds, progress), "polling register 20 (the asynchronous output carries no " \
                                             "compensated magnetometer)"


def _poll(device, seconds, progress):
    clock = device.clock
    start = clock.now()
    t, mag, accel, gyro = [], [], [], []
    last = start
    while clock.now() - start < seconds:
        value = device.read_register(MagAccelRates)
        t.append(clock.now() - start)
        mag.append(value.mag)
        accel.append(value.accel)
        gyro.append(value.gyro)
        if progress is not None and clock.now() - last >= 0.5:
            last = clock.now()
            progress(clock.now() - start, mag)
        clock.sleep(POLL_INTERVAL)
    if not mag:
        raise NoResponseError("no magnetometer readings")
    return Samples(np.array(mag, float), np.array(t, float), np.array(accel, float), np.array(gyro, float),
                   units="G")


def check(device, seconds=60.0, max_norm_variation=DEFAULT_MAX_NORM_VARIATION_PCT,
          max_dip_spread=DEFAULT_MAX_DIP_SPREAD_DEG, progress=None, with_samples=False, reference=None):
    """Run the health check on an open device; returns the report (a dict), and with
    ``with_samples`` the samples too. Changes nothing. On a vehicle (``procedure.vehicle``) the
    heading bound is over the envelope its motion showed, and ``reference`` (the local field) is
    what the dip is held against."""
    info = device.info or device.identify()
    registers = {str(cls.id): device.read_register(cls).to_dict()
                 for cls in (MagCompensation, MagCalControl, CalculatedMagCal)}
    samples, heard = listen(device, seconds, progress)
    judged, gyro_consistent, envelope, bound = check_vehicle(samples, reference)   # a vehicle's: its lean out
    out = judge(judged, max_norm_variation, max_dip_spread, gyro_consistent, bound)
    out.update(envelope=envelope, reference=None if reference is None else reference.to_json())
    out.update(kind="check", serial_number=info.serial_number, firmware=info.firmware, model=info.model,
               seconds=float(seconds), input=heard, registers=registers)
    return (out, samples) if with_samples else out
