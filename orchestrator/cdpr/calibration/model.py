"""The model behind the calibration: the unknown parameters as one vector, the rest state the
physics predicts for them, and the commands that send the nominal model to a pose.

At rest, with the winches held at angles q, the unstretched cable lengths are
l_u = l0 + r (q0 - q) (paper eq. 1), the EE sits at the static equilibrium of those lengths
(:func:`components.physics.plant.rest_state`) and the torques that hold the winches are
zeta = r tau (:func:`components.physics.plant.holding_torques`). The calibration fits
b (9), r (3), q0 (3), ES and m to measured (q, zeta, x) with l0, the homing lengths of the
experiment, known; g is known. Everything here is the physics of ``components.physics``.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from components.physics.geometry import GeometryError
from components.physics.params import HelixParams, RobotParams
from components.physics.plant import X, holding_torques, rest_state
from components.physics.reference import (ReferenceModelError, ReferenceParams,
                                          elasto_static_reference, feed_forward)

from ...core.errors import CosimError

#: The unknowns, in the order of the parameter vector, by the reference FMU's FMI names
#: (ES is the axial rigidity E pi d_cable^2 / 4 [N]).
PARAMETER_NAMES = tuple([f"b[{i},{j}]" for i in (1, 2, 3) for j in (1, 2, 3)]
                        + [f"r[{i}]" for i in (1, 2, 3)] + [f"q0[{i}]" for i in (1, 2, 3)]
                        + ["ES", "m"])
PARAMETER_UNITS = ("m",) * 9 + ("m/rad",) * 3 + ("rad",) * 3 + ("N", "kg")
N_PARAMETERS = len(PARAMETER_NAMES)


class CalibrationError(CosimError):
    """The calibration cannot be done as asked; the message lists every problem."""


class CalibrationDesignError(CalibrationError):
    """Poses that cannot make a calibration (too few, outside the workspace, a rank-deficient
    design), found before anything is held: bad input (exit status 2)."""

    exit_status = 2


class PoseCommand(NamedTuple):
    """What the nominal model commands to hold the EE at a pose."""

    x: tuple  # the pose [m]
    q_ref: tuple  # elasto-static winch angles of the nominal model [rad]
    zeta_ff: tuple  # nominal holding torques r tau [N m]


class Measurement(NamedTuple):
    """One pose as recorded at rest."""

    q: tuple  # winch angles (encoders) [rad]
    zeta: tuple  # commanded motor torques [N m]
    x: tuple  # EE position as the external instrument measures it [m]


def parameter_vector(robot: RobotParams) -> np.ndarray:
    """The unknowns of ``robot`` in the order of :data:`PARAMETER_NAMES`."""
    return np.array([c for row in robot.b for c in row] + list(robot.r) + list(robot.q0)
                    + [robot.es, robot.mass])


def robot_of(theta, base: RobotParams) -> RobotParams:
    """``base`` with the unknowns set from the vector ``theta``."""
    t = [float(v) for v in theta]
    return dataclasses.replace(base, b=(t[0:3], t[3:6], t[6:9]), r=t[9:12], q0=t[12:15],
                               es=t[15], mass=t[16])


def predict(q, robot: RobotParams) -> tuple[tuple, tuple]:
    """EE position [m] and holding torques [N m] at rest with the winches at ``q`` [rad].

    Raises
    ------
    GeometryError
        If there is no static equilibrium with taut cables.
    """
    y = rest_state(q, robot)
    return tuple(y[X]), holding_torques(y, robot)


def pose_command(x, nominal: RobotParams, min_tension: float, cond_max: float) -> PoseCommand:
    """Winch angles and holding torques with which the nominal model holds the EE at ``x``.

    The pose is a helix of radius and pitch 0 centred on ``x``, so that the reference model's
    own feed-forward and elasto-static reference (paper eqs. 2, 5-6) give the command.

    Raises
    ------
    ReferenceModelError
        If the wrench matrix at ``x`` is ill-conditioned or a cable tension would be below
        ``min_tension`` [N] (a slack cable, or a pose outside the workspace).
    """
    helix = HelixParams(a=(0.0,) * 6, radius=0.0, pitch=0.0, centre=tuple(x))
    rp = ReferenceParams(robot=nominal, helix=helix, tau_min=min_tension, cond_max=cond_max)
    ff = feed_forward(0.0, rp)
    q_ref, _ = elasto_static_reference(ff, nominal)
    return PoseCommand(tuple(float(c) for c in x), q_ref, ff.zeta)


def pose_problems(poses, nominal: RobotParams, min_tension: float, cond_max: float) -> list[str]:
    """Every pose outside the nominal model's workspace (above the exit points, W
    ill-conditioned, or a cable tension below ``min_tension``), one line each."""
    z_max = min(row[2] for row in nominal.b)
    out = []
    for k, x in enumerate(poses, start=1):
        where = f"pose {k} {[float(c) for c in x]} m"
        if not x[2] < z_max:
            out.append(f"{where} is not below the exit points (z must be < {z_max} m)")
            continue
        try:
            command = pose_command(x, nominal, min_tension, cond_max)
            predict(command.q_ref, nominal)
        except (ReferenceModelError, GeometryError) as exc:
            out.append(f"{where} is outside the workspace: {str(exc).split(': ', 1)[-1]}")
    return out
