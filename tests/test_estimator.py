"""CdprEstimator (docs/estimator.md): the identification law against synthetic winches whose
equation holds exactly, its behaviour without excitation, its refusals, and the FMU in the
co-simulation on a mismatched plant with quantized, noisy encoders."""
from __future__ import annotations

import math
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from components.cdpr_estimator import CdprEstimator
from components.cdpr_reference import CdprReference
from components.fmi_support import FmuInputError
from components.physics import estimator
from components.physics.sensing import SensingParams, gaussian, measured_winches
from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import run_in_memory, run_scenario
from orchestrator.cdpr.schema import ScenarioError, parse_scenario

from c_hosts import BARE_ENV, c_master_system
from test_fmu_classes import get, make

REPO = Path(__file__).resolve().parents[1]
H = 1e-3


# --- the law, on synthetic winches -----------------------------------------------------------
#: A regression of unit scale (not the CDPR's, where J q'' and f_v q' are 1e-3 of the torque),
#: so that every unknown is excited as strongly as the mass.
TRUE = (1.3, 0.7, 1.2, 0.8, 1.5, 0.6, 1.1)
GAIN = ((1.0, 0.2, 0.1), (0.2, 1.0, 0.3), (0.1, 0.3, 1.0))


def synthetic_inputs(t: float, theta=TRUE) -> estimator.EstimatorInputs:
    """Winches whose equation zeta = m r phi_x + J q'' + f_v q' holds exactly (r = 1, the
    initial estimates 1): angles and tensions that vary at incommensurate frequencies, the
    reference speed half the winch speed (so that the EE-acceleration term is excited)."""
    w = (1.3, 2.1, 3.4)
    q = tuple(math.sin(w[i] * t) + 0.3 * math.sin(5.3 * t + i) for i in range(3))
    qd = tuple(w[i] * math.cos(w[i] * t) + 1.59 * math.cos(5.3 * t + i) for i in range(3))
    qdd = tuple(-w[i] ** 2 * math.sin(w[i] * t) - 8.427 * math.sin(5.3 * t + i) for i in range(3))
    phi = tuple(1.0 + 0.5 * math.sin(0.7 * t + 2 * i) for i in range(3))
    length_accel = [0.5 * a for a in qdd]  # r (q'' - q''_ref) with q_ref' = q' / 2
    phi_x = [phi[i] + sum(GAIN[i][j] * length_accel[j] for j in range(3)) for i in range(3)]
    zeta = tuple(theta[0] * phi_x[i] + theta[1 + i] * qdd[i] + theta[4 + i] * qd[i]
                 for i in range(3))
    return estimator.EstimatorInputs(zeta, q, qd, phi, (0.0, 0.0, 0.0),
                                     tuple(0.5 * v for v in qd), GAIN)


def run_law(inputs_at, params: estimator.EstimatorParams, duration: float):
    state = None
    for k in range(int(round(duration / H))):
        inputs = inputs_at(k * H)
        state = state or estimator.initial_state(inputs, params)
        state = estimator.estimator_step(state, inputs, H, params)
    return state


UNIT = estimator.EstimatorParams(m_init=1.0, J_init=1.0, f_v_init=1.0, r=1.0,
                                 winch_prior_rsd=1.0, bound_low=0.1, bound_high=10.0)


def test_the_filtered_equation_recovers_exact_winches():
    """The signals are sampled and held over each 1 ms step while the filter is exact for held
    inputs only: this discretisation leaves the estimates within 1e-3 of the truth (3.4e-4
    measured; the reported uncertainty, which sees noise and not this bias, is 1e-5)."""
    state = run_law(synthetic_inputs, UNIT, 20.0)
    np.testing.assert_allclose(state.theta, TRUE, rtol=1e-3)
    assert max(estimator.relative_std(state)) < 1e-3


def test_with_noise_the_estimates_fall_within_their_reported_uncertainty():
    """White noise of 0.5 on the commanded torque (torques of order 1 to 3), large enough that
    the noise, not the discretisation bias of the test above, makes the error: each estimate
    within 4 of its reported standard deviations of the truth, and those below 1 %."""
    params = estimator.EstimatorParams(**{**UNIT.__dict__, "torque_noise": 0.5})

    def noisy(t):
        clean = synthetic_inputs(t)
        k = int(round(t / H))
        return clean._replace(zeta=tuple(z + 0.5 * gaussian(7, k, i)
                                         for i, z in enumerate(clean.zeta)))

    state = run_law(noisy, params, 20.0)
    rsd = estimator.relative_std(state)
    for k in range(estimator.N_UNKNOWNS):
        assert abs(state.theta[k] - TRUE[k]) <= 4 * rsd[k], (k, state.theta, rsd)
    assert max(rsd) < 0.01


def at_rest(zeta_scale: float):
    """Constant inputs: the winches still, the torque zeta_scale times what the model says."""
    phi = (6.0, 2.0, 3.5)
    return lambda t: estimator.EstimatorInputs(
        tuple(zeta_scale * 0.05 * 20.0 * p for p in phi), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0),
        phi, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), GAIN)


