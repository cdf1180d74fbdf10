"""``cdpr-cosim``: build the FMUs, run scenarios, reproduce the paper, check FMUs."""
from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from pathlib import Path

from ..core.errors import CosimError

logger = logging.getLogger("orchestrator")


def _build(args) -> int:
    from components.build import BuildError, build_fmus, robot_build
    robot, out, notes = robot_build(args.robot, args.out)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    try:
        built = build_fmus(out, embed_python=args.embed_python, fmi=args.fmi, robot=robot)
    except BuildError as exc:
        raise CosimError(str(exc)) from None
    for path in built.values():
        print(path)
    return 0


def _run(args) -> int:
    from .runner import load_checked, run_scenario
    scenario = load_checked(args.scenario, args.fmus)
    summary = run_scenario(scenario, args.out, args.fmus, progress=not args.quiet,
                           overwrite=args.overwrite)
    metrics = summary.get("metrics", {})
    if summary["status"] != "completed":
        kept = (f"{summary['rows_recorded']} rows kept in {summary['results_csv']}"
                if summary["rows_recorded"] else "no rows were kept")
        print(f"error: run stopped: {summary['error']['message']} ({kept})", file=sys.stderr)
        return 1
    print(f"{scenario.name}: RMS |dp| = {metrics.get('rms_norm_mm', float('nan')):.3f} mm, "
          f"RMS dz = {metrics.get('rms_z_mm', float('nan')):.3f} mm "
          f"({summary['wall_time_s']:.1f} s wall); wrote {Path(args.out) / 'summary.json'}")
    return 0


