"""Rotations in three dimensions on plain floats: unit quaternions and 3 x 3 rotation matrices.

A quaternion is a sequence (w, x, y, z) with w the scalar part; the rotation it stands for is
that of the unit quaternion q / |q| (every function here normalises), so a quaternion whose norm
drifted a little in an integration still gives an exact rotation matrix. Matrices are three rows.
Standard library only: this runs inside the FMUs.
"""
from __future__ import annotations

import math


def normalised(q) -> tuple[float, float, float, float]:
    """q / |q| (raises ZeroDivisionError for the zero quaternion)."""
    s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def multiply(a, b) -> tuple[float, float, float, float]:
    """The Hamilton product a b (the rotation b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def matrix(q) -> tuple[tuple[float, ...], ...]:
    """Rotation matrix R of the unit quaternion q / |q| (platform axes to world axes, by rows)."""
    w, x, y, z = normalised(q)
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))


def from_rotation_vector(v) -> tuple[float, float, float, float]:
    """Unit quaternion of the rotation by the angle |v| [rad] about the axis v / |v|."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-8:  # sin(a/2)/a = 1/2 - a^2/48 + ...: exact to rounding below 1e-8
        s = 0.5 - angle * angle / 48.0
    else:
        s = math.sin(0.5 * angle) / angle
    return normalised((math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2]))


def from_roll_pitch_yaw(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion of R = Rz(yaw) Ry(pitch) Rx(roll) [rad] (roll about x first, in fixed axes).

    This is the meaning of the three angles of a rigid robot's pose in a robot file.
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return multiply((cy, 0.0, 0.0, sy), multiply((cp, 0.0, sp, 0.0), (cr, sr, 0.0, 0.0)))


def rotate(R, v) -> tuple[float, float, float]:
    """R v."""
    return (R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2],
            R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2],
            R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2])


def rotate_back(R, v) -> tuple[float, float, float]:
    """R^T v (world axes to platform axes)."""
    return (R[0][0] * v[0] + R[1][0] * v[1] + R[2][0] * v[2],
            R[0][1] * v[0] + R[1][1] * v[1] + R[2][1] * v[2],
            R[0][2] * v[0] + R[1][2] * v[1] + R[2][2] * v[2])


def rate(q, omega_body) -> tuple[float, float, float, float]:
    """dq/dt = q (0, omega) / 2 for the angular velocity omega in platform axes [rad/s]."""
    return tuple(0.5 * c for c in multiply(q, (0.0, *omega_body)))
