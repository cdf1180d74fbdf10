"""The ``study`` and ``tune`` subcommands of ``cdpr-cosim``."""
from __future__ import annotations

import argparse
import signal
from pathlib import Path


def at_least_one(text: str) -> int:
    """A command-line whole number >= 1 (argparse ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; it must be >= 1")
    return value


def _address(text: str) -> str:
    """A Dask scheduler address, ``[tcp://]HOST:PORT`` (or another of Dask's schemes)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    try:
        scheme, location = parse_address(text)
        if scheme != "inproc":
            parse_host_port(location)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a scheduler address ({exc}); "
                                         "give tcp://HOST:PORT") from None
    return text


def _cluster_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--fmus", default="fmus", help="folder of our FMUs, built when missing (default: fmus)")
    p.add_argument("--scheduler", type=_address, default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler, e.g. tcp://HOST:8786 (default: a "
                        "LocalCluster on this machine)")
    p.add_argument("--workers", type=at_least_one, default=None, metavar="N",
                   help="LocalCluster worker processes, one thread each (default: CPU count)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="use an output folder that holds another command's results or other "
                        "files (or, for tune, another tuning): empty it first")


def add_study_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", help="study TOML file")
    _cluster_arguments(p)
    p.add_argument("--samples", type=at_least_one, default=None, metavar="N",
                   help="random draws per grid point instead of the file's [study] samples")
    p.add_argument("--keep-results", action="store_true",
                   help="also write each sample's time series to DIR/results/<scenario>/"
                        "sample-<k>.csv (written by the worker that ran it: with --scheduler, "
                        "DIR must be on a file system the workers share)")


def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file")
    _cluster_arguments(p)
    p.add_argument("--budget", type=at_least_one, default=48, metavar="N",
                   help="co-simulations to spend (default: 48)")
    p.add_argument("--per-winch", action="store_true", help="one set of gains per winch (9 unknowns)")
    p.add_argument("--cost", choices=("rms", "ise"), default="rms",
                   help="rms: RMS ||dp|| [mm] over the run (default); ise: integral of "
                        "sum (q_ref - q)^2 dt [rad^2 s]")
    p.add_argument("--stop-time", type=float, default=None, metavar="S",
                   help="stop time of each evaluation [s] (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default: 0)")


def _sigterm_as_interrupt():
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        pass


def study_command(args) -> int:
    from .engine import run_study
    from .plan import check_study
    study = check_study(args.study, args.fmus)
    _sigterm_as_interrupt()
    summary = run_study(study, args.out, args.fmus, scheduler=args.scheduler,
                        workers=args.workers, samples=args.samples, progress=not args.quiet,
                        keep_results=args.keep_results, overwrite=args.overwrite)
    print((Path(args.out) / "table.md").read_text(), end="")
    s = summary["study"]
    failed = sum(v["n_failed"] for v in summary["strategies"].values())
    print(f"wrote {Path(args.out) / 'samples.csv'}, summary.json, table.md and figures "
          f"({s['n_runs']} runs, {failed} failed; {summary['wall_time_s']:.1f} s wall)")
    return 0


def tune_command(args) -> int:
    from ..reproduce import ensure_fmus
    from ..runner import load_checked
    from .tune import tune_scenario
    ensure_fmus(args.fmus)  # as tune_scenario will: ours are built when missing
    scenario = load_checked(args.scenario, args.fmus)  # the file's and its FMUs' problems at once
    _sigterm_as_interrupt()
    result = tune_scenario(scenario, args.out, args.fmus, scheduler=args.scheduler,
                           workers=args.workers, budget=args.budget, per_winch=args.per_winch,
                           cost=args.cost, stop_time=args.stop_time, seed=args.seed,
                           progress=not args.quiet, overwrite=args.overwrite)
    g = result["gains"]
    own = "failed" if result["own_cost"] is None else f"{result['own_cost']:.6g}"
    fmt = ", ".join
    print(f"{scenario.name}: Kp = {fmt(f'{v:.4g}' for v in g['kp'])}, Ki = "
          f"{fmt(f'{v:.4g}' for v in g['ki'])}, Kd = {fmt(f'{v:.4g}' for v in g['kd'])}: "
          f"{args.cost} = {result['cost']:.6g} (own gains: {own}); wrote "
          f"{Path(args.out) / 'tuned.json'}")
    return 0
