"""Statics and workspace of robots from description files: the elasto-static equilibrium against
scipy and the plant's own solver, the stiffness against finite differences, the payload sag
against K^-1 dw, the workspace against its geometric definition, and the commands."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as Polygon
from scipy.optimize import fsolve

from components.physics import plant, statics, tension
from components.physics.geometry import cable_vectors
from orchestrator.cdpr.cli import main
from orchestrator.cdpr.robot_file import load_robot, parse_robot, robot_params
from orchestrator.cdpr.statics import statics_at
from orchestrator.cdpr.workspace import BORDER, GridAxis, evaluate

REPO = Path(__file__).resolve().parents[1]
PAPER = load_robot(REPO / "robots/paper.toml")
PAPER4 = load_robot(REPO / "robots/paper4.toml")


def _numpy_forces(x, b, l_u, ea):
    """The cables' force on the platform, written here with numpy (paper law, eq. 5)."""
    d = np.asarray(b) - np.asarray(x)
    lengths = np.linalg.norm(d, axis=1)
    tau = np.maximum(0.0, np.asarray(ea) * (lengths - np.asarray(l_u)) / lengths)
    return (tau[:, None] * d / lengths[:, None]).sum(axis=0)


@pytest.mark.parametrize("robot", [PAPER, PAPER4], ids=["paper", "paper4"])
def test_the_equilibrium_balances_the_load_as_scipy_finds_it(robot):
    """Cables set to their lengths at the start (no stretch) sag under the platform's weight:
    the equilibrium is scipy's root of the force balance, to 1e-9 m."""
    b, ea = robot.exit_points, [c.ea for c in robot.cables]
    x0 = np.array(robot.pose("start"))
    l_u = np.linalg.norm(np.asarray(b) - x0, axis=1)
    load = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    ours = statics.equilibrium(b, l_u, ea, load, x0)
    theirs = fsolve(lambda x: _numpy_forces(x, b, l_u, ea) + load, x0 - [0, 0, 0.01], xtol=1e-13)
    np.testing.assert_allclose(ours.x, theirs, atol=1e-9)
    assert ours.residual < 1e-9 and ours.x[2] < x0[2]


def test_the_paper_robots_sag_is_the_plants_rest_state():
    """For three cables the plant's own static solver (trilateration and Newton) lands on the
    same point: the plant homed at the start sags by (-4.43, -0.96, -8.34) mm."""
    x0 = PAPER.pose("start")
    l0 = cable_vectors(x0, PAPER.exit_points)[0]
    p = robot_params(PAPER, l0)
    expected = plant.static_equilibrium(l0, p)
    load = (0.0, 0.0, -p.mass * p.gravity)
    ours = statics.equilibrium(PAPER.exit_points, l0, [p.es] * 3, load, x0)
    np.testing.assert_allclose(ours.x, expected, atol=1e-10)
    np.testing.assert_allclose((np.subtract(ours.x, x0)) * 1e3, [-4.43, -0.96, -8.34], atol=0.01)


@pytest.mark.parametrize("robot", [PAPER, PAPER4], ids=["paper", "paper4"])
def test_the_stiffness_is_the_derivative_of_the_cable_force(robot):
    b, ea = robot.exit_points, [c.ea for c in robot.cables]
    x = np.array([0.3, -0.4, 0.8])
    t = tension.distribute_tensions("qp", tension.structure_matrix(b, x), [0, 0, 196.2],
                                    [c.t_min for c in robot.cables],
                                    [c.t_max for c in robot.cables]).tensions
    l_u = statics.unstretched_lengths(b, x, t, ea)
    k = np.array(statics.stiffness(b, x, l_u, ea))
    h, fd = 1e-6, np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd[:, j] = -(np.array(statics.cable_forces(b, x + e, l_u, ea)[1])
                     - np.array(statics.cable_forces(b, x - e, l_u, ea)[1])) / (2 * h)
    np.testing.assert_allclose(k, fd, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(k, k.T, atol=1e-6)  # conservative: the law has a potential
    assert np.all(np.linalg.eigvalsh(k) > 0)


def test_a_small_payload_moves_the_platform_by_k_inverse_dw():
    """On paper4 at the start, the nonlinear move under an added payload and the linear
    prediction K^-1 dw differ at second order: 0.01 kg agrees to 1e-5 relative, and the
    relative difference grows in proportion to the payload (20 kg: about 2000 times more)."""
    def relative_gap(payload):
        r = statics_at(PAPER4, PAPER4.pose("start"), payload=payload).response
        dx, lin = np.array(r.displacement), np.array(r.linear_prediction)
        assert lin[2] < 0
        return np.linalg.norm(dx - lin) / np.linalg.norm(lin)

    small, big = relative_gap(0.01), relative_gap(20.0)
    assert small < 1e-5
    assert 500 < big / small < 8000


def _prism_mask(robot, points):
    """Below the exit points and inside the convex hull of their (x, y): the wrench-feasible
    workspace of a suspended point mass with t_min = 0 and no upper bound."""
    xy = np.array(robot.exit_points)[:, :2]
    centre = xy.mean(axis=0)
    hull = xy[np.argsort(np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0]))]
    inside = Polygon(hull).contains_points(points[:, :2])
    return inside & (points[:, 2] < min(p[2] for p in robot.exit_points))


