"""What a study will run: every sample of every scenario, drawn and checked against the FMUs."""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..runner import file_digest, find_fmus, read_variables, system_problems
from ..scenario import (cable_count, check_reference_model, reserved, scenario_parameters,
                        scenario_record)
from ..scenario_keys import keys_of
from ..schema import (GAIN_KEYS, Problems, Scenario, Study, StudyError, build_scenario,
                      read_study, read_toml)
from .rows import TAIL_COLUMNS
from .samples import canonical_digest, sample_values


@dataclass(frozen=True)
class FmuRef:
    """An FMU as the workers get it: its SHA-256 and its file name."""

    digest: str
    filename: str


@dataclass(frozen=True)
class Task:
    """One sample of one scenario: what a worker runs.

    Attributes
    ----------
    sample : int
        Sample number.
    scenario : str
        Scenario name.
    sample_scenario : Scenario
        The scenario of this sample (its drawn values set).
    values : dict
        Column -> drawn value.
    fmus : dict
        Role -> :class:`FmuRef`.
    measures : tuple of str
        Measures besides the error metrics: ``"ise"`` (the integral of the squared winch error).
    results_csv : str or None
        Where the worker writes the sample's series (``--keep-results``); None: nowhere.
    calibration : CalibrationSettings or None
        Calibrate the sample's plant first; the identified model goes to the reference FMU.
    """

    sample: int
    scenario: str
    sample_scenario: Scenario
    values: dict
    fmus: dict
    measures: tuple = ()
    results_csv: str | None = None
    calibration: object = None

    @property
    def key(self) -> tuple:
        return self.sample, self.scenario


@dataclass(frozen=True)
class Plan:
    """What a study will run.

    Attributes
    ----------
    tasks : list of Task
        One per sample and scenario, sample-major.
    columns : list of str
        The columns of samples.csv.
    fingerprint : str
        SHA-256 of what defines the samples (study definition, scenario files, FMUs).
    parts : dict
        The digests the fingerprint is made of, to say what differs.
    files : dict
        sha256 -> FMU path, every FMU the study needs.
    scenarios : dict
        Scenario name -> file.
    units : dict
        Column of a varied parameter -> the unit its FMU declares for it ("" where it declares
        none), for the figures' axes.
    study : Study or None
        The study as planned: its ``[*]`` expanded to the elements of its FMUs' variables
        (``J[1]`` .. ``J[N]``), what its samples, columns and report follow.
    """

    tasks: list
    columns: list
    fingerprint: str
    parts: dict
    files: dict
    scenarios: dict
    units: dict = field(default_factory=dict)
    study: Study | None = None


@dataclass(frozen=True)
class _Base:
    """One scenario of the study as planned: its table, its FMUs and their variables;
    ``usable`` False when it or its FMUs have problems (noted), so that it is not run but its
    [[vary]] entries are still checked against the FMUs that could be read."""

    path: str
    data: dict
    scenario: Scenario
    fmus: dict
    variables: dict
    digests: dict
    usable: bool = True


def _scenario_problems(problems: Problems, where: str, scenario_problems: Problems) -> None:
    """The problems of a scenario of the study, each under the study file and ``where``."""
    problems.extend(f"{problems.source}: {where}: {p}" for p in scenario_problems.lines)


def _base(study: Study, path: str, fmu_dir, problems: Problems) -> _Base | None:
    """The scenario as the study changes it, checked against its FMUs (the problems noted in
    ``problems``, the base then not ``usable``); None when its file cannot be read."""
    src = study.source
    try:
        data = read_toml(Path(path), "scenario", StudyError)
    except StudyError as exc:
        problems.extend(f"{src}: [study] scenarios: {p}" for p in exc.problems)
        return None
    for table, overrides in (("simulation", study.simulation), ("sensing", study.sensing),
                             ("plant", study.plant), ("robot", study.robot)):
        if overrides:
            data[table] = {**data.get(table, {}), **overrides}
    own = Problems(path)
    base = build_scenario(data, own, source=path, base_dir=Path(path).parent)
    _scenario_problems(problems, "[study] scenarios / [simulation] / [sensing] / [plant] / "
                       "[robot]", own)
    checked = Problems(path)
    fmus = find_fmus(base, fmu_dir, checked)
    variables = read_variables(fmus, checked, {r: f"FMU '{p}' ({r})" for r, p in fmus.items()})
    system_problems(base, fmus, variables, checked)
    scenario_parameters(base, variables, checked)  # its own [parameters], before any sample
    scenario_record(base, variables, checked)
    _scenario_problems(problems, "[study] scenarios", checked)
    if own.lines or checked.lines:
        return _Base(path, data, base, fmus, variables, {}, usable=False)
    return _Base(path, data, base, fmus, variables,
                 {role: file_digest(p) for role, p in fmus.items()})


