"""What a study will run: every sample of every scenario, drawn and checked against the FMUs."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..runner import resolve_fmus, variables_of
from ..scenario import GAIN_VARIABLES, check_reference_model, fmu_parameters
from ..schema import (Problems, Scenario, ScenarioError, Study, StudyError, parse_scenario,
                      read_toml)
from .rows import TAIL_COLUMNS
from .samples import canonical_digest, file_digest, sample_values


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
    """

    tasks: list
    columns: list
    fingerprint: str
    parts: dict
    files: dict
    scenarios: dict
    units: dict = None


@dataclass(frozen=True)
class _Base:
    """One scenario of the study as planned: its table, its FMUs and their variables."""

    path: str
    data: dict
    scenario: Scenario
    fmus: dict
    variables: dict
    digests: dict


def _base(study: Study, path: str, fmu_dir) -> _Base:
    src = study.source
    try:
        data = read_toml(Path(path), "scenario", StudyError)
    except StudyError as exc:
        raise StudyError(f"{src}: [study] scenarios: {exc}") from None
    for table, overrides in (("simulation", study.simulation), ("sensing", study.sensing),
                             ("plant", study.plant), ("robot", study.robot)):
        if overrides:
            data[table] = {**data.get(table, {}), **overrides}
    try:
        base = parse_scenario(data, source=path, base_dir=Path(path).parent)
    except ScenarioError as exc:
        raise StudyError(*(f"{src}: [study] scenarios / [simulation] / [sensing] / [plant] / "
                           f"[robot]: {p}" for p in exc.problems)) from None
    fmus = resolve_fmus(base, fmu_dir)
    return _Base(path, data, base, fmus, variables_of(fmus),
                 {role: file_digest(p) for role, p in fmus.items()})


def _nominal(v, base: _Base):
    """The value the random draws of ``v`` vary around (None: the FMU gives none)."""
    scenario, var = base.scenario, base.variables.get(v.target, {}).get(v.name)
    if v.target == "controller":
        return getattr(scenario.controller, v.name)
    if v.name in scenario.parameters.get(v.target, {}):
        return float(scenario.parameters[v.target][v.name])
    if v.target in ("plant", "reference") and v.name in scenario.robot:
        return float(scenario.robot[v.name])
    return None if var.start is None else float(var.start)


def _vary_problem(v, base: _Base) -> str | None:
    """Why the FMU cannot take the varied parameter ``v``, or None."""
    if v.target == "controller":
        return None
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


def _nominals(study: Study, base: _Base) -> dict:
    """Column -> nominal value of every random draw, checking every varied parameter.

    Raises
    ------
    StudyError
        With every varied parameter the FMU does not have or cannot draw.
    """
    problems, out = Problems(study.source, StudyError), {}
    for v in study.vary:
        problem = _vary_problem(v, base)
        if problem is None and v.random:
            out[v.column] = _nominal(v, base)
            if out[v.column] is None:
                problem = f"{v.column}: the FMU gives no start value to vary around"
        if problem is not None:
            problems.add(f"[[vary]] {v.entry} parameter", problem)
    problems.raise_if_any()
    return out


def _unit(v, base: _Base) -> str:
    """The unit the FMU declares for the varied parameter ``v`` (for a [controller] gain, the
    PID's first gain of that name); "" where it declares none."""
    inst, name = (("pid", f"{GAIN_VARIABLES[v.name]}[1]") if v.target == "controller"
                  and v.name in GAIN_VARIABLES else (v.target, v.name))
    var = base.variables.get(inst, {}).get(name)
    if var is None:
        return ""
    return var.unit or getattr(var.declaredType, "unit", None) or ""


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


def _tasks(study: Study, base: _Base, measures: tuple, results_dir) -> list:
    nominal = _nominals(study, base)
    refs = {role: FmuRef(base.digests[role], Path(p).name) for role, p in base.fmus.items()}
    name, tasks = base.scenario.name, []
    for k in range(study.n_samples()):
        values = sample_values(study, k, nominal)
        try:
            run = parse_scenario(_with_values(base.data, values), base_dir=Path(base.path).parent,
                                 source=f"{base.path} (sample {k} of study {study.source})")
            check_reference_model(run, base.variables)
            if k == 0:  # every sample sets the same keys: check their names once, here
                fmu_parameters(run, base.variables)
        except ScenarioError as exc:
            raise StudyError(*(f"{study.source}: [[vary]]: {p}" for p in exc.problems)) from None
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
        A varied parameter the FMU does not have or cannot take, naming the study file and the
        ``[[vary]]`` entry; a scenario that does not load, naming both files.
    """
    bases = {}
    for path in study.scenarios:
        base = _base(study, path, fmu_dir)
        name = base.scenario.name
        if name in bases:
            raise StudyError(f"{study.source}: [study] scenarios: two scenarios are named "
                             f"'{name}' ({bases[name].path} and {path}); names must differ")
        bases[name] = base
    by_scenario = {name: _tasks(study, b, measures, results_dir) for name, b in bases.items()}
    parts = {"study": canonical_digest(study.definition()),
             "scenarios": {name: file_digest(b.path) for name, b in bases.items()},
             "fmus": {name: b.digests for name, b in bases.items()}}
    files = {d: b.fmus[role] for b in bases.values() for role, d in b.digests.items()}
    return Plan(tasks=[t for ts in zip(*by_scenario.values()) for t in ts],
                columns=["sample", "scenario", *(v.column for v in study.vary), *TAIL_COLUMNS],
                fingerprint=canonical_digest(parts), parts=parts, files=files,
                scenarios={name: b.path for name, b in bases.items()},
                units={v.column: _unit(v, next(iter(bases.values()))) for v in study.vary})

