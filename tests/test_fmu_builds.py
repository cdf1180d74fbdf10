"""FMUs built for a robot file: the robot data they carry, scenarios and studies that name their
robot, and the one policy that builds them on demand (orchestrator/cdpr/fmu_builds.py)."""
from __future__ import annotations

import runpy
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import pytest

from components import robot_data
from components.build import (FINGERPRINT_MEMBER, FMUS, fmus_up_to_date, robot_module_text)
from orchestrator.cdpr.fmu_builds import fmu_folder, scenario_fmu_folder
from orchestrator.cdpr.robot_file import RobotFileError, fmu_robot, load_robot, parse_robot
from orchestrator.cdpr.runner import find_fmus
from orchestrator.cdpr.schema import Problems, ScenarioError, load_study, parse_scenario

REPO = Path(__file__).resolve().parents[1]
PAPER4 = REPO / "robots/paper4.toml"


def cosim(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_the_fmu_robot_of_robots_paper_toml_is_the_shipped_robot_data():
    robot = fmu_robot(load_robot(REPO / "robots/paper.toml"))
    assert robot.data == robot_data.ROBOT and robot.notes == ()
    assert list(robot.data) == list(robot_data.ROBOT)  # same keys, same order


def test_the_written_robot_module_gives_back_every_float_exactly(tmp_path):
    data = fmu_robot(parse_robot({"cable_defaults": {"EA": 1234.5678901234567, "t_max": 1e300},
                                  "cable": [{"exit_point": [0.1, 0.2, 3.0000000000000004]},
                                            {"exit_point": [1 / 3, 0, 3]},
                                            {"exit_point": [0, 2 / 3, 3]}]})).data
    (tmp_path / "robot_data.py").write_text(robot_module_text(data))
    module = runpy.run_path(str(tmp_path / "robot_data.py"))
    assert module["ROBOT"] == data and module["N_CABLES"] == 3


def test_ea_becomes_e_with_the_diameter_and_the_build_says_so():
    robot = fmu_robot(parse_robot({"cable_defaults": {"EA": 1000.0, "diameter": 2e-3},
                                   "cable": [{"exit_point": [0, 0, 3]}, {"exit_point": [1, 0, 3]},
                                             {"exit_point": [0, 1, 3]}]}, source="ea.toml"))
    assert robot.data["diameter"] == 2e-3
    assert robot.data["E"] == 1000.0 / (3.141592653589793 * 1e-3 ** 2)
    assert len(robot.notes) == 1 and "ea.toml" in robot.notes[0] and "E = EA" in robot.notes[0]


def test_what_the_fmus_cannot_model_is_one_line_per_problem():
    cables = [{"exit_point": [0, 0, 3], "damping": 1.0}, {"exit_point": [1, 0, 3], "E": 1e9},
              {"exit_point": [0, 1, 3]}, {"exit_point": [1, 1, 3]}, {"exit_point": [2, 1, 3]},
              {"exit_point": [1, 2, 3]}]
    rigid = parse_robot({"model": "rigid", "platform": {"inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
                         "cable": [{**c, "attachment": [0, 0, 0]} for c in cables]}, source="r.toml")
    with pytest.raises(RobotFileError) as err:
        fmu_robot(rigid)
    lines = err.value.problems
    assert [l.split(": ")[1] for l in lines] == ["model", "[[cable]] E",
                                                  "[[cable]] damping"], lines
    assert all(l.startswith("r.toml: ") for l in lines)


def _bad_robot(tmp_path) -> Path:
    bad = tmp_path / "bad.toml"
    bad.write_text('[cable_defaults]\nt_min = -1.0\n[[cable]]\nexit_point = [0, 0, 3]\n'
                   '[[cable]]\nexit_point = [1, 0, 3]\ndamping = 2.0\n')
    return bad


def test_build_robot_with_a_bad_file_is_one_line_per_problem(tmp_path):
    proc = cosim("build", "--robot", _bad_robot(tmp_path), "--out", tmp_path / "out")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 2 and all(l.startswith(f"error: {tmp_path / 'bad.toml'}: ") for l in lines)
    assert "t_min" in lines[0] and "at least 3" in lines[1] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
    same = subprocess.run([sys.executable, "-m", "components.build", "--robot",
                           str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=REPO)
    assert same.returncode == 2 and same.stderr == proc.stderr


def test_a_scenario_naming_a_bad_robot_file_is_one_line_per_problem(tmp_path, fmu_dir):
    _bad_robot(tmp_path)
    (tmp_path / "s.toml").write_text('[robot]\nfile = "bad.toml"\n[simulation]\nstop_time = 0.01\n')
    proc = cosim("run", tmp_path / "s.toml", "--out", tmp_path / "run", "--fmus", fmu_dir, "--quiet")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 2, proc.stderr
    assert all(l.startswith(f"error: {tmp_path / 's.toml'}: [robot] file: {tmp_path / 'bad.toml'}: ")
               for l in lines), lines


def test_fmus_cannot_model_a_robot_whose_cables_differ_named_by_a_scenario(tmp_path):
    (tmp_path / "r.toml").write_text('[[cable]]\nexit_point = [0, 0, 3]\nE = 1e9\n'
                                     '[[cable]]\nexit_point = [1, 0, 3]\n'
                                     '[[cable]]\nexit_point = [0, 1, 3]\n')
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"robot": {"file": "r.toml"}}, source="s.toml", base_dir=tmp_path)
    assert err.value.problems == [f"s.toml: [robot] file: {tmp_path / 'r.toml'}: [[cable]] E: "
                                  "differs between cables (1: 1000000000.0, 2: 70000000000.0, 3: "
                                  "70000000000.0); the FMUs take one cable material for every "
                                  "cable"]


def test_the_paper_robot_named_by_file_uses_the_fmu_folder_itself(tmp_path):
    s = parse_scenario({"robot": {"file": str(REPO / "robots/paper.toml")}}, base_dir=tmp_path)
    assert s.robot_data == robot_data.ROBOT and s.robot == {}
    assert scenario_fmu_folder(s, tmp_path / "fmus", build=False) == tmp_path / "fmus"
    assert not (tmp_path / "fmus").exists()


@pytest.fixture(scope="module")
def paper4_build(tmp_path_factory):
    """A scenario naming paper4 (relative to its file), its FMUs built on demand by the
    scenario's FMU lookup, as run, export and study do."""
    root = tmp_path_factory.mktemp("paper4")
    (root / "scenarios").mkdir()
    scen = root / "scenarios" / "p4.toml"
    shutil.copy(PAPER4, root / "paper4.toml")
    scen.write_text('[robot]\nfile = "../paper4.toml"\nm = 20.0\n')
    scenario = parse_scenario({"robot": {"file": "../paper4.toml", "m": 20.0}}, source=str(scen),
                              base_dir=scen.parent)
    problems = Problems(str(scen))
    fmus = find_fmus(scenario, root / "fmus", problems)
    return root, scenario, fmus, problems


def test_a_scenario_naming_paper4_builds_its_fmus_into_a_folder_of_their_own_once(paper4_build):
    root, scenario, fmus, problems = paper4_build
    folder = root / "fmus" / "paper4"
    assert problems.lines == [] and scenario.robot == {"m": 20.0}
    assert fmus == {r: str(folder / f) for r, f in (("reference", "CdprReference.fmu"),
                                                     ("pid", "CdprPid.fmu"), ("plant", "CdprPlant.fmu"))}
    assert fmu_folder(root / "fmus", scenario.robot_data) == folder
    assert fmus_up_to_date(folder, scenario.robot_data) and not fmus_up_to_date(folder)
    assert not (root / "fmus" / "CdprPid.fmu").exists()  # the paper robot's are not built
    with zipfile.ZipFile(folder / "CdprPid.fmu") as z:
        name = next(n for n in z.namelist() if n.endswith("/robot_data.py"))
        (root / "robot_data.py").write_bytes(z.read(name))
    assert runpy.run_path(str(root / "robot_data.py"))["ROBOT"] == fmu_robot(load_robot(PAPER4)).data
    mtimes = {f: (folder / f"{f}.fmu").stat().st_mtime_ns for f in FMUS}
    again = Problems(str(root))
    assert find_fmus(scenario, root / "fmus", again) == fmus and again.lines == []
    assert {f: (folder / f"{f}.fmu").stat().st_mtime_ns for f in FMUS} == mtimes  # not rebuilt


def test_a_stale_build_of_a_robot_is_rebuilt(paper4_build):
    root, scenario, _, _ = paper4_build
    folder = root / "fmus" / "paper4"
    with zipfile.ZipFile(folder / "CdprPlant.fmu", "a") as z, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name": the later member wins on read
        z.writestr(FINGERPRINT_MEMBER, "an older build")
    assert not fmus_up_to_date(folder, scenario.robot_data)
    scenario_fmu_folder(scenario, root / "fmus")
    assert fmus_up_to_date(folder, scenario.robot_data)


def test_the_source_tree_keeps_its_robot_data():
    assert runpy.run_path(str(REPO / "components/robot_data.py"))["ROBOT"] == robot_data.ROBOT
    assert fmu_robot(load_robot(REPO / "robots/paper.toml")).data == robot_data.ROBOT


def test_a_gain_list_of_the_wrong_length_names_the_key_the_length_and_n(tmp_path, fmu_dir):
    (tmp_path / "s.toml").write_text('[controller]\nkp = [1.0, 2.0, 3.0, 4.0]\nki = 1.0\n')
    proc = cosim("run", tmp_path / "s.toml", "--out", tmp_path / "run", "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: {tmp_path / 's.toml'}: [controller] kp: a list of 4 gains; the FMUs' robot has "
        "N = 3 cables: give 3 gains (one per winch) or one number"]


def test_a_study_names_its_robot_relative_to_the_study_file(tmp_path):
    (tmp_path / "s.toml").write_text("")
    (tmp_path / "st").mkdir()
    (tmp_path / "st" / "study.toml").write_text(
        '[study]\nscenarios = ["../s.toml"]\n[robot]\nfile = "../../paper4.toml"\nm = 21.0\n')
    shutil.copy(PAPER4, tmp_path.parent / "paper4.toml")
    study = load_study(tmp_path / "st" / "study.toml")
    assert study.robot == {"m": 21.0, "file": str((tmp_path.parent / "paper4.toml").resolve())}


@pytest.mark.parametrize("robot", ["paper", "paper4"])
def test_the_fmus_of_both_shipped_robots_pass_the_strict_exercised_check(robot, fmu_dir,
                                                                         paper4_build):
    """Needs the N-cable slaves (issue 28's other items) for paper4."""
    folder = fmu_dir if robot == "paper" else paper4_build[0] / "fmus" / "paper4"
    proc = cosim("check", "--strict", "--exercise", *sorted(folder.glob("*.fmu")))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
