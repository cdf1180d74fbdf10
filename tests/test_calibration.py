"""Calibration (docs/calibration.md): recovery of known parameters, honest uncertainty, the
identifiability of a degenerate design, the parameter file in a scenario, bad input."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from components.physics.geometry import cable_vectors
from components.physics.params import HelixParams, RobotParams
from components.physics.trajectory import start_point
from orchestrator.cdpr.calibration import MIN_POSES, calibrate
from orchestrator.cdpr.calibration.identify import (Noise, design_identifiability, identify,
                                                    rank_problem)
from orchestrator.cdpr.calibration.model import (PARAMETER_NAMES, CalibrationError, Measurement,
                                                 parameter_vector, pose_command, predict)
from orchestrator.cdpr.calibration.output import write_calibration
from orchestrator.cdpr.calibration.poses import default_poses
from orchestrator.cdpr.calibration.experiment import with_noise
from orchestrator.cdpr.cli import main
from orchestrator.cdpr.runner import prepare
from orchestrator.cdpr.schema import (CalibrationSettings, Problems, ScenarioError, Table,
                                      load_scenario, parse_scenario, parse_study)

NOISE = Noise(5e-5, 1e-3)
NOMINAL = RobotParams(l0=cable_vectors(start_point(HelixParams()), RobotParams().b)[0])
#: A plant off the nominal robot in every unknown (exit points by mm, r by 1 %, ES by 7 %).
TRUE = dataclasses.replace(
    NOMINAL, mass=21.3, r=(0.0504, 0.0497, 0.0502), es=NOMINAL.es * 1.07, q0=(0.01, -0.02, 0.0),
    b=((2.003, -1.996, 3.502), (-2.004, -2.001, 3.497), (0.002, 2.004, 3.503)))


def physics_measurements(robot: RobotParams, poses) -> list:
    """Exact rest values from the physics (the co-simulated hold is still only to ~1e-9 m/s)."""
    out = []
    for x in poses:
        q = pose_command(x, NOMINAL, 1.0, 1e3).q_ref
        x_rest, zeta = predict(q, robot)
        out.append(Measurement(q, zeta, x_rest))
    return out


def test_noise_free_recovery_to_1e9():
    result = identify(physics_measurements(TRUE, default_poses(NOMINAL)), NOMINAL, NOISE)
    truth = parameter_vector(TRUE)
    scale = np.where(truth == 0.0, 1.0, np.abs(truth))
    assert result.identifiability.rank == len(PARAMETER_NAMES)
    assert np.max(np.abs(result.theta - truth) / scale) < 1e-9


def test_noisy_estimates_within_three_reported_sigma():
    """Over 40 noise draws, the error of every unknown against its reported sigma: within 3
    sigma nearly always, and the z-scores have about unit spread (the sigma is honest)."""
    exact = physics_measurements(TRUE, default_poses(NOMINAL))
    truth = parameter_vector(TRUE)
    z = []
    for seed in range(40):
        noisy = with_noise(exact, NOISE, np.random.default_rng(seed))
        r = identify(noisy, NOMINAL, NOISE)
        z.append((r.theta - truth) / r.std)
    z = np.array(z)
    assert np.mean(np.abs(z) < 3.0) > 0.98
    assert 0.7 < np.std(z) < 1.3


def test_poses_on_a_line_name_what_they_cannot_determine():
    line = [(0.0, -0.5, z) for z in (0.0, 0.3, 0.6, 0.9, 1.2, 1.5)]
    q_all = [pose_command(x, NOMINAL, 1.0, 1e3).q_ref for x in line]
    ident = design_identifiability(q_all, NOMINAL, NOISE)
    assert ident.rank < len(PARAMETER_NAMES)
    message = rank_problem(ident)
    for name in ident.undetermined_parameters:
        assert name in message
    # Independent check: moving the exit points by a rotation about the vertical line of the
    # poses changes no prediction, and the rotation's parameters are the ones named.
    angle = 1e-4
    c, s = np.cos(angle), np.sin(angle)
    axis = np.array([0.0, -0.5])
    b_rot = []
    for row in NOMINAL.b:
        d = np.array(row[:2]) - axis
        b_rot.append((axis[0] + c * d[0] - s * d[1], axis[1] + s * d[0] + c * d[1], row[2]))
    rotated = dataclasses.replace(NOMINAL, b=b_rot)
    for q in q_all:
        x0, z0 = predict(q, NOMINAL)
        x1, z1 = predict(q, rotated)
        assert np.allclose(x0[2], x1[2], atol=1e-12) and np.allclose(z0, z1, rtol=1e-9)
    moved = {f"b[{i + 1},{j + 1}]" for i in range(3) for j in range(2)
             if abs(b_rot[i][j] - NOMINAL.b[i][j]) > 1e-6 * angle}
    assert set(ident.undetermined_parameters) <= moved | {"b[1,3]", "b[2,3]", "b[3,3]"}
    assert set(ident.undetermined_parameters) & moved


@pytest.fixture(scope="module")
def calibrated(fmu_dir, tmp_path_factory):
    """The calibration of a mismatched plant through the co-simulated hold, written out."""
    out = tmp_path_factory.mktemp("calibration")
    scenario = parse_scenario({"parameters": {"plant": {"m": 21.0, "r[2]": 0.0504, "E": 75e9,
                                                        "b[3,2]": 2.004}}}, source="mismatch")
    cal = calibrate(scenario, CalibrationSettings(), fmu_dir)
    return cal, write_calibration(cal, out, "mismatch"), out


def test_cosimulated_calibration_finds_the_plant(calibrated):
    cal, _written, _out = calibrated
    truth = parameter_vector(cal.setup.plant)
    assert np.all(np.abs(cal.result.theta - truth) < 3.5 * cal.result.std)
    assert 0.3 < cal.result.residual_variance < 3.0


def test_parameter_file_round_trips_into_a_scenario(calibrated, fmu_dir):
    cal, written, out = calibrated
    scenario_file = out / "calibrated.toml"
    scenario_file.write_text('[model]\nparameters = "calibration.toml"\n')
    scenario = load_scenario(scenario_file)
    reference = prepare(scenario, fmu_dir, progress=False).parameters["reference"]
    theta = dict(zip(PARAMETER_NAMES, cal.result.theta))
    assert reference["b[3,2]"] == theta["b[3,2]"] and reference["m"] == theta["m"]
    es = reference["E"] * np.pi * (0.5 * cal.setup.d_cable) ** 2
    assert es == pytest.approx(theta["ES"], rel=1e-15)
    assert set(written) == {"calibration.toml", "report.md", "residuals.png"}


def test_model_file_and_reference_parameters_clash(calibrated, fmu_dir):
    _cal, _written, out = calibrated
    path = out / "clash.toml"
    path.write_text('[model]\nparameters = "calibration.toml"\n[parameters.reference]\n"r[1]" = 0.05\n')
    with pytest.raises(ScenarioError, match=r"r\[1\].*set it in one place"):
        prepare(load_scenario(path), fmu_dir, progress=False)


def test_bad_poses_are_all_reported_and_nothing_is_written(fmu_dir, tmp_path, capsys):
    pose_file = tmp_path / "poses.toml"
    pose_file.write_text("poses = [[0.0, -0.5, 0.5], [5.0, 0.0, 0.5], [0.0, -0.5, 4.0], "
                         "[0.0, -2.5, 1.0], [0.5, -1.0, 1.0]]\n")
    out = tmp_path / "out"
    code = main(["calibrate", "scenarios/paper/rigid.toml", "--out", str(out), "--fmus",
                 str(fmu_dir), "--poses", str(pose_file)])
    lines = capsys.readouterr().err.splitlines()
    assert code == 2 and not out.exists()  # bad input: the experiment did not start
    assert [line.split(": ")[3].split(" [")[0] for line in lines] == ["pose 2", "pose 3", "pose 4"]
    assert "outside the workspace" in lines[0] and "below the exit points" in lines[1]
    assert "tau_rg[" in lines[2] and "below tau_min = 1 N" in lines[2]


def test_too_few_poses_and_a_degenerate_design_fail_before_the_experiment(fmu_dir):
    few = default_poses(NOMINAL)[:MIN_POSES - 1]
    with pytest.raises(CalibrationError, match="too few") as err:
        calibrate(parse_scenario({}), CalibrationSettings(poses=few), fmu_dir)
    assert err.value.exit_status == 2  # bad input: nothing was held
    line = tuple((0.0, -0.5, z) for z in (0.0, 0.5, 1.0, 1.5))
    with pytest.raises(CalibrationError, match="undetermined: b") as err:
        calibrate(parse_scenario({}), CalibrationSettings(poses=line), fmu_dir)
    assert err.value.exit_status == 2


def test_a_short_hold_is_not_still(fmu_dir):
    """A heavier plant than the model sags when the hold starts; 0.2 s is too short to rest."""
    heavy = parse_scenario({"parameters": {"plant": {"m": 22.0}}})
    with pytest.raises(CalibrationError, match="not still after hold_time = 0.2 s") as err:
        calibrate(heavy, CalibrationSettings(hold_time=0.2), fmu_dir)
    assert len(str(err.value).splitlines()) == 12  # every pose
    assert err.value.exit_status == 1  # the experiment ran and failed


def test_calibration_table_lists_every_bad_key(tmp_path):
    study = {"study": {"scenarios": [str(tmp_path / "s.toml")]},
             "calibration": {"noise_x": -1.0, "seed": -2, "poses": [[0, 0]], "typo": 1}}
    (tmp_path / "s.toml").write_text("")
    with pytest.raises(ScenarioError) as err:
        parse_study(study, source="study.toml")
    text = str(err.value)
    for what in ("noise_x", "seed", "pose 1", "unknown key 'typo'"):
        assert what in text
    assert len(text.splitlines()) == 4


def test_noise_free_measurements_are_a_calibration_too():
    """--noise-x 0 --noise-zeta 0: the residuals weighed as at the default levels, exact data
    recovered as exactly as with those levels assumed."""
    measured = physics_measurements(TRUE, default_poses(NOMINAL))
    result = identify(measured, NOMINAL, Noise(0.0, 0.0))
    truth = parameter_vector(TRUE)
    scale = np.where(truth == 0.0, 1.0, np.abs(truth))
    assert result.identifiability.rank == len(PARAMETER_NAMES)
    assert np.max(np.abs(result.theta - truth) / scale) < 1e-9
    assert np.all(np.isfinite(result.std)) and np.all(np.isfinite(result.residuals_x))
    settings = CalibrationSettings.from_table(Table(Problems("t"), "t", {"noise_x": 0.0}))
    assert settings.noise_x == 0.0