def _nominal(v, base: _Base):
    """The value the random draws of ``v`` vary around (None: the FMU gives none)."""
    scenario, var = base.scenario, base.variables.get(v.target, {}).get(v.name)
    if v.target == "controller":
        value = getattr(scenario.controller, v.name)
        if v.name in GAIN_KEYS and v.name not in scenario.controller.per_winch:
            value = value[:1] * cable_count(base.variables)  # one number: each of the N winches
        return value
    if v.name in scenario.parameters.get(v.target, {}):
        return float(scenario.parameters[v.target][v.name])
    if v.target in ("plant", "reference") and v.name in scenario.robot:
        return float(scenario.robot[v.name])
    return None if var.start is None else float(var.start)


def _vary_problem(v, base: _Base) -> str | None:
    """Why the FMU cannot take the varied parameter ``v`` (or no scenario may set it), or None."""
    if v.target == "controller":
        return None
    taken = reserved(cable_count(base.variables))
    if (v.target, v.name) in taken:
        return f"'{v.column}' {taken[(v.target, v.name)]}"
    if v.target not in base.scenario.roles:
        return (f"'{v.column}': scenario '{base.scenario.name}' has no {v.target} FMU "
                "(the estimator runs only with an [estimator] table)")
    variables = base.variables[v.target]
    var = variables.get(v.name)
    if var is None:
        close = sorted(x for x in variables if x.split("[")[0] == v.name.split("[")[0])
        hint = f"; it has {', '.join(close[:9])}" if close else ""
        return (f"FMU instance '{v.target}' ({Path(base.fmus[v.target]).name}) has no "
                f"variable '{v.name}'{hint}")
    if v.random and var.type != "Real":
        return f"'{v.column}' is {var.type}; random draws need a Real parameter (use a grid)"
    return None


def _nominals(study: Study, base: _Base, problems: Problems) -> dict | None:
    """Column -> nominal value of every random draw, checking every varied parameter; None
    when one cannot be drawn (noted in ``problems``: the FMU does not have it, gives no value
    to vary around, or a relative spread of a nominal value 0)."""
    out, ok = {}, True
    for v in study.vary:
        if v.target != "controller" and v.target in base.scenario.roles \
                and v.target not in base.variables:
            ok = False  # its FMU is missing or unreadable, noted where it is looked for
            continue
        problem = _vary_problem(v, base)
        if problem is None and v.random:
            out[v.column] = _nominal(v, base)
            nominal = out[v.column]
            if nominal is None:
                problem = f"{v.column}: the FMU gives no start value to vary around"
            elif v.relative and 0.0 in (nominal if isinstance(nominal, tuple) else (nominal,)):
                problems.add(f"[[vary]] {v.entry} relative", f"'{v.column}': nominal is 0 (in "
                             f"scenario '{base.scenario.name}'), so a relative spread leaves it "
                             "0: use absolute (in the parameter's SI unit)")
                ok = False
        if problem is not None:
            problems.add(f"[[vary]] {v.entry} parameter", problem)
            ok = False
    return out if ok else None


def _unit(v, base: _Base) -> str:
    """The unit the FMU of ``base`` declares for the varied parameter ``v`` (for a
    [controller] gain, the PID's first gain of that name); "" where it declares none (the plan
    takes the first scenario's FMU that declares one)."""
    entry = keys_of("controller").get(v.name) if v.target == "controller" else None
    inst, name = (entry.roles[0], entry.names(1)[0]) if entry is not None else (v.target, v.name)
    var = base.variables.get(inst, {}).get(name)
    if var is None:
        return entry.unit if entry is not None else ""
    return var.unit or getattr(var.declaredType, "unit", None) or ""


def _expansion(v, base: _Base):
    """The varied quantities ``v`` stands for with the FMUs of ``base`` (None: its FMU was not
    read, so they are not known)."""
    variables = base.variables.get(v.target)
    if v.target == "controller" or "*" not in v.name or variables is None:
        return None
    return v.expanded(variables)


def _expanded(study: Study, bases: list, problems: Problems) -> Study:
    """The study with each ``[*]`` expanded to the elements of its scenarios' FMU variables
    (``J[*]`` -> J[1] .. J[N]); noted in ``problems``: scenarios whose FMUs make it stand
    for different elements (robots of other N), an element varied twice."""
    out, origin = [], {}
    for v in study.vary:
        known = [(b, e) for b in bases if (e := _expansion(v, b)) is not None]
        expanded = known[0][1] if known else (v,)
        for b, e in known[1:]:
            if e != expanded:
                first = known[0][0]
                problems.add(f"[[vary]] {v.entry} parameter", f"'{v.column}' stands for "
                             f"{_names(expanded)} with the FMUs of scenario "
                             f"'{first.scenario.name}' (N = {cable_count(first.variables)} "
                             f"cables) but {_names(e)} with "
                             f"those of '{b.scenario.name}' (N = {cable_count(b.variables)}): "
                             "the scenarios of a study must agree on it; vary each element "
                             "by name")
                break
        for x in expanded:
            key = (x.target, x.name)
            if key in origin and origin[key] != v.name:  # the same name twice: noted as read
                problems.add(f"[[vary]] {v.entry} parameter", f"'{x.column}' is varied twice")
            if key not in origin:
                origin[key] = v.name
                out.append(x)
    return dataclasses.replace(study, vary=tuple(out))