def test_without_excitation_the_estimates_hold():
    """At rest with the model's own torque: nothing moves over 20 s, and the winch data, which
    nothing excites, keep their prior uncertainty (no wind-up: the forgetting returns to the
    prior, it does not inflate P)."""
    params = estimator.EstimatorParams()
    state = run_law(at_rest(1.0), params, 20.0)
    assert state.published == params.initial
    np.testing.assert_allclose(state.theta, 1.0, rtol=0, atol=1e-12)
    rsd = estimator.relative_std(state)
    assert all(abs(r / math.sqrt(state.residual_var) - params.winch_prior_rsd) < 1e-9
               for r in rsd[1:])


def test_at_rest_only_the_mass_is_learnt():
    """A torque 5 % above the model's at rest: the mass estimate goes to 1.05 m, the winch
    data (not excited) stay where they were."""
    params = estimator.EstimatorParams()
    state = run_law(at_rest(1.05), params, 2.0)
    assert state.published[0] == pytest.approx(1.05 * params.m_init, rel=1e-9)
    assert state.published[1:] == params.initial[1:]


def test_bad_settings_are_refused_each_by_name():
    problems = estimator.EstimatorParams(forgetting=0.0, bound_low=-0.1, filter_time=-1.0,
                                         J_init=(1e-3, 0.0, 1e-3)).problems()
    text = "\n".join(problems)
    assert len(problems) == 4, text
    for name in ("forgetting = 0.0", "bound_low = -0.1", "filter_time = -1.0", "J_init[2] = 0.0"):
        assert name in text
    assert "(0, 1]" in text
    slave = make(CdprEstimator, forgetting=1.5)
    slave.enter_initialization_mode()
    with pytest.raises(FmuInputError, match=r"forgetting = 1.5 .*out of range"):
        slave._initialize()


def test_a_scenario_with_bad_estimator_settings_names_each():
    with pytest.raises(ScenarioError) as info:
        parse_scenario({"estimator": {"forgetting": 1.5, "bound_low": -0.2, "lambda": 1.0}},
                       source="bad.toml")
    lines = info.value.problems
    assert len(lines) == 3, lines
    assert any("bad.toml: [estimator] forgetting: 1.5" in p and "(0, 1]" in p for p in lines)
    assert any("[estimator] bound_low" in p for p in lines)
    assert any("unknown key 'lambda'" in p for p in lines)


# --- sensing -----------------------------------------------------------------------------------
def test_the_encoder_quantizes_and_the_noise_is_white_and_reproducible():
    s = SensingParams(counts=2 ** 18, qd_noise=2e-3, seed=3)
    count = 2 * math.pi / 2 ** 18
    q, qd = measured_winches((0.1, -2.0, 7.3), (0.0, 0.0, 0.0), s, 5)
    assert all(abs(v / count - round(v / count)) < 1e-6 for v in q)
    assert all(abs(a - b) <= count / 2 for a, b in zip(q, (0.1, -2.0, 7.3)))
    assert (q, qd) == measured_winches((0.1, -2.0, 7.3), (0.0, 0.0, 0.0), s, 5)
    draws = np.array([measured_winches((0, 0, 0), (0, 0, 0), s, k)[1] for k in range(4000)])
    assert abs(draws.std() / 2e-3 - 1) < 0.05 and abs(draws.mean()) < 2e-4
    lag1 = np.corrcoef(draws[1:, 0], draws[:-1, 0])[0, 1]
    assert abs(lag1) < 0.05
    assert measured_winches((0.1, 0.2, 0.3), (1, 2, 3), SensingParams(), 9) == ((0.1, 0.2, 0.3),
                                                                                (1, 2, 3))


# --- the reference takes the estimates ----------------------------------------------------------
def stepped_reference(**values):
    slave = make(CdprReference, model=2, winch_feedforward=True, **values)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    out = []
    for k in range(200):
        slave.do_step(k * H, H)
        out.append([get(slave, f"{n}[{i}]") for n in ("zeta_rg", "q_ref", "x_model")
                    for i in (1, 2, 3)])
    return np.array(out)


def test_unconnected_estimates_change_nothing():
    """use_estimates with the inputs at their start values (the default parameters) gives the
    same outputs, bit for bit, as the parameters themselves; other estimates do change them."""
    base = stepped_reference()
    assert np.array_equal(stepped_reference(use_estimates=True), base)
    heavier = stepped_reference(use_estimates=True, m_hat=22.0)
    assert np.max(np.abs(heavier[:, :3] - base[:, :3])) > 0.5  # N.m: 10 % of the torque


# --- the FMU in the co-simulation --------------------------------------------------------------
MISMATCH = {"m": 21.5, "J[1]": 1.15e-3, "f_v[2]": 1.4e-3}
SENSING = {"encoder_counts": 2 ** 18, "qd_noise": 2e-3, "seed": 1}
ESTIMATES = ["m_hat", "m_rsd"] + [f"{n}[{i}]" for n in ("J_hat", "J_rsd", "f_v_hat", "f_v_rsd")
                                  for i in (1, 2, 3)]


