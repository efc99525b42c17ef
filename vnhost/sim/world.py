"""The simulated device's surroundings: Earth's field, gravity, hard and soft iron, and noise.

AN012's model: m = S_d M_earth + H_l (+ noise), in the sensor frame, in Gauss. The attitude R turns
body vectors into the North-East-Down frame, so a field known in NED reads R^T M in the body.
"""

import math

import numpy as np

GRAVITY = 9.80665


class World:
    """Field strength ``field`` (G) at ``dip_deg`` below horizontal, a hard and a soft iron, noise."""

    def __init__(self, field=0.5, dip_deg=60.0, hard_iron=(0.0, 0.0, 0.0), soft_iron=None,
                 noise=0.001, accel_noise=0.01, gyro_noise=0.002):
        dip = math.radians(dip_deg)
        self.field_ned = np.array([field * math.cos(dip), 0.0, field * math.sin(dip)])
        self.gravity_ned = np.array([0.0, 0.0, GRAVITY])
        self.hard_iron = np.asarray(hard_iron, dtype=float)
        self.soft_iron = np.eye(3) if soft_iron is None else np.asarray(soft_iron, dtype=float)
        self.noise = float(noise)
        self.accel_noise = float(accel_noise)
        self.gyro_noise = float(gyro_noise)

    def raw_mag(self, R, rng):
        """What the magnetometer reads at attitude R, before any user compensation."""
        body = R.T @ self.field_ned
        return self.soft_iron @ body + self.hard_iron + rng.normal(0.0, self.noise, 3)

    def accel(self, R, rng, linear=(0.0, 0.0, 0.0)):
        """Specific force: minus gravity in the body frame plus any linear acceleration."""
        return R.T @ (np.asarray(linear) - self.gravity_ned) + rng.normal(0.0, self.accel_noise, 3)

    def gyro(self, omega, rng):
        return np.asarray(omega) + rng.normal(0.0, self.gyro_noise, 3)


def seeded_world(rng):
    """A world with a hard iron and a mild, non-symmetric soft iron drawn from ``rng``."""
    hard = rng.uniform(-0.2, 0.2, 3)
    soft = np.eye(3) + rng.uniform(-0.08, 0.08, (3, 3))
    return World(hard_iron=hard, soft_iron=soft)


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


class SlowTumble:
    """A smooth slow rotation that wanders over many attitudes: yaw turns, pitch and roll sway."""

    def attitude(self, t):
        """(R, omega): body-to-NED rotation and body angular rate (rad/s) at time t."""
        R = self._matrix(t)
        dt = 1e-3
        dR = (self._matrix(t + dt) - self._matrix(t - dt)) / (2 * dt)
        W = R.T @ dR  # skew-symmetric body rate matrix
        return R, (W[2, 1], W[0, 2], W[1, 0])

    @staticmethod
    def _matrix(t):
        yaw = 0.35 * t
        pitch = math.radians(60.0) * math.sin(0.21 * t)
        roll = math.radians(80.0) * math.sin(0.13 * t + 0.7)
        return matrix_from_ypr(yaw, pitch, roll)
