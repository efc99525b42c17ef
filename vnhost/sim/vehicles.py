"""Vehicles as motions: a boat, a car, and a parked vehicle (``motion=boat``, ``car``, ``parked``).

A vehicle is never tumbled: it goes round every heading in slow turns both ways while its roll
and pitch stay within a band (the envelope a calibration from its motion is valid over). It moves
whether or not anyone told it to: the motion runs from the simulator's start unless
``motion_start`` gives a time. Its accelerometer sees gravity plus the centripetal acceleration of
its turns (forward speed times yaw rate) and, on a boat, the sensor's swing about the roll centre
below it (``LEVER_M``): what makes a vehicle's vertical harder to know than a table's.

- ``boat``: roll within +-15 deg at about 7 s, pitch within +-7 deg at about 5 s (two incommensurate
  tones each, so the pairs of roll and pitch fill the band), yaw swinging through +-200 deg over
  150 s (every heading, turns both ways, at up to 8 deg/s), 2 m/s;
- ``car``: roll and pitch within +-5 deg (body roll in turns, road slopes), yaw through +-230 deg
  over 90 s (up to 16 deg/s), 3 m/s;
- ``parked``: a fixed attitude, a little off level.
"""

import math

import numpy as np

from ..geometry import matrix_from_ypr
from .motion import Motion

TWO_PI = 2.0 * math.pi
LEVER_M = 0.5                 # the sensor this far above the boat's roll centre (metres)


def _tones(tau, tones):
    return sum(a * math.sin(TWO_PI * tau / period + phase) for a, period, phase in tones)


class Vehicle(Motion):
    """Yaw, pitch and roll as sums of tones (amplitude in radians, period in seconds, phase)."""

    held = False
    nominal_rate_dps = 6.0
    YAW, PITCH, ROLL = (), (), ()
    SPEED = 0.0                   # m/s forward: centripetal acceleration in turns
    LEVER = 0.0                   # metres above the roll centre

    def __init__(self, start=None, **variants):
        super().__init__(0.0 if start is None else start, **variants)

    def pose(self, tau):
        return matrix_from_ypr(0.3 + _tones(tau, self.YAW), _tones(tau, self.PITCH), _tones(tau, self.ROLL))

    def _position(self, t):
        """Where the sensor is (NED, metres) relative to where the hull's centre would be: the lever arm."""
        return self._attitude(t) @ np.array([0.0, 0.0, -self.LEVER])

    def state(self, t):
        R, omega, _, _ = super().state(t)
        dt = 1e-2
        yaw = lambda s: 0.3 + _tones(self._script_time(s), self.YAW)
        rate = (yaw(t + dt) - yaw(t - dt)) / (2 * dt)
        heading = yaw(t)
        linear = self.SPEED * rate * np.array([-math.sin(heading), math.cos(heading), 0.0])
        if not self.LEVER:
            return R, omega, linear, np.zeros(3)
        here = self._position(t)
        return R, omega, linear + (self._position(t + dt) - 2 * here + self._position(t - dt)) / dt ** 2, here


class Boat(Vehicle):
    YAW = ((3.5, 150.0, 0.0),)
    ROLL = ((0.20, 7.0, 0.0), (0.06, 11.3, 1.0))           # at most 14.9 deg
    PITCH = ((0.09, 5.0, 0.5), (0.03, 8.1, 2.0))           # at most 6.9 deg
    SPEED = 2.0
    LEVER = LEVER_M


class Car(Vehicle):
    YAW = ((4.0, 90.0, 0.0),)
    ROLL = ((0.06, 9.0, 0.0), (0.025, 3.7, 1.3))            # at most 4.9 deg
    PITCH = ((0.05, 13.0, 1.0), (0.035, 4.3, 0.2))          # at most 4.9 deg
    SPEED = 3.0
    nominal_rate_dps = 12.0


class Parked(Vehicle):
    def pose(self, tau):
        return matrix_from_ypr(0.5, 0.02, -0.015)


VEHICLES = {"boat": Boat, "car": Car, "parked": Parked}
