"""Calibration files: the settings of the experiment (a study's [calibration] table, the
options of ``cdpr-cosim calibrate``), pose files and the parameter files ``calibrate`` writes
(the shared checks: :mod:`.file_checks`)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from .file_checks import (BadValue, Problems, ScenarioError, Table, got, at_least, number,
                          positive, read_toml, whole)


def _pose(value) -> tuple:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise BadValue(f"a pose must be [x, y, z] in m, got {got(value)}")
    for axis, v in zip("xyz", value):
        if not math.isfinite(v):
            raise BadValue(f"{axis} = {v!r} is not a finite number; a pose is [x, y, z] in m")
    return tuple(float(v) for v in value)


def poses_value(value) -> tuple:
    """A list of poses [[x, y, z], ...] [m]."""
    if not isinstance(value, list) or not value:
        raise BadValue(f"expected a non-empty list of poses [[x, y, z], ...] in m, got {got(value)}")
    bad = []
    for k, v in enumerate(value, start=1):
        try:
            _pose(v)
        except BadValue as exc:
            bad.append(f"pose {k}: {exc}")
    if bad:
        raise BadValue("; ".join(bad), bad)
    return tuple(_pose(v) for v in value)


def load_poses(path) -> tuple:
    """The poses of a pose file (``poses = [[x, y, z], ...]``, in m).

    Raises
    ------
    ScenarioError
        If the file cannot be read, is not TOML, or its poses are malformed.
    """
    path = Path(path)
    problems = Problems(str(path))
    table = Table(problems, "top level", read_toml(path, "pose", ScenarioError), ("poses",))
    if "poses" not in table:
        table.fail("poses", "missing: a pose file holds poses = [[x, y, z], ...] in m")
    poses = table.read("poses", poses_value, ())
    problems.raise_if_any()
    return poses


def _poses_setting(value, base_dir: Path | None):
    """``poses``: a pose file (relative to the study file) or the list itself."""
    if isinstance(value, str):
        path = Path(value) if base_dir is None or Path(value).is_absolute() else base_dir / value
        try:
            return load_poses(path)
        except ScenarioError as exc:
            raise BadValue("; ".join(exc.problems), exc.problems) from None
    return poses_value(value)


@dataclass(frozen=True)
class CalibrationSettings:
    """How the calibration experiment runs (``cdpr-cosim calibrate``, a study's [calibration]).

    Attributes
    ----------
    poses : tuple or None
        Poses [m] the EE visits; None: the default set covering the workspace.
    noise_x : float
        Instrument noise, standard deviation per axis [m].
    noise_zeta : float
        Motor torque noise, standard deviation [N m].
    seed : int
        Seed of the noise (a study adds the sample number).
    hold_time : float
        How long each pose is held before it is recorded [s].
    hold_kp, hold_kd : float
        PD gains that hold the winches [N m/rad, N m s/rad] (no integral: the rest is
        recorded as it is).
    average_time : float
        The readings are the means over the last ``average_time`` of the hold [s] (encoders
        and motors may be noisy; the plant's ``[sensing]``).
    still_speed : float
        The hold counts as still when the EE's mean velocity over that time is below this
        [m/s] (its drift: with noisy encoders the hold jitters about the pose).
    min_tension : float
        Smallest cable tension [N] the nominal model may need at a pose; less is a slack cable.
    """

    poses: tuple | None = None
    noise_x: float = 5e-5
    noise_zeta: float = 1e-3
    seed: int = 0
    hold_time: float = 8.0
    hold_kp: float = 20.0
    hold_kd: float = 1.0
    average_time: float = 1.0
    still_speed: float = 1e-6
    min_tension: float = 1.0

    CHECKS: ClassVar[dict] = {
        "poses": None, "noise_x": at_least(0.0, "m"), "noise_zeta": at_least(0.0, "N.m"),
        "seed": whole, "hold_time": positive(number, "s"), "hold_kp": positive(number, "N.m/rad"),
        "hold_kd": positive(number, "N.m.s/rad"), "average_time": positive(number, "s"),
        "still_speed": positive(number, "m/s"),
        "min_tension": positive(number, "N")}

    @classmethod
    def from_table(cls, table: Table, base_dir: Path | None = None) -> "CalibrationSettings":
        values = {k: table.read(k, check, getattr(cls, k))
                  for k, check in cls.CHECKS.items() if check is not None}
        if values["seed"] < 0:
            table.fail("seed", f"{values['seed']} is not allowed; it must be >= 0")
        if values["average_time"] > values["hold_time"] and table.ok("average_time", "hold_time"):
            table.fail("average_time", f"{values['average_time']!r} s is longer than hold_time "
                       f"= {values['hold_time']!r} s; it must be at most that")
        poses = table.read("poses", lambda v: _poses_setting(v, base_dir), None)
        return cls(poses=poses, **values)


def load_model_parameters(path) -> dict:
    """The reference FMU's {FMI name: value} of a parameter file of ``cdpr-cosim calibrate``.

    Raises
    ------
    ScenarioError
        If the file cannot be read or its [parameters] table is missing or not numbers.
    """
    path = Path(path)
    problems = Problems(str(path))
    data = read_toml(path, "parameter", ScenarioError)
    if not isinstance(data.get("parameters"), dict):
        problems.add("[parameters]", "missing: a parameter file holds the reference FMU's "
                     "parameters by FMI name")
    table = Table(problems, "[parameters]", data.get("parameters", {}))
    values = {k: table.read(k, number) for k in table.data}
    problems.raise_if_any()
    return values