GRID = (GridAxis(-2.0, 2.0, 17), GridAxis(-2.0, 2.0, 17), GridAxis(0.0, 3.0, 13))


@pytest.mark.parametrize("robot", [PAPER, PAPER4], ids=["paper", "paper4"])
def test_the_workspace_of_a_suspended_robot_without_bounds_is_the_prism(robot):
    unbounded = parse_robot({"gravity": robot.gravity, "platform": {"mass": robot.mass},
                             "cable": [{"exit_point": list(p)} for p in robot.exit_points]})
    result = evaluate(unbounded, GRID, methods=("lp",))
    clear = np.abs(result.margins) >= BORDER
    expected = _prism_mask(unbounded, result.points)
    assert clear.sum() > 0.8 * len(clear)
    np.testing.assert_array_equal(result.feasible["lp"][clear], expected[clear])


def test_the_lp_and_the_improved_closed_form_agree_point_by_point():
    result = evaluate(PAPER4, GRID, methods=("lp", "icf", "cf"))
    clear = np.abs(result.margins) >= BORDER
    np.testing.assert_array_equal(result.feasible["lp"][clear], result.feasible["icf"][clear])
    assert not np.any(result.feasible["cf"] & ~result.feasible["lp"])  # cf: a subset
    assert result.feasible["cf"].sum() < result.feasible["lp"].sum()


def test_permuting_the_cables_of_a_file_permutes_the_tensions():
    order = [2, 0, 3, 1]
    data = {"cable_defaults": {"t_min": 5.0, "t_max": 500.0},
            "cable": [{"exit_point": list(PAPER4.exit_points[i])} for i in order]}
    shuffled = parse_robot(data)
    for method in tension.DISTRIBUTION_METHODS:
        a = statics_at(PAPER4, (1.0, -1.0, 0.25), method=method)
        b = statics_at(shuffled, (1.0, -1.0, 0.25), method=method)
        np.testing.assert_allclose(b.solution.tensions, [a.solution.tensions[i] for i in order],
                                   rtol=1e-9, atol=1e-9)
        assert b.margin.margin == pytest.approx(a.margin.margin, abs=1e-9)


def test_the_statics_command_prints_json_and_fails_where_no_tension_holds(capsys):
    assert main(["statics", "paper4", "--pose", "1,-1,0.25", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["feasible"] and len(doc["tensions_N"]) == 4 and doc["margin_N"] > 0
    # far outside the frame the cables cannot hold the platform within [5, 500] N
    assert main(["statics", "paper4", "--pose", "5,5,0.25"]) == 1
    out = capsys.readouterr().out
    assert "feasible: no" in out and "tension margin: -" in out
    assert main(["statics", "paper4", "--pose", "1,x,0"]) == 2
    assert "--pose 1,x,0: expected X,Y,Z" in capsys.readouterr().err
    assert main(["statics", "paper4", "--pose", "2,2,3.5"]) == 2  # at an exit point: bad input
    assert "coincides with exit point b_4" in capsys.readouterr().err


def test_the_workspace_command_writes_its_files(tmp_path, capsys):
    out = tmp_path / "ws"
    assert main(["workspace", "paper4", "--grid", "-2:2:5,-2:2:5,0:3:4", "--method", "icf",
                 "--out", str(out), "--quiet"]) == 0
    info = json.loads((out / "workspace.json").read_text())
    assert info["points"] == 100 and set(info["feasible"]) == {"lp", "icf"}
    rows = (out / "points.csv").read_text().splitlines()
    assert len(rows) == 101 and rows[0].startswith("x_m,y_m,z_m,margin_N")
    assert (out / "workspace.png").stat().st_size > 10_000
    assert "icf:" in capsys.readouterr().out
    assert main(["workspace", "paper4", "--grid", "-2:2,0:1:2", "--out", str(tmp_path / "x")]) == 2
    assert "--grid" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_the_methods_table_of_the_docs_is_the_registrys():
    from orchestrator.cdpr.statics import methods_table
    assert methods_table() in (REPO / "docs/robots.md").read_text()
