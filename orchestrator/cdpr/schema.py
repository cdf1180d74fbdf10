"""Scenario and study files: one TOML reader, one way to check a table, and the sections of
both formats as frozen dataclasses, each built by its ``from_table``.

Every problem of a file is collected and reported at once (:class:`ScenarioError`,
:class:`StudyError`), one line each, naming the file, the key and what is allowed.

Scenario files (every table and key is optional; unknown ones are errors)::

    [scenario]
    name = "rigid"                      # default: the file name
    description = "..."

    [fmus]                              # replace an FMU of a role; relative to this file
    plant = "my_plant.fmu"

    [plant]                             # or pick one of our plant FMUs by name (not both):
    fmu = "CdprCablePlant"              # CdprPlant (default) | CdprCablePlant (cables with mass)

    [controller]
    reference_model = "rigid"           # a name of the reference FMU's Enumeration: rigid |
                                        # elasto_static | elasto_dynamic | elasto_dynamic_open_loop
    kp = 3.0                            # N.m/rad, scalar or [k1, k2, k3]; also sets the
    ki = 1.5                            # predictor's copy of the PID in the reference FMU;
    kd = 1.5                            # default: the paper's gains of the reference model
    winch_feedforward = false           # beyond the paper: add J qdd_ref + f_v qd_ref to zeta_rg

    [simulation]
    start_time = 0.0                    # s
    stop_time = 15.0                    # s
    step_size = 1e-3                    # s
    algorithm = "gauss-seidel"          # gauss-seidel | jacobi
    record = ["plant.tau[1]"]           # extra variables, "instance.variable"
    time_grid = "exact"                 # exact (t0 + k h) | nanoseconds (as libcosim)
    initial_inputs = "resolved"         # jacobi only: resolved | zero (as fmpy's SSP runner)

    [robot]                             # set on every FMU that has the parameter
    m = 20.0

    [estimator]                         # online identification of m, J, f_v (docs/estimator.md);
    forgetting = 1.0                    # its presence adds CdprEstimator and sets the reference's
    filter_time = 0.05                  # use_estimates; any CdprEstimator parameter below:
    update_period = 0.01                # forgetting, filter_time [s], update_period [s],
    rsd_max = 0.05                      # mass_prior_rsd, winch_prior_rsd, torque_noise [N.m],
                                        # rsd_max, bound_low, bound_high (the initial estimates:
                                        # the reference's model)

    [sensing]                           # the plant's encoders: quantization and white noise
    encoder_counts = 262144             # counts per revolution (0: none)
    q_noise = 0.0                       # rad, standard deviation
    qd_noise = 2e-3                     # rad/s, standard deviation
    seed = 1                            # seeds the noise

    [parameters.plant]                  # any variable of one FMU, by its FMI name
    "b[1,3]" = 3.5

    [model]                             # the reference FMU's robot model from a parameter
    parameters = "calibration.toml"     # file of 'cdpr-cosim calibrate'; relative to this file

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
    rho_cable = 7850.0                    # (same rules as there)

    [[vary]]                              # one table per varied quantity
    parameter = "plant.m"                 # "instance.FMI name" (plant, reference, pid) or
                                          # "controller.kp" (kp, ki, kd; grids: any key);
                                          # "[*]" stands for [1], [2], [3] (each drawn on its own)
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
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

from components.physics.params import PAPER_GAINS

from ..core.algorithms import ALGORITHMS, Jacobi
from ..core.errors import CosimError
from ..core.execution import Execution, step_count
from .roles import DEFAULT_ORDER, PLANT_FMUS

ROLE_NAMES = DEFAULT_ORDER
#: The paper's gains (Kp, Ki, Kd) of each of its reference models, by the name the reference
#: FMU's Enumeration gives the model (the open-loop reading uses the elasto-dynamic gains).
MODEL_GAINS = {"rigid": PAPER_GAINS["rigid"], "elasto_static": PAPER_GAINS["elasto_static"],
               "elasto_dynamic": PAPER_GAINS["elasto_dynamic"],
               "elasto_dynamic_open_loop": PAPER_GAINS["elasto_dynamic"]}
GAIN_KEYS = ("kp", "ki", "kd")
DRAWS = ("uniform", "normal", "grid")


class ScenarioError(CosimError):
    """A scenario file is malformed.

    Attributes
    ----------
    problems : list of str
        Every problem found, each naming the file, the key and what is allowed.
    exit_status : int
        The command's exit status: 2, bad input (nothing ran), as for a bad option.
    """

    exit_status = 2

    def __init__(self, *problems: str):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class StudyError(ScenarioError):
    """A study file is malformed; each problem names the file, the key and what is allowed."""


def read_toml(path: Path, kind: str, error: type[Exception]) -> dict:
    """The table of a TOML file; ``error`` names the file when it cannot be read or parsed.

    ``kind`` names the file in the message ("scenario", "study").
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read the {kind} file: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise error(f"{path}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; a "
                    f"{kind} file is TOML, which is UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def _read(path, build: Callable, kind: str, problems: "Problems"):
    """``build(data, problems, source, base_dir)`` of the TOML file ``path``, its folder the
    base of the paths in it; None (the reason in ``problems``) when it cannot be read."""
    path = Path(path)
    try:
        data = read_toml(path, kind, problems.error)
    except ScenarioError as exc:
        problems.extend(exc.problems)
        return None
    return build(data, problems, source=str(path), base_dir=path.parent)


# --- checking values -----------------------------------------------------------------------
class BadValue(ValueError):
    """A value a key does not take; the message says what was given and what is allowed.

    Attributes
    ----------
    lines : list of str
        The problems, one line each: several when several items of a list are bad (the
        message joins them), else the message alone.
    """

    def __init__(self, message: str, lines=()):
        super().__init__(message)
        self.lines = list(lines) or [message]


def _got(value) -> str:
    return f"{type(value).__name__} {value!r}"


def number(value) -> float:
    """A finite number (an integer is taken as a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadValue(f"expected a number, got {_got(value)}")
    if not math.isfinite(value):
        raise BadValue(f"expected a finite number, got {value!r}")
    return float(value)


def whole(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadValue(f"expected a whole number, got {_got(value)}")
    return value


def text(value) -> str:
    if not isinstance(value, str):
        raise BadValue(f"expected a string, got {_got(value)}")
    return value


def flag(value) -> bool:
    if not isinstance(value, bool):
        raise BadValue(f"expected true or false, got {_got(value)}")
    return value


def gain(value) -> tuple:
    """Three gains >= 0, one per winch, from a number or a list of three."""
    values = value if isinstance(value, list) else [value] * 3
    if len(values) != 3:
        raise BadValue(f"expected a number or a list of 3 numbers, got {value!r}")
    out = tuple(number(v) for v in values)
    if any(v < 0 for v in out):
        raise BadValue(f"gains must be >= 0, got {value!r}")
    return out


def scalar(value):
    """A parameter value: a finite number, a boolean or a string."""
    if isinstance(value, bool) or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return number(value)
    raise BadValue(f"expected a number, boolean or string, got {_got(value)}")


def one_of(*allowed: str) -> Callable:
    """A check that takes one of the strings ``allowed``."""
    def check(value) -> str:
        if value not in allowed:
            raise BadValue(f"{value!r} is not allowed; allowed values: {', '.join(allowed)}")
        return value
    return check


def positive(check: Callable, unit: str = "") -> Callable:
    """``check``, and the value must be > 0."""
    def checked(value):
        out = check(value)
        if not out > 0:
            raise BadValue(f"{value!r}{' ' + unit if unit else ''} is not allowed; it must be > 0")
        return out
    return checked


class Problems:
    """The problems found in one file, each ``file: where: what``."""

    def __init__(self, source: str, error: type[ScenarioError] = ScenarioError):
        self.source, self.error, self.lines = source, error, []

    def add(self, where: str, message: str) -> None:
        self.lines.append(f"{self.source}: {where}: {message}")

    def extend(self, lines) -> None:
        """Add problems that already name their file (``file: where: what``)."""
        self.lines.extend(lines)

    def raise_if_any(self) -> None:
        if self.lines:
            raise self.error(*self.lines)


class Table:
    """One TOML table of a file, read key by key.

    Opening it notes a value that is not a table and every unknown key (``keys`` None: any
    key is allowed). Each :meth:`read` checks one value and notes what is wrong with it.

    Parameters
    ----------
    problems : Problems
        Where the problems go.
    name : str
        The table in messages, e.g. ``[simulation]`` or ``[[vary]] 2``.
    data : object
        The parsed value of the table.
    keys : iterable of str or None
        The keys the table may have.
    """

    def __init__(self, problems: Problems, name: str, data, keys=None):
        self.problems, self.name, self.bad = problems, name, set()
        if not isinstance(data, dict):
            problems.add(name, f"must be a table, got {type(data).__name__}")
            data = {}
        self.data = data
        if keys is not None:
            keys = tuple(keys)
            for key in data:
                if key not in keys:
                    problems.add(name, f"unknown key '{key}'; allowed keys: {', '.join(sorted(keys))}")

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def read(self, key: str, check: Callable, default=None):
        """The checked value of ``key``; ``default`` when it is absent or bad (then noted)."""
        if key not in self.data:
            return default
        try:
            return check(self.data[key])
        except BadValue as exc:
            for line in exc.lines:  # one line per problem
                self.fail(key, line)
            return default

    def fail(self, key: str | None, message: str) -> None:
        """Note a problem with ``key`` (None: with the table itself)."""
        self.problems.add(self.name if key is None else f"{self.name} {key}", message)
        self.bad.add(key)

    def ok(self, *keys: str) -> bool:
        """No problem was noted with any of ``keys``."""
        return not self.bad.intersection(keys)

    def sub(self, key: str, keys=None) -> "Table":
        """The sub-table ``[name.key]`` (``[key]`` at the top level)."""
        name = f"[{key}]" if self.name == "top level" else f"[{self.name.strip('[]')}.{key}]"
        return Table(self.problems, name, self.data.get(key, {}), keys)


# --- scenario files ----------------------------------------------------------------------
@dataclass(frozen=True)
class Controller:
    """Reference model and PID gains (one value per winch).

    Gains the scenario leaves out are the paper's gains for its reference model.
    ``winch_feedforward`` (beyond the paper) sets the reference FMU's parameter of that name:
    the feed-forward then also inverts the winches, r tau_rg + J qdd_ref + f_v qd_ref.
    ``reference_model`` is a name of the reference FMU's Enumeration; it is looked up there
    when the run is prepared.
    """

    reference_model: str = "rigid"
    kp: tuple = (PAPER_GAINS["rigid"][0],) * 3
    ki: tuple = (PAPER_GAINS["rigid"][1],) * 3
    kd: tuple = (PAPER_GAINS["rigid"][2],) * 3
    gains_given: bool = False  # the scenario set kp, ki or kd itself
    winch_feedforward: bool = False

    CHECKS: ClassVar[dict] = {"reference_model": text, "kp": gain, "ki": gain, "kd": gain,
                              "winch_feedforward": flag}

    @classmethod
    def from_table(cls, table: Table) -> "Controller":
        model = table.read("reference_model", text, cls.reference_model)
        gains = {k: table.read(k, gain, None) for k in GAIN_KEYS if k in table}
        defaults = MODEL_GAINS.get(model)
        if defaults is None:
            if len(gains) < len(GAIN_KEYS) and table.ok("reference_model"):
                table.fail("reference_model", f"'{model}' is not one of the paper's reference "
                           f"models ({', '.join(MODEL_GAINS)}), whose gains are the defaults; "
                           "another model of a replacement reference FMU needs kp, ki and kd")
            defaults = MODEL_GAINS[cls.reference_model]
        values = {k: gains.get(k) or (g,) * 3 for k, g in zip(GAIN_KEYS, defaults)}
        return cls(reference_model=model, gains_given=bool(gains),
                   winch_feedforward=table.read("winch_feedforward", flag, False), **values)


def in_unit_interval(value) -> float:
    """A number in (0, 1]."""
    out = number(value)
    if not 0.0 < out <= 1.0:
        raise BadValue(f"{value!r} is not allowed; it must be in (0, 1]")
    return out


def at_least(low: float, unit: str = "") -> Callable:
    """A check that takes a finite number >= ``low``."""
    def check(value) -> float:
        out = number(value)
        if out < low:
            raise BadValue(f"{value!r}{' ' + unit if unit else ''} is not allowed; it must be "
                           f">= {low:g}")
        return out
    return check


def _whole_at_least_zero(value) -> int:
    out = whole(value)
    if out < 0:
        raise BadValue(f"{value!r} is not allowed; it must be >= 0")
    return out


@dataclass(frozen=True)
class Estimator:
    """The ``[estimator]`` table: CdprEstimator's settings by its parameter names.

    The table's presence adds the estimator to the system; the reference then uses the
    estimates (its ``use_estimates``). The initial estimates are the reference's model.
    """

    settings: dict = field(default_factory=dict)

    CHECKS: ClassVar[dict] = {
        "forgetting": in_unit_interval, "filter_time": positive(number, "s"),
        "update_period": positive(number, "s"), "mass_prior_rsd": positive(number),
        "winch_prior_rsd": positive(number),
        "torque_noise": positive(number, "N.m"), "rsd_max": positive(number),
        "bound_low": in_unit_interval, "bound_high": at_least(1.0)}

    @classmethod
    def from_table(cls, table: Table) -> "Estimator":
        values = {k: table.read(k, check) for k, check in cls.CHECKS.items() if k in table}
        return cls({k: v for k, v in values.items() if v is not None})


@dataclass(frozen=True)
class Sensing:
    """The ``[sensing]`` table: the plant's encoder resolution and measurement noise."""

    encoder_counts: int = 0
    q_noise: float = 0.0
    qd_noise: float = 0.0
    seed: int = 0

    CHECKS: ClassVar[dict] = {"encoder_counts": _whole_at_least_zero,
                              "q_noise": at_least(0.0, "rad"), "qd_noise": at_least(0.0, "rad/s"),
                              "seed": _whole_at_least_zero}
    #: Key -> the plant's parameter.
    PLANT_PARAMETERS: ClassVar[dict] = {"encoder_counts": "encoder_counts", "q_noise": "q_noise",
                                        "qd_noise": "qd_noise", "seed": "noise_seed"}

    @classmethod
    def from_table(cls, table: Table) -> "Sensing":
        return cls(**{k: table.read(k, check, getattr(cls, k)) for k, check in cls.CHECKS.items()})

    def plant_values(self) -> dict:
        """The plant's parameters that differ from the ideal sensors' defaults."""
        return {self.PLANT_PARAMETERS[k]: getattr(self, k) for k in self.CHECKS
                if getattr(self, k) != getattr(Sensing, k)}


def _record_entry(item) -> tuple[str, str]:
    inst, dot, name = text(item).partition(".")
    if not dot or inst not in ROLE_NAMES or not name:
        raise BadValue(f"'{item}' must be \"instance.variable\" with an instance among "
                       f"{', '.join(ROLE_NAMES)}")
    return inst, name


def _record(value) -> tuple:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise BadValue(f"expected a list of \"instance.variable\" strings, got {value!r}")
    return tuple(dict.fromkeys(_record_entry(v) for v in value))  # each once, in order


@dataclass(frozen=True)
class Simulation:
    """Time grid, coupling algorithm and recorded variables."""

    start_time: float = 0.0
    stop_time: float = 15.0
    step_size: float = 1e-3
    algorithm: str = "gauss-seidel"
    record: tuple = ()
    time_grid: str = "exact"
    initial_inputs: str = "resolved"

    #: How each key is checked on its own (a study's [simulation] uses the same checks).
    CHECKS: ClassVar[dict] = {
        "start_time": number, "stop_time": number, "step_size": positive(number, "s"),
        "algorithm": one_of(*ALGORITHMS), "record": _record,
        "time_grid": one_of(*Execution.TIME_GRIDS), "initial_inputs": one_of(*Jacobi.INITIAL_INPUTS)}

    @classmethod
    def from_table(cls, table: Table) -> "Simulation":
        sim = cls(**{k: table.read(k, check, getattr(cls, k)) for k, check in cls.CHECKS.items()})
        # Each check runs when the keys it compares are good, whatever is wrong elsewhere.
        times_ok = table.ok("start_time", "stop_time")
        if times_ok and not sim.stop_time > sim.start_time:
            table.fail("stop_time", f"{sim.stop_time!r} s is not allowed; it must be > "
                       f"start_time = {sim.start_time!r} s")
        elif times_ok and table.ok("step_size"):
            sim._check_grid(table)
        if table.ok("step_size", "start_time", "time_grid"):
            sim._check_nanoseconds(table)
        if table.ok("algorithm", "initial_inputs") and sim.initial_inputs != "resolved" \
                and sim.algorithm != "jacobi":
            table.fail("initial_inputs", f"only the jacobi algorithm takes '{sim.initial_inputs}'; "
                       "Gauss-Seidel always propagates the values of t0")
        return sim

    def _check_grid(self, table: Table) -> None:
        try:
            n = step_count(self.start_time, self.stop_time, self.step_size)
        except CosimError as exc:
            return table.fail("stop_time", str(exc))
        if n > 10**9:
            table.fail("step_size", f"{n} steps of {self.step_size!r} s is more than 1e9 steps")

    def _check_nanoseconds(self, table: Table) -> None:
        if self.time_grid != "nanoseconds":
            return
        for key in ("step_size", "start_time"):
            value = getattr(self, key)
            ns = value * 1e9
            if abs(ns - round(ns)) > 1e-6 * max(1.0, abs(ns)) or (key == "step_size" and round(ns) < 1):
                table.fail(key, f"{value!r} s is not a whole number of nanoseconds, which "
                           "time_grid = \"nanoseconds\" needs")


@dataclass(frozen=True)
class ScenarioSection:
    """The ``[scenario]`` table: the scenario's name (default: the file name) and free text."""

    name: str
    description: str = ""

    KEYS: ClassVar[tuple] = ("name", "description")

    @classmethod
    def from_table(cls, table: Table, default_name: str) -> "ScenarioSection":
        return cls(name=table.read("name", text, default_name),
                   description=table.read("description", text, ""))


@dataclass(frozen=True)
class Scenario:
    """A whole run, as read from a TOML file.

    Attributes
    ----------
    name : str
        Scenario name.
    description : str
        Free text.
    fmus : dict
        Role -> FMU path chosen by the scenario (roles left out use the defaults).
    plant_fmu : str
        Which of our plant FMUs fills the plant role when ``fmus`` names none.
    controller : Controller
        Reference model and gains.
    simulation : Simulation
        Time grid and algorithm.
    robot : dict
        Parameters set on every FMU that has them.
    parameters : dict
        Role -> {FMI variable name: value}.
    estimator : Estimator or None
        The online identification, None without an ``[estimator]`` table.
    sensing : Sensing
        The plant's encoders.
    model_parameters : dict
        Reference FMU's {FMI variable name: value} from the ``[model] parameters`` file.
    source : str
        File the scenario came from.
    """

    name: str
    description: str = ""
    fmus: dict = field(default_factory=dict)
    plant_fmu: str = PLANT_FMUS[0]
    controller: Controller = field(default_factory=Controller)
    simulation: Simulation = field(default_factory=Simulation)
    robot: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    estimator: Estimator | None = None
    sensing: Sensing = field(default_factory=Sensing)
    model_parameters: dict = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def roles(self) -> tuple:
        """The roles of its system: reference, pid, plant, and the estimator if it has one."""
        return tuple(r for r in ROLE_NAMES if r != "estimator" or self.estimator is not None)


#: The tables of a scenario file.
SCENARIO_TABLES = ("scenario", "fmus", "plant", "controller", "simulation", "robot", "parameters",
                   "model", "estimator", "sensing")
#: The keys of a [plant] table (scenario or study) and their checks.
PLANT_CHECKS = {"fmu": one_of(*PLANT_FMUS)}


def _fmu_paths(table: Table, base_dir: Path | None) -> dict:
    out = {}
    for role in table.data:
        path = table.read(role, text)
        if path is not None:
            p = Path(path)
            out[role] = str(base_dir / p if base_dir is not None and not p.is_absolute() else p)
    return out


def _parameter_tables(table: Table) -> dict:
    out = {}
    for role, data in table.data.items():
        if role not in ROLE_NAMES:
            table.problems.add(f"[parameters.{role}]", f"unknown FMU instance '{role}'; "
                               f"allowed: {', '.join(ROLE_NAMES)}")
            continue
        values = table.sub(role)
        out[role] = {k: values.read(k, scalar) for k in values.data}
    return out


def parse_scenario(data: dict, source: str = "<memory>", base_dir: Path | None = None) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML, checking every key and value.

    Raises
    ------
    ScenarioError
        With every problem, each naming the file, the key and what is allowed.
    """
    problems = Problems(source)
    scenario = build_scenario(data, problems, source, base_dir)
    problems.raise_if_any()
    return scenario


def build_scenario(data: dict, problems: Problems, source: str = "<memory>",
                   base_dir: Path | None = None) -> Scenario:
    """The :class:`Scenario` of parsed TOML, every problem noted in ``problems``: a value
    that is bad is left at its default, so that what depends on the FMUs can still be checked."""
    top = Table(problems, "top level", data, SCENARIO_TABLES)
    default_name = Path(source).stem if source != "<memory>" else "scenario"
    meta = ScenarioSection.from_table(top.sub("scenario", ScenarioSection.KEYS), default_name)
    controller = Controller.from_table(top.sub("controller", Controller.CHECKS))
    simulation = Simulation.from_table(top.sub("simulation", Simulation.CHECKS))
    fmus = _fmu_paths(top.sub("fmus", ROLE_NAMES), base_dir)
    plant = top.sub("plant", PLANT_CHECKS)
    plant_fmu = plant.read("fmu", PLANT_CHECKS["fmu"])
    if plant_fmu is not None and "plant" in fmus:
        plant.fail("fmu", f"'{plant_fmu}' and [fmus] plant = '{fmus['plant']}' both choose the "
                   "plant FMU; keep one")
    robot = top.sub("robot")
    robot_values = {k: robot.read(k, scalar) for k in robot.data}
    parameters = _parameter_tables(top.sub("parameters"))
    model = _model_parameters(top.sub("model", ("parameters",)), base_dir)
    estimator = (Estimator.from_table(top.sub("estimator", Estimator.CHECKS))
                 if "estimator" in top else None)
    sensing = Sensing.from_table(top.sub("sensing", Sensing.CHECKS))
    for where, table in (("[fmus] estimator", fmus), ("[parameters.estimator]", parameters)):
        if estimator is None and "estimator" in table:
            problems.add(where, "the scenario has no [estimator] table, so no estimator runs")
    return Scenario(name=meta.name, description=meta.description, fmus=fmus,
                    plant_fmu=plant_fmu or PLANT_FMUS[0], controller=controller,
                    simulation=simulation, robot=robot_values, parameters=parameters,
                    model_parameters=model, estimator=estimator, sensing=sensing, source=source)


def load_scenario(path) -> Scenario:
    """Read and check a scenario file.

    Raises
    ------
    ScenarioError
        If the file is missing, is not valid TOML, or has bad keys or values.
    """
    problems = Problems(str(path))
    scenario = read_scenario(path, problems)
    problems.raise_if_any()
    return scenario


def read_scenario(path, problems: Problems) -> Scenario | None:
    """The scenario of a file, its problems noted in ``problems`` (:func:`build_scenario`);
    None when the file cannot be read or is not TOML."""
    return _read(path, build_scenario, "scenario", problems)


# --- study files ---------------------------------------------------------------------------
#: [controller] keys a random draw may change (numbers); a grid may set any controller key.
RANDOM_CONTROLLER_KEYS = GAIN_KEYS
CONTROLLER_KEYS = tuple(Controller.CHECKS)


def expand_indices(name: str) -> list[str]:
    """``J[*]`` -> J[1], J[2], J[3]; ``b[*,*]`` -> the nine b[i,j].

    Raises
    ------
    BadValue
        If a '*' stands for something else than an index.
    """
    if "*" not in name:
        return [name]
    if not re.fullmatch(r"[^\[\]*]+\[(\*|\d+)(,(\*|\d+))*\]", name):
        raise BadValue(f"'{name}': '*' may only stand for an index, as in \"J[*]\" or \"b[*,*]\"")
    out = [name]
    while any("*" in n for n in out):
        out = [n.replace("*", str(i), 1) for n in out for i in (1, 2, 3)]
    return out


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
    """One varied quantity, after expanding ``[*]``.

    Attributes
    ----------
    target : str
        ``instance`` (plant, reference, pid) or ``controller``.
    name : str
        FMI variable name, or the [controller] key.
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

    @classmethod
    def from_table(cls, table: Table, entry: int) -> tuple["Vary", ...]:
        """The quantities of one ``[[vary]]`` table: one per index when the name has ``[*]``."""
        draw = table.read("draw", one_of(*DRAWS))
        if "draw" not in table:
            table.fail("draw", f"None is not allowed; allowed values: {', '.join(DRAWS)}")
        target, name = cls._parameter(table, draw)
        spec = cls._grid(table) if draw == "grid" else cls._spread(table, draw)
        if draw is None or name is None or spec is None:
            return ()
        try:
            names = expand_indices(name)
        except BadValue as exc:
            table.fail("parameter", str(exc))
            return ()
        return tuple(cls(target=target, name=n, draw=draw, entry=entry, **spec) for n in names)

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
        The varied quantities, ``[*]`` expanded.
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
    robot_overrides = {k: robot.data[k] for k in robot.data if robot.read(k, scalar) is not None}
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
    return _read(path, build_study, "study", problems)


# --- calibration: the [calibration] table of studies, pose files, parameter files ---------------
def _pose(value) -> tuple:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise BadValue(f"a pose must be [x, y, z] in m, got {_got(value)}")
    for axis, v in zip("xyz", value):
        if not math.isfinite(v):
            raise BadValue(f"{axis} = {v!r} is not a finite number; a pose is [x, y, z] in m")
    return tuple(float(v) for v in value)


def poses_value(value) -> tuple:
    """A list of poses [[x, y, z], ...] [m]."""
    if not isinstance(value, list) or not value:
        raise BadValue(f"expected a non-empty list of poses [[x, y, z], ...] in m, got {_got(value)}")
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


def _model_parameters(table: Table, base_dir: Path | None) -> dict:
    given = table.read("parameters", text)
    if given is None:
        return {}
    path = Path(given) if base_dir is None or Path(given).is_absolute() else base_dir / given
    try:
        return load_model_parameters(path)
    except ScenarioError as exc:
        table.fail("parameters", "; ".join(exc.problems))
        return {}