def _reproduce(args) -> int:
    from .reproduce import reproduce
    summary = reproduce(args.out, args.fmus, jobs=args.jobs, progress=not args.quiet,
                        overwrite=args.overwrite, robot=args.robot,
                        tension_method=args.tension_method)
    print((Path(args.out) / "table.md").read_text(), end="")
    failed = [n for n, r in summary["results"].items() if r["status"] != "completed"]
    print(f"wrote {Path(args.out) / 'summary.json'} and figures in {args.out} "
          f"({summary['wall_time_s']:.1f} s wall)")
    if failed:
        print(f"error: scenarios failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _export(args) -> int:
    from .export import export
    from .runner import load_checked
    scenario = load_checked(args.scenario, args.fmus)
    written = export(scenario, args.out, args.fmus, overwrite=args.overwrite)
    print(f"wrote {written['ssp']}" + (f" and {written['osp']}" if written["osp"] else ""))
    if written["note"]:
        print(f"note: {written['note']}", file=sys.stderr)
    if scenario.simulation.algorithm != "jacobi":
        print(f"warning: {args.scenario} uses {scenario.simulation.algorithm} coupling; "
              "OMSimulator resolves the PID's feedthrough in dependency order, as ours does, but "
              "libcosim, fmpy's SSP runner and the FMU container run the exported system with "
              "Jacobi coupling, which adds a one-step delay (see docs/other-tools.md, "
              "'Exporting a scenario')", file=sys.stderr)
    return 0


def _calibrate(args) -> int:
    from .calibration import calibrate, design_problems
    from .calibration.experiment import experiment_setup
    from .calibration.output import write_calibration
    from .calibration.output import CALIBRATION_FILES
    from .outputs import OutputFolderError, check_output
    from .runner import resolve
    from .schema import (CalibrationSettings, Problems, ScenarioError, Table, load_poses,
                         read_scenario)
    # The scenario's, the options', the pose file's, the design's and the output folder's
    # problems at once, before the experiment.
    problems = Problems(args.scenario)
    scenario = read_scenario(args.scenario, problems)
    fmus = resolve(scenario, args.fmus, problems).fmus if scenario is not None else {}
    scenario_ok = scenario is not None and not problems.lines
    given = {k: getattr(args, k) for k in CalibrationSettings.CHECKS
             if k != "poses" and getattr(args, k, None) is not None}
    options = Problems("command line")
    settings = CalibrationSettings.from_table(Table(options, "calibrate", given))
    problems.extend(options.lines)
    poses_ok = True
    if args.poses is not None:  # a file of its own: its messages name it
        try:
            settings = dataclasses.replace(settings, poses=load_poses(args.poses))
        except ScenarioError as exc:
            problems.extend(exc.problems)
            poses_ok = False
    setup = None
    if scenario_ok and poses_ok:  # the design needs the nominal model of the scenario's FMUs
        setup = experiment_setup(scenario, args.fmus)
        problems.extend(design_problems(scenario, settings, setup, args.poses))
    inputs = [args.scenario, *fmus.values(), args.poses]  # what --overwrite must not delete
    try:
        check_output(args.out, "calibrate", args.overwrite, inputs=inputs,
                     writes=CALIBRATION_FILES)
    except OutputFolderError as exc:
        problems.extend([str(exc)])
    problems.raise_if_any()
    from ..core.progress import TaskProgress
    with TaskProgress(0, f"calibrate {scenario.name}", "pose", enabled=not args.quiet) as progress:
        cal = calibrate(scenario, settings, args.fmus, poses_source=args.poses, progress=progress,
                        setup=setup)
    written = write_calibration(cal, args.out, scenario.source, overwrite=args.overwrite,
                                inputs=inputs)
    ident = cal.result.identifiability
    print(f"{scenario.name}: {len(cal.poses)} poses, rank {ident.rank}, condition "
          f"{ident.condition:.4g}, s^2 = {cal.result.residual_variance:.3g}; wrote "
          f"{', '.join(written.values())}")
    return 0


def _robot(path: str):
    """The robot description file ``path``, or a shipped robot by name (``paper``, ...)."""
    from .robot_file import load_robot, shipped_robot
    if not Path(path).exists() and shipped_robot(path) is not None:
        return load_robot(shipped_robot(path))
    return load_robot(path)


def _pose(robot, text: str) -> tuple:
    """``X,Y,Z`` [m], or the name of one of the robot file's [poses]."""
    parts = text.split(",")
    if len(parts) == 1:
        return robot.pose(text)
    try:
        pose = tuple(float(v) for v in parts)
    except ValueError:
        pose = ()
    if len(pose) != 3 or not all(map(math.isfinite, pose)):
        raise _UsageError(f"--pose {text}: expected X,Y,Z (three finite numbers, m) or the name "
                          f"of a pose of {robot.file} ({', '.join(robot.poses) or 'it has none'})")
    return pose


def _statics(args) -> int:
    import json
    from .statics import format_report, statics_at
    robot = _robot(args.robot)
    report = statics_at(robot, _pose(robot, args.pose), args.payload, args.method)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(format_report(report), end="")
    return 0 if report.solution.feasible else 1


def _workspace(args) -> int:
    import json
    from ..core.progress import TaskProgress
    from .outputs import check_output, claim_output
    from .workspace import WORKSPACE_FILES, evaluate, parse_grid, write_workspace
    robot = _robot(args.robot)
    try:
        axes = parse_grid(args.grid)
    except ValueError as exc:
        raise _UsageError(f"--grid {exc}") from None
    writes = WORKSPACE_FILES
    check_output(args.out, "workspace", args.overwrite, inputs=[robot.file], writes=writes)
    methods = ("lp",) if args.method == "lp" else ("lp", args.method)
    with TaskProgress(axes[0].count, f"workspace {robot.name}", "x plane",
                      enabled=not args.quiet) as progress:
        result = evaluate(robot, axes, args.payload, methods, progress)
    claim_output(args.out, "workspace", args.overwrite, inputs=[robot.file], writes=writes)
    info = write_workspace(robot, result, args.out, args.payload, args.method)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for m in methods:
            f = info["feasible"][m]
            print(f"{robot.name}: {m}: {f['count']} of {info['points']} points feasible "
                  f"({100 * f['fraction']:.1f} %)")
        print(f"wrote {Path(args.out) / 'workspace.json'}, points.csv and workspace.png")
    return 0


class _UsageError(CosimError):
    """A command-line value that does not parse (exit status 2)."""

    exit_status = 2


def _study(args) -> int:
    from .study.cli import study_command
    return study_command(args)


def _tune(args) -> int:
    from .study.cli import tune_command
    return tune_command(args)


def _check(args) -> int:
    from ..compliance.command import run
    return run(args)


def _scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--fmus", default="fmus", help="folder of our FMUs (default: fmus)")
    _overwrite_argument(p)


def _overwrite_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="use an output folder that holds another command's results or other "
                        "files: empty it first")


