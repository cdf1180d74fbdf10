"""The one table from scenario keys to FMU variables, and per-cable keys for N cables
(robots/paper4.toml's FMUs, built once for the module)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cdpr.fmu_builds import ensure_fmus
from orchestrator.cdpr.robot_file import fmu_robot, load_robot
from orchestrator.cdpr.runner import find_fmus, variables_of
from orchestrator.cdpr.scenario import fmu_parameters
from orchestrator.cdpr.scenario_keys import markdown_table, reserved_variables
from orchestrator.cdpr.schema import (Problems, ScenarioError, Sensing, StudyError, parse_scenario,
                                      parse_study)
from orchestrator.cdpr.study.plan import plan_study

REPO = Path(__file__).resolve().parents[1]
PAPER4 = REPO / "robots" / "paper4.toml"
RIGID = REPO / "scenarios" / "paper" / "rigid.toml"


@pytest.fixture(scope="module")
def paper4_fmus(tmp_path_factory):
    """An FMU folder whose paper4/ holds robots/paper4.toml's FMUs (built once)."""
    out = tmp_path_factory.mktemp("fmus4")
    ensure_fmus(out, PAPER4, fmu_robot(load_robot(PAPER4)).data)
    return out


def paper4_scenario(tmp: Path, extra: str = "") -> Path:
    path = tmp / "rigid4.toml"
    path.write_text(f'[scenario]\nname = "rigid4"\n[robot]\nfile = "{PAPER4}"\n'
                    f'[simulation]\nstop_time = 0.1\n{extra}')
    return path


def resolved(path: Path, fmu_dir) -> dict:
    from orchestrator.cdpr.schema import load_scenario
    scenario = load_scenario(path)
    problems = Problems(str(path))
    fmus = find_fmus(scenario, fmu_dir, problems)
    assert not problems.lines, problems.lines
    return fmu_parameters(scenario, variables_of(fmus))


def study_of(tmp: Path, scenarios, vary: str) -> object:
    listed = ", ".join(f'"{s}"' for s in scenarios)
    text = f'[study]\nname = "s"\nscenarios = [{listed}]\nsamples = 2\nseed = 1\n{vary}'
    return parse_study(__import__("tomllib").loads(text), source=str(tmp / "s.toml"),
                       base_dir=tmp)


# --- the table ---------------------------------------------------------------------------
def test_reserved_variables_of_the_paper_robot():
    """Written out by hand: what the scenario keys set, for N = 3."""
    gains = {(inst, f"{g}[{i}]") for inst in ("pid", "reference") for g in ("Kp", "Ki", "Kd")
             for i in (1, 2, 3)}
    others = {("reference", "model"), ("reference", "winch_feedforward"),
              ("reference", "use_estimates"), ("plant", "encoder_counts"), ("plant", "q_noise"),
              ("plant", "qd_noise"), ("plant", "noise_seed")}
    got = reserved_variables(3)
    assert set(got) == gains | others
    assert got[("pid", "Kp[2]")] == "is set by [controller] kp, ki, kd"
    assert got[("plant", "noise_seed")] == "is set by [sensing] seed"
    assert got[("reference", "use_estimates")] == "is set by the presence of an [estimator] table"
    assert ("reference", "Kd[4]") in reserved_variables(4)


def test_sensing_goes_to_the_variables_of_the_table():
    assert Sensing(seed=5, q_noise=1e-4).fmu_values() == {"plant": {"q_noise": 1e-4,
                                                                    "noise_seed": 5}}


def test_docs_show_the_table():
    assert markdown_table() in (REPO / "docs" / "scenarios.md").read_text()


