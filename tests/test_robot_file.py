"""Robot description files: the shipped robots, and every problem of a bad file in one run."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from components.physics import params
from orchestrator.cdpr.robot_file import (RobotFileError, load_robot, parse_robot, robot_params)

REPO = Path(__file__).resolve().parents[1]


def test_the_paper_robot_file_is_the_physics_default_robot():
    robot = load_robot(REPO / "robots/paper.toml")
    assert robot.n_cables == 3 and robot.model == "point" and robot.source
    assert robot_params(robot) == params.RobotParams()
    assert all(c.t_min == 0.0 and c.t_max == math.inf for c in robot.cables)
    assert robot.pose("start") == (1.0, -1.0, 0.25)


def test_paper4_is_the_paper_robot_with_a_fourth_cable_and_bounds():
    paper, paper4 = load_robot(REPO / "robots/paper.toml"), load_robot(REPO / "robots/paper4.toml")
    assert paper4.exit_points == (*paper.exit_points, (2.0, 2.0, 3.5))
    assert all((c.t_min, c.t_max) == (5.0, 500.0) for c in paper4.cables)
    same = ("ea", "damping", "law", "drum_radius", "winch_inertia", "viscous_friction",
            "torque_limit")
    assert all(getattr(c, k) == getattr(paper.cables[0], k) for c in paper4.cables for k in same)
    assert (paper4.mass, paper4.gravity) == (paper.mass, paper.gravity)
    with pytest.raises(RobotFileError, match="4 cables: the FMUs model 3"):
        robot_params(paper4)


def test_defaults_per_cable_overrides_and_ea():
    robot = parse_robot({"cable_defaults": {"EA": 1000.0, "drum_radius": 0.1},
                         "cable": [{"exit_point": [0, 0, 3]}, {"exit_point": [1, 0, 3]},
                                   {"exit_point": [0, 1, 3], "drum_radius": 0.2,
                                    "E": 1e9, "diameter": 2e-3}]})
    assert [c.drum_radius for c in robot.cables] == [0.1, 0.1, 0.2]
    assert [c.ea for c in robot.cables][:2] == [1000.0, 1000.0]
    assert robot.cables[2].ea == pytest.approx(1e9 * math.pi * 1e-6)


def _lines(data) -> list[str]:
    with pytest.raises(RobotFileError) as err:
        parse_robot(data, source="bad.toml")
    return err.value.problems


GOOD = [{"exit_point": [2.0, -2.0, 3.5]}, {"exit_point": [-2.0, -2.0, 3.5]},
        {"exit_point": [0.0, 2.0, 3.5]}]


@pytest.mark.parametrize("cables, where, what", [
    ([GOOD[0], GOOD[1], {"name": "c"}], "[[cable]] 3 exit_point", "missing"),
    ([GOOD[0], GOOD[1], {**GOOD[2], "t_min": 10.0, "t_max": 5.0}], "[[cable]] 3 t_min",
     "above t_max"),
    (GOOD[:2], "[[cable]]", "at least 3"),
    ([GOOD[0], GOOD[1], GOOD[0]], "[[cable]] 3 exit_point", "also the exit point of [[cable]] 1"),
    ([GOOD[0], GOOD[1], {"exit_point": [0.0, math.nan, 3.5]}], "[[cable]] 3 exit_point",
     "finite"),
    ([GOOD[0], GOOD[1], {**GOOD[2], "t_min": math.inf}], "[[cable]] 3 t_min", "finite"),
])
def test_each_bad_robot_file_gives_one_line_naming_file_and_key(cables, where, what):
    [line] = _lines({"cable": cables})
    assert line.startswith(f"bad.toml: {where}: ") and what in line, line


def test_a_file_with_five_mistakes_gets_five_lines():
    lines = _lines({"model": "point", "gravity": -1.0, "colour": "red",
                    "platform": {"mass": 0.0, "inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
                    "cable": [GOOD[0], GOOD[1], {**GOOD[2], "attachment": [0, 0, 0]}]})
    assert len(lines) == 5, lines
    for where in ("top level: unknown key 'colour'", "top level gravity", "[platform] mass",
                  "[platform] inertia", "[[cable]] 3 attachment"):
        assert any(line.startswith(f"bad.toml: {where}") for line in lines), (where, lines)


def test_bad_rigid_platforms_each_give_one_line():
    cables = [{"exit_point": [float(k), 0.0, 3.0], "attachment": [0, 0, 0]} for k in range(6)]
    assert len(_lines({"model": "rigid", "cable": cables})) == 1  # no inertia
    [line] = _lines({"model": "rigid", "cable": cables,
                     "platform": {"inertia": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}})
    assert "[platform] inertia" in line and "not positive definite" in line
    [line] = _lines({"model": "rigid", "platform": {"inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
                     "cable": [*cables[:5], {"exit_point": [9.0, 0.0, 3.0]}]})
    assert "[[cable]] 6 attachment: missing" in line
