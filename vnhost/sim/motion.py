"""Motion scripts: smooth attitude trajectories at the calm rates of a person turning a device.

A script gives the body-to-NED attitude as a function of the time since it started. Before it starts
(by default: until the on-board estimator is reset, as a person starts turning when told to) the
device holds the script's first pose; a hand-held device also sways by a few degrees all the time,
and the hand's small linear accelerations (a few tenths of m/s^2) reach the accelerometer.

Variants that break a calibrator's assumptions: ``turn_rate`` runs the script faster or slower (its
mean turning rate in deg/s; each script knows its own), ``hand_accel`` replaces the default jiggle by
seeded hand-like linear acceleration of that RMS per axis (m/s^2, many sinusoids between 0.2 and 2
Hz), ``pauses`` holds the device still for PAUSE_SECONDS every that many seconds (still moments),
``lever_arm`` puts the sensor that many metres from the point the hand turns it about (the wrist:
a hand-held device sits 10-30 cm from it), in a seeded direction of the body: the sensor then moves
on a sphere about the wrist, and its acceleration (centripetal and tangential, with the sway's) is
the second derivative of that very position, ``peak_rate`` sets the peak turning rate (deg/s) of
``axes`` (AN012's three revolutions; 30-150 deg/s is what a person does with it).

``tumble`` covers the sphere; ``axes`` is AN012's complete revolution about each principal axis in
turn; ``planar`` is a car (yaw, a few degrees of tilt); ``hemisphere`` never turns the device past
its side; ``still`` sits on a table; ``boat``, ``car`` and ``parked`` are vehicles
(``vnhost.sim.vehicles``: any heading, turns both ways, tilts within a band); ``file:PATH`` replays timestamped quaternions (``t x y z w``
per line, scalar last as the VN-100 prints it; ``#`` starts a comment).
"""

import math

import numpy as np

from ..errors import ConfigError
from ..geometry import matrix_from_quaternion, matrix_from_ypr, quaternion_from_matrix, rotation_vector

NAMES = ("tumble", "axes", "planar", "hemisphere", "still", "boat", "car", "ship", "parked")
RAMP_SECONDS = 1.0
PAUSE_SECONDS = 1.5               # a still moment, with ``pauses``
PAUSE_HAND = 0.1                  # the hand's acceleration while holding still, as a fraction
HAND_BAND_HZ = (0.2, 2.0)         # where a hand's linear acceleration has its power
HAND_TONES = 24


