"""Geometric calibration: identify the exit points, drum radii, cable stiffness, winch offsets
and payload mass of the plant from an external instrument's measurements (docs/calibration.md).
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ..schema import CalibrationSettings, Scenario
from .experiment import ExperimentSetup, experiment_setup, hold_pose, hold_problems, with_noise
from .identify import Identification, Noise, design_identifiability, identify, rank_problem
from .model import (N_PARAMETERS, CalibrationDesignError, CalibrationError, pose_command,
                    pose_problems)
from .poses import default_poses

__all__ = ["Calibration", "CalibrationDesignError", "CalibrationError", "calibrate",
           "calibrated_scenario", "design_problems"]

#: Fewest poses: 6 K measurements for 17 unknowns, and at least 7 left for the residual variance.
MIN_POSES = 4


class Calibration(NamedTuple):
    """A finished calibration."""

    settings: CalibrationSettings
    setup: ExperimentSetup
    poses: tuple
    measurements: list  # with noise, as identified
    result: Identification


def _design_problems(poses, setup: ExperimentSetup, s: CalibrationSettings, noise: Noise) -> list:
    if len(poses) < MIN_POSES:
        return [f"{len(poses)} poses are too few: at least {MIN_POSES} are needed for the "
                f"{N_PARAMETERS} unknowns (6 measurements a pose)"]
    problems = pose_problems(poses, setup.nominal, s.min_tension, cond_max=1e3)
    if problems:
        return problems
    q_all = [pose_command(x, setup.nominal, s.min_tension, 1e3).q_ref for x in poses]
    problem = rank_problem(design_identifiability(q_all, setup.nominal, noise))
    return [problem] if problem else []


def _poses(settings: CalibrationSettings, setup: ExperimentSetup) -> tuple:
    """The poses to hold: the settings' own, else the default set of the nominal robot."""
    return settings.poses if settings.poses is not None else default_poses(setup.nominal)


def _where(scenario: Scenario, settings: CalibrationSettings, poses_source: str | None) -> str:
    """What the messages about the poses name: their file, else the scenario."""
    return (f"{poses_source}: poses" if poses_source is not None and settings.poses is not None
            else f"{scenario.source}: calibration")


def design_problems(scenario: Scenario, settings: CalibrationSettings, setup: ExperimentSetup,
                    poses_source: str | None = None) -> list[str]:
    """Every reason the poses cannot make a calibration, known before anything is held (too
    few poses, one outside the nominal workspace, a rank-deficient design), one line each
    (``file: where: what``); ``poses_source`` as for :func:`calibrate`."""
    where = _where(scenario, settings, poses_source)
    noise = Noise(settings.noise_x, settings.noise_zeta)
    return [f"{where}: {p}" for p in _design_problems(_poses(settings, setup), setup, settings,
                                                        noise)]


def calibrate(scenario: Scenario, settings: CalibrationSettings, fmu_dir,
              seed_offset: int = 0, poses_source: str | None = None,
              progress=None, setup: ExperimentSetup | None = None) -> Calibration:
    """Run the calibration experiment on the scenario's plant and identify its parameters.

    The noise is seeded by (``settings.seed``, ``seed_offset``): a study passes the sample.
    ``poses_source`` names the file of ``settings.poses`` in the messages about the poses
    (None: they are the scenario's). ``progress`` (a
    :class:`~orchestrator.core.progress.TaskProgress` of one task per pose, or None) is told of
    each pose held and of the identification. ``setup`` is the scenario's
    :func:`~.experiment.experiment_setup` when the caller has it already.

    Raises
    ------
    CalibrationDesignError
        Listing every bad pose or a rank-deficient design (:func:`design_problems`), before
        anything is held.
    CalibrationError
        Listing every hold that failed or did not come to rest, or a failed fit.
    CosimError
        If the scenario cannot be run.
    """
    setup = experiment_setup(scenario, fmu_dir) if setup is None else setup
    poses = _poses(settings, setup)
    noise = Noise(settings.noise_x, settings.noise_zeta)
    where = _where(scenario, settings, poses_source)
    problems = design_problems(scenario, settings, setup, poses_source)
    if problems:
        raise CalibrationDesignError("\n".join(problems))
    commands = [pose_command(x, setup.nominal, settings.min_tension, 1e3) for x in poses]
    holds = []
    if progress is not None:
        progress.expect(len(commands))
    for k, command in enumerate(commands, start=1):
        holds.append(hold_pose(setup, command, settings))
        if progress is not None:
            progress.advance(f"pose {k} held")
    problems = hold_problems(holds, settings)
    if problems:
        raise CalibrationError("\n".join(f"{where}: {p}" for p in problems))
    rng = np.random.default_rng([settings.seed, seed_offset])
    measured = with_noise([h.measurement for h in holds], noise, rng)
    if progress is not None:
        progress.note("identifying b, r, q0, ES and m")
    return Calibration(settings, setup, tuple(poses), measured,
                       identify(measured, setup.nominal, noise))


#: This process's calibrations by what determines them: a study's strategies share a sample's.
_DONE: dict = {}


def calibrated_scenario(scenario: Scenario, settings: CalibrationSettings, sample: int) -> Scenario:
    """``scenario`` with the reference FMU's model calibrated on its plant (noise seeded by
    ``settings.seed`` and ``sample``); the FMUs of every role must be given in the scenario."""
    from .output import reference_parameters
    # What the experiment depends on: not the controller, not the estimator (a study's
    # strategies with and without it share their sample's calibration).
    key = repr(({r: scenario.fmus.get(r) for r in ("reference", "pid", "plant")}, scenario.robot,
                {r: scenario.parameters.get(r) for r in ("reference", "plant")},
                scenario.model_parameters, scenario.sensing, scenario.simulation.step_size,
                settings, sample))
    if key not in _DONE:
        if len(_DONE) >= 1024:  # a few hundred numbers each; a long study would grow it
            _DONE.clear()
        _DONE[key] = reference_parameters(calibrate(scenario, settings, None, seed_offset=sample))
    return dataclasses.replace(scenario, model_parameters=_DONE[key])
