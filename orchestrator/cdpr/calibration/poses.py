"""The default calibration poses: three levels, at each the centre of the exit points'
triangle and a point towards each exit point, inside the workspace of the nominal robot."""
from __future__ import annotations

from components.physics.params import RobotParams

#: Depths of the levels below the lowest exit point [m] (the paper's helix spans 2.0-3.25).
LEVEL_DEPTHS = (3.5, 2.75, 2.0)
#: How far from the triangle's centre towards each exit point (0: centre, 1: the exit point).
REACH = 0.55


def default_poses(robot: RobotParams) -> tuple:
    """12 poses [m] spanning the workspace in x, y and z."""
    b = robot.b
    centre = [sum(row[k] for row in b) / 3.0 for k in (0, 1)]
    top = min(row[2] for row in b)
    out = []
    for depth in LEVEL_DEPTHS:
        z = top - depth
        out.append((centre[0], centre[1], z))
        out += [(centre[0] + REACH * (row[0] - centre[0]), centre[1] + REACH * (row[1] - centre[1]), z)
                for row in b]
    return tuple(out)
