"""calibrate and tune identify and tune robots of three cables only so far: on the redundant
robot paper4 they refuse, naming the scenario's [robot] file and N, as bad input (exit 2),
instead of running the three-cable experiment on four cables."""
import pytest

from orchestrator.cdpr.calibration.experiment import experiment_setup
from orchestrator.cdpr.calibration.model import CalibrationDesignError
from orchestrator.cdpr.reproduce import scenario_path
from orchestrator.cdpr.schema import ScenarioError, load_scenario
from orchestrator.cdpr.study.tune import winch_loops


@pytest.fixture(scope="module")
def paper4(tmp_path_factory):
    """scenarios/paper4/rigid.toml and an FMU folder where its FMUs are built on demand."""
    return load_scenario(scenario_path("rigid", "paper4")), tmp_path_factory.mktemp("fmus")


def test_calibrate_refuses_a_robot_of_four_cables(paper4):
    scenario, fmus = paper4
    with pytest.raises(CalibrationDesignError) as err:
        experiment_setup(scenario, fmus)
    assert "[robot] file: the robot has 4 cables" in str(err.value)
    assert err.value.exit_status == 2


def test_tune_refuses_a_robot_of_four_cables(paper4):
    scenario, fmus = paper4
    with pytest.raises(ScenarioError) as err:
        winch_loops(scenario, fmus)
    assert "[robot] file: the robot has 4 cables" in str(err.value)
