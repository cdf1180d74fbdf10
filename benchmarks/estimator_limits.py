"""What limits the online estimator on a plant whose payload is off (docs/estimator.md).

One mismatched plant (payload +7.5 %, J[1] +15 %, f_v[2] +40 %; 2^18-count encoders, 2e-3 rad/s
of speed noise), the elasto-static strategy with the winch feed-forward, in five set-ups:

- without the estimator, and with it, from the paper's start (t = 0, the torques those of the
  model's payload);
- with the estimator told the true payload (m_init = the plant's m): only J and f_v are learnt;
- without and with the estimator after a hold of HOLD s at the start pose before the helix
  (the robot at rest with its payload, as after picking it up; the helix is held for t < 0).

For each it prints the RMS of |x_rg - x| over the helix (0 to 15 s) and over its last 12 s.

Run: python benchmarks/estimator_limits.py [--hold 10]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator.cdpr.runner import run_in_memory  # noqa: E402
from orchestrator.cdpr.schema import parse_scenario  # noqa: E402

PLANT = {"m": 21.5, "J[1]": 1.15e-3, "f_v[2]": 1.4e-3}
SENSING = {"encoder_counts": 2 ** 18, "qd_noise": 2e-3, "seed": 1}


def scenario(estimator: dict | None, start_time: float, m_init: float | None = None):
    table = {"scenario": {"name": "estimator_limits"},
             "controller": {"reference_model": "elasto_static", "kp": 0.53, "ki": 0.2,
                            "kd": 0.18, "winch_feedforward": True},
             "sensing": SENSING, "parameters": {"plant": dict(PLANT)},
             "simulation": {"start_time": start_time, "stop_time": 15.0}}
    if estimator is not None:
        table["estimator"] = estimator
        if m_init is not None:
            table["parameters"]["estimator"] = {"m_init": m_init}
    return parse_scenario(table, source="benchmarks/estimator_limits.py")


def rms_mm(run, t_from: float) -> float:
    s = run.series
    keep = s.time >= t_from - 1e-9
    err = np.column_stack([s[f"reference.x_rg[{i}]"] - s[f"plant.x[{i}]"] for i in (1, 2, 3)])
    return float(np.sqrt(np.mean(np.sum(err[keep] ** 2, axis=1)))) * 1e3


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hold", type=float, default=10.0, help="hold before the helix [s]")
    args = parser.parse_args(argv)
    cases = {
        "no estimator, start at t = 0": scenario(None, 0.0),
        "estimator, start at t = 0": scenario({}, 0.0),
        "estimator told the payload, t = 0": scenario({}, 0.0, m_init=PLANT["m"]),
        f"no estimator, {args.hold:g} s hold first": scenario(None, -args.hold),
        f"estimator, {args.hold:g} s hold first": scenario({}, -args.hold),
    }
    print(f"{'set-up':42s} {'RMS 0-15 s [mm]':>16s} {'RMS 3-15 s [mm]':>16s}")
    for label, scen in cases.items():
        run = run_in_memory(scen, REPO / "fmus")
        if run.outcome.status != "completed":
            print(f"{label:42s} failed: {run.outcome.error}")
            continue
        print(f"{label:42s} {rms_mm(run, 0.0):16.3f} {rms_mm(run, 3.0):16.3f}")


if __name__ == "__main__":
    main()
