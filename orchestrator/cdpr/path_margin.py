"""The tension margin along a run's desired path: how far inside their bounds the cables can
be kept at each instant, the smallest of it, and where the path leaves the wrench-feasible
workspace.

At each evaluated instant the cables must make the wrench w = m (a_rg - g) (the platform's
inertia and weight along the desired path x_rg, a_rg its acceleration; gravity along -z); the
margin is the linear program of :func:`components.physics.tension.tension_margin`: the largest
s [N] such that some tensions t with W t = w keep every t_i at least s inside [t_min, t_max].
A negative margin means no tensions within the bounds make the path's wrench: the path is
outside the (dynamic) wrench-feasible workspace there.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from components.physics import tension
from components.physics.geometry import GeometryError


class PathMargin(NamedTuple):
    """The margin along a path.

    Attributes
    ----------
    smallest : float
        Smallest margin over the evaluated instants [N] (NaN if none could be evaluated).
    time : float
        When it occurs [s].
    position : tuple of 3 floats
        Where [m].
    evaluated : int
        Instants evaluated.
    outside : tuple of (float, float)
        The intervals [s] (first and last evaluated instant of each run of negative margins)
        where the path is outside the workspace.
    """

    smallest: float
    time: float
    position: tuple
    evaluated: int
    outside: tuple

    def summary(self) -> dict:
        """JSON-ready, SI units in the keys."""
        return {"smallest_margin_N": self.smallest if math.isfinite(self.smallest)
                else str(self.smallest), "at_time_s": self.time, "at_position_m": list(self.position),
                "instants_evaluated": self.evaluated,
                "outside_workspace_s": [list(span) for span in self.outside]}

    def warning(self) -> str | None:
        """A one-line warning when the path leaves the workspace, else None."""
        if not self.outside:
            return None
        spans = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in self.outside[:5])
        more = f" and {len(self.outside) - 5} more" if len(self.outside) > 5 else ""
        return (f"the desired path leaves the wrench-feasible workspace (no tensions within "
                f"[t_min, t_max] make its wrench) during {spans}{more}; smallest tension "
                f"margin {self.smallest:.4g} N at t = {self.time:.4g} s")


def path_margin(exit_points, mass: float, gravity: float, t_min, t_max, times, positions,
                accelerations, every: int = 10) -> PathMargin:
    """The tension margin at every ``every``-th instant of a path (and its last).

    Parameters
    ----------
    exit_points : N sequences of 3 floats
        Cable exit points [m].
    mass, gravity : float
        Platform mass [kg], gravity [m/s^2] along -z.
    t_min, t_max : sequences of N floats
        Tension bounds [N] (t_max may be inf).
    times : sequence of floats
        Instants [s].
    positions, accelerations : sequences of 3-sequences
        Desired position [m] and acceleration [m/s^2] at each instant.
    every : int
        Stride of the evaluated instants (>= 1).

    Returns
    -------
    PathMargin
    """
    if every < 1:
        raise ValueError(f"every = {every!r} must be >= 1")
    n = len(times)
    indices = list(range(0, n, every))
    if n and indices[-1] != n - 1:
        indices.append(n - 1)
    smallest, at = math.nan, (math.nan, (math.nan,) * 3)
    outside, run = [], None
    for k in indices:
        x, a = tuple(positions[k]), accelerations[k]
        wrench = [mass * a[0], mass * a[1], mass * (a[2] + gravity)]
        try:
            margin = tension.tension_margin(tension.structure_matrix(exit_points, x), wrench,
                                            t_min, t_max).margin
        except GeometryError:
            margin = -math.inf  # at an exit point: no cable directions
        if math.isnan(smallest) or margin < smallest:
            smallest, at = margin, (float(times[k]), x)
        if margin < 0.0:
            run = [float(times[k]), float(times[k])] if run is None else [run[0], float(times[k])]
        elif run is not None:
            outside.append(tuple(run))
            run = None
    if run is not None:
        outside.append(tuple(run))
    return PathMargin(smallest, at[0], at[1], len(indices), tuple(outside))


class RunRobot(NamedTuple):
    """The robot a run's reference FMU models (its parameters as the run set them)."""

    exit_points: tuple  # N rows of 3 floats [m]
    mass: float  # kg
    gravity: float  # m/s^2, along -z
    t_min: tuple  # N floats [N]
    t_max: tuple  # N floats [N], inf where unbounded


def run_robot(variables: dict, parameters: dict) -> RunRobot | None:
    """The robot of a run's reference FMU: the start values of its ``b[i,j]``, ``m``, ``g``,
    ``t_min[i]``, ``t_max[i]`` (fmpy ScalarVariables by name, ``variables``) with the run's
    ``parameters`` (FMI name -> value) on top; None when it lacks any of them (another
    reference FMU than ours)."""
    def value(name):
        if name in parameters:
            return float(parameters[name])
        return float(variables[name].start)

    try:
        n = 0
        while f"b[{n + 1},1]" in variables:
            n += 1
        if n < 3:
            return None
        exit_points = tuple(tuple(value(f"b[{i},{j}]") for j in (1, 2, 3)) for i in range(1, n + 1))
        return RunRobot(exit_points, value("m"), value("g"),
                        tuple(value(f"t_min[{i}]") for i in range(1, n + 1)),
                        tuple(tension.upper_bound(value(f"t_max[{i}]")) for i in range(1, n + 1)))
    except (KeyError, TypeError, ValueError):
        return None


def run_margin(robot: RunRobot, times, positions, every: int = 10) -> PathMargin:
    """The margin along a run's recorded desired path ``positions`` [m] at ``times`` [s]; its
    acceleration by second differences of the recorded positions (numpy.gradient twice; the
    path is smooth, so the error is of the order of the step squared times its fourth
    derivative)."""
    import numpy as np

    t = np.asarray(times, dtype=float)
    x = np.asarray(positions, dtype=float)
    if len(t) < 3:
        return PathMargin(math.nan, math.nan, (math.nan,) * 3, 0, ())
    a = np.gradient(np.gradient(x, t, axis=0), t, axis=0)
    return path_margin(robot.exit_points, robot.mass, robot.gravity, robot.t_min, robot.t_max,
                       t, x.tolist(), a.tolist(), every)
