"""Benchmark: our master against the FMI floor and against a peer, all in one run.

Prints, as medians of ``--repeat`` runs (at least 3):

(a) a bare loop of ctypes calls (fmi2SetReal, fmi2DoStep, fmi2GetReal with prebuilt buffers)
    over three trivial pythonfmu FMUs (benchmarks/trivial/) with the CDPR system's variable
    counts and connections, Jacobi order: the FMI floor of this system;
(b) our master (orchestrator.core, Jacobi, no observer) over the same trivial FMUs;
(c) our master over the CDPR FMUs: the elasto-static scenario switched to Jacobi, with the CSV
    recorder, as ``cdpr-cosim run`` does it;
(d) libcosim (libcosimpy) over the same system exported to OSP (``cdpr-cosim export``);
(e) the same physics in-process (``components/physics/closed_loop.py``, elasto-static, no FMI):
    what (c) would cost without co-simulation;

and the ratios (b)/(a), (d)/(c) and (c)/(e). Every figure is per communication step of 1 ms.

Usage::

    python benchmarks/bench_master.py [--repeat 3] [--stop 15] [--fmus DIR]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # other_tools: the libcosim driver of the cross-checks

from orchestrator.cdpr.export import export  # noqa: E402
from orchestrator.cdpr.reproduce import ensure_fmus, paper_scenario_dir  # noqa: E402
from orchestrator.cdpr.roles import REQUIRED_ROLES, connections_among  # noqa: E402

#: The loop of paper Fig. 1, without the estimator.
DEFAULT_ORDER = REQUIRED_ROLES
DEFAULT_CONNECTIONS = connections_among(REQUIRED_ROLES)
from orchestrator.cdpr.runner import run_scenario  # noqa: E402
from orchestrator.core.algorithms import Jacobi  # noqa: E402
from orchestrator.core.execution import Execution  # noqa: E402
from orchestrator.core.system import System  # noqa: E402

H = 1e-3
TRIVIAL = {"reference": "trivial_reference.py", "pid": "trivial_pid.py", "plant": "trivial_plant.py"}


def build_trivial(out: Path) -> dict:
    from pythonfmu import FmuBuilder
    here = REPO / "benchmarks" / "trivial"
    return {role: str(FmuBuilder.build_FMU(here / script, dest=out,
                                           project_files=[here / "trivial_io.py"]))
            for role, script in TRIVIAL.items()}


def bare_loop(fmus: dict, n_steps: int) -> float:
    """Seconds per step of the plain ctypes loop (a)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference
    slaves, vrs = {}, {}
    for role in DEFAULT_ORDER:
        md = read_model_description(fmus[role])
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmus[role]),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        slaves[role], vrs[role] = s, {v.name: v.valueReference for v in md.modelVariables}
    plan = []
    for role in DEFAULT_ORDER:
        incoming = [c for c in DEFAULT_CONNECTIONS if c.target == role]
        outgoing = sorted({c.source_var for c in DEFAULT_CONNECTIONS if c.source == role})
        in_vr = (fmi2ValueReference * len(incoming))(*[vrs[role][c.target_var] for c in incoming])
        out_vr = (fmi2ValueReference * len(outgoing))(*[vrs[role][n] for n in outgoing])
        plan.append((role, slaves[role], incoming, in_vr, (fmi2Real * len(incoming))(),
                     {n: i for i, n in enumerate(outgoing)}, out_vr, (fmi2Real * len(outgoing))()))
    outputs = {p[0]: p[7] for p in plan}
    position = {p[0]: p[5] for p in plan}
    sources = {p[0]: [(outputs[c.source], position[c.source][c.source_var]) for c in p[2]]
               for p in plan}
    calls = [(p[1].dll.fmi2SetReal, p[1].dll.fmi2DoStep, p[1].dll.fmi2GetReal, p[1].component,
              p[3], len(p[3]), p[4], sources[p[0]], p[6], len(p[6]), p[7]) for p in plan]
    started = time.perf_counter()
    for k in range(n_steps):
        t = k * H
        for set_real, _, _, c, in_vr, n_in, in_val, src, _, _, _ in calls:
            if n_in:
                in_val[:] = [buf[i] for buf, i in src]
                set_real(c, in_vr, n_in, in_val)
        for _, do_step, _, c, *_ in calls:
            do_step(c, t, H, 1)
        for _, _, get_real, c, _, _, _, _, out_vr, n_out, out_val in calls:
            get_real(c, out_vr, n_out, out_val)
    elapsed = time.perf_counter() - started
    for s in slaves.values():
        s.terminate()
        s.freeInstance()
    return elapsed / n_steps


