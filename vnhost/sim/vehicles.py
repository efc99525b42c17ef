"""Vehicles as motions: a boat, a car, a ship, and a parked vehicle (``motion=boat``, ``car``, ``ship``, ``parked``).

A vehicle is never tumbled: it goes round every heading in turns while its roll and pitch stay
within a band (the envelope a calibration from its motion is valid over). It moves whether or not
anyone told it to: the motion runs from the simulator's start unless ``motion_start`` gives a time.

How it turns (the variants, ``vnhost.sim.options``):
- ``turns``: ``both`` (slow swings of heading through every heading, turning one way then the
  other), ``right`` or ``left`` (circles the same way round, as the manuals of boats' heading
  sensors ask: two full circles, or 540 deg without changing direction);
- ``turn_rate``: its mean turn rate, deg/s (0.2 for a large ship to 45 for a car; none: its own);
- ``speed_mps``: its speed through the water or over the ground (none: its own).

Under way in a turn the vehicle accelerates towards the turn's centre, speed times the rate its
course turns (``state``): the accelerometer's vertical leans by that over g (a car at 3 m/s turning
20 deg/s: 1.05 m/s^2, 6 deg; a boat at 3 knots turning 3 deg/s: 0.08 m/s^2, 0.5 deg). A car's
course is its heading (its tyres do not slip sideways), so its steering's wobble reaches the
accelerometer too; a boat's and a ship's course is the steady part of the heading: the yaw the
waves add turns the hull, not its course. In a turn a car's body rolls outwards and a boat heels
inwards (``ROLL_PER_ACCEL``). On top: waves (roll, pitch and yaw as tones) or bumps; on a boat the
sensor's swing about the roll centre below it (``LEVER``) reaches the accelerometer too.

- ``boat``: roll within +-15 deg at about 7 s, pitch within +-7 deg at about 5 s (two incommensurate
  tones each), 2 m/s, 6 deg/s, turning both ways;
- ``car``: roll and pitch within +-5 deg (road slopes, bumps), 3 m/s, 12 deg/s, both ways;
- ``ship``: roll within +-5 deg at 12 s, pitch within +-2 deg, 6 m/s, 0.5 deg/s, one way (right);
- ``parked``: a fixed attitude, a little off level.

``make_motion`` makes any motion by name, a person's (``motion``) or a vehicle's: it lives here, the
module that knows both.
"""

import math

import numpy as np

from ..geometry import matrix_from_ypr
from ..errors import ConfigError
from .motion import NAMES, RAMP_SECONDS, Axes, FromFile, Hemisphere, Motion, Planar, Still, Tumble

TWO_PI = 2.0 * math.pi
LEVER_M = 0.5                 # the boat's sensor this far above its roll centre (metres)
TURNS = ("both", "right", "left")


def _tones(tau, tones, rate=False):
    """A sum of tones (amplitude, period, phase) at ``tau``, or its rate of change."""
    if rate:
        return sum(a * TWO_PI / p * math.cos(TWO_PI * tau / p + ph) for a, p, ph in tones)
    return sum(a * math.sin(TWO_PI * tau / p + ph) for a, p, ph in tones)


class Vehicle(Motion):
    """Heading from the turns (``turns``, ``turn_rate``) plus the waves' yaw; pitch and roll as sums
    of tones (amplitude in radians, period in seconds, phase) plus the roll of turning."""

    held = False
    nominal_rate_dps = 6.0        # mean turn rate, deg/s
    TURNS = "both"
    SWING = ((3.5, 150.0, 0.0),)  # turning both ways: the heading's swing at the nominal rate
    YAW, PITCH, ROLL = (), (), () # the waves' (or the road's) yaw, pitch and roll
    SPEED = 0.0                   # m/s forward
    LEVER = 0.0                   # metres above the roll centre
    COURSE_WOBBLES = False        # the waves' yaw turns the course too (a car's steering), not only the hull
    ROLL_PER_ACCEL = 0.0          # rad of roll per m/s^2 of the turn's acceleration (to the right, positive)

    def __init__(self, start=None, speed_mps=None, turns=None, turn_rate=None, **variants):
        super().__init__(0.0 if start is None else start, **variants)
        self.speedup = 1.0        # the waves keep their periods; the turns have their own rate
        self.rate = math.radians(float(turn_rate) if turn_rate else self.nominal_rate_dps)
        self.speed = self.SPEED if speed_mps is None else float(speed_mps)
        self.turns = turns or self.TURNS
        # both ways: the swing's period scaled so that its mean |rate| is the rate asked for
        peak = sum(abs(a) * TWO_PI / p for a, p, _ in self.SWING)
        self.swing_scale = (self.rate * math.pi / 2.0) / peak if peak else 0.0

    def _course(self, tau, rate=False):
        """The heading's steady part (the course while it turns), or its rate of change."""
        if self.turns == "both":
            k = self.swing_scale
            return (k if rate else 1.0) * _tones(k * tau, self.SWING, rate) + (0.0 if rate else 0.3)
        sign = 1.0 if self.turns == "right" else -1.0
        # the ramp the script time has: d tau / d s = 1 - exp(-s / RAMP), small effect, ignored in the rate
        return sign * self.rate * (1.0 if rate else tau) + (0.0 if rate else 0.3)

    def course_rate(self, tau):
        out = self._course(tau, rate=True)
        return out + _tones(tau, self.YAW, rate=True) if self.COURSE_WOBBLES else out

    def turn_accel(self, tau):
        """The turn's acceleration towards its centre (m/s^2; positive to the right)."""
        return self.speed * self.course_rate(tau)

    def pose(self, tau):
        roll = _tones(tau, self.ROLL) + self.ROLL_PER_ACCEL * self.turn_accel(tau)
        return matrix_from_ypr(self._course(tau) + _tones(tau, self.YAW), _tones(tau, self.PITCH), roll)

    def _position(self, t):
        """Where the sensor is (NED, metres) relative to where the hull's centre would be: the lever arm."""
        return self._attitude(t) @ np.array([0.0, 0.0, -self.LEVER])

    def state(self, t):
        R, omega, _, _ = super().state(t)
        tau = self._script_time(t)
        course = self._course(tau) + (_tones(tau, self.YAW) if self.COURSE_WOBBLES else 0.0)
        ramp = 1.0 - math.exp(-(t - self.start) / RAMP_SECONDS) if self.start is not None and t > self.start else 0.0
        linear = self.turn_accel(tau) * ramp * np.array([-math.sin(course), math.cos(course), 0.0])
        if not self.LEVER:
            return R, omega, linear, np.zeros(3)
        dt = 1e-2
        here = self._position(t)
        return R, omega, linear + (self._position(t + dt) - 2 * here + self._position(t - dt)) / dt ** 2, here

    def tilt_range(self, seconds=600.0):
        """(roll, pitch) half-ranges and centres (radians) the motion takes over its first ``seconds``."""
        taus = np.arange(0.0, seconds, 0.05)
        roll = np.array([_tones(tau, self.ROLL) + self.ROLL_PER_ACCEL * self.turn_accel(tau) for tau in taus])
        pitch = np.array([_tones(tau, self.PITCH) for tau in taus])
        return (float(np.ptp(roll)) / 2.0, float(np.ptp(pitch)) / 2.0,
                float(roll.max() + roll.min()) / 2.0, float(pitch.max() + pitch.min()) / 2.0)


