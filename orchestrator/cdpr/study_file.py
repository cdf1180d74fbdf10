"""Study files: the [study] table, the varied quantities, the study as a frozen dataclass
(the shared checks: :mod:`.file_checks`; the tables it shares with scenarios:
:mod:`.scenario_file`).

Study files (unknown tables and keys are errors, as in scenario files)::

    [study]
    name = "robustness"                   # default: the file name
    description = "..."
    scenarios = ["../paper/rigid.toml"]   # the strategies to compare; relative to this file
    samples = 100                         # random draws (per grid point); --samples overrides
    seed = 2018                           # seeds the random draws

    [simulation]                          # optional: overrides these keys of every scenario's
    stop_time = 2.0                       # [simulation] table (same keys and rules)

    [sensing]                             # optional: overrides these keys of every scenario's
    encoder_counts = 262144               # [sensing] table (same keys and rules)

    [plant]                               # optional: every scenario on this plant FMU, as a
    fmu = "CdprCablePlant"                # scenario's [plant] table says (same key and rule)

    [robot]                               # optional: set on top of every scenario's [robot]
    rho_cable = 7850.0                    # (same rules as there; file = "..." relative to
                                          # this file runs every scenario on that robot)

    [[vary]]                              # one table per varied quantity
    parameter = "plant.m"                 # "instance.FMI name" (plant, reference, pid) or
                                          # "controller.kp" (kp, ki, kd; grids: any key);
                                          # "[*]" stands for [1] .. [N], N the cables of the
                                          # scenarios' FMUs (each element drawn on its own)
    draw = "uniform"                      # uniform | normal | grid
    relative = 0.10                       # uniform: nominal * (1 + U(-a, a)); normal: nominal * (1 + N(0, a))
    # absolute = 5e-3                     # uniform: nominal + U(-a, a); normal: nominal + N(0, a), SI units
    # values = [10.0, 20.0, 30.0]         # grid: the values themselves (SI units)

    [calibration]                         # calibrate each sample's plant before it runs; the
    poses = "poses.toml"                  # identified model goes to the reference FMU
    noise_x = 5e-5                        # (keys and defaults: CalibrationSettings)
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from .calibration_file import CalibrationSettings
from .file_checks import (BadValue, Problems, ScenarioError, Table, number, one_of, positive,
                          read_checked, scalar, text, whole)
from .scenario_file import (GAIN_KEYS, PLANT_CHECKS, ROBOT_FILE_KEY, ROLE_NAMES, Controller,
                            Sensing, Simulation, robot_file_path)

DRAWS = ("uniform", "normal", "grid")


class StudyError(ScenarioError):
    """A study file is malformed; each problem names the file, the key and what is allowed."""



#: [controller] keys a random draw may change (numbers); a grid may set any controller key.
RANDOM_CONTROLLER_KEYS = GAIN_KEYS
CONTROLLER_KEYS = tuple(Controller.CHECKS)


def check_indices(name: str) -> str:
    """``name`` if each of its '*' stands for an index (``J[*]``, ``b[*,*]``, ``b[*,3]``).

    Raises
    ------
    BadValue
        If a '*' stands for something else than an index.
    """
    if "*" in name and not re.fullmatch(r"[^\[\]*]+\[(\*|\d+)(,(\*|\d+))*\]", name):
        raise BadValue(f"'{name}': '*' may only stand for an index, as in \"J[*]\" or \"b[*,*]\"")
    return name


def expand_indices(name: str, variables) -> list[str]:
    """The FMI names among ``variables`` that ``name`` stands for, in index order: for FMUs
    of N cables, ``J[*]`` -> J[1] .. J[N], ``b[*,*]`` -> b[1,1], b[1,2] .. b[N,3]; ``[name]``
    itself when it has no '*' or nothing matches (so that the problem names it). The
    expansion needs the FMUs: it is made when the study is planned, not when it is read."""
    if "*" not in name:
        return [name]
    pattern = re.compile(re.escape(check_indices(name)).replace(r"\*", r"([1-9][0-9]*)"))
    hits = sorted((tuple(int(i) for i in m.groups()), v) for v in variables
                  if (m := pattern.fullmatch(v)))
    return [v for _, v in hits] or [name]


def _grid_value(value):
    if not isinstance(value, (bool, int, float, str)) or (
            isinstance(value, float) and not math.isfinite(value)):
        raise BadValue(f"{value!r} is not a finite number, boolean or string")
    return value


def _grid_values(value) -> tuple:
    if not isinstance(value, list) or not value:
        raise BadValue(f"expected a non-empty list of values, got {value!r}")
    out = tuple(_grid_value(v) for v in value)
    if len(set(map(repr, out))) != len(out):
        raise BadValue(f"{value!r} lists a value twice")
    return out


@dataclass(frozen=True)
class Vary:
    """One varied quantity: as read, its name may have ``[*]``; the plan expands it
    (:meth:`expanded`) with the FMUs' variables.

    Attributes
    ----------
    target : str
        ``instance`` (plant, reference, pid) or ``controller``.
    name : str
        FMI variable name (as read, maybe with ``[*]``), or the [controller] key.
    draw : str
        ``uniform``, ``normal`` or ``grid``.
    relative : bool
        Random draws only: the spread multiplies the nominal value.
    spread : float
        Random draws only: half-width (uniform) or standard deviation (normal); a fraction when
        ``relative``, else in the parameter's SI unit.
    values : tuple
        Grid only: the values.
    entry : int
        Index of the ``[[vary]]`` table in the file (1-based), for error messages.
    """

    target: str
    name: str
    draw: str
    relative: bool = False
    spread: float = 0.0
    values: tuple = ()
    entry: int = 0

    KEYS: ClassVar[tuple] = ("parameter", "draw", "relative", "absolute", "values")

    @property
    def column(self) -> str:
        """Column name in samples.csv, e.g. ``plant.J[1]``."""
        return f"{self.target}.{self.name}"

    @property
    def random(self) -> bool:
        return self.draw != "grid"

    def expanded(self, variables) -> tuple["Vary", ...]:
        """One per element of the FMU variables ``variables`` (names) that ``[*]`` stands for
        (:func:`expand_indices`)."""
        names = expand_indices(self.name, variables)
        return tuple(dataclasses.replace(self, name=n) for n in names)

    @classmethod
    def from_table(cls, table: Table, entry: int) -> tuple["Vary", ...]:
        """The quantity of one ``[[vary]]`` table (its ``[*]`` not yet expanded)."""
        draw = table.read("draw", one_of(*DRAWS))
        if "draw" not in table:
            table.fail("draw", f"None is not allowed; allowed values: {', '.join(DRAWS)}")
        target, name = cls._parameter(table, draw)
        spec = cls._grid(table) if draw == "grid" else cls._spread(table, draw)
        if draw is None or name is None or spec is None:
            return ()
        try:
            check_indices(name)
        except BadValue as exc:
            table.fail("parameter", str(exc))
            return ()
        return (cls(target=target, name=name, draw=draw, entry=entry, **spec),)

    @staticmethod
    def _parameter(table: Table, draw: str | None) -> tuple:
        param = table.data.get("parameter")
        if not isinstance(param, str):
            table.fail("parameter", f"expected \"instance.name\" or \"controller.key\", got {param!r}")
            return None, None
        target, dot, name = param.partition(".")
        if not dot or not name or target not in (*ROLE_NAMES, "controller"):
            table.fail("parameter", f"'{param}' must be \"instance.name\" with an instance "
                       f"among {', '.join(ROLE_NAMES)}, or \"controller.key\"")
            return None, None
        allowed = RANDOM_CONTROLLER_KEYS if draw != "grid" else CONTROLLER_KEYS
        if target == "controller" and draw is not None and name not in allowed:
            table.fail("parameter", f"'{param}': a {draw} draw may change the [controller] "
                       f"keys {', '.join(allowed)}")
            return None, None
        return target, name

    @staticmethod
    def _grid(table: Table) -> dict | None:
        for key in ("relative", "absolute"):
            if key in table:
                table.fail(key, f"a grid takes 'values' (the values themselves), not '{key}'")
        values = table.read("values", _grid_values)
        if "values" not in table:
            table.fail("values", "expected a non-empty list of values, got None")
        return None if values is None else {"values": values}

    @staticmethod
    def _spread(table: Table, draw: str | None) -> dict | None:
        if draw is None:
            return None
        if "values" in table:
            table.fail("values", f"a {draw} draw takes 'relative' or 'absolute', not 'values'")
        given = [k for k in ("relative", "absolute") if k in table]
        if len(given) != 1:
            table.fail(None, f"a {draw} draw needs exactly one of 'relative' (a fraction of "
                       "the nominal value) and 'absolute' (in the parameter's SI unit)")
            return None
        key = given[0]
        spread = table.read(key, positive(number))
        if spread is not None and key == "relative" and draw == "uniform" and spread >= 1.0:
            table.fail(key, f"{spread!r} is not allowed; a uniform relative half-width must "
                       "be < 1 (the value would change sign)")
            spread = None
        return None if spread is None else {"relative": key == "relative", "spread": spread}


@dataclass(frozen=True)
class StudySection:
    """The ``[study]`` table: what the study compares and how many samples it draws."""

    name: str
    scenarios: tuple
    samples: int = 1
    seed: int = 0
    description: str = ""

    KEYS: ClassVar[tuple] = ("name", "description", "scenarios", "samples", "seed")

    @classmethod
    def from_table(cls, table: Table, default_name: str, base_dir: Path | None) -> "StudySection":
        samples = table.read("samples", whole, 1)
        seed = table.read("seed", whole, 0)
        if samples < 1:
            table.fail("samples", f"{samples} is not allowed; it must be >= 1")
            samples = 1
        if seed < 0:
            table.fail("seed", f"{seed} is not allowed; it must be >= 0")
            seed = 0
        return cls(name=table.read("name", text, default_name),
                   description=table.read("description", text, ""),
                   scenarios=_scenario_files(table, base_dir), samples=samples, seed=seed)


def _scenario_files(table: Table, base_dir: Path | None) -> tuple:
    given = table.data.get("scenarios")
    if not isinstance(given, list) or not given or not all(isinstance(s, str) for s in given):
        table.fail("scenarios", f"expected a non-empty list of scenario file paths, got {given!r}")
        return ()
    paths = []
    for s in given:
        p = Path(s)
        if base_dir is not None and not p.is_absolute():
            p = base_dir / p
        if not p.is_file():
            table.fail("scenarios", f"'{s}' is not a file (looked for '{p}'; paths are "
                       "relative to the study file)")
            continue
        paths.append(str(p.resolve()))
    if len(set(paths)) != len(paths):
        table.fail("scenarios", f"{given!r} names a scenario twice")
    return tuple(paths)


@dataclass(frozen=True)
class Study:
    """A study, as read from a TOML file.

    Attributes
    ----------
    name, description : str
        Study name (default: the file name) and free text.
    scenarios : tuple of str
        Scenario files (absolute paths).
    samples : int
        Random draws per grid point (1 when nothing is drawn at random).
    seed : int
        Seed of the random draws.
    simulation : dict
        Keys that override every scenario's [simulation] table.
    sensing : dict
        Keys that override every scenario's [sensing] table.
    plant, robot : dict
        Keys that override every scenario's [plant] and [robot] tables.
    vary : tuple of Vary
        The varied quantities: as read, ``[*]`` not expanded; the plan's study
        (:attr:`.study.plan.Plan.study`) has them expanded for its FMUs.
    source : str
        File the study came from.
    """

    name: str
    scenarios: tuple
    samples: int = 1
    seed: int = 0
    description: str = ""
    simulation: dict = field(default_factory=dict)
    sensing: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)
    robot: dict = field(default_factory=dict)
    vary: tuple = ()
    calibration: "CalibrationSettings | None" = None
    source: str = "<memory>"

    @property
    def random_vary(self) -> tuple:
        return tuple(v for v in self.vary if v.random)

    @property
    def grid_vary(self) -> tuple:
        return tuple(v for v in self.vary if not v.random)

    def grid_points(self) -> list[tuple]:
        """Every combination of the grid values (one empty combination without grids)."""
        return list(itertools.product(*(v.values for v in self.grid_vary)))

    def n_samples(self, samples: int | None = None) -> int:
        """Number of samples per scenario: grid points times random draws."""
        return len(self.grid_points()) * (self.samples if samples is None else samples)

    def definition(self) -> dict:
        """What defines the study's samples, except their number (for the fingerprint)."""
        return {"name": self.name, "seed": self.seed, "simulation": self.simulation,
                **({"sensing": self.sensing} if self.sensing else {}),
                **({"plant": self.plant} if self.plant else {}),
                **({"robot": self.robot} if self.robot else {}),
                "vary": [[v.target, v.name, v.draw, v.relative, v.spread, list(v.values)]
                         for v in self.vary],
                **({"calibration": dataclasses.asdict(self.calibration)} if self.calibration else {})}

    def with_samples(self, samples: int) -> "Study":
        """The same study with another number of random draws (``--samples``)."""
        if samples < 1:
            raise StudyError(f"{self.source}: --samples: {samples} is not allowed; it must be >= 1")
        if not self.random_vary and samples != 1:
            raise StudyError(f"{self.source}: --samples: {samples}: the study draws nothing at "
                             "random (grids only), so it has exactly one sample per grid point")
        return dataclasses.replace(self, samples=samples)


