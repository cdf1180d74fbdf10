"""Every bad input gets one clear answer, all at once (issue 27, items 9 and 10).

A file's problems, those of its own keys and those only its FMUs can tell, come in one run,
one line each, naming the file and the [table] key; no input the user controls ends in an
internal error.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from orchestrator.cdpr.cli import main

REPO = Path(__file__).resolve().parents[1]
RIGID = REPO / "scenarios" / "paper" / "rigid.toml"

#: Eleven mistakes of a scenario file: (the text, the [table] key of its line, what it says).
SCENARIO_MISTAKES = [
    ('[scenario]\nname = 7\n', "[scenario] name", "expected a string"),
    ('colour = "red"\n', "[scenario]", "unknown key 'colour'"),
    ('[controller]\nreference_model = "rigidd"\nkp = 1.0\nki = 1.0\nkd = 1.0\n',
     "[controller] reference_model", "'rigidd' is not an item of the Enumeration"),
    ('[simulation]\nstart_time = 1.0\nstop_time = 0.5\n', "[simulation] stop_time",
     "must be > start_time = 1.0 s"),
    ('step_size = -1e-3\n', "[simulation] step_size", "it must be > 0"),
    ('algorithm = "euler"\n', "[simulation] algorithm", "allowed values: gauss-seidel, jacobi"),
    ('[fmus]\npid = "missing.fmu"\n', "[fmus] pid", "not found"),
    ('[parameters.plant]\nfrobnicate = 1.0\n', "[parameters.plant] frobnicate",
     "FMU instance 'plant' has no variable 'frobnicate'"),
    ('[parameters.reference]\n"Kp[1]" = 2.0\n', "[parameters.reference] Kp[1]",
     "is set by [controller] kp, ki, kd"),
    ('[sensing]\nencoder_counts = -5\n', "[sensing] encoder_counts", "it must be >= 0"),
    ('[estimator]\nforgetting = 2.0\n', "[estimator] forgetting", "it must be in (0, 1]"),
]


def _errors(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def _one_line_each(lines: list[str], path: Path, expected) -> None:
    """Each expected problem is exactly one line ``error: file: [table] key: what``."""
    assert all(line.startswith(f"error: {path}: ") for line in lines), lines
    for where, what in expected:
        hits = [line for line in lines if line.startswith(f"error: {path}: {where}: ") and what in line]
        assert len(hits) == 1, (where, what, lines)
    assert len(lines) == len(expected), lines


def test_eleven_mistakes_of_a_scenario_come_in_one_run(tmp_path, fmu_dir, capsys):
    path = tmp_path / "eleven.toml"
    path.write_text("".join(text for text, _, _ in SCENARIO_MISTAKES))
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    _one_line_each(_errors(capsys), path, [(w, m) for _, w, m in SCENARIO_MISTAKES])
    assert rc == 2 and not (tmp_path / "out" / "summary.json").exists()


def test_tune_gets_the_scenarios_and_its_fmus_problems_in_one_run(tmp_path, fmu_dir, capsys):
    """As run: the file's own mistakes and those only its FMUs can tell, before any cluster."""
    path = tmp_path / "eleven.toml"
    path.write_text("".join(text for text, _, _ in SCENARIO_MISTAKES))
    rc = main(["tune", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir),
               "--quiet", "--budget", "2"])
    _one_line_each(_errors(capsys), path, [(w, m) for _, w, m in SCENARIO_MISTAKES])
    assert rc == 2 and not (tmp_path / "out").exists()


