"""Run one scenario: resolve its FMUs and parameters, execute, keep the series in memory;
write results.csv and summary.json when asked."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from fmpy import read_model_description

from ..core import archive
from ..core.algorithms import ALGORITHMS
from ..core.errors import CosimError, Interrupted
from ..core.execution import Execution, Outcome
from ..core.observers import CsvRecorder, ProgressObserver, TimeSeriesObserver
from ..core.system import check_connections, check_interface
from .outputs import claim_output
from .path_margin import run_margin, run_robot
from .fmu_builds import scenario_fmu_folder
from .results import Results, error_metrics
from .roles import cable_count, cdpr_system
from .scenario import scenario_parameters, scenario_record
from .schema import Problems, Scenario, read_scenario

logger = logging.getLogger(__name__)

#: Role -> file name of our FMU in the FMU folder.
DEFAULT_FMU_FILES = {"reference": "CdprReference.fmu", "pid": "CdprPid.fmu", "plant": "CdprPlant.fmu",
                     "estimator": "CdprEstimator.fmu"}


def _fmu_key(scenario: Scenario, role: str, path) -> str:
    """Where a problem of the FMU of ``role`` is: the key that chose it, or our FMU."""
    return f"[fmus] {role}" if role in scenario.fmus else f"FMU '{path}' ({role})"


def find_fmus(scenario: Scenario, fmu_dir, problems: Problems) -> dict:
    """Role -> FMU path: the scenario's choice, else ours from ``fmu_dir`` (the plant: the one
    its [plant] fmu names; ``fmu_dir`` None: the scenario must name every role's FMU); every
    FMU that is not there is noted in ``problems`` and left out. Ours are those of the
    scenario's robot and FMI version (:func:`.fmu_builds.scenario_fmu_folder`: for a robot
    other than the paper's, in ``fmu_dir/<robot>``, built there when missing or stale; with
    ``[simulation] fmi = 3``, the FMI 3.0 builds in the ``fmi3/`` sub-folder of that)."""
    out = {}
    files = {**DEFAULT_FMU_FILES, "plant": f"{scenario.plant_fmu}.fmu"}
    defaults = [r for r in scenario.roles if r not in scenario.fmus]
    given_dir = fmu_dir
    if defaults and fmu_dir is not None:  # ours for the scenario's robot, built if need be
        try:
            fmu_dir = scenario_fmu_folder(scenario, fmu_dir)
        except CosimError as exc:
            problems.add("[robot] file", str(exc))
            return out
    if defaults and fmu_dir is not None and not Path(fmu_dir).is_dir():
        where = "" if Path(fmu_dir) == Path(given_dir) else f" {fmu_dir}"
        problems.add(f"--fmus {given_dir}", f"no such folder{where}, and the FMUs of "
                     f"{', '.join(defaults)} are ours from it (run 'cdpr-cosim build' first, or "
                     "name them in [fmus])")
        defaults = []
    for role in scenario.roles:
        given = scenario.fmus.get(role)
        if given is None and fmu_dir is None:
            problems.add(f"[fmus] {role}", "missing: no folder of our FMUs is given, so the "
                         "scenario must name the FMU of every role")
            continue
        if given is None and role not in defaults:
            continue
        path = Path(given if given is not None else Path(fmu_dir) / files[role])
        if not path.is_file():
            why = ("not found (a path in [fmus] is relative to the scenario file)" if given
                   is not None else "not found (run 'cdpr-cosim build' first)")
            problems.add(_fmu_key(scenario, role, path), f"FMU for '{role}' {why}: '{path}'")
            continue
        out[role] = str(path)
    return out


def resolve_fmus(scenario: Scenario, fmu_dir) -> dict:
    """Role -> FMU path (:func:`find_fmus`).

    Raises
    ------
    ScenarioError
        Naming every FMU that is not there.
    """
    problems = Problems(scenario.source)
    out = find_fmus(scenario, fmu_dir, problems)
    problems.raise_if_any()
    return out


def _model_variables(path, role: str) -> dict:
    try:
        md = read_model_description(path)
    except Exception as exc:  # fmpy raises assorted types for a broken archive
        raise CosimError(f"FMU '{path}' for '{role}' cannot be read: "
                         f"{' '.join(str(exc).split()) or type(exc).__name__}") from exc
    return {v.name: v for v in md.modelVariables}


def read_variables(fmus: dict, problems: Problems, keys: dict) -> dict:
    """Instance -> {variable name: fmpy ScalarVariable} of each FMU that can be read; each
    that cannot, or whose archive is refused (:func:`~orchestrator.core.archive.verify`,
    before its model description is read), is noted in ``problems`` under ``keys[role]``
    and left out."""
    out = {}
    for role, path in fmus.items():
        try:
            archive.verify(path)
            out[role] = _model_variables(path, role)
        except CosimError as exc:
            problems.add(keys[role], str(exc))
    return out


def variables_of(fmus: dict) -> dict:
    """Instance -> {variable name: fmpy ScalarVariable}, read from each FMU's model description."""
    return {role: _model_variables(path, role) for role, path in fmus.items()}