#: The tables of a study file.
STUDY_TABLES = ("study", "simulation", "sensing", "plant", "robot", "vary", "calibration")


def _vary_entries(problems: Problems, entries) -> tuple:
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        problems.add("vary", "must be an array of tables ([[vary]])")
        return ()
    out, seen = [], set()
    for n, entry in enumerate(entries, start=1):
        table = Table(problems, f"[[vary]] {n}", entry, Vary.KEYS)
        for v in Vary.from_table(table, n):
            if (v.target, v.name) in seen:
                table.fail("parameter", f"'{v.column}' is varied twice")
            seen.add((v.target, v.name))
            out.append(v)
    return tuple(out)


def _overrides(table: Table, checks: dict) -> dict:
    """The keys of a study's table that override the scenarios' table of that name."""
    return {k: table.data[k] for k, check in checks.items()
            if k in table and table.read(k, check) is not None}


def parse_study(data: dict, source: str = "<memory>", base_dir: Path | None = None) -> Study:
    """Build a :class:`Study` from parsed TOML, checking every key and value.

    Raises
    ------
    StudyError
        With every problem, each naming the file, the key, the value and what is allowed.
    """
    problems = Problems(source, StudyError)
    study = build_study(data, problems, source, base_dir)
    problems.raise_if_any()
    return study