def estimator_table(stop: float, algorithm: str = "gauss-seidel", with_estimator=True) -> dict:
    """The elasto-static strategy with the winch feed-forward on the mismatched plant, with
    the sensing of the studies and, if asked, the estimator."""
    record = [f"estimator.{n}" for n in ESTIMATES if "rsd[" in n] if with_estimator else []
    return {"scenario": {"name": "elasto_static_winch_ff_estimator"},
            "controller": {"reference_model": "elasto_static", "kp": 0.53, "ki": 0.2,
                           "kd": 0.18, "winch_feedforward": True},
            **({"estimator": {}} if with_estimator else {}),
            "sensing": SENSING, "parameters": {"plant": dict(MISMATCH)},
            "simulation": {"stop_time": stop, "algorithm": algorithm, "record": record}}


@pytest.fixture(scope="module")
def mismatched_run(fmu_dir):
    run = run_in_memory(parse_scenario(estimator_table(15.0), source="estimator"), fmu_dir)
    assert run.outcome.status == "completed", run.outcome
    return run


def test_the_estimator_recovers_a_mismatched_plant(mismatched_run):
    """15 s of the helix with 2^18-count encoders and 2e-3 rad/s of speed noise: each estimate
    within 3 of its reported standard deviations (what the excitation and the residual give)
    of the plant's value, and the mass to 0.1 %."""
    series = mismatched_run.series
    truth = {"m": (21.5,), "J": (1.15e-3, 1e-3, 1e-3), "f_v": (1e-3, 1.4e-3, 1e-3)}
    last = {n: series[f"estimator.{n}"][-1] for n in ESTIMATES}
    assert abs(last["m_hat"] / truth["m"][0] - 1) <= min(3 * last["m_rsd"], 1e-3), last
    for name in ("J", "f_v"):
        for i in (1, 2, 3):
            error = abs(last[f"{name}_hat[{i}]"] / truth[name][i - 1] - 1)
            assert error <= 3 * last[f"{name}_rsd[{i}]"], (name, i, error, last)


def test_the_estimator_reduces_the_error_of_a_mismatched_plant(mismatched_run, fmu_dir):
    """On a payload 7.5 % heavier than the model, the estimator at least quarters the RMS
    error (16.0 mm without it, 2.1 mm with it when this was written)."""
    without = run_in_memory(parse_scenario(estimator_table(15.0, with_estimator=False),
                                           source="no estimator"), fmu_dir)
    assert mismatched_run.metrics()["rms_norm_mm"] < 0.25 * without.metrics()["rms_norm_mm"]


def test_the_c_master_runs_the_four_fmus_with_an_empty_environment(c_master, tmp_path, fmu_dir):
    """CdprEstimator with the three others in the C host under ``env -i``: 2 s of the
    mismatched plant under Jacobi coupling, the EE path as our master's within 1e-9 m."""
    from orchestrator.cdpr.export import resolve
    stop = 2.0
    scenario = parse_scenario(estimator_table(stop, "jacobi"), source="estimator (Jacobi)")
    workdir = tmp_path / "bare_host"
    workdir.mkdir()
    system = c_master_system(resolve(scenario, fmu_dir), workdir, stop, H)
    csv = workdir / "x.csv"
    proc = subprocess.run([str(c_master), str(system), str(csv)], capture_output=True, text=True,
                          env=BARE_ENV, cwd=workdir, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    theirs = np.loadtxt(csv, delimiter=",", skiprows=1)
    summary = run_scenario(scenario, tmp_path / "ours", fmu_dir, progress=False)
    mine = Results.from_csv(summary["results_csv"]).vector("plant", "x")
    assert theirs.shape == (int(round(stop / H)), 4)
    assert np.max(np.abs(theirs[:, 1:] - mine[1:])) < 1e-9


def test_libcosim_runs_the_exported_system_with_the_estimator(tmp_path, fmu_dir):
    """`cdpr-cosim export` of a scenario with [estimator] and [sensing]: the SSP carries the
    four FMUs, and libcosim (Jacobi, nanosecond time grid) gives our master's EE path within
    1e-9 m over 2 s of the mismatched plant."""
    pytest.importorskip("libcosimpy")
    from orchestrator.cdpr.export import export
    from other_tools import run_libcosim
    stop = 2.0
    table = estimator_table(stop, "jacobi")
    table["simulation"]["time_grid"] = "nanoseconds"
    scenario = parse_scenario(table, source="estimator (Jacobi, ns)")
    written = export(scenario, tmp_path / "exported", fmu_dir)
    with zipfile.ZipFile(written["ssp"]) as z:
        assert {f"resources/{n}.fmu" for n in ("CdprReference", "CdprPid", "CdprPlant",
                                                 "CdprEstimator")} <= set(z.namelist())
    ok, theirs = run_libcosim(written["ssp"], int(round(stop / H)))
    assert ok
    mine = run_in_memory(scenario, fmu_dir).series
    assert np.max(np.abs(theirs - np.column_stack([mine[f"plant.x[{i}]"] for i in (1, 2, 3)]))) < 1e-9
