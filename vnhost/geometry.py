"""Rotations: rotation vectors, 3-2-1 Euler angles and quaternions, as the VN-100 uses them.

The attitude R turns body vectors into the North-East-Down frame; quaternions are (x, y, z, w),
scalar last as the device prints them.
"""

import functools
import math

import numpy as np


def rotation_vector(v):
    """The rotation matrix of rotation vector v (radians), by Rodrigues' formula, I + sin K + (1 - cos)
    K^2, written out in scalars (the simulator asks for one at every sample: half the time of numpy's)."""
    x, y, z = (float(c) for c in np.asarray(v, dtype=float).reshape(3))
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-15:
        return np.eye(3)
    x, y, z = x / angle, y / angle, z / angle
    s, c = math.sin(angle), 1.0 - math.cos(angle)
    return np.array([[1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
                     [c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x],
                     [c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)]])


def rotation_vector_of(R):
    """The rotation vector (radians) of a rotation matrix: the inverse of ``rotation_vector``."""
    R = np.asarray(R, dtype=float)
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))
    if angle < 1e-12:
        return np.zeros(3)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return angle * v / (2.0 * math.sin(angle))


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


def compose(C23, B23, C47, B47):
    """Register 47 applied after register 23, as one map of the raw field: (C47 C23, B23 + C23^-1 B47).

    Both are m_comp = C (m - B); this is the spec's rule for writing an on-board solution found
    behind a non-identity register 23 back into register 23."""
    C23, C47 = np.asarray(C23, float), np.asarray(C47, float)
    return C47 @ C23, np.asarray(B23, float) + np.linalg.solve(C23, np.asarray(B47, float))


@functools.lru_cache(maxsize=None)
def attitude_grid(yaw_step=30.0, pitch_limit=60.0, pitch_step=30.0, roll_step=45.0):
    """A grid of attitudes: (rotations N x 3 x 3, tilts N x 3 x 3, yaws N radians), the tilt being the
    rotation without its yaw (roll and pitch only), for tilt-compensated headings. Made once per set
    of steps and shared (read it, do not write to it)."""
    rotations, tilts, yaws = [], [], []
    for yaw in np.radians(np.arange(0.0, 360.0, yaw_step)):
        for pitch in np.radians(np.arange(-pitch_limit, pitch_limit + 1e-9, pitch_step)):
            for roll in np.radians(np.arange(-180.0, 180.0, roll_step)):
                rotations.append(matrix_from_ypr(yaw, pitch, roll))
                tilts.append(matrix_from_ypr(0.0, pitch, roll))
                yaws.append(yaw)
    return np.array(rotations), np.array(tilts), np.array(yaws)


def headings(m, tilts):
    """Tilt-compensated magnetic heading (radians) of body-frame fields m (N x 3) at the given tilts."""
    level = np.einsum("nij,nj->ni", tilts, m)
    return np.arctan2(-level[:, 1], level[:, 0])