def test_a_plant_that_is_not_a_plant_is_a_head_line_and_one_line_per_variable(tmp_path, fmu_dir,
                                                                               capsys):
    path = tmp_path / "swap.toml"
    path.write_text(f'[fmus]\nplant = "{fmu_dir / "CdprPid.fmu"}"\n')
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    lines = _errors(capsys)
    assert rc == 2 and all(line.startswith(f"error: {path}: [fmus] plant: ") for line in lines), lines
    assert "CdprPid.fmu' does not fit role 'plant'" in lines[0]
    # The plant role's 18 Real variables (zeta, q, qd, x, q_init, l0; 3 each): the PID has none.
    missing = sorted(re.search(r"variable '([^']+)'", line).group(1) for line in lines[1:])
    assert missing == sorted(f"{n}[{i}]" for n in ("zeta", "q", "qd", "x", "q_init", "l0")
                             for i in (1, 2, 3)), lines
    assert f"{len(missing)} problems" in lines[0]
    assert max(len(line) - len(str(path)) for line in lines) < 200, lines  # not one of 3,419


def test_a_study_with_mistakes_of_its_own_and_of_its_fmus_comes_in_one_run(tmp_path, fmu_dir, capsys):
    scenario = tmp_path / "base.toml"  # a mistake of the scenario that only its FMU can tell
    scenario.write_text('[parameters.plant]\nfrobnicate = 1.0\n')
    path = tmp_path / "bad_study.toml"
    path.write_text(f"""
[study]
scenarios = ["{scenario}"]
seed = -1
colour = 1
[simulation]
stop_time = "late"
[[vary]]
parameter = "plant.J[4]"
draw = "uniform"
relative = 0.1
[[vary]]
parameter = "plant.c_damp"
draw = "uniform"
relative = 0.1
[[vary]]
parameter = "pid.Kp[1]"
draw = "grid"
values = [1.0, 2.0]
""")
    rc = main(["study", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    expected = [("[study]", "unknown key 'colour'"), ("[study] seed", "-1 is not allowed"),
                ("[simulation] stop_time", "expected a number, got str 'late'"),
                ("[study] scenarios", f"{scenario}: [parameters.plant] frobnicate: FMU instance "
                 "'plant' has no variable 'frobnicate'"),
                ("[[vary]] 1 parameter", "has no variable 'J[4]'"),
                ("[[vary]] 2 relative", "nominal is 0 (in scenario 'base'), so a relative "
                 "spread leaves it 0: use absolute"),
                ("[[vary]] 3 parameter", "'pid.Kp[1]' is set by [controller] kp, ki, kd")]
    lines = _errors(capsys)
    # the base scenario's parameters and the reserved grid are known without any sample
    _one_line_each(lines, path, expected)
    assert rc == 2 and not (tmp_path / "out").exists()


def test_a_study_sample_that_sets_a_reserved_parameter_is_named(tmp_path, fmu_dir, capsys):
    path = tmp_path / "reserved.toml"
    path.write_text(f'[study]\nscenarios = ["{RIGID}"]\nseed = -1\n[[vary]]\nparameter = '
                    f'"pid.Kp[1]"\ndraw = "grid"\nvalues = [1.0, 2.0]\n')
    rc = main(["study", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    lines = _errors(capsys)
    assert rc == 2 and len(lines) == 2, lines
    assert lines[0] == f"error: {path}: [study] seed: -1 is not allowed; it must be >= 0"
    assert lines[1] == (f"error: {path}: [[vary]] 1 parameter: 'pid.Kp[1]' is set by "
                        "[controller] kp, ki, kd"), lines


# --- item 10: no internal errors from input ---------------------------------------------------
NOT_UTF8 = b'[simulation]\nstop_time = 1.0\n# caf\xe9 in Latin-1\n'


@pytest.mark.parametrize("command", ["run", "study", "calibrate-poses"])
def test_a_file_that_is_not_utf8_is_named(tmp_path, fmu_dir, capsys, command):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(NOT_UTF8)
    out = ["--out", str(tmp_path / "out"), "--fmus", str(fmu_dir)]
    argv = {"run": ["run", str(bad), *out, "--quiet"], "study": ["study", str(bad), *out, "--quiet"],
            "calibrate-poses": ["calibrate", str(RIGID), *out, "--poses", str(bad)]}[command]
    rc = main(argv)
    lines = _errors(capsys)
    assert rc == 2 and lines == [f"error: {bad}: line 3: byte 0xe9 is not UTF-8 text; a "
                                 f"{'pose' if command.endswith('poses') else command.replace('run', 'scenario')} "
                                 "file is TOML, which is UTF-8"], lines


def _usage_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


def test_a_scheduler_that_is_not_an_address_is_a_usage_error(tmp_path, capsys):
    err = _usage_error(capsys, ["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"),
                                "--scheduler", "notanaddress"])
    assert err == ("cdpr-cosim study: error: argument --scheduler: 'notanaddress' is not a "
                   "scheduler address (missing port number in address 'notanaddress'); give "
                   "tcp://HOST:PORT")
    assert not (tmp_path / "o").exists()


def test_traceback_is_taken_after_the_subcommand_too(tmp_path):
    from orchestrator.cdpr.schema import ScenarioError
    with pytest.raises(ScenarioError, match="cannot read the scenario file"):
        main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"), "--traceback"])


def test_reproduce_jobs_must_be_at_least_one(capsys):
    assert _usage_error(capsys, ["reproduce", "--jobs", "0"]) == (
        "cdpr-cosim reproduce: error: argument --jobs: 0 is not allowed; it must be >= 1")


def test_check_options_of_the_dynamic_checks_need_exercise(fmu_dir, capsys, monkeypatch):
    fmu = str(fmu_dir / "CdprPid.fmu")
    assert _usage_error(capsys, ["check", fmu, "--timeout", "5"]) == (
        "cdpr-cosim check: error: --timeout: it applies only to the dynamic checks; add --exercise")
    assert _usage_error(capsys, ["check", fmu, "--quiet"]) == (
        "cdpr-cosim check: error: --quiet: it applies only to the dynamic checks; add --exercise")
    import orchestrator.compliance.exercise as exercise
    seen = []
    monkeypatch.setattr(exercise, "exercise_fmus", lambda paths, **kw: seen.append(kw) or {})
    assert main(["check", fmu, "--exercise", "--steps", "7"]) == 0
    assert main(["check", fmu, "--exercise", "--quiet"]) == 0
    # given and left out: the value given, else the option's own default
    assert [(k["timeout"], k["seed"], k["sequences"], k["steps"], k["checks"], k["progress"])
            for k in seen] == [(30.0, 0, 20, 7, None, True), (30.0, 0, 20, 5, None, False)]


def test_calibrate_names_its_pose_file_and_takes_noise_free_measurements(tmp_path, fmu_dir, capsys):
    poses = tmp_path / "three.toml"
    poses.write_text("poses = [[0.0, -0.5, 0.5], [0.1, -0.5, 0.5], [0.0, -0.4, 0.5]]\n")
    rc = main(["calibrate", str(RIGID), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir),
               "--poses", str(poses), "--noise-x", "0", "--noise-zeta", "0"])
    lines = _errors(capsys)
    assert rc == 2 and len(lines) == 1, lines  # a design that cannot work is bad input
    assert lines[0].startswith(f"error: {poses}: poses: 3 poses are too few"), lines


def test_a_pose_that_is_not_finite_is_named(tmp_path, fmu_dir, capsys):
    poses = tmp_path / "inf.toml"
    poses.write_text("poses = [[0.0, -0.5, 0.5], [inf, -0.5, 0.5], [0.0, nan, 0.5]]\n")
    rc = main(["calibrate", str(RIGID), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir),
               "--poses", str(poses)])
    lines = _errors(capsys)
    assert rc == 2 and lines == [  # one line per problem
        f"error: {poses}: top level poses: pose 2: x = inf is not a finite number; a pose is "
        "[x, y, z] in m",
        f"error: {poses}: top level poses: pose 3: y = nan is not a finite number; a pose is "
        "[x, y, z] in m"], lines


def _no_experiment(monkeypatch):
    """Fail the test if calibrate holds a pose (starts its experiment)."""
    import orchestrator.cdpr.calibration as calibration

    def hold(*args):
        raise AssertionError("the experiment started")
    monkeypatch.setattr(calibration, "hold_pose", hold)


def test_calibrate_gets_the_design_options_and_output_folder_problems_in_one_run(
        tmp_path, fmu_dir, capsys, monkeypatch):
    _no_experiment(monkeypatch)
    poses = tmp_path / "three.toml"
    poses.write_text("poses = [[0.0, -0.5, 0.5], [0.1, -0.5, 0.5], [0.0, -0.4, 0.5]]\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    rc = main(["calibrate", str(RIGID), "--out", str(out), "--fmus", str(fmu_dir),
               "--poses", str(poses), "--hold-time", "-1"])
    lines = _errors(capsys)
    assert rc == 2 and len(lines) == 3, lines
    assert lines[0].startswith("error: command line: calibrate hold_time: "), lines
    assert lines[1].startswith(f"error: {poses}: poses: 3 poses are too few"), lines
    assert lines[2].startswith(f"error: --out {out}: holds files that 'cdpr-cosim calibrate' "
                               "did not write (notes.txt)"), lines
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_calibrate_checks_its_output_folder_before_the_experiment(tmp_path, fmu_dir, capsys,
                                                                   monkeypatch):
    """--overwrite never deletes the pose file or an FMU calibrate reads; refused at once."""
    _no_experiment(monkeypatch)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    poses = out / "poses.toml"
    poses.write_text("poses = " + repr([list(p) for p in _default_poses()]) + "\n")
    rc = main(["calibrate", str(RIGID), "--out", str(out), "--fmus", str(fmu_dir),
               "--poses", str(poses), "--overwrite"])
    lines = _errors(capsys)
    assert rc == 2 and lines == [f"error: --out {out}: holds files that 'cdpr-cosim calibrate' "
                                 f"did not write (notes.txt); --overwrite would "
                                 f"delete '{poses}', which this command reads"], lines
    assert poses.exists()
    plant = out / "MyPlant.fmu"
    import shutil
    shutil.copy(fmu_dir / "CdprPlant.fmu", plant)
    scenario = tmp_path / "mine.toml"
    scenario.write_text(f'[fmus]\nplant = "{plant}"\n')
    rc = main(["calibrate", str(scenario), "--out", str(out), "--fmus", str(fmu_dir),
               "--overwrite"])
    lines = _errors(capsys)
    assert rc == 2 and len(lines) == 1 and f"--overwrite would delete '{plant}'" in lines[0], lines
    assert plant.exists()


