"""Benchmark: the paper's 15 s elasto-static scenario co-simulated on CdprCablePlant.fmu.

Prints, for each number N of lumped masses per cable, the wall and CPU time of the whole
``run_scenario`` call (loading the FMUs, 15 000 steps of 1 ms, writing the results) and the
real-time factor (simulated seconds per wall second, and per CPU second, which other processes
on the machine disturb far less), next to the same run on CdprPlant.fmu
(massless cables). The cables are steel, 1 mm (the plant's other data: the scenario's).

Usage::

    python benchmarks/bench_cable_plant.py [--nodes 4 8 16] [--fmus DIR] [--profile N]
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import sys
import tempfile
import time
from pathlib import Path

from bench_cosim import cpu_seconds
from orchestrator.cdpr.reproduce import ensure_fmus, paper_scenario_dir
from orchestrator.cdpr.runner import run_scenario
from orchestrator.cdpr.schema import load_scenario

STEEL = 7850.0  # kg/m3


def timed_run(scenario, fmu_dir) -> tuple[float, float]:
    """Wall and CPU seconds of one run_scenario call."""
    with tempfile.TemporaryDirectory() as out:
        wall, cpu = time.perf_counter(), cpu_seconds()
        summary = run_scenario(scenario, out, fmu_dir, progress=False)
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
    if summary["status"] != "completed":
        sys.exit(f"{scenario.name}: {summary['status']}: {summary.get('error')}")
    return wall, cpu


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--fmus", default="fmus")
    parser.add_argument("--profile", type=int, metavar="N",
                        help="profile the run with N nodes (in-process slave time) instead")
    args = parser.parse_args(argv)
    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir)
    base = load_scenario(paper_scenario_dir() / "elasto_static.toml")
    stop = base.simulation.stop_time

    def on_cable_plant(n):
        return dataclasses.replace(base, name=f"elasto_static_N{n}", plant_fmu="CdprCablePlant",
                                   parameters={"plant": {"rho_cable": STEEL, "n_nodes": n}})

    if args.profile:
        cProfile.runctx("timed_run(on_cable_plant(args.profile), fmu_dir)", globals(), locals(),
                        "/tmp/bench_cable_plant.prof")
        pstats.Stats("/tmp/bench_cable_plant.prof").sort_stats("tottime").print_stats(15)
        return
    print(f"{'plant':<22} {'wall [s]':>9} {'CPU [s]':>9} {'RTF (wall)':>11} {'RTF (CPU)':>10}")
    runs = [("CdprPlant", base)] + [(f"CdprCablePlant N = {n}", on_cable_plant(n))
                                    for n in args.nodes]
    for label, scenario in runs:
        wall, cpu = timed_run(scenario, fmu_dir)
        print(f"{label:<22} {wall:9.2f} {cpu:9.2f} {stop / wall:11.2f} {stop / cpu:10.2f}",
              flush=True)


if __name__ == "__main__":
    main()
