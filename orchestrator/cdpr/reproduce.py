"""The main job: reproduce the paper's comparison (§3.3, Figs. 2b, 3, 4), and go beyond it.

Besides the paper's four strategies (scenarios/paper/), it runs the two "beyond the paper"
strategies of scenarios/beyond/: the elasto-static and elasto-dynamic references with a
feed-forward that also inverts the winches (``[controller] winch_feedforward = true``).

With ``robot = "paper4"`` it runs the same six strategies on the redundant robot
robots/paper4.toml (scenarios/paper4/), with the reference FMU's tension distribution
``tension_method`` (default: the FMU's, qp).
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib.resources
import json
import logging
import os
import time
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path

from components.physics.reference import MODELS
from components.physics.tension import DISTRIBUTION_METHODS

from . import plotting
from ..core.progress import TaskProgress
from .outputs import check_output, claim_output, folder_owner
from .results import Results
from .robot_file import fmu_robot, load_robot, shipped_robot
from .runner import RUN_FILES, run_scenario
from .schema import load_scenario

logger = logging.getLogger(__name__)

#: The paper scenarios, one per reference model of the registry (scenarios/paper/<name>.toml).
STRATEGIES = tuple(MODELS)
#: Beyond the paper (scenarios/beyond/<name>.toml): the winch feed-forward.
BEYOND = ("elasto_static_winch_ff", "elasto_dynamic_winch_ff")
#: Every strategy reproduce runs, the paper's first.
ALL_STRATEGIES = STRATEGIES + BEYOND
#: What reproduce writes into its folder (a run's folder per strategy, the table, the summary,
#: the figures), and all its folder may hold besides its FMUs.
REPRODUCE_FILES = (*ALL_STRATEGIES, "table.md", "summary.json", "path_3d.png", "error_norm.png",
                   "error_z.png", "rms_bars.png")
#: Paper Fig. 4 / §3.3 (RMS of ||delta p|| in mm; the paper gives no RMS delta z values), from
#: the reference models' registry.
PAPER = {name: dict(cls.paper) for name, cls in MODELS.items() if cls.paper}
#: An independent implementation with the same defaults and set-up (docs/model.md,
#: "Independent numbers"): RMS of ||delta p|| and of delta z in mm.
INDEPENDENT = {name: dict(cls.independent) for name, cls in MODELS.items() if cls.independent}


#: The shipped robots reproduce runs the six strategies on: robot name -> the scenario folders
#: (under scenarios/) of the paper's four strategies and of the two beyond it.
SCENARIO_SETS = {"paper": ("paper", "beyond"), "paper4": ("paper4", "paper4")}


def paper_scenario_dir() -> Path:
    """Folder of the shipped paper scenarios."""
    return Path(str(importlib.resources.files("orchestrator.scenarios") / "paper"))


def beyond_scenario_dir() -> Path:
    """Folder of the shipped scenarios that go beyond the paper."""
    return Path(str(importlib.resources.files("orchestrator.scenarios") / "beyond"))


def scenario_path(name: str, robot: str = "paper") -> Path:
    """Scenario file of a strategy of :data:`ALL_STRATEGIES` on a robot of
    :data:`SCENARIO_SETS`."""
    paper, beyond = SCENARIO_SETS[robot]
    folder = beyond if name in BEYOND else paper
    return Path(str(importlib.resources.files("orchestrator.scenarios") / folder)) / f"{name}.toml"


def ensure_fmus(fmu_dir, robot: str = "paper") -> None:
    """Build the FMUs of the shipped robot ``robot`` under ``fmu_dir`` (the paper's: into
    ``fmu_dir`` itself) when one is missing or was built from other source (the one policy:
    :func:`.fmu_builds.ensure_fmus`, a child process), once, before the runs share them."""
    from .fmu_builds import ensure_fmus as build_if_needed
    if robot == "paper":
        build_if_needed(fmu_dir)
        return
    robot_file = shipped_robot(robot)
    build_if_needed(fmu_dir, robot_file, fmu_robot(load_robot(robot_file)).data)


def with_tension_method(scenario, method: str | None):
    """``scenario`` with the reference FMU's ``tension_method`` set to ``method`` (a name of
    :data:`~components.physics.tension.DISTRIBUTION_METHODS`; the FMU's Enumeration has their
    order); None: unchanged."""
    if method is None:
        return scenario
    parameters = {inst: dict(values) for inst, values in scenario.parameters.items()}
    parameters.setdefault("reference", {})["tension_method"] = list(DISTRIBUTION_METHODS).index(method)
    return dataclasses.replace(scenario, parameters=parameters)


def _run_one(args):
    name, scenario_path, out_dir, fmu_dir, overwrite, method = args
    scenario = with_tension_method(load_scenario(scenario_path), method)
    return name, run_scenario(scenario, out_dir, fmu_dir, progress=False, overwrite=overwrite)


def _fmt(value, digits=2):
    return "–" if value is None else f"{value:.{digits}f}"


def write_table(results: dict, path, robot: str = "paper") -> str:
    """Markdown table: ours beside the paper's numbers and those of an independent implementation
    (the paper robot), or beside the smallest tension margin along the path (another robot,
    which neither the paper nor the independent implementation has).

    The strategies beyond the paper follow in a group of their own (a bold row announces it),
    when ``results`` has them.
    """
    paper_robot = robot == "paper"
    lines = ["| strategy | ours: RMS ‖δp‖ [mm] | ours: RMS δz [mm] | ours: max ‖δp‖ [mm] "
             + ("| paper: RMS ‖δp‖ [mm] | independent: RMS ‖δp‖ / δz [mm] |" if paper_robot
                else "| smallest tension margin along the path [N] |"),
             "|---|---|---|---|---|---|" if paper_robot else "|---|---|---|---|---|"]
    names = list(STRATEGIES)
    if any(n in results for n in BEYOND):
        names += [None, *BEYOND]
    for name in names:
        if name is None:
            lines.append("| **beyond the paper: winch feed-forward** | | | | |"
                         + (" |" if paper_robot else ""))
            continue
        r = results.get(name, {})
        dn = INDEPENDENT.get(name, {})
        label = plotting.LABELS[name]
        if r.get("status") != "completed":
            err = r.get("error") or {}
            label += f" (**run failed at t = {err.get('time')} s; partial**)"
        d = 3 if name in BEYOND else 2  # the errors beyond the paper are below 0.1 mm
        ours = (f"| {label} | {_fmt(r.get('rms_norm_mm'), d)} | {_fmt(r.get('rms_z_mm'), d)} "
                f"| {_fmt(r.get('max_norm_mm'), d)} ")
        if paper_robot:
            lines.append(ours + f"| {_fmt(PAPER.get(name, {}).get('rms_norm_mm'))} "
                         f"| {_fmt(dn.get('rms_norm_mm'))} / {_fmt(dn.get('rms_z_mm'))} |")
        else:
            margin = (r.get("path_tension_margin") or {}).get("smallest_margin_N")
            lines.append(ours + f"| {_fmt(margin if isinstance(margin, float) else None, 1)} |")
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return text


def _run_all(tasks, jobs: int, progress: TaskProgress) -> dict:
    """Strategy name -> run summary, ``jobs`` at a time; ``progress`` counts each run done."""
    runs = {}
    with ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else contextlib.nullcontext() as pool:
        done = (map(Future.result, as_completed(pool.submit(_run_one, t) for t in tasks))
                if pool else map(_run_one, tasks))
        for name, run in done:
            runs[name] = run
            progress.advance(f"{name} {run['status']}")
    return runs


def reproduce(out_dir, fmu_dir="fmus", jobs: int | None = None, progress: bool = True,
              overwrite: bool = False, robot: str = "paper",
              tension_method: str | None = None) -> dict:
    """Build the FMUs if needed, run the four paper scenarios and the two beyond the paper,
    write summary, table and figures; ``progress``: show each scenario done (a bar on a
    terminal, a line otherwise).

    ``robot`` names the shipped robot (:data:`SCENARIO_SETS`; its FMUs under ``fmu_dir``:
    :func:`ensure_fmus`), ``tension_method`` the reference FMU's tension distribution (a name
    of :data:`~components.physics.tension.DISTRIBUTION_METHODS`; None: the scenarios').

    ``out_dir`` (and each strategy's run folder in it) is checked before the FMUs are built,
    and claimed for ``reproduce`` (:func:`~.outputs.claim_output`, with ``overwrite``) after:
    a folder of ``reproduce`` holding anything else than :data:`REPRODUCE_FILES` is refused.

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    out_dir = Path(out_dir)
    started = time.perf_counter()
    # The slowest runs (the elasto-dynamic predictors) first, so that the pool ends together.
    order = sorted(ALL_STRATEGIES, key=lambda n: not n.startswith("elasto_dynamic"))
    tasks = [(name, str(scenario_path(name, robot)), str(out_dir / name), str(fmu_dir), overwrite,
              tension_method) for name in order]
    jobs = jobs or min(len(tasks), os.cpu_count() or 1)
    check_output(out_dir, "reproduce", overwrite, inputs=[fmu_dir], writes=REPRODUCE_FILES)
    if folder_owner(out_dir) == "reproduce":  # its run folders are used again: check them too
        for name in order:
            check_output(out_dir / name, "run", overwrite, inputs=[fmu_dir], writes=RUN_FILES)
    with TaskProgress(len(tasks), "reproduce", "scenario", enabled=progress) as bar:
        bar.note(f"checking the FMUs in {fmu_dir} (built when missing or stale)")
        ensure_fmus(fmu_dir, robot)
        claim_output(out_dir, "reproduce", overwrite, inputs=[fmu_dir], writes=REPRODUCE_FILES)
        bar.note(f"running {len(tasks)} scenarios, {jobs} at a time")
        runs = _run_all(tasks, jobs, bar)

    results, series = {}, {}
    for name in ALL_STRATEGIES:
        run = runs[name]
        entry = dict(run.get("metrics", {}))
        entry.update(status=run["status"], wall_time_s=run["wall_time_s"],
                     reference_model=run["reference_model"], gains=run["gains"],
                     winch_feedforward=run["winch_feedforward"])
        if "path_tension_margin" in run:
            entry["path_tension_margin"] = run["path_tension_margin"]
        if run["status"] != "completed":
            entry["error"] = run["error"]
        results[name] = entry
        if run["status"] == "completed":  # the figures show complete runs only
            series[name] = Results.from_csv(run["results_csv"])
    first = runs[STRATEGIES[0]]
    paper_robot = robot == "paper"
    summary = {"robot": robot, "tension_method": tension_method, "results": results,
               "paper_strategies": list(STRATEGIES), "beyond_the_paper": list(BEYOND),
               "paper": PAPER if paper_robot else {},
               "independent": INDEPENDENT if paper_robot else {},
               "step_size_s": first["step_size_s"], "stop_time_s": first["stop_time_s"],
               "algorithm": first["algorithm"], "wall_time_s": time.perf_counter() - started,
               "jobs": jobs}
    write_table(results, out_dir / "table.md", robot)
    if series:
        plotting.plot_path(next(iter(series.values())), out_dir / "path_3d.png",
                           load_robot(shipped_robot(robot)).exit_points)
        plotting.plot_error_norm(series, out_dir / "error_norm.png")
        plotting.plot_error_z(series, out_dir / "error_z.png")
        plotting.plot_rms_bars({n: results[n] for n in series if "rms_norm_mm" in results[n]},
                               summary["paper"], out_dir / "rms_bars.png")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
