"""The core runs FMI 3.0 co-simulation FMUs: the FMI 3.0 Reference FMUs (the folder
shared/reference-fmus/3.0 beside the clone; the tests skip where it is absent), against
fmpy.simulate_fmu of the same FMU at the same fixed step and, for Dahlquist, against the
analytic solution x(t) = x0 exp(-k t)."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from orchestrator.core.algorithms import GaussSeidel, Jacobi
from orchestrator.core.execution import Execution
from orchestrator.core.observers import Observer
from orchestrator.core.system import Connection, System

#: The Reference FMUs' folder: beside the clone, or where CDPR_REFERENCE_FMUS says (a worktree).
REFERENCE3 = Path(os.environ.get("CDPR_REFERENCE_FMUS", Path(__file__).resolve().parents[2] /
                                 "shared" / "reference-fmus")) / "3.0"
pytestmark = pytest.mark.skipif(not (REFERENCE3 / "Dahlquist.fmu").is_file(),
                                reason=f"the FMI 3.0 Reference FMUs are not in {REFERENCE3}")


class Series(Observer):
    """Every communication point's values of some (instance, variable) pairs."""

    def __init__(self, pairs):
        self.pairs, self.time, self.rows = list(pairs), [], []

    def reads(self):
        return self.pairs

    def start(self, n_steps, algorithm):
        self._columns = algorithm.columns(self.pairs)

    def observe(self, step, time, algorithm):
        self.time.append(time)
        self.rows.append(algorithm.gather(self._columns))


def run_core(fmus, pairs, stop, h, parameters=None, connections=(), algorithm=None):
    series = Series(pairs)
    system = System(fmus={k: str(REFERENCE3 / f"{v}.fmu") for k, v in fmus.items()},
                    connections=tuple(connections))
    outcome = Execution(system, algorithm or GaussSeidel(), 0.0, stop, h, parameters or {},
                        [series]).run()
    assert outcome.status == "completed", outcome.error
    return np.array(series.time), np.array(series.rows)


def fmpy_run(name, names, stop, h, start_values=None):
    from fmpy import simulate_fmu
    res = simulate_fmu(str(REFERENCE3 / f"{name}.fmu"), stop_time=stop, output_interval=h,
                       step_size=h, fmi_type="CoSimulation", output=list(names),
                       start_values=start_values or {})
    return res["time"], np.column_stack([res[n] for n in names])


@pytest.mark.parametrize("name, outputs, stop, h", [
    ("Dahlquist", ["x"], 10.0, 0.1),
    ("VanDerPol", ["x0", "x1"], 20.0, 0.01),
    ("BouncingBall", ["h", "v"], 3.0, 0.01),
])
def test_the_core_runs_a_reference_fmu_as_fmpy_does(name, outputs, stop, h):
    t, rows = run_core({"m": name}, [("m", n) for n in outputs], stop, h)
    t_ref, ref = fmpy_run(name, outputs, stop, h)
    assert len(t) == len(t_ref) and np.allclose(t, t_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows, ref, rtol=1e-12, atol=1e-12)


def test_dahlquist_follows_the_analytic_solution():
    """x' = -k x, x(0) = 1: the Reference FMU integrates with forward Euler over each
    communication step h, so x(t_n) = (1 - k h)^n to rounding, within O(h) of exp(-k t)."""
    for k in (1.0, 2.0):
        t, rows = run_core({"m": "Dahlquist"}, [("m", "x")], 10.0, 0.1,
                           parameters={"m": {"k": k}})
        n = np.arange(len(t))
        np.testing.assert_allclose(rows[:, 0], (1.0 - k * 0.1) ** n, rtol=1e-12, atol=1e-15)
        assert np.max(np.abs(rows[:, 0] - np.exp(-k * t))) < 0.1 * k


def test_a_parameter_set_by_the_master_reaches_the_fmu_as_in_fmpy():
    t, rows = run_core({"m": "VanDerPol"}, [("m", "x0")], 5.0, 0.01,
                       parameters={"m": {"mu": 2.5}})
    _t, ref = fmpy_run("VanDerPol", ["x0"], 5.0, 0.01, {"mu": 2.5})
    np.testing.assert_allclose(rows, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("make", [GaussSeidel, Jacobi], ids=["gauss-seidel", "jacobi"])
def test_feedthrough_connected_to_another_fmu(make):
    """Dahlquist's x into Feedthrough's Float64 input: at t0 the output (direct feedthrough)
    is resolved to x(t0); after each step it holds the input of that step, x(t_k), while
    Dahlquist is at x(t_k+1), with either algorithm (nothing downstream of the feedthrough)."""
    t, rows = run_core({"d": "Dahlquist", "f": "Feedthrough"},
                       [("d", "x"), ("f", "Float64_continuous_output")], 2.0, 0.1,
                       connections=[Connection("d", "x", "f", "Float64_continuous_input")],
                       algorithm=make())
    x, y = rows[:, 0], rows[:, 1]
    assert y[0] == x[0]
    np.testing.assert_array_equal(y[1:], x[:-1])
    assert math.isclose(x[-1], 0.9 ** 20, rel_tol=1e-12)


def test_the_core_sees_feedthrough_in_an_fmi3_model_structure():
    from orchestrator.core.slave import FmuFile, open_slave
    f = FmuFile(REFERENCE3 / "Feedthrough.fmu")
    d = FmuFile(REFERENCE3 / "Dahlquist.fmu")
    try:
        ft, da = open_slave("f", f), open_slave("d", d)
        assert (ft.fmi, da.fmi) == (3, 3)
        assert ft.has_feedthrough(["Float64_continuous_output"])
        assert not da.has_feedthrough(["x"])
        assert ft.variable("Float64_continuous_input").base_type == "Real"
    finally:
        f.cleanup()
        d.cleanup()
