"""Scenario files: their tables as frozen dataclasses, each built by its ``from_table``
(the shared checks: :mod:`.file_checks`).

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
    kp = 3.0                            # N.m/rad, scalar or [k1, ..., kN]; also sets the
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
    fmi = 2                             # our FMUs of FMI 2.0 (<fmu folder>) | 3.0 (<fmu folder>/fmi3)

    [robot]                             # the robot: its description file (relative to this
    file = "../../robots/paper4.toml"   # file; default: the paper robot), whose FMUs run it;
    m = 20.0                            # any other key is set on every FMU that has it

    [estimator]                         # online identification of m, J, f_v (docs/estimator.md);
    forgetting = 1.0                    # its presence adds CdprEstimator and sets the reference's
    filter_time = 0.05                  # use_estimates; any CdprEstimator parameter below:
    update_period = 0.01                # forgetting, filter_time [s], update_period [s],
    rsd_max = 0.05                      # mass_prior_rsd, winch_prior_rsd, torque_noise [N.m],
                                        # rsd_max, bound_low, bound_high, weigh,
                                        # bumpless_transfer (the PID's) (the initial
                                        # estimates: the reference's model)

    [sensing]                           # the plant's encoders: quantization and white noise
    encoder_counts = 262144             # counts per revolution (0: none)
    q_noise = 0.0                       # rad, standard deviation
    qd_noise = 2e-3                     # rad/s, standard deviation
    seed = 1                            # seeds the noise

    [parameters.plant]                  # any variable of one FMU, by its FMI name
    "b[1,3]" = 3.5

    [model]                             # the reference FMU's robot model from a parameter
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from components.physics.params import PAPER_GAINS
from components.physics.reference import MODELS

from ..core.algorithms import ALGORITHMS, Jacobi
from ..core.errors import CosimError
from ..core.execution import Execution, step_count
from .calibration_file import load_model_parameters
from .file_checks import (BadValue, Problems, ScenarioError, Table, at_least, flag,
                          in_unit_interval, number, one_of, positive, read_checked, scalar, text,
                          whole_at_least_zero)
from .roles import DEFAULT_ORDER, PLANT_FMUS
from .scenario_keys import key_variable, keys_of

ROLE_NAMES = DEFAULT_ORDER
#: The paper's gains (Kp, Ki, Kd) of each of its reference models, by the name the reference
#: FMU's Enumeration gives the model: from the models' registry
#: (:data:`components.physics.reference.MODELS`, each class's ``gains``).
MODEL_GAINS = {name: tuple(cls.gains) for name, cls in MODELS.items()}
GAIN_KEYS = ("kp", "ki", "kd")


def _unit(table: str, key: str) -> str:
    """The unit of ``[table] key``'s FMU variable (:mod:`.scenario_keys`)."""
    return key_variable(table, key).unit


def gain(value) -> tuple:
    """Gains >= 0, one per winch: a number (three copies; the run gives every winch of the
    FMUs' robot that number) or a list (its length checked against the FMUs' N when the run
    is prepared)."""
    values = value if isinstance(value, list) else [value] * 3
    if not values:
        raise BadValue(f"expected a number or a list of numbers (one per winch), got {value!r}")
    out = tuple(number(v) for v in values)
    if any(v < 0 for v in out):
        raise BadValue(f"gains must be >= 0, got {value!r}")
    return out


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
    #: The gain keys given as a list, one value per winch (the others: one value for all).
    per_winch: frozenset = frozenset()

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
        per_winch = frozenset(k for k in gains if isinstance(table.data[k], list))
        return cls(reference_model=model, gains_given=bool(gains), per_winch=per_winch,
                   winch_feedforward=table.read("winch_feedforward", flag, False), **values)


