"""The payload in the torque from the first step (issue 32, items 1-2; docs/estimator.md).

One plant: the payload m = 22 kg against the model's 20, the elasto-static strategy with the
winch feed-forward (Kp 0.53, Ki 0.2, Kd 0.18). Printed for each set-up: the RMS of
|x_rg - x| over 0-15 s, the largest error and when, the RMS after 5 s [mm].

- FMU runs (``cdpr-cosim build --out fmus`` first), ideal encoders: (a) without the
  estimator, (b) with today's estimator (CdprEstimator), and its m_hat at 0.1, 0.2, 0.3 s;
- the same loop in one process (components/physics: plant, reference, PID, sensing, the
  Gauss-Seidel discretisation of closed_loop.py), with the ideal and the shipped encoders
  (2^18 counts, 2e-3 rad/s): (a) no estimate, (c) the load observer's weighing fed to the
  feed-forward from the first step, without bumpless transfer, (d) with the bumpless transfer
  of the brief (the integral takes off d zeta_ff / Ki), (d') with the limited one (it hands
  over at most what it holds).

Run: python benchmarks/payload_start.py [--stop 15] [--no-fmu]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from components.physics.load_observer import (ObserverParams, PayloadWeigher,  # noqa: E402
                                               bumpless_integral)
from components.physics.params import HelixParams, PidGains, RobotParams  # noqa: E402
from components.physics.pid import pid_integrate, pid_output  # noqa: E402
from components.physics.plant import QD, Q, X, integrate, plant_rhs, rest_state  # noqa: E402
from components.physics.reference import (ELASTO_STATIC, ReferenceParams, feed_forward,  # noqa: E402
                                          feedforward_torque, reference_outputs)
from components.physics.sensing import SensingParams, measured_winches  # noqa: E402

PLANT_MASS, MODEL_MASS = 22.0, 20.0
GAINS = PidGains(kp=0.53, ki=0.2, kd=0.18)
IDEAL = SensingParams()
SHIPPED = SensingParams(counts=2 ** 18, qd_noise=2e-3, seed=1)


def figures(time, err_mm) -> tuple[float, float, float, float]:
    """(RMS 0-end, largest error, its time, RMS from 5 s) [mm, mm, s, mm]."""
    time, err_mm = np.asarray(time), np.asarray(err_mm)
    k = int(np.argmax(err_mm))
    late = time >= 5.0 - 1e-9
    return (float(np.sqrt(np.mean(err_mm ** 2))), float(err_mm[k]), float(time[k]),
            float(np.sqrt(np.mean(err_mm[late] ** 2))) if late.any() else math.nan)


def fmu_runs(stop: float) -> dict:
    """(a) and (b) with the FMUs, ideal encoders: label -> (figures, m_hat at 0.1/0.2/0.3 s)."""
    from orchestrator.cdpr.runner import run_in_memory
    from orchestrator.cdpr.schema import parse_scenario
    out = {}
    for label, est in (("(a) FMUs, no estimator", None), ("(b) FMUs, today's estimator", {})):
        table = {"scenario": {"name": "payload_start"},
                 "controller": {"reference_model": "elasto_static", "kp": 0.53, "ki": 0.2,
                                "kd": 0.18, "winch_feedforward": True},
                 "parameters": {"plant": {"m": PLANT_MASS}},
                 "simulation": {"start_time": 0.0, "stop_time": stop}}
        if est is not None:
            table["estimator"] = est
        run = run_in_memory(parse_scenario(table, source="benchmarks/payload_start.py"),
                            REPO / "fmus")
        if run.outcome.status != "completed":
            print(f"{label}: failed: {run.outcome.error}")
            continue
        s = run.series
        err = np.column_stack([s[f"reference.x_rg[{i}]"] - s[f"plant.x[{i}]"] for i in (1, 2, 3)])
        m_hat = ([float(np.interp(t, s.time, s["estimator.m_hat"])) for t in (0.1, 0.2, 0.3)]
                 if est is not None else None)
        out[label] = (figures(s.time, np.linalg.norm(err, axis=1) * 1e3), m_hat)
    return out


def closed_loop(stop: float, sensing: SensingParams, estimate: str, bumpless: str = "none",
                step: float = 1e-3) -> dict:
    """The loop in one process; ``estimate`` 'none' or 'observer', ``bumpless`` 'none', 'full'
    or 'limited'. Returns time, error [mm] and m_hat."""
    model = RobotParams(mass=MODEL_MASS)
    plant = dataclasses.replace(model, mass=PLANT_MASS)
    helix = HelixParams()
    cache = {}

    def params(mass: float) -> ReferenceParams:
        if mass not in cache:
            cache[mass] = ReferenceParams(robot=dataclasses.replace(model, mass=mass),
                                          helix=helix, gains=GAINS, winch_feedforward=True)
        return cache[mass]

    def ff_and_torque(t: float, mass: float):
        rp = params(mass)
        ff = feed_forward(t, rp)
        q_ref, qd_ref, _ = reference_outputs(ELASTO_STATIC, ff, [], rp.robot)
        return ff, q_ref, qd_ref, feedforward_torque(ELASTO_STATIC, ff, [], rp, qd_ref)

    m_hat = MODEL_MASS
    ff, q_ref, _, _ = ff_and_torque(0.0, m_hat)
    y = rest_state(q_ref, plant)  # the plant at rest with its own payload, at the model's q_ref
    phi0, psi0 = ff.tau_per_kg, ff.tau_wrench
    integral = (0.0, 0.0, 0.0)
    weigher = PayloadWeigher(ObserverParams(model.inertia, model.friction, model.r, step),
                             MODEL_MASS)
    n = int(round(stop / step))
    times, errors, masses = [], [], []
    w_state = None
    for k in range(n + 1):
        t = k * step
        ff, q_ref, qd_ref, zeta_ff = ff_and_torque(t, m_hat)
        times.append(t)
        errors.append(math.dist(ff.x, y[X]) * 1e3)
        masses.append(m_hat)
        if k == n:
            break
        q_m, qd_m = measured_winches(y[Q], y[QD], sensing, k)
        if w_state is None:
            w_state = weigher.start(zeta_ff, qd_m)
        e = [q_ref[i] - q_m[i] for i in range(3)]
        e_rate = [qd_ref[i] - qd_m[i] for i in range(3)]
        zeta = pid_output(e, e_rate, integral, zeta_ff, GAINS)
        integral = pid_integrate(e, e_rate, integral, zeta_ff, GAINS, step)
        y = integrate(plant_rhs, t, y, step, (*zeta, 0.0, 0.0, 0.0), plant, 1e-3)
        if estimate == "observer":
            _, qd_next = measured_winches(y[Q], y[QD], sensing, k + 1)
            w_state = weigher.step(w_state, zeta, qd_next, step, phi0, psi0)
            if w_state.m_hat != m_hat and bumpless != "none":
                t1 = (k + 1) * step
                old = ff_and_torque(t1, m_hat)[3]
                new = ff_and_torque(t1, w_state.m_hat)[3]
                integral = bumpless_integral(integral, [b - a for a, b in zip(old, new)],
                                             GAINS.ki, limited=bumpless == "limited")
            m_hat = w_state.m_hat
    return {"time": times, "error": errors, "m_hat": masses}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=15.0, help="end of the helix [s]")
    parser.add_argument("--no-fmu", action="store_true", help="skip the FMU runs")
    args = parser.parse_args(argv)
    header = (f"{'set-up':58s} {'RMS 0-end':>9s} {'max':>8s} {'at [s]':>7s} {'RMS 5 s-':>9s}"
              "   [mm]")
    print(header)
    if not args.no_fmu:
        for label, (fig, m_hat) in fmu_runs(args.stop).items():
            print(f"{label:58s} {fig[0]:9.3f} {fig[1]:8.3f} {fig[2]:7.3f} {fig[3]:9.3f}")
            if m_hat is not None:
                print(f"{'':4s}m_hat at 0.1 / 0.2 / 0.3 s: " + " / ".join(f"{m:.2f}" for m in m_hat)
                      + " kg")
    cases = [("(a) no estimate", "none", "none"),
             ("(c) observer, no bumpless transfer", "observer", "none"),
             ("(d) observer, bumpless transfer (d zeta_ff / Ki)", "observer", "full"),
             ("(d') observer, limited bumpless transfer", "observer", "limited")]
    for sensing_label, sensing in (("ideal", IDEAL), ("2^18, 2e-3 rad/s", SHIPPED)):
        for label, estimate, bumpless in cases:
            run = closed_loop(args.stop, sensing, estimate, bumpless)
            fig = figures(run["time"], run["error"])
            m1 = run["m_hat"][min(2, len(run["m_hat"]) - 1)]
            text = f"in process, {sensing_label}: {label}"
            print(f"{text:58s} {fig[0]:9.3f} {fig[1]:8.3f} {fig[2]:7.3f} {fig[3]:9.3f}"
                  + (f"   m_hat(2 ms) = {m1:.3f} kg" if estimate != "none" else ""))


if __name__ == "__main__":
    main()
