"""``cdpr-cosim workspace``: the wrench-feasible workspace of a robot on a grid of positions.

A position is in the wrench-feasible workspace when some tensions within every cable's bounds
hold the platform there (with its payload, at rest): when its tension margin, the linear
program of :func:`components.physics.tension.tension_margin`, is >= 0. That LP is the
definition (method ``lp``). The closed forms (``icf``, ``cf``) find tensions only in part of it;
their method-dependent subsets are reported apart, beside the LP's.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from components.physics import tension
from components.physics.geometry import GeometryError

from .robot_file import RobotDescription
from .statics import StaticsInputError, holding_wrench, tension_bounds

#: The methods a workspace can be judged by: the margin LP (the definition) and the closed forms.
METHODS = ("lp", *(m for m in tension.DISTRIBUTION_METHODS if m != "qp"))
#: What ``workspace`` writes in its folder (its folder holding anything else is refused).
WORKSPACE_FILES = ("workspace.json", "points.csv", "workspace.png")
#: Below this |margin| [N] a point is on the workspace's border, where methods may disagree;
#: the workspace is closed (margin >= 0), so to rounding a border point counts as inside.
BORDER = 1e-6


class GridAxis(NamedTuple):
    """``numpy.linspace(start, stop, count)`` along one axis [m]."""

    start: float
    stop: float
    count: int

    def values(self) -> np.ndarray:
        return np.linspace(self.start, self.stop, self.count)


def parse_grid(text: str) -> tuple[GridAxis, GridAxis, GridAxis]:
    """``X0:X1:NX,Y0:Y1:NY,Z0:Z1:NZ`` as three :class:`GridAxis`.

    Raises
    ------
    ValueError
        Naming each axis that is malformed (the message is for ``--grid``).
    """
    parts, axes, problems = text.split(","), [], []
    if len(parts) != 3:
        raise ValueError(f"{text!r}: expected three axes X0:X1:NX,Y0:Y1:NY,Z0:Z1:NZ, got "
                         f"{len(parts)}")
    for name, part in zip("xyz", parts):
        fields = part.split(":")
        try:
            start, stop, count = float(fields[0]), float(fields[1]), int(fields[2])
            if len(fields) != 3:
                raise ValueError
        except (ValueError, IndexError):
            problems.append(f"{name} axis {part!r}: expected START:STOP:COUNT (metres, metres, "
                            "a whole number)")
            continue
        if not (math.isfinite(start) and math.isfinite(stop)) or count < 1:
            problems.append(f"{name} axis {part!r}: START and STOP must be finite and COUNT >= 1")
            continue
        axes.append(GridAxis(start, stop, count))
    if problems:
        raise ValueError("; ".join(problems))
    return tuple(axes)


class WorkspaceResult(NamedTuple):
    """The workspace on a grid.

    Attributes
    ----------
    axes : tuple of GridAxis
    points : ndarray (P, 3)
        Every grid position [m], x slowest.
    margins : ndarray (P,)
        Tension margin at each [N] (-inf outside the cables' span).
    feasible : dict
        Method -> boolean ndarray (P,): ``lp`` is margin >= 0 (> -BORDER, to rounding); a
        closed form, whether it found tensions within the bounds.
    """

    axes: tuple
    points: np.ndarray
    margins: np.ndarray
    feasible: dict

    def fraction(self, method: str) -> float:
        return float(np.mean(self.feasible[method]))


def evaluate(robot: RobotDescription, axes, payload: float = 0.0, methods=METHODS,
             progress=None) -> WorkspaceResult:
    """Tension margin and each method's feasibility at every position of the grid ``axes``,
    the platform carrying ``payload`` [kg] at rest; ``progress`` (a TaskProgress, or None) is
    told of each x plane done."""
    if robot.model != "point":
        raise StaticsInputError(f"{robot.file}: model = \"{robot.model}\": the workspace "
                                "handles point-mass platforms only so far")
    t_min, t_max = tension_bounds(robot)
    wrench = holding_wrench(robot, robot.mass + payload)
    xs, ys, zs = (a.values() for a in axes)
    points, margins = [], []
    feasible = {m: [] for m in methods}
    for x in xs:
        for y in ys:
            for z in zs:
                pose = (float(x), float(y), float(z))
                points.append(pose)
                try:
                    w_matrix = tension.structure_matrix(robot.exit_points, pose)
                except GeometryError:  # at an exit point: no cable direction, no equilibrium
                    margins.append(-math.inf)
                    for m in methods:
                        feasible[m].append(False)
                    continue
                margin = tension.tension_margin(w_matrix, wrench, t_min, t_max).margin
                margins.append(margin)
                for m in methods:
                    feasible[m].append(margin > -BORDER if m == "lp" else tension.distribute_tensions(
                        m, w_matrix, wrench, t_min, t_max).feasible)
        if progress is not None:
            progress.advance(f"x = {x:g} m")
    return WorkspaceResult(tuple(axes), np.array(points), np.array(margins),
                           {m: np.array(v, dtype=bool) for m, v in feasible.items()})


def summary(robot: RobotDescription, result: WorkspaceResult, payload: float) -> dict:
    """JSON-ready: the grid, and for each method the count and fraction of feasible points."""
    finite = result.margins[np.isfinite(result.margins)]
    return {"robot": robot.name, "robot_file": robot.file, "payload_kg": payload,
            "grid": [a._asdict() for a in result.axes], "points": int(len(result.points)),
            "feasible": {m: {"count": int(f.sum()), "fraction": result.fraction(m)}
                         for m, f in result.feasible.items()},
            "border_points": int(np.sum(np.abs(result.margins) < BORDER)),
            "margin_N": {"min": float(finite.min()) if finite.size else None,
                         "max": float(finite.max()) if finite.size else None}}


def write_points(result: WorkspaceResult, path: Path) -> None:
    """points.csv: x, y, z [m], the margin [N] and each method's feasibility (0 or 1)."""
    methods = list(result.feasible)
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["x_m", "y_m", "z_m", "margin_N", *(f"feasible_{m}" for m in methods)])
        for k, p in enumerate(result.points):
            out.writerow([repr(float(p[0])), repr(float(p[1])), repr(float(p[2])),
                          repr(float(result.margins[k])),
                          *(int(result.feasible[m][k]) for m in methods)])