@dataclass(frozen=True)
class Estimator:
    """The ``[estimator]`` table: CdprEstimator's settings by its parameter names.

    The table's presence adds the estimator to the system; the reference then uses the
    estimates (its ``use_estimates``). The initial estimates are the reference's model.
    """

    settings: dict = field(default_factory=dict)

    CHECKS: ClassVar[dict] = {
        "forgetting": in_unit_interval,
        "filter_time": positive(number, _unit("estimator", "filter_time")),
        "update_period": positive(number, _unit("estimator", "update_period")),
        "mass_prior_rsd": positive(number), "winch_prior_rsd": positive(number),
        "torque_noise": positive(number, _unit("estimator", "torque_noise")),
        "rsd_max": positive(number),
        "bound_low": in_unit_interval, "bound_high": at_least(1.0), "weigh": flag,
        "bumpless_transfer": flag}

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

    CHECKS: ClassVar[dict] = {"encoder_counts": whole_at_least_zero,
                              "q_noise": at_least(0.0, _unit("sensing", "q_noise")),
                              "qd_noise": at_least(0.0, _unit("sensing", "qd_noise")),
                              "seed": whole_at_least_zero}

    @classmethod
    def from_table(cls, table: Table) -> "Sensing":
        return cls(**{k: table.read(k, check, getattr(cls, k)) for k, check in cls.CHECKS.items()})

    def fmu_values(self) -> dict:
        """{instance: {FMI name: value}} of the keys that differ from the ideal sensors'
        defaults (the variables: :data:`.scenario_keys.SCENARIO_KEYS`)."""
        out = {}
        for key, entry in keys_of("sensing").items():
            if getattr(self, key) != getattr(Sensing, key):
                for inst in entry.roles:
                    out.setdefault(inst, {})[entry.variable] = getattr(self, key)
        return out


#: The FMI versions of our FMUs a scenario can run (``[simulation] fmi``).
FMI_VERSIONS = (2, 3)


def fmi_version(value) -> int:
    """``[simulation] fmi``: 2 or 3, the FMI version of our FMUs the run takes."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in FMI_VERSIONS:
        raise BadValue(f"{value!r} is not allowed; allowed values: "
                       f"{', '.join(map(str, FMI_VERSIONS))} (FMI 2.0 or FMI 3.0 builds of our FMUs)")
    return int(value)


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
    """Time grid, coupling algorithm, recorded variables, and the FMI version of our FMUs
    (``fmi``: 2, those of the FMU folder; 3, those of its ``fmi3/`` sub-folder; FMUs the
    scenario names in ``[fmus]`` run in whatever version they are)."""

    start_time: float = 0.0
    stop_time: float = 15.0
    step_size: float = 1e-3
    algorithm: str = "gauss-seidel"
    record: tuple = ()
    time_grid: str = "exact"
    initial_inputs: str = "resolved"
    fmi: int = 2

    #: How each key is checked on its own (a study's [simulation] uses the same checks).
    CHECKS: ClassVar[dict] = {
        "start_time": number, "stop_time": number, "step_size": positive(number, "s"),
        "algorithm": one_of(*ALGORITHMS), "record": _record,
        "time_grid": one_of(*Execution.TIME_GRIDS), "initial_inputs": one_of(*Jacobi.INITIAL_INPUTS),
        "fmi": fmi_version}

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
    robot_file : str or None
        The robot description file of ``[robot] file`` (absolute); None: the paper robot.
    robot_data : dict or None
        The FMUs' robot data of that file (:func:`.robot_file.fmu_robot`): our FMUs are
        those built for it (:mod:`.fmu_builds`); None: the paper robot.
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
    robot_file: str | None = None
    robot_data: dict | None = None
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


#: The key of a [robot] table (scenario or study) that names the robot description file.
ROBOT_FILE_KEY = "file"


def robot_file_path(value, base_dir: Path | None) -> str:
    """``[robot] file``: a path relative to the file that names it, made absolute."""
    path = Path(text(value))
    return str((base_dir / path if base_dir is not None and not path.is_absolute()
                else path).resolve())


def _robot_file(table: Table, base_dir: Path | None) -> tuple:
    """The robot file of ``[robot] file`` and its FMU robot data (None, None: the paper
    robot); each problem of the file, or of what the FMUs cannot model, one line under the
    key."""
    from .robot_file import fmu_robot, load_robot

    path = table.read(ROBOT_FILE_KEY, lambda v: robot_file_path(v, base_dir))
    if path is None:
        return None, None
    try:
        return path, fmu_robot(load_robot(path)).data
    except ScenarioError as exc:
        for line in exc.problems:
            table.fail(ROBOT_FILE_KEY, line)
        return None, None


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
    robot_file, robot_data = _robot_file(robot, base_dir)
    robot_values = {k: robot.read(k, scalar) for k in robot.data if k != ROBOT_FILE_KEY}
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
                    simulation=simulation, robot=robot_values, robot_file=robot_file,
                    robot_data=robot_data, parameters=parameters,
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
    return read_checked(path, build_scenario, "scenario", problems)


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
