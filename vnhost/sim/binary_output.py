"""The simulated VN-100's binary outputs (registers 75-77) and the measurement registers that
clients such as VectorNav's SDK and ``vectornav-vn200`` read beside the ones vnhost uses.

A binary output with AsyncMode on sends a packet (``wire.binary_packet``) every RateDivisor ticks of
the IMU's 800 Hz, whatever ``$VNASY,0`` says (ASY pauses the ASCII output only), from the same
sensor values as the ASCII output. A write that the link's baud rate could not carry together with
what already streams is refused with error 12, as the ASCII output is.
"""

import math

import numpy as np

from . import wire

BINARY_REGISTERS = (75, 76, 77)
MEASUREMENT_REGISTERS = (15, 54, 80, 239)
FACTORY = [0, 0, 0]      # off, no groups


class BinaryOutputs:
    """Registers 75-77 of ``device`` (a SimulatedVN100), their packets and their load on the link."""

    def __init__(self, device):
        self.device = device
        self._next = {}          # register -> (origin, k): packets fall at origin + k * divisor / 800
        self._last_delta = {}    # register -> time of the previous packet (for the delta fields)

    # ---- registers -------------------------------------------------------------------------

    @staticmethod
    def parse(args):
        """The wire fields of a write (AsyncMode, RateDivisor, hex group, hex field masks): a flat
        list, or None when they are not well formed."""
        try:
            mode, divisor = int(args[0]), int(args[1])
            group = int(args[2], 16)
            masks = [int(a, 16) for a in args[3:]]
        except (ValueError, IndexError):
            return None
        if len(masks) != bin(group).count("1") or not 0 <= mode <= 3 or divisor < 0 or group > 0x7F:
            return None
        if mode and divisor < 1:
            return None
        mask_by_group = dict(zip(wire.bits(group), masks))
        if any(m == 0 or m > 0xFFFF for m in masks) or wire.binary_length(group, mask_by_group) is None:
            return None
        return [mode, divisor, group] + masks

    @staticmethod
    def format(values):
        return ["%d" % values[0], "%d" % values[1], "%02X" % values[2]] + ["%04X" % m for m in values[3:]]

    def written(self, reg, now):
        """A register was written (or reloaded): its packets start one period from ``now``."""
        self._next[reg] = (now + self._period(reg), 0)
        self._last_delta[reg] = now

    def reloaded(self, now):
        for reg in BINARY_REGISTERS:
            self.written(reg, now)

    def _period(self, reg):
        values = self.device.regs.get(reg, FACTORY)
        return values[1] / wire.IMU_RATE if values[0] and values[1] else math.inf

    def _length(self, values):
        return wire.binary_length(values[2], dict(zip(wire.bits(values[2]), values[3:]))) or 0

    def load(self, regs=None):
        """Bytes per second the binary outputs send."""
        regs = regs or self.device.regs
        total = 0.0
        for reg in BINARY_REGISTERS:
            values = regs.get(reg, FACTORY)
            if values[0] and values[1] and values[2]:
                total += self._length(values) * wire.IMU_RATE / values[1]
        return total

    # ---- time ------------------------------------------------------------------------------

    def next_time(self):
        """(time, register) of the next packet, (inf, None) when none is due."""
        best, which = math.inf, None
        for reg in BINARY_REGISTERS:
            values = self.device.regs.get(reg, FACTORY)
            if not (values[0] and values[1] and values[2]) or reg not in self._next:
                continue
            origin, k = self._next[reg]
            t = max(origin + k * values[1] / wire.IMU_RATE, self.device._reboot_until)
            if t < best:
                best, which = t, reg
        return best, which

    def emit(self, t, reg):
        d = self.device
        values = d.regs[reg]
        origin, k = self._next[reg]
        self._next[reg] = (origin, k + 1)
        masks = dict(zip(wire.bits(values[2]), values[3:]))
        d._samples.append((t, wire.binary_packet(values[2], masks, self.values(t, reg))))

    def values(self, t, reg=None):
        """The named values of a packet at time t (``wire.BINARY_FIELDS`` names)."""
        d = self.device
        s = d.sample(t)
        last = self._last_delta.get(reg, t) if reg is not None else t
        dt = max(t - last, 0.0)
        if reg is not None:
            self._last_delta[reg] = t
        gyro, accel = np.array(s["gyro"]), np.array(s["accel"])
        return {
            "time_startup": int(round(t * 1e9)), "ypr": s["ypr"], "quat": s["quat"], "gyro": s["gyro"],
            "accel": s["accel"], "imu": tuple(s["accel"]) + tuple(s["gyro"]),
            "mag_pres": tuple(s["mag"]) + (s["temp"][0], s["pressure"][0]),
            "delta": (dt,) + tuple(np.degrees(gyro * dt)) + tuple(accel * dt),
            "ins_status": 0, "mag_uncomp": s["mag_uncomp"], "accel_uncomp": s["accel"], "gyro_uncomp": s["gyro"],
            "temp": s["temp"][0], "pressure": s["pressure"][0], "mag": s["mag"],
        }

    # ---- the measurement registers other clients read ----------------------------------------

    def measurement(self, reg, now, rng):
        """Values of registers 15 (QMR), 54 (IMU), 80 (delta theta and velocity) and 239 (yaw, pitch,
        roll, body acceleration without gravity, rates), or None for another register."""
        d = self.device
        if reg not in MEASUREMENT_REGISTERS:
            return None
        s = d.sample(now, rng)
        if reg == 15:
            return list(s["quat"]) + list(s["mag"]) + list(s["accel"]) + list(s["gyro"])
        if reg == 54:
            return list(s["mag_uncomp"]) + list(s["accel"]) + list(s["gyro"]) + [s["temp"][0], s["pressure"][0]]
        if reg == 80:
            last = getattr(self, "_last_register_delta", 0.0)
            self._last_register_delta = now
            dt = max(now - last, 0.0)
            return [dt] + list(np.degrees(np.array(s["gyro"]) * dt)) + list(np.array(s["accel"]) * dt)
        R = d.motion.state(now)[0]
        body = np.array(s["accel"]) + R.T @ d.world.gravity_ned
        return list(s["ypr"]) + list(body) + list(s["gyro"])