def build_study(data: dict, problems: Problems, source: str = "<memory>",
                base_dir: Path | None = None) -> Study | None:
    """The :class:`Study` of parsed TOML, every problem noted in ``problems`` (a bad value
    left at its default or out); None without a [study] table."""
    top = Table(problems, "top level", data, STUDY_TABLES)
    if not isinstance(data.get("study"), dict):
        problems.add("[study]", "missing; it must name the scenarios to compare")
        return None
    default_name = Path(source).stem if source != "<memory>" else "study"
    meta = StudySection.from_table(top.sub("study", StudySection.KEYS), default_name, base_dir)
    overrides = {table: _overrides(top.sub(table, checks), checks) for table, checks
                 in (("simulation", Simulation.CHECKS), ("sensing", Sensing.CHECKS),
                     ("plant", PLANT_CHECKS))}
    robot = top.sub("robot")
    robot_overrides = {k: robot.data[k] for k in robot.data if k != ROBOT_FILE_KEY
                       and robot.read(k, scalar) is not None}
    if ROBOT_FILE_KEY in robot:  # relative to the study file; checked with each scenario
        path = robot.read(ROBOT_FILE_KEY, lambda v: robot_file_path(v, base_dir))
        if path is not None:
            robot_overrides[ROBOT_FILE_KEY] = path
    vary = _vary_entries(problems, data.get("vary", []))
    calibration = (CalibrationSettings.from_table(top.sub("calibration", CalibrationSettings.CHECKS),
                                                  base_dir) if "calibration" in data else None)
    if not any(v.random for v in vary) and meta.samples > 1:
        problems.add("[study] samples", f"{meta.samples}: the study draws nothing at random "
                     "(grids only), so leave 'samples' out: every grid point is run once")
    return Study(name=meta.name, description=meta.description, scenarios=meta.scenarios,
                 samples=meta.samples, seed=meta.seed, simulation=overrides["simulation"],
                 sensing=overrides["sensing"], plant=overrides["plant"], robot=robot_overrides,
                 vary=vary, calibration=calibration, source=source)


def load_study(path) -> Study:
    """Read and check a study file.

    Raises
    ------
    StudyError
        If the file is missing, is not valid TOML, or has bad keys or values.
    """
    problems = Problems(str(path), StudyError)
    study = read_study(path, problems)
    problems.raise_if_any()
    return study


def read_study(path, problems: Problems) -> Study | None:
    """The study of a file, its problems noted in ``problems`` (:func:`build_study`); None
    when the file cannot be read, is not TOML or has no [study] table."""
    return read_checked(path, build_study, "study", problems)
