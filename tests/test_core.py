"""The co-simulation core on its own: a system that is no CDPR, against the analytic solution.

A mass-spring oscillator split into two FMUs built here with plain pythonfmu (tests/data): a
point mass (input force F, outputs x and v, exact integration with F held over a step) and a
spring (inputs x and v, output F = -k x - c v, direct feedthrough). Coupled with a fixed
communication step h, the force is sampled once a step, so the coupled solution converges to
the analytic one, x(t) = x0 cos(w t) with w = sqrt(k/m), at first order in h: halving h halves
the error. That holds for both algorithms; only the constant differs.
"""
from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from orchestrator.core.algorithms import GaussSeidel, Jacobi
from orchestrator.core.execution import Execution
from orchestrator.core.observers import CsvRecorder, Observer
from orchestrator.core.system import Connection, Port, System

REPO = Path(__file__).resolve().parents[1]
MASS, K, X0 = 2.0, 8.0 * math.pi ** 2, 0.1  # w = 2 pi rad/s: a period of 1 s
OMEGA = math.sqrt(K / MASS)


@pytest.fixture(scope="module")
def oscillator_fmus(tmp_path_factory):
    from pythonfmu import FmuBuilder
    out = tmp_path_factory.mktemp("oscillator")
    return {name: Path(FmuBuilder.build_FMU(REPO / "tests" / "data" / f"{name}_fmu.py", dest=out))
            for name in ("mass", "spring")}


def oscillator(fmus, **extra) -> System:
    return System(
        fmus={"spring": str(fmus["spring"]), "mass": str(fmus["mass"])},
        connections=(Connection("mass", "x", "spring", "x"), Connection("mass", "v", "spring", "v"),
                     Connection("spring", "F", "mass", "F")),
        order=("spring", "mass"), **extra)


class Trajectory(Observer):
    """Keeps the mass's position in memory: an observer that declares what it reads."""

    def __init__(self):
        self.time, self.x = [], []

    def reads(self):
        return [("mass", "x")]

    def observe(self, step, time, algorithm):
        self.time.append(time)
        self.x.append(algorithm.gather(self._columns)[0])

    def start(self, n_steps, algorithm):
        self._columns = algorithm.columns(self.reads())


def run(fmus, algorithm, h, stop=2.0):
    traj = Trajectory()
    outcome = Execution(oscillator(fmus), algorithm, 0.0, stop, h,
                        {"mass": {"m": MASS, "x0": X0, "v0": 0.0}, "spring": {"k": K, "c": 0.0}},
                        [traj]).run()
    assert outcome.status == "completed", outcome.error
    t, x = np.array(traj.time), np.array(traj.x)
    return t, x, np.max(np.abs(x - X0 * np.cos(OMEGA * t)))


@pytest.mark.parametrize("make", [GaussSeidel, Jacobi], ids=["gauss-seidel", "jacobi"])
def test_oscillator_converges_to_the_analytic_solution_at_first_order(oscillator_fmus, make):
    steps, stop = (4e-3, 2e-3, 1e-3), 2.0
    errors = [run(oscillator_fmus, make(), h, stop)[2] for h in steps]
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.7 < coarse / fine < 2.3, errors  # first order in h
    # To first order, a force sampled once a step shifts the phase and (under Jacobi, one step
    # late) grows the amplitude, each by about x0 w^2 h t / 2: the error stays below their sum.
    for h, error in zip(steps, errors):
        assert error < X0 * OMEGA ** 2 * h * stop, (h, error)


def test_gauss_seidel_samples_the_force_of_the_current_point(oscillator_fmus):
    """One step by hand: under Gauss-Seidel the mass steps on F(t_0) = -k x0 (exactly
    integrated), under Jacobi on the spring's output of before the first step: the same at t_0
    (propagated at initialization), so both agree after one step and differ after two."""
    h = 1e-2
    t, gs, _ = run(oscillator_fmus, GaussSeidel(), h, stop=2 * h)
    _, ja, _ = run(oscillator_fmus, Jacobi(), h, stop=2 * h)
    a0 = -K * X0 / MASS
    x1 = X0 + 0.5 * a0 * h * h
    assert gs[1] == pytest.approx(x1, rel=1e-14) and ja[1] == pytest.approx(x1, rel=1e-14)
    v1 = a0 * h
    a1 = -K * x1 / MASS
    assert gs[2] == pytest.approx(x1 + v1 * h + 0.5 * a1 * h * h, rel=1e-14)
    assert ja[2] == pytest.approx(x1 + v1 * h + 0.5 * a0 * h * h, rel=1e-14)  # F one step late


def test_the_core_checks_interfaces_and_connections_of_any_system(oscillator_fmus, tmp_path):
    from orchestrator.core.errors import InterfaceError
    system = oscillator(oscillator_fmus, interfaces={
        "spring": ("the spring", [Port("F", ("output",), None), Port("k", ("parameter",), None)]),
        "mass": ("the mass", [Port("x", ("output",), None), Port("E", ("parameter",), None)])})
    bad = System(fmus=system.fmus, connections=system.connections + (
        Connection("spring", "F", "mass", "x"), Connection("mass", "nothing", "spring", "x")),
        order=system.order, interfaces=system.interfaces)
    with pytest.raises(InterfaceError) as err:
        Execution(bad, GaussSeidel(), 0.0, 1.0, 0.1,
                  observers=[CsvRecorder(tmp_path / "x.csv", [("mass", "x")])]).check()
    problems = err.value.problems
    assert any("the mass needs Real variable 'E'" in p for p in problems)
    assert any("spring.F -> mass.x" in p and "causality 'output', needs input" in p for p in problems)
    assert any("has no variable 'nothing'" in p for p in problems)
    assert len(problems) == 3, problems


def test_the_core_imports_nothing_of_the_application():
    for path in sorted((REPO / "orchestrator" / "core").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                module = ("." * node.level) + (node.module or "")
            elif isinstance(node, ast.Import):
                module = node.names[0].name
            else:
                continue
            assert not module.startswith(("orchestrator.cdpr", "components", "..cdpr",
                                          "..compliance", "orchestrator.compliance")), (path, module)


def test_an_observer_that_cannot_start_fails_the_run_and_the_others_finish(oscillator_fmus, tmp_path):
    """A CSV recorder whose file cannot be created (its folder is a file) is a failed run with
    the reason, not an exception out of run(); the other observers still finish."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    recorder = CsvRecorder(blocker / "out.csv", [("mass", "x")])
    traj = Trajectory()
    outcome = Execution(oscillator(oscillator_fmus), GaussSeidel(), 0.0, 0.1, 0.01,
                        {"mass": {"m": MASS, "x0": X0, "v0": 0.0}, "spring": {"k": K, "c": 0.0}},
                        [traj, recorder]).run()
    assert outcome.status == "failed"
    assert "could not start" in outcome.error["message"] and "out.csv" in outcome.error["message"]
