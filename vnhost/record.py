"""Recording raw magnetometer samples from a device, leaving its registers as they were.

For the recording, register 23 is set to identity and HSIOutput to "register 23 only", so that the
samples are the field as the sensor reports it with no user compensation and no on-board solution;
the asynchronous output is set to a type that carries the magnetometer and the accelerometer if it
does not already. Everything touched is backed up first and written back afterwards, on failure
and on Ctrl-C or SIGTERM too, each verified by read-back.
"""

import logging

import numpy as np

from .registers import (AsyncDataOutputFrequency, AsyncDataOutputType, HsiOutput, MagCalControl,
                        MagCompensation)

log = logging.getLogger(__name__)

#: Async types whose lines carry the magnetometer and the accelerometer (VNIMU's field is after
#: register 23 and before register 47, which is what a recording with register 23 at identity wants).
WITH_MAG_AND_ACCEL = {8: "QMR", 13: "MAR", 14: "YMR", 19: "IMU"}
RECORD_TYPE = 14
RECORD_RATE = 40


class RawOutput:
    """Context manager: the device outputs the raw field while inside; restored on the way out."""

    def __init__(self, device):
        self.device = device
        self.saved = []

    def __enter__(self):
        d = self.device
        generation = d.generation or d.identify().generation
        reg23 = d.read_register(MagCompensation)
        reg44 = d.read_register(MagCalControl)
        ador = d.read_register(AsyncDataOutputType)
        rate = d.read_register(AsyncDataOutputFrequency)
        self.saved = [reg23, reg44, ador, rate]
        try:
            if reg23 != MagCompensation():
                d.write_register(MagCompensation())
            wanted = reg44.replace(generation, output=HsiOutput.REGISTER_23)
            if wanted != reg44:
                d.write_register(wanted)
            if ador.ador not in WITH_MAG_AND_ACCEL:
                d.write_register(AsyncDataOutputType(RECORD_TYPE, ador.port))
            if rate.rate == 0:
                d.write_register(AsyncDataOutputFrequency(RECORD_RATE, rate.port))
        except BaseException:
            self.restore()
            raise
        return self

    def restore(self):
        """Write back whatever differs from the backup; every register is tried even if one fails."""
        first_error = None
        for value in self.saved:
            try:
                if self.device.read_register(type(value)) != value:
                    self.device.write_register(value)
                    log.info("restored register %d", type(value).id)
            except Exception as exc:  # keep restoring the others
                first_error = first_error or exc
        if first_error is not None:
            raise first_error

    def __exit__(self, *exc):
        self.restore()


def collect(device, seconds, progress=None):
    """Read asynchronous messages for ``seconds`` of the device's clock: (t, mag, accel, gyro) arrays.

    ``progress(elapsed, mags)`` is called now and then."""
    from .errors import NoResponseError
    clock = device.clock
    device.async_messages.clear()
    start = clock.now()
    t, mag, accel, gyro = [], [], [], []
    last_report = start
    while clock.now() - start < seconds:
        message = device.read_async(timeout=2.0)
        if message is None:
            raise NoResponseError("the device stopped sending asynchronous output")
        values = message.values
        if "mag" not in values:
            continue
        t.append(message.time - start)
        mag.append(values["mag"])
        accel.append(values.get("accel", (np.nan,) * 3))
        gyro.append(values.get("gyro", (np.nan,) * 3))
        if progress is not None and clock.now() - last_report >= 0.5:
            last_report = clock.now()
            progress(clock.now() - start, mag)
    from .solver.data import regular_times
    t = list(regular_times(t, device.read_register(AsyncDataOutputFrequency).rate or None))
    accel = np.array(accel, float) if accel else np.zeros((0, 3))
    gyro = np.array(gyro, float) if gyro else np.zeros((0, 3))
    return (np.array(t, float), np.array(mag, float).reshape(-1, 3),
            accel if np.all(np.isfinite(accel)) else None, gyro if np.all(np.isfinite(gyro)) else None)


def record(device, seconds, progress=None):
    """Samples of the raw field for ``seconds``, and the header lines that say how they were taken."""
    from .solver.data import Samples
    with RawOutput(device) as raw:
        t, mag, accel, gyro = collect(device, seconds, progress)
        reg23, reg44 = raw.saved[0], raw.saved[1]
    info = device.info
    header = {
        "model": info.model, "firmware": info.firmware, "serial_number": info.serial_number,
        "compensation": "none: register 23 set to identity and HSIOutput to register 23 only for the "
                        "recording, then restored",
        "register_23_before": " ".join("%.6g" % v for v in reg23.flat()),
        "register_44_before": " ".join(str(v) for v in reg44.flat()),
    }
    return Samples(mag, t, accel, gyro, units="G", meta=header), header