def test_model_gains_and_strategies_come_from_the_registry():
    """A model registered before the scenario files are read has its gains and a strategy."""
    code = """
from components.physics import reference as r
@r.reference_model("extra_model")
class Extra(r.RigidModel):
    gains = (1.0, 2.0, 3.0)
from orchestrator.cdpr.schema import MODEL_GAINS
from orchestrator.cdpr.reproduce import STRATEGIES
print(MODEL_GAINS["extra_model"], STRATEGIES[-1], list(MODEL_GAINS) == list(r.MODELS))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["(1.0,", "2.0,", "3.0)", "extra_model", "True"]


# --- N cables ----------------------------------------------------------------------------
def test_parameters_may_not_set_the_fourth_gain(tmp_path, paper4_fmus):
    path = paper4_scenario(tmp_path, '[parameters.pid]\n"Kp[4]" = 1.0\n')
    with pytest.raises(ScenarioError) as err:
        resolved(path, paper4_fmus)
    assert err.value.problems == [
        f"{path}: [parameters.pid] Kp[4]: is set by [controller] kp, ki, kd"]


def test_gain_lists_of_four(tmp_path, paper4_fmus):
    out = resolved(paper4_scenario(tmp_path, "[controller]\nkp = [1.0, 2.0, 3.0, 4.0]\n"),
                   paper4_fmus)
    assert [out[inst][f"Kp[{i}]"] for inst in ("pid", "reference") for i in (1, 2, 3, 4)] \
        == [1.0, 2.0, 3.0, 4.0] * 2
    with pytest.raises(ScenarioError, match=r"\[controller\] kp: a list of 3 gains; .* N = 4"):
        resolved(paper4_scenario(tmp_path, "[controller]\nkp = [1.0, 2.0, 3.0]\n"), paper4_fmus)


def test_initial_estimates_for_every_cable(tmp_path, paper4_fmus):
    out = resolved(paper4_scenario(tmp_path, "[estimator]\n"), paper4_fmus)
    fmus = find_fmus(parse_scenario({"robot": {"file": str(PAPER4)}}), paper4_fmus, Problems("x"))
    reference = variables_of(fmus)["reference"]
    for i in (1, 2, 3, 4):
        assert out["estimator"][f"J_init[{i}]"] == float(reference[f"J[{i}]"].start)
        assert out["estimator"][f"r[{i}]"] == float(reference[f"r[{i}]"].start)


def test_study_star_draws_one_column_per_cable(tmp_path, paper4_fmus):
    study = study_of(tmp_path, [paper4_scenario(tmp_path)],
                     '[[vary]]\nparameter = "plant.J[*]"\ndraw = "normal"\nrelative = 0.1\n'
                     '[[vary]]\nparameter = "plant.b[*,3]"\ndraw = "grid"\nvalues = [3.5]\n'
                     '[[vary]]\nparameter = "controller.kp"\ndraw = "uniform"\nrelative = 0.1\n')
    plan = plan_study(study, paper4_fmus)
    varied = plan.columns[2:plan.columns.index("rms_norm_mm")]
    assert varied == [f"plant.J[{i}]" for i in (1, 2, 3, 4)] \
        + [f"plant.b[{i},3]" for i in (1, 2, 3, 4)] + ["controller.kp"]
    assert len(plan.tasks) == 2 and all(len(t.values["controller.kp"]) == 4 for t in plan.tasks)
    assert len({t.values["plant.J[4]"] for t in plan.tasks}) == 2  # drawn, not the nominal
    assert plan.study.vary[3].name == "J[4]" and plan.units["plant.J[4]"] == "kg.m2"


def test_study_star_on_robots_of_other_n(tmp_path, paper4_fmus):
    ensure_fmus(paper4_fmus)  # the paper robot's, for rigid.toml
    study = study_of(tmp_path, [paper4_scenario(tmp_path), RIGID],
                     '[[vary]]\nparameter = "plant.J[*]"\ndraw = "normal"\nrelative = 0.1\n')
    with pytest.raises(StudyError) as err:
        plan_study(study, paper4_fmus)
    assert any("[[vary]] 1 parameter: 'plant.J[*]' stands for J[1], J[2], J[3], J[4] with the "
               "FMUs of scenario 'rigid4' (N = 4 cables) but J[1], J[2], J[3] with those of "
               "'rigid' (N = 3)" in p for p in err.value.problems), err.value.problems


def test_study_reserved_star(tmp_path, paper4_fmus):
    study = study_of(tmp_path, [paper4_scenario(tmp_path)],
                     '[[vary]]\nparameter = "pid.Kp[*]"\ndraw = "normal"\nrelative = 0.1\n')
    with pytest.raises(StudyError) as err:
        plan_study(study, paper4_fmus)
    assert [p.split(": ", 1)[1] for p in err.value.problems] == [
        f"[[vary]] 1 parameter: 'pid.Kp[{i}]' is set by [controller] kp, ki, kd"
        for i in (1, 2, 3, 4)]


def test_star_that_matches_nothing_names_it(tmp_path, paper4_fmus):
    study = study_of(tmp_path, [paper4_scenario(tmp_path)],
                     '[[vary]]\nparameter = "plant.Jx[*]"\ndraw = "normal"\nrelative = 0.1\n'
                     '[[vary]]\nparameter = "plant.J[*]"\ndraw = "normal"\nrelative = 0.1\n'
                     '[[vary]]\nparameter = "plant.J[2]"\ndraw = "normal"\nrelative = 0.1\n')
    with pytest.raises(StudyError) as err:
        plan_study(study, paper4_fmus)
    lines = [p.split(": ", 1)[1] for p in err.value.problems]
    assert lines[0].startswith("[[vary]] 3 parameter: 'plant.J[2]' is varied twice")
    assert lines[1].startswith("[[vary]] 1 parameter: FMU instance 'plant' (CdprPlant.fmu) has "
                               "no variable 'Jx[*]'")
    assert len(lines) == 2


def test_the_tables_checks_are_the_key_tables():
    """[estimator] and [sensing] check exactly the keys the key table maps to FMU variables:
    a key added to one and not the other would be refused, or read and never set."""
    from orchestrator.cdpr.scenario_file import Estimator, Sensing
    from orchestrator.cdpr.scenario_keys import keys_of
    assert set(Estimator.CHECKS) == set(keys_of("estimator"))
    assert set(Sensing.CHECKS) == set(keys_of("sensing"))
