"""Building our FMUs on demand: the one policy of ``run``, ``export``, ``study``, ``tune`` and
``reproduce``.

The FMUs of the paper robot (``components/robot_data.py``, the default build) are in the FMU
folder itself (``--fmus``, default ``fmus/``); those of another robot in a sub-folder named
after it (``fmus/paper4/``). A folder is current when every FMU in it carries the fingerprint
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


def fmu_folder(fmu_dir, robot: dict | None = None) -> Path:
    """Where the FMUs of ``robot`` (FMU robot data; None: the paper robot) are: ``fmu_dir``
    for the default build's robot, else ``fmu_dir/<robot name>``."""
    return Path(fmu_dir) if is_default_robot(robot) else Path(fmu_dir) / robot["name"]


def ensure_fmus(fmu_dir, robot_file=None, robot: dict | None = None) -> Path:
    """The folder of the FMUs of the robot of ``robot_file`` (its FMU robot data ``robot``;
    both None: the paper robot) under ``fmu_dir``, built there first when an FMU is missing or
    was built from other source or for other robot data.

    Raises
    ------
    FmuBuildError
        If the build fails, with its last line of error.
    """
    from components.build import fmus_up_to_date
    folder = fmu_folder(fmu_dir, robot)
    if fmus_up_to_date(folder, None if is_default_robot(robot) else robot):
        return folder
    logger.info("building the FMUs into %s (missing, or built from other source or for another "
                "robot)", folder)
    command = ["--out", folder]
    if robot_file is not None and not is_default_robot(robot):
        command += ["--robot", Path(robot_file).resolve()]
    proc = subprocess.run(python_module("components.build", *command), capture_output=True,
                          text=True)
    if proc.returncode != 0:
        last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode
        raise FmuBuildError(f"building the FMUs into '{folder}' failed: {last}")
    return folder


def scenario_fmu_folder(scenario, fmu_dir, build: bool | None = None) -> Path:
    """The folder of our FMUs for ``scenario``'s robot (its ``[robot] file``) under
    ``fmu_dir``. With ``build`` (default: for a robot other than the paper's, whose folder is
    ours to manage) they are built first when missing or stale (:func:`ensure_fmus`)."""
    robot = getattr(scenario, "robot_data", None)
    if build is None:
        build = not is_default_robot(robot)
    if build:
        return ensure_fmus(fmu_dir, getattr(scenario, "robot_file", None), robot)
    return fmu_folder(fmu_dir, robot)
