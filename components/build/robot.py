"""The robot an FMU is built for: the source tree's, or one of a robot file, as the FMU's own
``robot_data.py``.
"""
from __future__ import annotations

from pathlib import Path

from .layout import DEFAULT_OUT, HERE, ROBOT_MODULE


def default_robot() -> dict:
    """The robot of ``components/robot_data.py`` (the paper's), read afresh from the file."""
    import runpy
    return runpy.run_path(str(HERE / ROBOT_MODULE))["ROBOT"]


def robot_module_text(robot: dict) -> str:
    """The ``robot_data.py`` of an FMU built for ``robot`` (the keys of ROBOT in
    ``components/robot_data.py``): its values repr'd, so that every float is the same float."""
    lines = [f'"""The robot these FMUs are built for ({robot["name"]}), written by the build from '
             'its robot file.\n\nStandard library only (it runs inside the FMUs).\n"""',
             "", 'inf = float("inf")', "", "ROBOT = {"]
    lines += [f"    {key!r}: {value!r}," for key, value in robot.items()]
    lines += ["}", "", "#: Number of cables N.", 'N_CABLES = len(ROBOT["exit_points"])', ""]
    return "\n".join(lines)


def robot_build(robot_file: str | None, out: str | None) -> tuple[dict | None, Path, tuple]:
    """The robot data, the output folder and the notes of a build for ``robot_file`` (None:
    the source tree's robot, into ``out`` or ``fmus/``); for a robot file, the output folder
    defaults to the FMU folder of that robot under ``fmus/`` (``fmus/<name>/``, the paper
    robot's: ``fmus/``).

    Raises
    ------
    orchestrator.cdpr.robot_file.RobotFileError
        With every problem of the file and every way it goes beyond what the FMUs model.
    """
    if robot_file is None:
        return None, Path(out or DEFAULT_OUT), ()
    from orchestrator.cdpr.fmu_builds import fmu_folder
    from orchestrator.cdpr.robot_file import fmu_robot, load_robot

    described = fmu_robot(load_robot(robot_file))
    folder = Path(out) if out is not None else fmu_folder(DEFAULT_OUT, described.data)
    return described.data, folder, described.notes
