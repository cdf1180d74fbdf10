"""Is the calibration's reported uncertainty honest? Over the plants of a calibrated study,
the share of identified unknowns within 3 (and 2, 1) reported standard deviations of the plant's
true value, overall and per unknown.

Run: python benchmarks/calibration_coverage.py [--study FILE] [--samples N] [--jobs J]
(default: scenarios/studies/robustness_calibrated.toml, its first 100 samples, 2 processes).
Each sample is calibrated as the study does it (the same poses, noise and seeds); prints one
line per unknown and the overall shares.
"""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator.cdpr.calibration import calibrate  # noqa: E402
from orchestrator.cdpr.calibration.model import PARAMETER_NAMES, parameter_vector  # noqa: E402
from orchestrator.cdpr.schema import load_study  # noqa: E402
from orchestrator.cdpr.study.plan import plan_study  # noqa: E402


def z_scores(task) -> np.ndarray:
    """(identified - true) / reported standard deviation of each unknown of one sample."""
    cal = calibrate(task.sample_scenario, task.calibration, "fmus", seed_offset=task.sample)
    truth = parameter_vector(cal.setup.plant)
    return (np.asarray(cal.result.theta) - truth) / np.asarray(cal.result.std)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default=str(REPO / "scenarios/studies/robustness_calibrated.toml"))
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    study = load_study(args.study).with_samples(args.samples)
    plan = plan_study(study, REPO / "fmus")
    first = next(iter(plan.scenarios))
    tasks = [t for t in plan.tasks if t.scenario == first]
    with ProcessPoolExecutor(args.jobs) as pool:
        z = np.array(list(pool.map(z_scores, tasks)))
    print(f"{len(tasks)} calibrated plants of {Path(args.study).name} "
          f"({len(PARAMETER_NAMES)} unknowns each)")
    print(f"{'unknown':>8} {'|z|<=1':>7} {'|z|<=2':>7} {'|z|<=3':>7} {'rms z':>7}")
    for k, name in enumerate(PARAMETER_NAMES):
        col = np.abs(z[:, k])
        print(f"{name:>8} {np.mean(col <= 1):7.2f} {np.mean(col <= 2):7.2f} "
              f"{np.mean(col <= 3):7.2f} {np.sqrt(np.mean(z[:, k] ** 2)):7.2f}")
    a = np.abs(z)
    print(f"{'all':>8} {np.mean(a <= 1):7.2f} {np.mean(a <= 2):7.2f} {np.mean(a <= 3):7.2f} "
          f"{np.sqrt(np.mean(z ** 2)):7.2f}")
    print(f"samples with every unknown within 3 sigma: {np.mean(np.all(a <= 3, axis=1)):.2f}")


if __name__ == "__main__":
    main()
