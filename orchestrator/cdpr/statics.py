"""``cdpr-cosim statics``: the tensions that hold a robot's platform at one pose, how far inside
their bounds they can be kept (the tension margin), and how far the platform moves when a
payload is added (elasto-static, nonlinear, beside the linear prediction K^-1 dw).

The physics is that of the FMUs (:mod:`components.physics.tension`,
:mod:`components.physics.statics`); this module only arranges it for one pose of a
:class:`~.robot_file.RobotDescription`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from components.physics import linalg, statics, tension
from components.physics.geometry import GeometryError

from ..core.errors import CosimError
from .robot_file import RobotDescription


class StaticsInputError(CosimError):
    """A robot or pose that statics and workspace cannot take (bad input: exit status 2)."""

    exit_status = 2


class PayloadResponse(NamedTuple):
    """The platform's move when ``payload`` is added, its cables set for the platform alone.

    Attributes
    ----------
    displacement : tuple of 3 floats
        Nonlinear elasto-static displacement [m].
    linear_prediction : tuple of 3 floats
        K^-1 dw [m], K the stiffness at the pose, dw the payload's weight.
    tensions : tuple of N floats
        Tensions at the displaced equilibrium [N].
    """

    displacement: tuple
    linear_prediction: tuple
    tensions: tuple


class StaticsReport(NamedTuple):
    """What ``cdpr-cosim statics`` reports for one pose."""

    robot: str
    pose: tuple
    mass: float
    payload: float
    method: str
    solution: tension.TensionSolution
    margin: tension.TensionMargin
    response: PayloadResponse | None

    def as_dict(self) -> dict:
        """JSON-ready, in SI units (the keys say which)."""
        s, m, r = self.solution, self.margin, self.response
        out = {"robot": self.robot, "pose_m": list(self.pose), "platform_mass_kg": self.mass,
               "payload_kg": self.payload, "method": self.method,
               "tensions_N": list(s.tensions), "feasible": s.feasible, "message": s.message,
               "margin_N": _json_number(m.margin), "margin_tensions_N": list(m.tensions),
               "margin_message": m.message}
        if r is not None:
            out.update(displacement_m=list(r.displacement),
                       linear_prediction_m=list(r.linear_prediction),
                       displaced_tensions_N=list(r.tensions))
        return out


def _json_number(value: float):
    return value if math.isfinite(value) else str(value)


def tension_bounds(robot: RobotDescription) -> tuple[list, list]:
    """Every cable's (t_min, t_max) [N], as two lists in the order of the cables."""
    return [c.t_min for c in robot.cables], [c.t_max for c in robot.cables]


def gravity_load(robot: RobotDescription, mass: float) -> list[float]:
    """The weight m g [N] of ``mass`` on the robot's platform (gravity along -z)."""
    return [0.0, 0.0, -mass * robot.gravity]


def holding_wrench(robot: RobotDescription, mass: float) -> list[float]:
    """The force w = -m g [N] the cables must exert to hold ``mass`` at rest."""
    return [-f for f in gravity_load(robot, mass)]


def payload_response(robot: RobotDescription, pose, tensions, payload: float) -> PayloadResponse:
    """The platform's elasto-static move when ``payload`` [kg] is added at ``pose``, the cables'
    unstretched lengths being those that pull with ``tensions`` there."""
    b, ea = robot.exit_points, [c.ea for c in robot.cables]
    l_u = statics.unstretched_lengths(b, pose, tensions, ea)
    extra = gravity_load(robot, payload)
    k = statics.stiffness(b, pose, l_u, ea)
    linear = tuple(linalg.solve(k, extra))
    moved = statics.equilibrium(b, l_u, ea, gravity_load(robot, robot.mass + payload), pose)
    return PayloadResponse(tuple(moved.x[i] - pose[i] for i in range(3)), linear, moved.tensions)


def statics_at(robot: RobotDescription, pose, payload: float = 0.0,
               method: str = "qp") -> StaticsReport:
    """The statics of ``robot`` at ``pose`` [m] carrying ``payload`` [kg] beyond its platform.

    The tensions and the margin are those that hold the platform with the payload; the payload
    response (when ``payload`` > 0) starts from cables set, by ``method``, for the platform
    alone.

    Raises
    ------
    StaticsInputError
        If the robot is not a point-mass one, or the pose is at an exit point.
    CosimError
        If the tensions that hold the platform alone are infeasible (then no cable setting
        exists to add the payload to).
    """
    if robot.model != "point":
        raise StaticsInputError(f"{robot.file}: model = \"{robot.model}\": statics handles "
                                "point-mass platforms only so far")
    pose = tuple(float(v) for v in pose)
    t_min, t_max = tension_bounds(robot)
    try:
        w_matrix = tension.structure_matrix(robot.exit_points, pose)
    except GeometryError as exc:
        raise StaticsInputError(f"{robot.file}: pose {list(pose)} m: {exc}") from None
    total = robot.mass + payload
    wrench = holding_wrench(robot, total)
    solution = tension.distribute_tensions(method, w_matrix, wrench, t_min, t_max)
    margin = tension.tension_margin(w_matrix, wrench, t_min, t_max)
    response = None
    if payload > 0.0:
        alone = tension.distribute_tensions(method, w_matrix,
                                            holding_wrench(robot, robot.mass), t_min, t_max)
        if not alone.feasible:
            raise CosimError(f"{robot.file}: pose {list(pose)} m: no feasible tensions hold the "
                             f"platform alone ({alone.message}), so there is no cable setting "
                             "to add the payload to")
        response = payload_response(robot, pose, alone.tensions, payload)
    return StaticsReport(robot.name, pose, robot.mass, payload, method, solution, margin,
                         response)


def format_report(report: StaticsReport) -> str:
    """The report as text lines, in N, m and mm."""
    s, m, r = report.solution, report.margin, report.response
    lines = [f"{report.robot} at x = {list(report.pose)} m, platform {report.mass:g} kg + "
             f"payload {report.payload:g} kg, method {report.method}:",
             "  tensions [N]: " + ", ".join(f"{t:.4f}" for t in s.tensions),
             f"  feasible: {'yes' if s.feasible else 'no: ' + s.message}",
             f"  tension margin: {m.margin:.4f} N" + (f" ({m.message})" if m.message else "")]
    if r is not None:
        mm = lambda v: ", ".join(f"{1e3 * x:.4f}" for x in v)  # noqa: E731
        lines += [f"  displacement when the payload is added [mm]: {mm(r.displacement)} "
                  f"(|dx| = {1e3 * math.dist(r.displacement, (0, 0, 0)):.4f} mm)",
                  f"  linear prediction K^-1 dw [mm]: {mm(r.linear_prediction)}"]
    return "\n".join(lines) + "\n"


def methods_table() -> str:
    """The Markdown table of the tension distributions, from their registry (docs/robots.md
    holds it; a test keeps the two equal)."""
    lines = ["| `--method` | what it computes |", "|---|---|"]
    lines += [f"| `{m.name}` | {m.description} |" for m in tension.DISTRIBUTION_METHODS.values()]
    return "\n".join(lines) + "\n"
