"""The plant's static equilibrium on a redundant robot (4 cables): unstretched lengths set so
that the cables pull with given tensions at a pose must put the platform back at that pose,
pulling with those tensions (the construction is the independent result)."""
import pytest

from components.physics import params, plant, tension
from components.physics.geometry import cable_vectors

PAPER4 = [(2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5), (2.0, 2.0, 3.5)]


@pytest.mark.parametrize("pose", [(1.0, -1.0, 0.25), (0.0, 0.0, 0.25), (0.5, -1.0, 1.5),
                                  (0.8, 1.0, 0.6)])
@pytest.mark.parametrize("method", ["qp", "icf"])
def test_unstretched_lengths_of_distributed_tensions_hold_the_platform_there(pose, method):
    robot = params.RobotParams(b=PAPER4, t_min=5.0, t_max=500.0)
    wrench = [0.0, 0.0, robot.mass * robot.gravity]
    solution = tension.distribute_tensions(method, tension.structure_matrix(PAPER4, pose), wrench,
                                           robot.t_min, robot.t_max)
    assert solution.feasible
    lengths, _ = cable_vectors(pose, PAPER4)
    l_u = [L * (1.0 - t / robot.es) for L, t in zip(lengths, solution.tensions)]
    x = plant.static_equilibrium(l_u, robot)
    assert x == pytest.approx(pose, abs=1e-9)
    y = [*x, 0.0, 0.0, 0.0, *[0.0] * 4, *[0.0] * 4]
    robot_at = params.RobotParams(b=PAPER4, l0=l_u, t_min=5.0, t_max=500.0)
    _dy, tau = plant.plant_rhs(0.0, y, [0.0] * 7, robot_at)
    assert tau == pytest.approx(solution.tensions, rel=1e-6)