def _default_poses():
    from components.physics.params import RobotParams
    from orchestrator.cdpr.calibration.poses import default_poses
    return default_poses(RobotParams())


def test_an_internal_error_has_an_exit_status_of_its_own(tmp_path, capsys, monkeypatch):
    """3: a bug, neither bad input (2) nor work that failed (1)."""
    import orchestrator.cdpr.runner as runner

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")
    monkeypatch.setattr(runner, "load_checked", broken)
    rc = main(["run", str(RIGID), "--out", str(tmp_path / "out")])
    assert rc == 3 and _errors(capsys) == [
        "error: internal error: ZeroDivisionError: a bug (rerun with --traceback)"]


def test_calibrate_refuses_its_own_folder_holding_other_files(tmp_path, fmu_dir, capsys,
                                                             monkeypatch):
    """As run: a folder of calibrate's is used again only when it holds nothing but its files
    (calibration.toml, report.md, residuals.png); refused before the experiment."""
    from orchestrator.cdpr.outputs import claim_output
    _no_experiment(monkeypatch)
    out = claim_output(tmp_path / "out", "calibrate")
    for name in ("calibration.toml", "report.md", "residuals.png"):
        (out / name).write_text("old\n")
    (out / "notes.txt").write_text("mine\n")
    rc = main(["calibrate", str(RIGID), "--out", str(out), "--fmus", str(fmu_dir)])
    assert rc == 2 and _errors(capsys) == [
        f"error: --out {out}: holds files that 'cdpr-cosim calibrate' did not write (notes.txt); "
        "use another --out folder, or add --overwrite to empty it first"]