def system_problems(scenario: Scenario, fmus: dict, variables: dict, problems: Problems) -> None:
    """Note every way in which the FMUs miss their roles: for each FMU a head line under the
    key that chose it, then one line per missing or mismatched variable; then every
    connection between FMUs that fit their roles whose ends differ."""
    system = cdpr_system(fmus, cable_count(variables))
    misfits = set()
    for role, (label, ports) in system.interfaces.items():
        if role not in variables:
            continue
        key = _fmu_key(scenario, role, fmus[role])
        lines = check_interface(label, ports, variables[role], key)
        if lines:
            misfits.add(role)
            problems.add(key, f"'{fmus[role]}' does not fit {label}: {len(lines)} problems, "
                         "one a line:")
            problems.extend(f"{problems.source}: {line}" for line in lines)
    fitting = {r: v for r, v in variables.items() if r not in misfits}
    for connections, at_init in ((system.connections, False), (system.init_couplings, True)):
        among = [c for c in connections if {c.source, c.target} <= set(fitting)]
        for line in check_connections(among, fitting, at_init=at_init):
            problems.add("[fmus]", line)


class Resolved(NamedTuple):
    """A scenario against its FMUs: what a run of it needs."""

    fmus: dict  # role -> FMU path
    variables: dict  # role -> {name: fmpy ScalarVariable}
    parameters: dict  # role -> {FMI name: value}
    record: list  # (instance, variable) recorded


def resolve(scenario: Scenario, fmu_dir, problems: Problems) -> Resolved:
    """Check the scenario against the FMUs it names, noting every problem in ``problems``:
    FMUs not there or unreadable, FMUs that miss their roles, parameters the FMUs do not have
    or take, variables to record, the reference model. What cannot be checked (an FMU that is
    missing) is left out."""
    fmus = find_fmus(scenario, fmu_dir, problems)
    keys = {r: _fmu_key(scenario, r, p) for r, p in fmus.items()}
    variables = read_variables(fmus, problems, keys)
    system_problems(scenario, fmus, variables, problems)
    parameters = scenario_parameters(scenario, variables, problems)
    record = scenario_record(scenario, variables, problems)
    return Resolved(fmus, variables, parameters, record)


def load_checked(path, fmu_dir) -> Scenario:
    """Read a scenario file and check it against the FMUs it names (:func:`resolve`).

    Raises
    ------
    ScenarioError
        With every problem of the file and of its FMUs, one a line, in one go.
    """
    problems = Problems(str(path))
    scenario = read_scenario(path, problems)
    if scenario is not None:
        resolve(scenario, fmu_dir, problems)
    problems.raise_if_any()
    return scenario


def prepare(scenario: Scenario, fmu_dir, out_csv=None, progress: bool = True,
            in_memory: bool = False) -> Execution:
    """Build the :class:`Execution` of a scenario and check its system (nothing runs yet).

    The recorded variables go to a :class:`~orchestrator.core.observers.TimeSeriesObserver`
    with ``in_memory`` and to a CSV recorder with ``out_csv``; with neither there is no
    recorder (what an export needs: the initial values).

    Raises
    ------
    ScenarioError
        Listing every FMU that is missing or misses its role, and every parameter or recorded
        variable the FMUs do not have or take (:func:`resolve`), before anything is instantiated.
    """
    problems = Problems(scenario.source)
    resolved = resolve(scenario, fmu_dir, problems)
    problems.raise_if_any()
    fmus, variables, parameters = resolved.fmus, resolved.variables, resolved.parameters
    observers = []
    if in_memory or out_csv is not None:
        record = resolved.record
        observers += [TimeSeriesObserver(record)] if in_memory else []
        observers += [CsvRecorder(out_csv, record)] if out_csv is not None else []
    if progress:
        observers.append(ProgressObserver(scenario.name))
    sim = scenario.simulation
    algorithm = (ALGORITHMS["jacobi"](sim.initial_inputs) if sim.algorithm == "jacobi"
                 else ALGORITHMS[sim.algorithm]())
    execution = Execution(cdpr_system(fmus, cable_count(variables)), algorithm, sim.start_time,
                          sim.stop_time,
                          sim.step_size, parameters, observers, time_grid=sim.time_grid)
    execution.check(variables)  # the one system check of the run
    return execution


@dataclass(frozen=True)
class Run:
    """A finished run (complete or not).

    Attributes
    ----------
    outcome : Outcome
        How it ended.
    series : Results
        The recorded variables at every communication point reached.
    fmus : dict
        Role -> FMU path.
    """

    outcome: Outcome
    series: Results
    fmus: dict

    def metrics(self) -> dict | None:
        """The paper's error metrics (:func:`~.results.error_metrics`); None without rows."""
        return error_metrics(self.series) if len(self.series) else None