def _version() -> str:
    """The installed distribution's version (``pyproject.toml``'s), or where it is not
    installed, that it is run from a source tree."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("cdpr-cosim")
    except PackageNotFoundError:
        return "(not installed: run from a source tree)"


def _robot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("robot", help="robot description file (TOML), or a shipped robot's name")
    p.add_argument("--payload", type=_payload, default=0.0,
                   help="extra mass on the platform [kg] (default 0)")


def _payload(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"{text} kg is not allowed; it must be finite and >= 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    from components.physics.tension import DISTRIBUTION_METHODS

    from .reproduce import SCENARIO_SETS
    from .study.cli import add_study_arguments, add_tune_arguments, at_least_one
    parser = argparse.ArgumentParser(prog="cdpr-cosim", description=(
        "Elasto-dynamic model-based control of cable-driven parallel robots "
        "as FMI 2.0 and FMI 3.0 co-simulation FMUs."))
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress and FMU messages")
    parser.add_argument("--traceback", action="store_true", help="show a traceback on errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build the five FMUs",
                       description="Build CdprReference.fmu, CdprPid.fmu, CdprPlant.fmu, "
                                   "CdprEstimator.fmu and CdprCablePlant.fmu.")
    p.add_argument("--out", default=None,
                   help="output folder (default: fmus; with --robot, the robot's folder there: "
                        "fmus/<robot name>, fmus for the paper robot)")
    p.add_argument("--robot", metavar="FILE", default=None,
                   help="robot description file the FMUs are built for (default: the paper "
                        "robot, robots/paper.toml)")
    p.add_argument("--embed-python", action="store_true",
                   help="put a minimal Python runtime (this Python's libpython and the standard "
                        "library modules the FMUs import) into each FMU, so that it runs on a "
                        "Linux x86-64 machine with no Python installed (about 3 MB per FMU)")
    p.add_argument("--fmi", choices=("2", "3", "both"), default="both",
                   help="the FMI versions to build: FMI 2.0 FMUs into OUT, FMI 3.0 FMUs into "
                        "OUT/fmi3 (default: both)")
    p.set_defaults(func=_build)

    p = sub.add_parser("run", help="run one scenario file",
                       description="Run a scenario; write DIR/results.csv and DIR/summary.json.")
    _scenario_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)

    p = sub.add_parser("reproduce", help="reproduce the paper's comparison (the main job)",
                       description="Build the FMUs if missing or built from other source, run "
                                   "the six scenarios (the paper's four and the two beyond it), "
                                   "write summary.json, table.md and the figures.")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--fmus", default="fmus", help="folder of the FMUs (default: fmus)")
    p.add_argument("--jobs", type=at_least_one, default=None, metavar="N",
                   help="scenarios run in parallel (default: the number of CPUs, at most one per "
                        "scenario)")
    p.add_argument("--robot", choices=tuple(SCENARIO_SETS), default="paper",
                   help="the shipped robot whose scenario set runs (default: paper; paper4: "
                        "scenarios/paper4/, the redundant robot)")
    p.add_argument("--tension-method", choices=tuple(DISTRIBUTION_METHODS), default=None,
                   help="the reference FMU's tension distribution (default: the scenarios'; "
                        "changes nothing on a robot of 3 cables)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    _overwrite_argument(p)
    p.set_defaults(func=_reproduce)

    p = sub.add_parser("export", help="write a scenario as SSP 1.0 and as an OSP system structure",
                       description="Write DIR/<scenario>.ssp (SSP 1.0, FMUs in resources/, "
                                   "parameter values inline) and DIR/osp/OspSystemStructure.xml "
                                   "with the FMUs beside it; the plant's initial winch angles "
                                   "and cable lengths are resolved to plain numbers.")
    _scenario_arguments(p)
    p.set_defaults(func=_export)

    p = sub.add_parser("calibrate", help="identify the plant's geometry, stiffness and mass",
                       description="Hold the scenario's plant at each pose, record the winch "
                                   "angles, the commanded torques and the EE position as an "
                                   "external instrument measures it, and identify b, r, q0, "
                                   "ES and m by least squares; write DIR/calibration.toml (a "
                                   "parameter file for [model] parameters), DIR/report.md and "
                                   "DIR/residuals.png.")
    _scenario_arguments(p)
    p.add_argument("--poses", help="pose file (poses = [[x, y, z], ...] in m; default: 12 "
                                   "poses over the workspace)")
    p.add_argument("--noise-x", dest="noise_x", type=float, help="instrument noise per axis [m] "
                                                                 "(default 5e-5)")
    p.add_argument("--noise-zeta", dest="noise_zeta", type=float,
                   help="motor torque noise [N.m] (default 1e-3)")
    p.add_argument("--seed", type=int, help="seed of the noise (default 0)")
    p.add_argument("--hold-time", dest="hold_time", type=float,
                   help="how long each pose is held [s] (default 8)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=_calibrate)

    p = sub.add_parser("study", help="run a study (model mismatch, sweeps) on Dask",
                       description="Run every sample of every scenario of a study file as one "
                                   "co-simulation on a Dask cluster; write DIR/samples.csv (resumed "
                                   "when rerun), DIR/summary.json, DIR/table.md and figures.")
    add_study_arguments(p)
    p.set_defaults(func=_study)

    p = sub.add_parser("tune", help="tune the PID gains of a scenario on Dask",
                       description="Find Kp, Ki, Kd (one set, or per winch) that minimise a cost, "
                                   "within bounds that keep the winch loop stable; each "
                                   "evaluation a co-simulation on a Dask cluster; write "
                                   "DIR/tuned.json.")
    add_tune_arguments(p)
    p.set_defaults(func=_tune)

    from .workspace import METHODS as WORKSPACE_METHODS
    p = sub.add_parser("statics", help="tensions, tension margin and payload sag at one pose",
                       description="For the robot of a description file (or a shipped one: "
                                   "paper, paper4) at one pose: the tensions that hold its "
                                   "platform (with the payload), whether they are within the "
                                   "cables' bounds, the tension margin (linear program), and "
                                   "the elasto-static displacement when the payload is added "
                                   "to cables set for the platform alone. Exit 1 when no "
                                   "feasible tensions exist.")
    _robot_arguments(p)
    p.add_argument("--pose", required=True, help="X,Y,Z [m], or a pose named in the file")
    p.add_argument("--method", choices=list(DISTRIBUTION_METHODS), default="qp",
                   help="tension distribution (default qp: bounded minimum norm)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_statics)

    p = sub.add_parser("workspace", help="the wrench-feasible workspace on a grid",
                       description="Evaluate the wrench-feasible workspace of a robot on a grid "
                                   "of positions (numpy.linspace triples, every combination): "
                                   "the tension margin at each (the definition: margin >= 0), "
                                   "and a closed form's subset with --method icf or cf; write "
                                   "DIR/workspace.json, DIR/points.csv and DIR/workspace.png.")
    _robot_arguments(p)
    p.add_argument("--grid", required=True, metavar="X0:X1:NX,Y0:Y1:NY,Z0:Z1:NZ",
                   help="the grid [m]")
    p.add_argument("--method", choices=list(WORKSPACE_METHODS), default="lp",
                   help="lp (the margin, the definition; default), or a closed form whose "
                        "feasible subset is reported beside it")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    _overwrite_argument(p)
    p.set_defaults(func=_workspace)

    from ..compliance.command import DESCRIPTION, add_arguments
    p = sub.add_parser("check", help="check FMUs against the FMI 2.0 or FMI 3.0 standard",
                       description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=_check)
    for command in sub.choices.values():  # where the error hint tells users to add it
        command.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                             help="show a traceback on errors (as before the command)")
    return parser


#: Options whose value may start with '-' (a negative coordinate): ``--grid -2:2:17,...``.
_VALUES_MAY_BE_NEGATIVE = ("--grid", "--pose")


def _glue_negative_values(argv: list) -> list:
    """``--grid -2:2:5,...`` as ``--grid=-2:2:5,...``, which argparse would otherwise take for
    an unknown option."""
    out, k = [], 0
    while k < len(argv):
        token = argv[k]
        if token in _VALUES_MAY_BE_NEGATIVE and k + 1 < len(argv) and argv[k + 1][:1] == "-" \
                and argv[k + 1][1:2].isdigit():
            out.append(f"{token}={argv[k + 1]}")
            k += 2
            continue
        out.append(token)
        k += 1
    return out


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(_glue_negative_values(list(sys.argv[1:] if argv is None else argv)))
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not args.verbose:
        logging.getLogger("orchestrator.fmu").setLevel(logging.CRITICAL)
    try:
        return args.func(args)
    except CosimError as exc:
        if args.traceback:
            raise
        for line in str(exc).splitlines() or [""]:  # a file with several problems: one line each
            print(f"error: {line}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:  # a file or folder the user named cannot be used
        if args.traceback:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # an Interrupted says what was kept
        print(f"error: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line, with the way to see more
        if args.traceback:
            raise
        print(f"error: internal error: {type(exc).__name__}: {exc} (rerun with --traceback)",
              file=sys.stderr)
        return INTERNAL_ERROR


#: The exit status of an internal error (a bug): neither bad input (2) nor failed work (1).
INTERNAL_ERROR = 3


if __name__ == "__main__":
    sys.exit(main())
