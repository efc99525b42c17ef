"""The simulated device's surroundings, after AN012's equation, in Gauss and m/s^2.

    m = S_d (M_earth + MI_DC(position)) + H_l + MB_DC(t) + MB_AC(t) + noise

Earth's field has a strength and a dip angle below the horizontal; ``S_d`` (soft iron, not
necessarily symmetric) and ``H_l`` (hard iron) are given or drawn from the seed; the optional
disturbances are a DC bias that steps on and off (``MB_DC``), an AC ripple (``MB_AC``) and a field
gradient (steel nearby, so the field is not uniform over the motion). The attitude R turns body
vectors into the North-East-Down frame: a vector known in NED reads R^T v in the body.
"""

import math

import numpy as np

from ..geometry import rotation_vector

GRAVITY = 9.80665


class World:
    def __init__(self, field=0.5, dip_deg=60.0, hard_iron=(0.0, 0.0, 0.0), soft_iron=None, noise=0.001,
                 accel_noise=0.01, gyro_noise=0.002, dc_bias=0.0, dc_period=10.0, ac_ripple=0.0,
                 ac_freq=50.0, gradient=0.0, gyro_bias=(0.0, 0.0, 0.0), gyro_scale=0.0, gyro_sign=1,
                 gyro_units="rad"):
        dip = math.radians(dip_deg)
        self.field = float(field)
        self.dip_deg = float(dip_deg)
        self.field_ned = np.array([field * math.cos(dip), 0.0, field * math.sin(dip)])
        self.gravity_ned = np.array([0.0, 0.0, GRAVITY])
        self.hard_iron = np.asarray(hard_iron, dtype=float).reshape(3)
        self.soft_iron = np.eye(3) if soft_iron is None else np.asarray(soft_iron, dtype=float).reshape(3, 3)
        self.noise = float(noise)
        self.accel_noise = float(accel_noise)
        self.gyro_noise = float(gyro_noise)
        self.dc_bias = float(dc_bias)
        self.dc_period = float(dc_period)
        self.ac_ripple = float(ac_ripple)
        self.ac_freq = float(ac_freq)
        self.gradient = float(gradient)
        self.gyro_bias = np.asarray(gyro_bias, dtype=float).reshape(3)
        self.gyro_scale = float(gyro_scale)
        self.gyro_sign = -1.0 if gyro_sign in (-1, "-1") else 1.0
        self.gyro_units = gyro_units

    def earth_body(self, R, position=None):
        """Earth's field (plus any non-uniform part at ``position``, metres) in the body frame."""
        field = self.field_ned
        if self.gradient and position is not None:
            # a steel mass to the north-east: the field grows along its direction
            towards = np.array([0.6, 0.6, 0.53])
            field = field + self.gradient * float(np.dot(towards, position)) * towards
        return R.T @ field

    def bias(self, t):
        """MB_DC + MB_AC in the sensor frame at time t."""
        b = np.zeros(3)
        if self.dc_bias and self.dc_period > 0 and int(t // self.dc_period) % 2 == 1:
            b += self.dc_bias * np.array([0.8, -0.36, 0.48])
        if self.ac_ripple:
            b += self.ac_ripple * math.sin(2 * math.pi * self.ac_freq * t) * np.array([0.0, 0.6, 0.8])
        return b

    def iron(self, body):
        """The field ``body`` (one vector, or N x 3) in the body frame as the hard and soft iron make
        the magnetometer read it, noise-free: S_d m + H_l."""
        return np.asarray(body) @ self.soft_iron.T + self.hard_iron

    def raw_mag(self, R, t, rng, position=None):
        """What the magnetometer reads before any user compensation."""
        ideal = self.iron(self.earth_body(R, position)) + self.bias(t)
        return ideal + rng.normal(0.0, self.noise, 3)

    def accel(self, R, rng, linear=(0.0, 0.0, 0.0)):
        """Specific force: linear acceleration minus gravity, in the body frame."""
        return R.T @ (np.asarray(linear, dtype=float) - self.gravity_ned) + rng.normal(0.0, self.accel_noise, 3)

    def gyro(self, omega, rng):
        """The rate the gyro reports: with its scale error, bias and noise, and the faults a host must
        detect (a flipped sign, degrees per second where radians are promised)."""
        rate = (1.0 + self.gyro_scale) * np.asarray(omega, dtype=float) + self.gyro_bias
        rate = self.gyro_sign * (rate + rng.normal(0.0, self.gyro_noise, 3))
        return np.degrees(rate) if self.gyro_units == "deg" else rate

    def describe(self):
        return {"field": self.field, "dip_deg": self.dip_deg, "hard_iron": self.hard_iron.tolist(),
                "soft_iron": self.soft_iron.tolist(), "noise": self.noise}


def draw_hard_iron(rng):
    """Up to a few tenths of a Gauss along each axis."""
    return rng.uniform(-0.25, 0.25, 3)


def draw_soft_iron(rng):
    """Within about 20 % of identity, not symmetric: a symmetric stretch times a small rotation (up to
    3.5 degrees: a magnetometer mounted a little rotated, and soft iron that is not symmetric)."""
    stretch = np.eye(3) + np.diag(rng.uniform(-0.15, 0.15, 3))
    off = rng.uniform(-0.06, 0.06, 3)
    stretch[0, 1] = stretch[1, 0] = off[0]
    stretch[0, 2] = stretch[2, 0] = off[1]
    stretch[1, 2] = stretch[2, 1] = off[2]
    return rotation_vector(rng.uniform(-0.035, 0.035, 3)) @ stretch
