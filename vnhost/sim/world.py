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

GRAVITY = 9.80665


class World:
    def __init__(self, field=0.5, dip_deg=60.0, hard_iron=(0.0, 0.0, 0.0), soft_iron=None, noise=0.001,
                 accel_noise=0.01, gyro_noise=0.002, dc_bias=0.0, dc_period=10.0, ac_ripple=0.0,
                 ac_freq=50.0, gradient=0.0):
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

    def raw_mag(self, R, t, rng, position=None):
        """What the magnetometer reads before any user compensation."""
        ideal = self.soft_iron @ self.earth_body(R, position) + self.hard_iron + self.bias(t)
        return ideal + rng.normal(0.0, self.noise, 3)

    def accel(self, R, rng, linear=(0.0, 0.0, 0.0)):
        """Specific force: linear acceleration minus gravity, in the body frame."""
        return R.T @ (np.asarray(linear, dtype=float) - self.gravity_ned) + rng.normal(0.0, self.accel_noise, 3)

    def gyro(self, omega, rng):
        return np.asarray(omega, dtype=float) + rng.normal(0.0, self.gyro_noise, 3)

    def describe(self):
        return {"field": self.field, "dip_deg": self.dip_deg, "hard_iron": self.hard_iron.tolist(),
                "soft_iron": self.soft_iron.tolist(), "noise": self.noise}


def draw_hard_iron(rng):
    """Up to a few tenths of a Gauss along each axis."""
    return rng.uniform(-0.25, 0.25, 3)


def draw_soft_iron(rng):
    """Within about 20 % of identity, not symmetric: a symmetric stretch times a small rotation."""
    stretch = np.eye(3) + np.diag(rng.uniform(-0.15, 0.15, 3))
    off = rng.uniform(-0.06, 0.06, 3)
    stretch[0, 1] = stretch[1, 0] = off[0]
    stretch[0, 2] = stretch[2, 0] = off[1]
    stretch[1, 2] = stretch[2, 1] = off[2]
    return rotation_vector(rng.uniform(-0.06, 0.06, 3)) @ stretch


def rotation_vector(v):
    """The rotation matrix of rotation vector v (radians), by Rodrigues' formula."""
    v = np.asarray(v, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def ypr_from_matrix(R):
    """Yaw, pitch, roll in degrees (3-2-1 Euler angles) of the body-to-NED rotation R."""
    yaw = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    pitch = math.degrees(-math.asin(max(-1.0, min(1.0, R[2, 0]))))
    roll = math.degrees(math.atan2(R[2, 1], R[2, 2]))
    return yaw, pitch, roll


def matrix_from_ypr(yaw, pitch, roll):
    """Body-to-NED rotation from 3-2-1 Euler angles in radians."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def quaternion_from_matrix(R):
    """Unit quaternion (x, y, z, w), scalar last as the VN-100 prints it."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    return x, y, z, w


def matrix_from_quaternion(q):
    """Body-to-NED rotation from a quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