def master_trivial(fmus: dict, n_steps: int) -> float:
    """Seconds per step of our master over the trivial FMUs (b)."""
    system = System(fmus=fmus, connections=DEFAULT_CONNECTIONS, order=DEFAULT_ORDER)
    execution = Execution(system, Jacobi(), 0.0, n_steps * H, H)
    started = time.perf_counter()
    outcome = execution.run()
    if outcome.status != "completed":
        raise SystemExit(f"trivial system failed: {outcome.error}")
    return (time.perf_counter() - started) / n_steps


def jacobi_scenario(stop: float):
    from other_tools import jacobi_variant
    return jacobi_variant(paper_scenario_dir() / "elasto_static.toml", stop)


def master_cdpr(fmu_dir: Path, out: Path, stop: float) -> float:
    """Seconds per step of our master over the CDPR FMUs, CSV recorder on (c)."""
    summary = run_scenario(jacobi_scenario(stop), out / "ours", fmu_dir, progress=False)
    if summary["status"] != "completed":
        raise SystemExit(f"CDPR run failed: {summary['error']['message']}")
    return summary["wall_time_s"] / summary["steps"]


def in_process(stop: float) -> float:
    """Seconds per step of the same physics run in-process, no FMI (e)."""
    from components.physics import closed_loop, geometry, params, trajectory
    from orchestrator.cdpr.schema import MODEL_GAINS
    helix = params.HelixParams()
    l0 = geometry.cable_vectors(trajectory.start_point(helix), params.DEFAULT_EXIT_POINTS)[0]
    kp, ki, kd = MODEL_GAINS["elasto_static"]
    started = time.perf_counter()
    closed_loop.simulate("elasto_static", params.RobotParams(l0=l0), helix,
                         params.PidGains(kp=kp, ki=ki, kd=kd), stop_time=stop)
    return (time.perf_counter() - started) / int(round(stop / H))


def libcosim_cdpr(osp_dir: Path, n_steps: int) -> float:
    """Seconds per step of libcosim over the exported CDPR system (d), loading included."""
    from other_tools import run_libcosim
    started = time.perf_counter()
    ok, _ = run_libcosim(osp_dir, n_steps)
    if not ok:
        raise SystemExit("libcosim run failed")
    return (time.perf_counter() - started) / n_steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (default 3, at least 3)")
    parser.add_argument("--stop", type=float, default=15.0, help="simulated seconds (default 15)")
    parser.add_argument("--fmus", default="fmus", help="CDPR FMU folder, built if missing")
    args = parser.parse_args(argv)
    repeat = max(3, args.repeat)
    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir)
    n_steps = int(round(args.stop / H))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trivial = build_trivial(tmp / "trivial")
        osp_dir = Path(export(jacobi_scenario(args.stop), tmp / "export", fmu_dir)["osp"]).parent
        runs = {"a": [], "b": [], "c": [], "d": [], "e": []}
        for _ in range(repeat):
            runs["a"].append(bare_loop(trivial, n_steps))
            runs["b"].append(master_trivial(trivial, n_steps))
            runs["c"].append(master_cdpr(fmu_dir, tmp, args.stop))
            runs["d"].append(libcosim_cdpr(osp_dir, n_steps))
            runs["e"].append(in_process(args.stop))
    med = {k: statistics.median(v) for k, v in runs.items()}
    labels = {"a": "bare ctypes loop, trivial FMUs", "b": "our master, trivial FMUs",
              "c": "our master, CDPR FMUs (CSV on)", "d": "libcosim, CDPR FMUs (exported)",
              "e": "in-process physics, no FMI"}
    print(f"{args.stop:g} s at h = 1 ms ({n_steps} steps), elasto-static under Jacobi; "
          f"medians of {repeat} runs")
    print(f"{'':4s}{'what':34s} {'per step [us]':>14s} {'real-time factor':>17s}")
    for k in runs:
        print(f"({k}) {labels[k]:34s} {med[k] * 1e6:14.1f} {H / med[k]:17.1f}")
    print(f"(b)/(a) = {med['b'] / med['a']:.2f}    (d)/(c) = {med['d'] / med['c']:.2f}    "
          f"(c)/(e) = {med['c'] / med['e']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