def run_in_memory(scenario: Scenario, fmu_dir, out_csv=None, progress: bool = False) -> Run:
    """Run a scenario, keeping the recorded series in memory (and in ``out_csv`` if given).

    Raises
    ------
    CosimError
        If the run cannot be set up (FMUs missing, interfaces or parameters wrong); a run
        that fails part-way is a :class:`Run` whose outcome says where and why.
    """
    return execute(prepare(scenario, fmu_dir, out_csv, progress, in_memory=True))


def execute(execution: Execution) -> Run:
    """Run an execution made by :func:`prepare` with ``in_memory``."""
    outcome = execution.run()
    return Run(outcome, Results(execution.observers[0].series()), execution.system.fmus)


def file_digest(path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fmu_records(fmus: dict) -> dict:
    """Instance -> the FMU it ran: ``{"path": absolute path, "sha256": hex digest}``, so that a
    summary tells exactly which build produced it (as a study's study.json does)."""
    return {inst: {"path": str(Path(path).resolve()), "sha256": file_digest(path)}
            for inst, path in fmus.items()}


#: What ``run`` writes into its folder (and all its folder may hold besides its inputs).
RUN_FILES = ("results.csv", "summary.json")


def run_scenario(scenario: Scenario, out_dir, fmu_dir="fmus", progress: bool = True,
                 overwrite: bool = False) -> dict:
    """Run a scenario; write ``results.csv`` and ``summary.json`` into ``out_dir``.

    ``out_dir`` is claimed for ``run`` (:func:`~.outputs.claim_output`, with ``overwrite``;
    a folder of ``run`` holding other files than :data:`RUN_FILES` is refused too) once the
    scenario and its FMUs are checked. A run that fails part-way keeps the rows
    recorded so far, and its summary says where and why it stopped; ``rows_recorded`` counts
    the rows in results.csv as written.

    Returns
    -------
    dict
        The summary that was written.

    Raises
    ------
    Interrupted
        On Ctrl-C, once the summary (status ``interrupted``) is written.
    """
    out_dir = Path(out_dir)
    csv_path = out_dir / "results.csv"
    execution = prepare(scenario, fmu_dir, csv_path, progress, in_memory=True)
    claim_output(out_dir, "run", overwrite, inputs=[scenario.source, *execution.system.fmus.values()],
                 writes=RUN_FILES)
    for stale in (csv_path, out_dir / "summary.json"):  # never report an earlier run's rows
        stale.unlink(missing_ok=True)
    try:
        run = execute(execution)
    except Interrupted as exc:
        run = Run(exc.outcome, Results(execution.observers[0].series()), execution.system.fmus)
        summary = _write_summary(scenario, run, out_dir, csv_path, execution)
        stop = Interrupted(f"run interrupted at t = {run.outcome.time:.6g} s: "
                           f"{summary['rows_recorded']} rows kept in {csv_path}; wrote "
                           f"{out_dir / 'summary.json'} (status interrupted)")
        stop.outcome = run.outcome
        raise stop from None
    return _write_summary(scenario, run, out_dir, csv_path, execution)


def path_workspace(run: Run, execution: Execution) -> dict | None:
    """The tension margin along the run's desired path (:mod:`.path_margin`), for the robot its
    reference FMU models with the run's parameters; None when the reference FMU is not ours
    (it has no exit points or tension bounds) or the desired path was not recorded. A path
    that leaves the wrench-feasible workspace is also logged as a warning."""
    path = run.fmus.get("reference")
    if path is None or not len(run.series) or "reference.x_rg[1]" not in run.series.columns:
        return None
    robot = run_robot(_model_variables(path, "reference"), execution.parameters.get("reference", {}))
    if robot is None:
        return None
    margin = run_margin(robot, run.series.time, run.series.vector("reference", "x_rg"))
    if margin.warning():
        logger.warning("%s", margin.warning())
    return margin.summary()


def _rows_in(csv_path: Path) -> int:
    """Data rows (whole lines after the header) in a CSV file; 0 when there is no file."""
    try:
        with open(csv_path, "rb") as f:
            lines = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b""))
    except FileNotFoundError:
        return 0
    return max(0, lines - 1)


def _write_summary(scenario: Scenario, run: Run, out_dir: Path, csv_path: Path,
                   execution: Execution) -> dict:
    c, sim = scenario.controller, scenario.simulation
    summary = {"command": "run", "scenario": scenario.name, "source": scenario.source,
               "reference_model": c.reference_model,
               "gains": {"kp": c.kp, "ki": c.ki, "kd": c.kd},
               "winch_feedforward": c.winch_feedforward,
               "estimator": None if scenario.estimator is None else scenario.estimator.settings,
               "sensing": dataclasses.asdict(scenario.sensing), "algorithm": sim.algorithm,
               "step_size_s": sim.step_size, "stop_time_s": sim.stop_time,
               "fmus": fmu_records(run.fmus), "results_csv": str(csv_path),
               "rows_recorded": _rows_in(csv_path)}
    summary.update(run.outcome.as_dict())
    metrics = run.metrics()
    if metrics is not None and run.outcome.status != "interrupted":
        summary["metrics"] = metrics
        workspace = path_workspace(run, execution)
        if workspace is not None:
            summary["path_tension_margin"] = workspace
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