class Boat(Vehicle):
    SWING = ((3.5, 150.0, 0.0),)
    YAW = ((0.03, 8.3, 0.4), (0.015, 12.7, 2.1))             # the waves' yaw, +-2.6 deg
    ROLL = ((0.20, 7.0, 0.0), (0.06, 11.3, 1.0))           # at most 14.9 deg
    PITCH = ((0.09, 5.0, 0.5), (0.03, 8.1, 2.0))           # at most 6.9 deg
    SPEED = 2.0
    LEVER = LEVER_M
    ROLL_PER_ACCEL = 0.02                                  # heels into the turn, 1.1 deg per m/s^2


class Car(Vehicle):
    SWING = ((4.0, 90.0, 0.0),)
    YAW = ((0.012, 5.3, 0.0), (0.006, 2.9, 1.1))           # the steering's wobble, +-1 deg
    ROLL = ((0.06, 9.0, 0.0), (0.025, 3.7, 1.3))            # at most 4.9 deg
    PITCH = ((0.05, 13.0, 1.0), (0.035, 4.3, 0.2))          # at most 4.9 deg
    SPEED = 3.0
    nominal_rate_dps = 12.0
    COURSE_WOBBLES = True
    ROLL_PER_ACCEL = -0.008                                # body roll outwards, 0.46 deg per m/s^2


class Ship(Vehicle):
    TURNS = "right"
    YAW = ((0.01, 10.0, 0.0),)                              # +-0.6 deg
    ROLL = ((0.07, 12.0, 0.0), (0.02, 17.3, 1.0))           # at most 5.2 deg
    PITCH = ((0.025, 8.0, 0.5), (0.01, 6.1, 2.0))           # at most 2.0 deg
    SPEED = 6.0
    nominal_rate_dps = 0.5
    ROLL_PER_ACCEL = -0.05                                 # heels outwards, 2.9 deg per m/s^2


class Parked(Vehicle):
    def pose(self, tau):
        return matrix_from_ypr(0.5, 0.02, -0.015)

    def state(self, t):
        R, omega, _, _ = Motion.state(self, t)
        return R, omega, np.zeros(3), np.zeros(3)

    def tilt_range(self):
        return 0.0, 0.0, 0.0, 0.0


VEHICLES = {"boat": Boat, "car": Car, "ship": Ship, "parked": Parked}


def vehicle_variants(options):
    """The variants only a vehicle takes (``turns``, ``speed_mps``) from the simulator's options."""
    if options.get("motion") not in VEHICLES:
        return {}
    return {"turns": options.get("turns"), "speed_mps": options.get("speed_mps")}


def make_motion(name, start=None, **variants):
    """A motion by name (``tumble``, ..., ``file:PATH``); ``start`` None means at the estimator reset;
    ``variants``: ``turn_rate``, ``hand_accel``, ``pauses``, ``seed``, ``lever_arm``, ``peak_rate``
    (see the module docstring)."""
    classes = dict({"tumble": Tumble, "axes": Axes, "planar": Planar, "hemisphere": Hemisphere, "still": Still},
                   **VEHICLES)
    if name.startswith("file:"):
        return FromFile(name[5:], start, **variants)
    if name not in classes:
        raise ConfigError("unknown motion {!r} (known: {}, file:PATH)".format(name, ", ".join(NAMES)))
    return classes[name](start, **variants)