def _smoothstep(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


class Motion:
    """Base: ``pose(tau)`` is the script; ``state(t)`` adds the start time, sway and the hand."""

    held = True          # sways and jiggles like a device in a person's hands
    nominal_rate_dps = 60.0   # the script's mean turning rate

    peak_over_mean = 1.0      # the script's peak turning rate over its mean (``peak_rate``)

    def __init__(self, start=None, turn_rate=None, hand_accel=None, pauses=0.0, seed=0, lever_arm=None,
                 peak_rate=None):
        self.start = start
        self.speedup = 1.0 if not turn_rate else float(turn_rate) / self.nominal_rate_dps
        if peak_rate:
            self.speedup = float(peak_rate) / (self.nominal_rate_dps * self.peak_over_mean)
        self.pauses = float(pauses or 0.0)
        self.lever = np.zeros(3)
        if lever_arm and self.held:
            direction = np.random.default_rng([int(seed), 104729]).normal(size=3)
            self.lever = float(lever_arm) * direction / np.linalg.norm(direction)
        self.hand = None
        if hand_accel is not None and self.held:
            rng = np.random.default_rng([int(seed), 7919])
            f = rng.uniform(HAND_BAND_HZ[0], HAND_BAND_HZ[1], (3, HAND_TONES))
            phase = rng.uniform(0.0, 2 * math.pi, (3, HAND_TONES))
            weight = rng.uniform(0.5, 1.0, (3, HAND_TONES))
            # sum of tones of amplitude a_k: RMS sqrt(sum a_k^2 / 2)
            amp = weight * float(hand_accel) / np.sqrt((weight ** 2).sum(axis=1, keepdims=True) / 2.0)
            self.hand = (2 * math.pi * f, phase, amp)

    def start_at(self, t):
        """Start the script at t unless it has started already (the estimator reset does this)."""
        if self.start is None:
            self.start = t

    def pose(self, tau):
        raise NotImplementedError

    def _script_time(self, t):
        """Seconds into the script: a person takes about a second to get up to speed."""
        if self.start is None or t <= self.start:
            return 0.0
        s = t - self.start
        if self.pauses > 0:  # the script stands still for PAUSE_SECONDS at the end of every period
            period = self.pauses + PAUSE_SECONDS
            whole, part = divmod(s, period)
            s = whole * self.pauses + min(part, self.pauses)
        s = s - RAMP_SECONDS * (1.0 - math.exp(-s / RAMP_SECONDS))
        return s * self.speedup

    def _paused(self, t):
        if self.pauses <= 0 or self.start is None or t <= self.start:
            return False
        return (t - self.start) % (self.pauses + PAUSE_SECONDS) > self.pauses

    def _attitude(self, t):
        R = self.pose(self._script_time(t))
        if self.held:
            sway = 0.07 * np.array([math.sin(0.31 * t), math.sin(0.47 * t + 1.0), math.sin(0.23 * t + 2.0)])
            R = R @ rotation_vector(sway)
        return R

    def state(self, t):
        """(R, omega in body rad/s, linear acceleration in NED m/s^2, position in metres)."""
        R = self._attitude(t)
        dt = 1e-3
        after, before = self._attitude(t + dt), self._attitude(t - dt)
        W = R.T @ (after - before) / (2 * dt)
        omega = (0.5 * (W[2, 1] - W[1, 2]), 0.5 * (W[0, 2] - W[2, 0]), 0.5 * (W[1, 0] - W[0, 1]))
        if not self.held:
            return R, omega, np.zeros(3), np.zeros(3)
        if self.hand is not None:
            w, phase, a = self.hand
            if self._paused(t):
                a = a * PAUSE_HAND
            s = np.sin(w * t + phase)
            accel, position = np.sum(a * s, axis=1), -np.sum(a / (w * w) * s, axis=1)
        else:
            amp, w = 0.06, np.array([1.9, 2.3, 1.6])
            phase = w * t + np.array([0.0, 1.0, 2.0])
            position = amp * np.sin(phase)
            accel = -amp * w * w * np.sin(phase)
        if self.lever.any():
            # the sensor at R lever from the wrist: its acceleration is that position's second derivative
            position = position + R @ self.lever
            accel = accel + (after - 2.0 * R + before) @ self.lever / (dt * dt)
        return R, omega, accel, position


class Tumble(Motion):
    def pose(self, tau):
        # yaw and roll turn on, pitch swings +-80 degrees: about 60 degrees/s on average
        return matrix_from_ypr(0.35 * tau + 0.3, 1.4 * math.sin(0.61 * tau), 0.9 * tau)


class Axes(Motion):
    """A full turn about body x, then y, then z, 8 s each with a second's pause between; repeats."""

    TURN, PAUSE = 8.0, 1.0
    nominal_rate_dps = 40.0
    peak_over_mean = 1.5 * 360.0 / 8.0 / 40.0   # smoothstep's peak is 1.5 x its mean: 67.5 deg/s

    def pose(self, tau):
        cycle = 3 * (self.TURN + self.PAUSE)
        local = tau % cycle
        axis = int(local // (self.TURN + self.PAUSE))
        angle = 2 * math.pi * _smoothstep((local - axis * (self.TURN + self.PAUSE)) / self.TURN)
        v = np.zeros(3)
        v[axis] = angle
        return matrix_from_ypr(0.3, 0.0, 0.0) @ rotation_vector(v)


class Planar(Motion):
    held = False

    def pose(self, tau):
        return matrix_from_ypr(0.5 * tau + 0.3, 0.05 * math.sin(0.7 * tau), 0.06 * math.sin(0.5 * tau + 1.0))


class Hemisphere(Motion):
    def pose(self, tau):
        return matrix_from_ypr(0.55 * tau + 0.3, 0.75 * math.sin(0.41 * tau), 0.75 * math.sin(0.27 * tau + 0.5))


class Still(Motion):
    held = False

    def pose(self, tau):
        return matrix_from_ypr(0.5, 0.0, 0.0)


class FromFile(Motion):
    """Timestamped quaternions, interpolated (normalised linear blend between neighbours)."""

    def __init__(self, path, start=None, **variants):
        super().__init__(start, **variants)
        rows = []
        try:
            with open(path) as f:
                for number, line in enumerate(f, 1):
                    text = line.split("#")[0].replace(",", " ").split()
                    if not text:
                        continue
                    if len(text) != 5:
                        raise ConfigError("{}:{}: expected 't x y z w'".format(path, number))
                    rows.append([float(v) for v in text])
        except OSError as exc:
            raise ConfigError("cannot read motion file {}: {}".format(path, exc)) from None
        except ValueError:
            raise ConfigError("{}: not a number on line {}".format(path, number)) from None
        if not rows:
            raise ConfigError("motion file {} has no samples".format(path))
        data = np.array(sorted(rows))
        self.times, self.quats = data[:, 0] - data[0, 0], data[:, 1:]
        for i in range(1, len(self.quats)):  # keep neighbours on the same hemisphere
            if np.dot(self.quats[i], self.quats[i - 1]) < 0:
                self.quats[i] = -self.quats[i]

    def pose(self, tau):
        i = int(np.searchsorted(self.times, tau))
        if i <= 0:
            return matrix_from_quaternion(self.quats[0])
        if i >= len(self.times):
            return matrix_from_quaternion(self.quats[-1])
        t0, t1 = self.times[i - 1], self.times[i]
        f = (tau - t0) / (t1 - t0) if t1 > t0 else 0.0
        return matrix_from_quaternion((1 - f) * self.quats[i - 1] + f * self.quats[i])


def write_motion_file(path, motion, seconds, rate=20.0):
    """Record a motion as a ``file:`` script (used by tests and to hand-edit a trajectory)."""
    with open(path, "w") as f:
        f.write("# t x y z w\n")
        for k in range(int(seconds * rate) + 1):
            t = k / rate
            x, y, z, w = quaternion_from_matrix(motion.pose(t))
            f.write("%.4f %.9f %.9f %.9f %.9f\n" % (t, x, y, z, w))