def plot(robot: RobotDescription, result: WorkspaceResult, path: Path, method: str) -> None:
    """workspace.png: the margin on up to six z levels of the grid, the LP's border (margin 0)
    drawn, the points where ``method`` finds no tensions marked, the exit points shown."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys, zs = (a.values() for a in result.axes)
    shape = (len(xs), len(ys), len(zs))
    margins = result.margins.reshape(shape)
    ok = result.feasible[method].reshape(shape)
    levels = sorted(set(np.linspace(0, len(zs) - 1, min(6, len(zs))).round().astype(int)))
    cols = min(3, len(levels))
    rows = math.ceil(len(levels) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False,
                            layout="constrained")
    finite = result.margins[np.isfinite(result.margins)]
    low = float(min(finite.min(), -1e-9)) if finite.size else -1.0
    high = float(max(finite.max(), 1e-9)) if finite.size else 1.0
    norm = matplotlib.colors.TwoSlopeNorm(vmin=low, vcenter=0.0, vmax=high)
    b = np.array(robot.exit_points)
    for ax, k in zip(axs.flat, levels):
        shown = np.where(np.isfinite(margins[:, :, k]), margins[:, :, k], low)
        image = ax.pcolormesh(xs, ys, shown.T, cmap="RdYlGn", norm=norm, shading="nearest")
        if len(xs) > 1 and len(ys) > 1 and shown.min() < 0.0 < shown.max():
            ax.contour(xs, ys, shown.T, levels=[0.0], colors="k", linewidths=1.0)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        miss = ~ok[:, :, k]
        ax.plot(gx[miss], gy[miss], "x", color="0.2", ms=3, lw=0.5)
        ax.plot(b[:, 0], b[:, 1], "k^", ms=6)
        ax.set_title(f"z = {zs[k]:.3g} m", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="box")
    for ax in list(axs.flat)[len(levels):]:
        ax.axis("off")
    fig.colorbar(image, ax=axs, label="tension margin [N] (green: inside)")
    fig.suptitle(f"{robot.name}: wrench-feasible workspace (line: margin 0; x: no tensions by "
                 f"{method}; triangles: exit points)", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_workspace(robot: RobotDescription, result: WorkspaceResult, out_dir, payload: float,
                    method: str) -> dict:
    """workspace.json, points.csv and workspace.png in ``out_dir``; returns the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    info = summary(robot, result, payload) | {"method": method}
    write_points(result, out_dir / "points.csv")
    plot(robot, result, out_dir / "workspace.png", method)
    (out_dir / "workspace.json").write_text(json.dumps(info, indent=2) + "\n")
    return info
