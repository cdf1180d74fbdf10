"""Building our FMUs on demand: the one policy of ``run``, ``export``, ``study``, ``tune`` and
``reproduce``.

The FMUs of the paper robot (``components/robot_data.py``, the default build) are in the FMU
folder itself (``--fmus``, default ``fmus/``); those of another robot in a sub-folder named
after it (``fmus/paper4/``); the FMI 3.0 builds of either in its ``fmi3/`` sub-folder
(``fmus/fmi3/``, ``fmus/paper4/fmi3/``: where ``cdpr-cosim build`` writes them). A folder is current when every FMU in it carries the fingerprint
of the present source and robot data (:func:`components.build.fmus_up_to_date`); otherwise the
FMUs are built into it, in an isolated child process (``python -m components.build``), so that
the build's imports never linger in this one.
"""
from __future__ import annotations

import logging
import subprocess
from pathlib import Path

from ..core.child import python_module
from ..core.errors import CosimError

logger = logging.getLogger(__name__)


class FmuBuildError(CosimError):
    """Building the FMUs of a robot failed; the message names the folder and the build's
    error."""


def is_default_robot(robot: dict | None) -> bool:
    """Whether ``robot`` (FMU robot data, None: the default) is the robot of the default build."""
    if robot is None:
        return True
    from components.build import default_robot
    return robot == default_robot()


def robot_folder(fmu_dir, robot: dict | None = None) -> Path:
    """Where the build of ``robot`` (FMU robot data; None: the paper robot) goes: ``fmu_dir``
    for the default build's robot, else ``fmu_dir/<robot name>``."""
    return Path(fmu_dir) if is_default_robot(robot) else Path(fmu_dir) / robot["name"]


def fmu_folder(fmu_dir, robot: dict | None = None, fmi: int = 2) -> Path:
    """Where the FMUs of ``robot`` (FMU robot data; None: the paper robot) in FMI version
    ``fmi`` (2 or 3) are: :func:`robot_folder`, and for FMI 3.0 its ``fmi3/`` sub-folder."""
    from components.build.fmi3_description import FMI3_FOLDER
    folder = robot_folder(fmu_dir, robot)
    return folder / FMI3_FOLDER if fmi == 3 else folder


def ensure_fmus(fmu_dir, robot_file=None, robot: dict | None = None, fmi: int = 2) -> Path:
    """The folder of the FMI ``fmi`` (2 or 3) FMUs of the robot of ``robot_file`` (its FMU
    robot data ``robot``; both None: the paper robot) under ``fmu_dir``, built there first
    when an FMU is missing or was built from other source or for other robot data (only
    that version: ``--fmi 2`` or ``--fmi 3``).

    Raises
    ------
    FmuBuildError
        If the build fails, with its last line of error.
    """
    from components.build import fmus_up_to_date
    folder = fmu_folder(fmu_dir, robot, fmi)
    if fmus_up_to_date(folder, None if is_default_robot(robot) else robot):
        return folder
    logger.info("building the FMI %d.0 FMUs into %s (missing, or built from other source or for "
                "another robot)", fmi, folder)
    command = ["--out", robot_folder(fmu_dir, robot), "--fmi", str(fmi)]
    if robot_file is not None and not is_default_robot(robot):
        command += ["--robot", Path(robot_file).resolve()]
    proc = subprocess.run(python_module("components.build", *command), capture_output=True,
                          text=True)
    if proc.returncode != 0:
        last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode
        raise FmuBuildError(f"building the FMUs into '{folder}' failed: {last}")
    return folder


def scenario_fmu_folder(scenario, fmu_dir, build: bool | None = None) -> Path:
    """The folder of our FMUs for ``scenario``'s robot (its ``[robot] file``) and FMI version
    (its ``[simulation] fmi``) under ``fmu_dir``, built first when missing or stale
    (:func:`ensure_fmus`).

    ``build`` None (the default): another robot's folder, ours to manage, is built when missing
    or stale; the paper robot's folder (``fmu_dir`` itself, the user's) is built when it holds
    none of our FMUs, and a stale one is only warned about (it may hold FMUs the user made or
    changed on purpose). True or False: build when missing or stale, or never."""
    from components.build import FMUS
    robot = getattr(scenario, "robot_data", None)
    simulation = getattr(scenario, "simulation", None)
    fmi = getattr(simulation, "fmi", 2)
    folder = fmu_folder(fmu_dir, robot, fmi)
    if build is None and is_default_robot(robot):
        if not any((folder / f"{name}.fmu").exists() for name in FMUS):
            return ensure_fmus(fmu_dir, None, robot, fmi)
        from components.build import fmus_up_to_date
        if not fmus_up_to_date(folder):
            logger.warning("the FMUs in %s were built from other source (or one is missing): "
                           "'cdpr-cosim build --out %s' rebuilds them", folder, fmu_dir)
        return folder
    if build or build is None:
        return ensure_fmus(fmu_dir, getattr(scenario, "robot_file", None), robot, fmi)
    return folder
