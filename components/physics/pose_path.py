"""A desired pose in six degrees of freedom: the paper's helix (eq. 10) for the platform's
reference point P, plus a small orientation profile (docs/rigid-body.md).

The orientation is R(t) = Rz(yaw) Ry(pitch) Rx(roll) (the robot file's convention,
:func:`.rotation.from_roll_pitch_yaw`) with angles that follow the helix angle's progress
s_a = t_a(t) - t_a(0) [rad]::

    roll  = A_roll  sin(s_a)
    pitch = A_pitch (1 - cos(s_a))
    yaw   = A_yaw   sin(s_a / 2)

so the path starts with no rotation, at rest (the quintic t_a starts and ends with zero rate and
acceleration), and the orientation moves with the position. Everything is analytic: the
position's first and second derivatives are the helix's (:func:`.trajectory.helix`); the angular
velocity in world axes is the sum of the three angle rates about their current axes,

    omega = yaw' e_z + pitch' Rz e_y + roll' Rz Ry e_x,

and its derivative, with omega_zy = yaw' e_z + pitch' Rz e_y the rate of Rz Ry,

    alpha = yaw'' e_z + pitch'' Rz e_y + pitch' yaw' e_z x Rz e_y
            + roll'' Rz Ry e_x + roll' omega_zy x (Rz Ry e_x).

Standard library only: this runs inside the FMUs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from . import rotation
from .geometry import cross
from .params import HelixParams, ParameterError
from .trajectory import helix, helix_angle

#: The default orientation amplitudes (roll, pitch, yaw) [rad]: a few degrees, well inside
#: the orientation workspace of a suspended robot such as CoGiRo.
DEFAULT_AMPLITUDES = (0.05, 0.05, 0.1)


@dataclass(frozen=True)
class PosePathParams:
    """A six-degree-of-freedom path: the helix of P and the orientation amplitudes.

    Attributes
    ----------
    helix : HelixParams
        Helix of the platform's reference point P (paper eq. 10).
    amplitudes : tuple of 3 floats
        A_roll, A_pitch, A_yaw [rad] of the orientation profile (module docstring).
    """

    helix: HelixParams = field(default_factory=HelixParams)
    amplitudes: tuple = DEFAULT_AMPLITUDES

    def __post_init__(self):
        if not isinstance(self.helix, HelixParams):
            raise ParameterError(f"helix must be a HelixParams, got {type(self.helix).__name__}")
        try:
            values = tuple(float(v) for v in self.amplitudes)
        except (TypeError, ValueError):
            raise ParameterError(f"amplitudes must be 3 numbers (roll, pitch, yaw) [rad], got "
                                 f"{self.amplitudes!r}") from None
        if len(values) != 3:
            raise ParameterError(f"amplitudes must be 3 numbers (roll, pitch, yaw) [rad], got "
                                 f"{len(values)}")
        object.__setattr__(self, "amplitudes", values)

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = self.helix.problems()
        for name, value in zip(("roll", "pitch", "yaw"), self.amplitudes):
            if not math.isfinite(value) or abs(value) > 0.5 * math.pi:
                out.append(f"amplitudes: {name} = {value!r} rad is out of range: must be finite "
                           "and at most pi/2 in magnitude")
        return out


def starting_at(position, helix_params: HelixParams | None = None,
                amplitudes=DEFAULT_AMPLITUDES) -> PosePathParams:
    """The path whose helix (``helix_params``' radius, pitch, angle and duration; the paper's
    by default) starts at ``position`` [m]: the helix's centre constants are chosen for it."""
    h = HelixParams() if helix_params is None else helix_params
    a0 = h.a[0]
    centre = (position[0] - h.radius * math.cos(a0), position[1] - h.radius * math.sin(a0),
              position[2] - h.pitch * a0)
    return PosePathParams(HelixParams(a=h.a, radius=h.radius, pitch=h.pitch, centre=centre,
                                      duration=h.duration), amplitudes)


class PoseSample(NamedTuple):
    """The desired pose of P and its derivatives at one instant (world axes)."""

    t: float
    position: tuple      # x_P [m]
    velocity: tuple      # dx_P/dt [m/s]
    acceleration: tuple  # d2x_P/dt2 [m/s^2]
    quaternion: tuple    # orientation (w, x, y, z), platform to world axes
    omega: tuple         # angular velocity [rad/s], world axes
    alpha: tuple         # angular acceleration [rad/s^2], world axes
    angles: tuple        # (roll, pitch, yaw) [rad]


def _angles(s: float, w: float, al: float, amplitudes) -> tuple[tuple, tuple, tuple]:
    """(roll, pitch, yaw), their rates and accelerations for progress s, rate w, acceleration al.

    Each angle is A f(s): d/dt = A f'(s) w, d2/dt2 = A (f''(s) w^2 + f'(s) al).
    """
    ar, ap, ay = amplitudes
    sin, cos = math.sin(s), math.cos(s)
    sh, ch = math.sin(0.5 * s), math.cos(0.5 * s)
    value = (ar * sin, ap * (1.0 - cos), ay * sh)
    first = (ar * cos, ap * sin, 0.5 * ay * ch)            # A f'(s)
    second = (-ar * sin, ap * cos, -0.25 * ay * sh)        # A f''(s)
    rate = tuple(f * w for f in first)
    accel = tuple(f2 * w * w + f1 * al for f1, f2 in zip(first, second))
    return value, rate, accel


def pose_path(t: float, p: PosePathParams) -> PoseSample:
    """The desired pose of P at time ``t`` [s], with exact first and second derivatives.

    Before 0 and after the helix's duration the pose is held (every rate zero), as the helix's.
    """
    x, v, a, _jerk = helix(t, p.helix)
    ta, w, al = helix_angle(t, p.helix)[:3]
    s = ta - p.helix.a[0]
    (roll, pitch, yaw), (d_roll, d_pitch, d_yaw), (dd_roll, dd_pitch, dd_yaw) = _angles(
        s, w, al, p.amplitudes)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ez = (0.0, 0.0, 1.0)
    y_axis = (-sy, cy, 0.0)                    # Rz e_y
    x_axis = (cy * cp, sy * cp, -sp)           # Rz Ry e_x
    omega_zy = tuple(d_yaw * ez[k] + d_pitch * y_axis[k] for k in range(3))
    omega = tuple(omega_zy[k] + d_roll * x_axis[k] for k in range(3))
    turn_y = cross(ez, y_axis)
    turn_x = cross(omega_zy, x_axis)
    alpha = tuple(dd_yaw * ez[k] + dd_pitch * y_axis[k] + d_pitch * d_yaw * turn_y[k]
                  + dd_roll * x_axis[k] + d_roll * turn_x[k] for k in range(3))
    return PoseSample(t, x, v, a, rotation.from_roll_pitch_yaw(roll, pitch, yaw), omega, alpha,
                      (roll, pitch, yaw))
