"""Run one scenario: resolve its FMUs and parameters, execute, keep the series in memory;
write results.csv and summary.json when asked."""
from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from ..core.algorithms import ALGORITHMS
from ..core.errors import CosimError, Interrupted
from ..core.execution import Execution, Outcome
from ..core.observers import CsvRecorder, ProgressObserver, TimeSeriesObserver
from .outputs import claim_output
from .results import Results, error_metrics
from .roles import cdpr_system
from .scenario import fmu_parameters, recorded_variables
from .schema import Scenario

logger = logging.getLogger(__name__)

#: Role -> file name of our FMU in the FMU folder.
DEFAULT_FMU_FILES = {"reference": "CdprReference.fmu", "pid": "CdprPid.fmu", "plant": "CdprPlant.fmu",
                     "estimator": "CdprEstimator.fmu"}


def resolve_fmus(scenario: Scenario, fmu_dir) -> dict:
    """Role -> FMU path: the scenario's choice, else ours from ``fmu_dir`` (the plant: the one
    its [plant] fmu names; ``fmu_dir`` None: the scenario must name every role's FMU)."""
    out = {}
    files = {**DEFAULT_FMU_FILES, "plant": f"{scenario.plant_fmu}.fmu"}
    for role in scenario.roles:
        given = scenario.fmus.get(role)
        if given is None and fmu_dir is None:
            raise CosimError(f"{scenario.source}: no FMU given for '{role}'")
        path = Path(given if given is not None else Path(fmu_dir) / files[role])
        if not path.is_file():
            hint = " (run 'cdpr-cosim build' first)" if given is None else ""
            raise CosimError(f"{scenario.source}: FMU for '{role}' not found at '{path}'{hint}")
        out[role] = str(path)
    return out


def variables_of(fmus: dict) -> dict:
    """Instance -> {variable name: fmpy ScalarVariable}, read from each FMU's model description."""
    out = {}
    for role, path in fmus.items():
        try:
            md = read_model_description(path)
        except Exception as exc:  # fmpy raises assorted types for a broken archive
            raise CosimError(f"FMU '{path}' for '{role}' cannot be read: {exc}") from exc
        out[role] = {v.name: v for v in md.modelVariables}
    return out


def prepare(scenario: Scenario, fmu_dir, out_csv=None, progress: bool = True,
            in_memory: bool = False) -> Execution:
    """Build the :class:`Execution` of a scenario and check its system (nothing runs yet).

    The recorded variables go to a :class:`~orchestrator.core.observers.TimeSeriesObserver`
    with ``in_memory`` and to a CSV recorder with ``out_csv``; with neither there is no
    recorder (what an export needs: the initial values).

    Raises
    ------
    InterfaceError
        Listing every role and connection mismatch, before anything is instantiated.
    ScenarioError
        Listing every parameter or recorded variable the FMUs do not have or take.
    """
    fmus = resolve_fmus(scenario, fmu_dir)
    variables = variables_of(fmus)
    parameters = fmu_parameters(scenario, variables)
    observers = []
    if in_memory or out_csv is not None:
        record = recorded_variables(scenario, variables)
        observers += [TimeSeriesObserver(record)] if in_memory else []
        observers += [CsvRecorder(out_csv, record)] if out_csv is not None else []
    if progress:
        observers.append(ProgressObserver(scenario.name))
    sim = scenario.simulation
    algorithm = (ALGORITHMS["jacobi"](sim.initial_inputs) if sim.algorithm == "jacobi"
                 else ALGORITHMS[sim.algorithm]())
    execution = Execution(cdpr_system(fmus), algorithm, sim.start_time, sim.stop_time,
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


def fmu_records(fmus: dict) -> dict:
    """Instance -> the FMU it ran: ``{"path": absolute path, "sha256": hex digest}``, so that a
    summary tells exactly which build produced it (as a study's study.json does)."""
    from .study.samples import file_digest
    return {inst: {"path": str(Path(path).resolve()), "sha256": file_digest(path)}
            for inst, path in fmus.items()}


def run_scenario(scenario: Scenario, out_dir, fmu_dir="fmus", progress: bool = True,
                 overwrite: bool = False) -> dict:
    """Run a scenario; write ``results.csv`` and ``summary.json`` into ``out_dir``.

    ``out_dir`` is claimed for ``run`` (:func:`~.outputs.claim_output`, with ``overwrite``)
    once the scenario and its FMUs are checked. A run that fails part-way keeps the rows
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
    claim_output(out_dir, "run", overwrite, inputs=[scenario.source, *execution.system.fmus.values()])
    for stale in (csv_path, out_dir / "summary.json"):  # never report an earlier run's rows
        stale.unlink(missing_ok=True)
    try:
        run = execute(execution)
    except Interrupted as exc:
        run = Run(exc.outcome, Results(execution.observers[0].series()), execution.system.fmus)
        summary = _write_summary(scenario, run, out_dir, csv_path)
        stop = Interrupted(f"run interrupted at t = {run.outcome.time:.6g} s: "
                           f"{summary['rows_recorded']} rows kept in {csv_path}; wrote "
                           f"{out_dir / 'summary.json'} (status interrupted)")
        stop.outcome = run.outcome
        raise stop from None
    return _write_summary(scenario, run, out_dir, csv_path)


def _rows_in(csv_path: Path) -> int:
    """Data rows (whole lines after the header) in a CSV file; 0 when there is no file."""
    try:
        with open(csv_path, "rb") as f:
            lines = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b""))
    except FileNotFoundError:
        return 0
    return max(0, lines - 1)


def _write_summary(scenario: Scenario, run: Run, out_dir: Path, csv_path: Path) -> dict:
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
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