def _names(vary: tuple) -> str:
    names = [v.name for v in vary]
    return ", ".join(names) if len(names) <= 4 else f"{names[0]} .. {names[-1]} ({len(names)})"


def _with_values(data: dict, values: dict) -> dict:
    """The scenario table with the drawn values: [controller] keys, [parameters.<instance>]."""
    out = {k: (dict(t) if isinstance(t, dict) else t) for k, t in data.items()}
    out["controller"] = dict(out.get("controller", {}))
    params = {k: dict(t) for k, t in out.get("parameters", {}).items()}
    for column, value in values.items():
        target, _, name = column.partition(".")
        if target == "controller":
            out["controller"][name] = list(value) if isinstance(value, tuple) else value
        else:
            params.setdefault(target, {})[name] = value
    if params:
        out["parameters"] = params
    return out


def results_file(results_dir: Path, scenario: str, sample: int) -> str:
    """Where ``--keep-results`` puts the series of a sample."""
    folder = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario).strip("_") or "scenario"
    return str(Path(results_dir).resolve() / folder / f"sample-{sample}.csv")


def _tasks(study: Study, base: _Base, measures: tuple, results_dir, problems: Problems) -> list:
    nominal = _nominals(study, base, problems)
    if nominal is None:
        return []
    refs = {role: FmuRef(base.digests[role], Path(p).name) for role, p in base.fmus.items()}
    name, tasks = base.scenario.name, []
    for k in range(study.n_samples()):
        values = sample_values(study, k, nominal)
        own = Problems(f"{base.path} (sample {k} of study {study.source})")
        run = build_scenario(_with_values(base.data, values), own, base_dir=Path(base.path).parent,
                             source=own.source)
        if not own.lines and k == 0:  # every sample sets the same keys: check them once, here
            scenario_parameters(run, base.variables, own)
        elif not own.lines:
            check_reference_model(run, base.variables, own)
        if own.lines:  # the first sample that fails says why; the others would repeat it
            _scenario_problems(problems, "[[vary]]", own)
            return []
        csv_path = results_file(results_dir, name, k) if results_dir is not None else None
        tasks.append(Task(sample=k, scenario=name, sample_scenario=run, values=values, fmus=refs,
                          measures=tuple(measures), results_csv=csv_path,
                          calibration=study.calibration))
    return tasks


def plan_study(study: Study, fmu_dir, measures=(), results_dir=None) -> Plan:
    """Draw every sample of every scenario and check them against the FMUs.

    ``measures`` go to every task (:class:`Task`); with ``results_dir`` each sample's series
    is written there (:func:`results_file`).

    Raises
    ------
    StudyError
        With every problem in one go (:func:`plan_problems`).
    """
    problems = Problems(study.source, StudyError)
    plan = plan_problems(study, fmu_dir, problems, measures, results_dir)
    problems.raise_if_any()
    return plan


def check_study(path, fmu_dir) -> Study:
    """Read a study file and check it against its scenarios and their FMUs, in one go.

    Raises
    ------
    StudyError
        With every problem of the file, of its scenarios and of their FMUs, one a line.
    """
    from ..reproduce import ensure_fmus
    problems = Problems(str(path), StudyError)
    study = read_study(path, problems)
    if study is not None:
        ensure_fmus(fmu_dir)  # as the study will: ours are built when missing
        plan_problems(study, fmu_dir, problems)
    problems.raise_if_any()
    return study


def plan_problems(study: Study, fmu_dir, problems: Problems, measures=(),
                  results_dir=None) -> Plan:
    """:func:`plan_study`, every problem noted in ``problems`` (a varied parameter the FMU
    does not have or cannot take, naming the study file and the ``[[vary]]`` entry; a
    scenario that does not load or whose FMUs miss their roles, naming both files); what has
    a problem is left out of the plan."""
    read = [b for b in (_base(study, path, fmu_dir, problems) for path in study.scenarios)
            if b is not None]
    study = _expanded(study, read, problems)
    bases = {}
    for base in read:
        path = base.path
        if not base.usable:  # not run; its [[vary]] entries are checked all the same
            _nominals(study, base, problems)
            continue
        name = base.scenario.name
        if name in bases:
            problems.add("[study] scenarios", f"two scenarios are named '{name}' "
                         f"({bases[name].path} and {path}); names must differ")
            continue
        bases[name] = base
    by_scenario = {name: _tasks(study, b, measures, results_dir, problems)
                   for name, b in bases.items()}
    parts = {"study": canonical_digest(study.definition()),
             "scenarios": {name: file_digest(b.path) for name, b in bases.items()},
             "fmus": {name: b.digests for name, b in bases.items()}}
    files = {d: b.fmus[role] for b in bases.values() for role, d in b.digests.items()}
    return Plan(tasks=[t for ts in zip(*by_scenario.values()) for t in ts],
                columns=["sample", "scenario", *(v.column for v in study.vary), *TAIL_COLUMNS],
                fingerprint=canonical_digest(parts), parts=parts, files=files,
                scenarios={name: b.path for name, b in bases.items()},
                units={v.column: next((u for b in bases.values() if (u := _unit(v, b))), "")
                       for v in study.vary}, study=study)

