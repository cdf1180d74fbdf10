"""Tier 4: the orchestrator with the real FMUs; scenarios, errors, the CLI."""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from components.physics import params, pid, plant, reference
from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import prepare, run_scenario
from orchestrator.cdpr.schema import MODEL_GAINS, Scenario, ScenarioError, load_scenario, parse_scenario
from orchestrator.cdpr.reproduce import beyond_scenario_dir, paper_scenario_dir

REPO = Path(__file__).resolve().parents[1]


def scenario(model="elasto_static", stop=2.0, h=1e-3, algorithm="gauss-seidel", record=(),
             winch_ff=False, **extra):
    kp, ki, kd = MODEL_GAINS[model]
    data = {"controller": {"reference_model": model, "kp": kp, "ki": ki, "kd": kd,
                           "winch_feedforward": winch_ff},
            "simulation": {"stop_time": stop, "step_size": h, "algorithm": algorithm,
                           "record": list(record)}}
    data.update(extra)
    return parse_scenario(data, source=f"<{model}>")


def run(tmp_path, scen, fmu_dir, name="run"):
    summary = run_scenario(scen, tmp_path / name, fmu_dir, progress=False)
    return summary, Results.from_csv(summary["results_csv"])


def in_process(model_name, robot, helix, stop, h, delayed=False, winch_ff=False):
    """The co-simulation written out in one loop over the physics functions.

    The PID sees the reference and the plant at t_k and its torque is held over the step
    (Gauss-Seidel); with ``delayed`` it sees them at t_(k-1), as under Jacobi coupling.
    With ``winch_ff`` the feed-forward is r tau_rg + J qdd_ref + f_v qd_ref, written out here
    around the physics' exact qdd_ref (checked against finite differences below).
    """
    model = reference.REFERENCE_MODELS.index(model_name)
    kp, ki, kd = MODEL_GAINS[model_name]
    g = params.PidGains(kp=kp, ki=ki, kd=kd)
    rp = reference.ReferenceParams(robot=robot, helix=helix, gains=g, winch_feedforward=winch_ff)

    def feedforward(ff, z, qd_ref):
        if not winch_ff:
            return ff.zeta
        qdd_ref = reference.reference_acceleration(model, ff, z, rp)
        return (np.multiply(robot.r, ff.tau) + np.multiply(robot.inertia, qdd_ref)
                + np.multiply(robot.friction, qd_ref))

    z = reference.initial_model_state(model, rp)
    integral = np.zeros(3)
    ff = reference.feed_forward(0.0, rp)
    q_ref, qd_ref, _ = reference.reference_outputs(model, ff, z, robot)
    y = plant.rest_state(q_ref, robot)
    seen = (np.subtract(q_ref, y[plant.Q]), np.subtract(qd_ref, y[plant.QD]), feedforward(ff, z, qd_ref))
    n = int(round(stop / h))
    x = np.empty((n + 1, 3))
    x[0] = y[plant.X]
    for k in range(n):
        t = k * h
        ff = reference.feed_forward(t, rp)
        q_ref, qd_ref, _ = reference.reference_outputs(model, ff, z, robot)
        now = (np.subtract(q_ref, y[plant.Q]), np.subtract(qd_ref, y[plant.QD]), feedforward(ff, z, qd_ref))
        e, e_rate, zeta_ff = seen if (delayed and k > 0) else now
        zeta = pid.pid_output(e, e_rate, integral, zeta_ff, g)
        integral = pid.pid_integrate(*now[:2], integral, now[2], g, h)
        seen = now
        z = reference.step_model_state(model, t, z, h, rp)
        y = plant.integrate(plant.plant_rhs, t, y, h, np.r_[zeta, np.zeros(3)], robot, 1e-3)
        x[k + 1] = y[plant.X]
    return x


@pytest.mark.parametrize("model", reference.REFERENCE_MODELS)
def test_gauss_seidel_master_matches_the_in_process_loop(tmp_path, fmu_dir, robot, helix, model):
    _, res = run(tmp_path, scenario(model, stop=2.0), fmu_dir)
    expected = in_process(model, robot, helix, 2.0, 1e-3)
    assert np.max(np.abs(res.vector("plant", "x") - expected)) < 1e-9


# --- beyond the paper: the winch feed-forward (issue 9) ---------------------------------------
@pytest.mark.parametrize("model", reference.REFERENCE_MODELS)
def test_winch_feedforward_master_matches_the_in_process_loop(tmp_path, fmu_dir, robot, helix, model):
    _, res = run(tmp_path, scenario(model, stop=2.0, winch_ff=True), fmu_dir)
    expected = in_process(model, robot, helix, 2.0, 1e-3, winch_ff=True)
    assert np.max(np.abs(res.vector("plant", "x") - expected)) < 1e-9
    paper = in_process(model, robot, helix, 2.0, 1e-3)
    assert np.max(np.abs(expected - paper)) > 1e-6  # the switch really changes the run


@pytest.mark.parametrize("model", ["rigid", "elasto_static"])
def test_winch_feedforward_with_ideal_winches_changes_nothing(tmp_path, fmu_dir, model):
    """With J and f_v of the reference FMU near zero the added torque J qdd_ref + f_v qd_ref is
    below 1e-10 N.m, so the switch must leave the run as it is: it adds that term and nothing
    else (no shift in time, no other q_ref). The plant keeps its winches: a plant with J = 1e-12
    kg.m2 would be stiff beyond RK4 at 1 ms under these gains (Kd h / J = 1.8e8). The
    elasto-dynamic models are left out because their predictor would carry those winches too."""
    ideal = {"reference": {**{f"J[{i}]": 1e-12 for i in (1, 2, 3)},
                           **{f"f_v[{i}]": 0.0 for i in (1, 2, 3)}}}
    _, off = run(tmp_path, scenario(model, parameters=ideal), fmu_dir, "off")
    _, on = run(tmp_path, scenario(model, parameters=ideal, winch_ff=True), fmu_dir, "on")
    assert np.max(np.abs(on.vector("plant", "x") - off.vector("plant", "x"))) < 1e-9
    assert np.max(np.abs(on.vector("pid", "zeta_m") - off.vector("pid", "zeta_m"))) < 1e-9


@pytest.mark.parametrize("model", reference.REFERENCE_MODELS)
def test_winch_feedforward_torque_matches_finite_differences(tmp_path, fmu_dir, robot, model):
    """zeta_rg = r tau_rg + J qdd_ref + f_v qd_ref, with qdd_ref (and qd_ref) by central finite
    differences of the recorded q_ref, at every communication point from 0.01 s to 4 s.

    Tolerance: the central second difference errs by h^2/12 d4q/dt4 (truncation) plus about
    4 eps |q| / h^2 (rounding); d4q/dt4 is estimated from the fourth differences of the same
    series, and the bound is doubled. Times J it is 2e-9 N.m (static models) to 2e-8 N.m
    (the predictor's q_ref carries its fast winch and cable modes), against J qdd_ref of up to
    6e-3 N.m; measured: half the bound. qd_ref is checked the same way (error h^2/6 d3q/dt3).
    """
    names = [f"reference.{v}[{i}]" for v in ("zeta_rg", "tau_rg", "qd_ref") for i in (1, 2, 3)]
    _, res = run(tmp_path, scenario(model, stop=4.0, winch_ff=True, record=names), fmu_dir)
    h = 1e-3
    q = res.vector("reference", "q_ref")
    qd = res.vector("reference", "qd_ref")
    zeta, tau = res.vector("reference", "zeta_rg"), res.vector("reference", "tau_rg")
    k = np.arange(10, len(q) - 3)
    qdd_fd = (q[k + 1] - 2 * q[k] + q[k - 1]) / h ** 2
    q4 = np.abs(q[k + 2] - 4 * q[k + 1] + 6 * q[k] - 4 * q[k - 1] + q[k - 2]) / h ** 4
    q3 = np.abs(q[k + 2] - 2 * q[k + 1] + 2 * q[k - 1] - q[k - 2]) / (2 * h ** 3)
    eps = np.finfo(float).eps * np.abs(q[k]).max()
    tol_qdd = 2 * (h ** 2 / 12 * q4.max() + 4 * eps / h ** 2)
    tol_qd = 2 * (h ** 2 / 6 * q3.max() + eps / h)
    np.testing.assert_allclose(qd[k], (q[k + 1] - q[k - 1]) / (2 * h), rtol=0, atol=tol_qd)
    expected = (np.multiply(robot.r, tau[k]) + np.multiply(robot.inertia, qdd_fd)
                + np.multiply(robot.friction, qd[k]))
    assert np.max(np.abs(zeta[k] - expected)) <= np.max(robot.inertia) * tol_qdd
    assert np.max(robot.inertia) * tol_qdd < 1e-7  # a tight check: J qdd_ref reaches 6e-3 N.m
    assert np.max(np.abs(zeta[k] - np.multiply(robot.r, tau[k]))) > 1e-3


def test_jacobi_adds_a_one_step_delay(tmp_path, fmu_dir, robot, helix):
    record = [f"plant.zeta[{i}]" for i in (1, 2, 3)]
    _, jac = run(tmp_path, scenario("elasto_static", stop=1.0, algorithm="jacobi", record=record),
                 fmu_dir, "jacobi")
    _, gs = run(tmp_path, scenario("elasto_static", stop=1.0, record=record), fmu_dir, "gs")
    delayed = in_process("elasto_static", robot, helix, 1.0, 1e-3, delayed=True)
    prompt = in_process("elasto_static", robot, helix, 1.0, 1e-3, delayed=False)
    assert np.max(np.abs(jac.vector("plant", "x") - delayed)) < 1e-9
    assert np.max(np.abs(gs.vector("plant", "x") - prompt)) < 1e-9
    assert np.max(np.abs(delayed - prompt)) > 1e-7  # the two orders really differ
    # Row k + 1 is recorded after step k. Under Jacobi the torque the plant stepped on is the
    # PID output read one row earlier; under Gauss-Seidel it is a fresher one.
    np.testing.assert_array_equal(jac.vector("plant", "zeta")[1:], jac.vector("pid", "zeta_m")[:-1])
    assert np.max(np.abs(gs.vector("plant", "zeta")[1:] - gs.vector("pid", "zeta_m")[:-1])) > 1e-6


def test_jacobi_delay_destabilises_the_rigid_gains_at_1_ms(tmp_path, fmu_dir):
    """Kd h / J = 1.5 N.m.s/rad * 1 ms / 1e-3 kg.m2: stable with the torque of t_k, not with
    the one-step-old torque that Jacobi coupling gives. The physics, not the master, refuses."""
    summary, _ = run(tmp_path, scenario("rigid", stop=1.0, algorithm="jacobi"), fmu_dir)
    assert summary["status"] == "failed"
    assert "left the region below the exit points" in summary["error"]["message"]
    assert summary["time_reached_s"] < 0.5
    gs, _ = run(tmp_path, scenario("rigid", stop=1.0), fmu_dir, "gs")
    assert gs["status"] == "completed"


def test_halving_the_step_moves_the_result_less_each_time(tmp_path, fmu_dir):
    runs = {h: run(tmp_path, scenario("elasto_static", stop=15.0, h=h), fmu_dir, f"h{h}")
            for h in (2e-3, 1e-3, 5e-4)}
    t_common = np.arange(0, 7501) * 2e-3
    xs = {h: r[1].vector("plant", "x")[::int(round(2e-3 / h))] for h, r in runs.items()}
    assert all(len(x) == len(t_common) for x in xs.values())
    d1 = np.max(np.abs(xs[2e-3] - xs[1e-3]))
    d2 = np.max(np.abs(xs[1e-3] - xs[5e-4]))
    # Holding the torque over a step is a first-order error in h: each halving should halve
    # the change (measured: 5.0e-5 m, then 2.6e-5 m).
    assert 0.4 < d2 / d1 < 0.65, (d1, d2)
    rms = {h: r[0]["metrics"]["rms_norm_mm"] for h, r in runs.items()}
    assert 0.4 < abs(rms[1e-3] - rms[5e-4]) / abs(rms[2e-3] - rms[1e-3]) < 0.65, rms


def test_fmus_are_extracted_once_and_cleaned_up(tmp_path, fmu_dir):
    execution = prepare(scenario("rigid", stop=0.01), fmu_dir, tmp_path / "r.csv", progress=False)
    outcome = execution.run()
    assert outcome.status == "completed"
    assert len(execution._files) == 3
    assert all(not Path(f._tmp).exists() for f in execution._files.values())


def test_two_instances_of_one_fmu_in_a_run(tmp_path, fmu_dir):
    """A system where the plant FMU is loaded twice: once as the plant, once as an observer copy."""
    from orchestrator.core.algorithms import GaussSeidel
    from orchestrator.core.execution import Execution
    from orchestrator.core.observers import CsvRecorder
    from orchestrator.cdpr.roles import (DEFAULT_INIT_COUPLINGS, REQUIRED_ROLES, ROLES,
                                         connections_among)
    from orchestrator.core.system import Connection, System
    fmus = {"reference": fmu_dir / "CdprReference.fmu", "pid": fmu_dir / "CdprPid.fmu",
            "plant": fmu_dir / "CdprPlant.fmu", "twin": fmu_dir / "CdprPlant.fmu"}
    twin_in = tuple(Connection("pid", f"zeta_m[{i}]", "twin", f"zeta[{i}]") for i in (1, 2, 3))
    twin_init = tuple(dataclasses.replace(c, target="twin") for c in DEFAULT_INIT_COUPLINGS)
    system = System(fmus={k: str(v) for k, v in fmus.items()},
                    connections=connections_among(REQUIRED_ROLES) + twin_in,
                    init_couplings=DEFAULT_INIT_COUPLINGS + twin_init,
                    order=("reference", "pid", "plant", "twin"),
                    interfaces={inst: (f"role '{role}'", ROLES[role]) for inst, role in
                                (("reference", "reference"), ("pid", "pid"), ("plant", "plant"),
                                 ("twin", "plant"))})
    rec = CsvRecorder(tmp_path / "twin.csv", [("plant", "x[3]"), ("twin", "x[3]")])
    out = Execution(system, GaussSeidel(), 0.0, 0.5, 1e-3, {}, [rec]).run()
    assert out.status == "completed"
    res = Results.from_csv(tmp_path / "twin.csv")
    np.testing.assert_array_equal(res["plant.x[3]"], res["twin.x[3]"])


# --- the paper scenarios -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def reproduced(tmp_path_factory, fmu_dir):
    from orchestrator.cdpr.reproduce import reproduce
    out = tmp_path_factory.mktemp("reproduce")
    progress = io.StringIO()  # not a terminal: the progress is plain lines
    with contextlib.redirect_stderr(progress):
        summary = reproduce(out, fmu_dir, jobs=2)
    return out, summary, progress.getvalue()


def test_reproduce_says_each_scenario_done_as_it_goes(reproduced):
    lines = [x for x in reproduced[2].splitlines() if x.startswith("reproduce: ")]
    done = [x for x in lines if " scenarios done (" in x]
    assert [x.split()[1] for x in done] == [f"{k}/6" for k in range(1, 7)], lines
    assert sorted(x.split("(")[1].split()[0] for x in done) == sorted(reproduced[1]["results"])
    assert "checking the FMUs" in lines[0]


def test_paper_scenarios_land_in_the_bands(reproduced):
    _, summary, _ = reproduced
    r = summary["results"]
    assert all(v["status"] == "completed" for v in r.values())
    assert 6.5 <= r["rigid"]["rms_norm_mm"] <= 10.5
    assert 0.9 <= r["elasto_static"]["rms_norm_mm"] <= 2.2
    assert r["elasto_dynamic"]["rms_norm_mm"] < r["elasto_static"]["rms_norm_mm"]
    for v in r.values():
        assert v["samples"] == 15001  # every communication point from 0 to 15 s


def test_reproduce_writes_summary_table_and_figures(reproduced):
    out, summary, _ = reproduced
    on_disk = json.loads((out / "summary.json").read_text())
    assert set(on_disk["results"]) == {"rigid", "elasto_static", "elasto_dynamic",
                                       "elasto_dynamic_open_loop", "elasto_static_winch_ff",
                                       "elasto_dynamic_winch_ff"}
    for entry in on_disk["results"].values():
        assert {"rms_norm_mm", "rms_z_mm", "max_norm_mm"} <= set(entry)
    assert on_disk["paper"]["rigid"]["rms_norm_mm"] == 8.27
    assert on_disk["step_size_s"] == 1e-3 and on_disk["wall_time_s"] > 0
    table = (out / "table.md").read_text()
    assert f"{on_disk['results']['rigid']['rms_norm_mm']:.2f}" in table and "8.27" in table
    for png in ("path_3d.png", "error_norm.png", "error_z.png", "rms_bars.png"):
        assert (out / png).stat().st_size > 10_000


def test_paper_results_match_the_golden_values(reproduced):
    """Regression: the numbers this implementation produced when it was written."""
    _, summary, _ = reproduced
    golden = json.loads((REPO / "tests" / "golden" / "paper_metrics.json").read_text())
    for name, metrics in golden.items():
        for key, value in metrics.items():
            assert summary["results"][name][key] == pytest.approx(value, rel=1e-6), (name, key)


def test_winch_feedforward_strategies_beat_the_papers_best(reproduced):
    """Issue 9: with the winches in the feed-forward, elasto-static lands below 0.1 mm (an
    independent fixed-step loop with finite-difference derivatives gives about 0.04 mm)."""
    out, summary, _ = reproduced
    r = summary["results"]
    assert r["elasto_static_winch_ff"]["rms_norm_mm"] <= 0.1
    assert r["elasto_dynamic_winch_ff"]["rms_norm_mm"] < r["elasto_dynamic"]["rms_norm_mm"] / 10
    for name in ("elasto_static_winch_ff", "elasto_dynamic_winch_ff"):
        assert r[name]["status"] == "completed" and r[name]["samples"] == 15001
        assert r[name]["winch_feedforward"] is True
    assert r["elasto_static"]["winch_feedforward"] is False
    table = (out / "table.md").read_text()
    paper_part, _, beyond_part = table.partition("beyond the paper")
    assert "rigid" in paper_part and "winch ff" not in paper_part
    assert f"{r['elasto_static_winch_ff']['rms_norm_mm']:.3f}" in beyond_part


def test_beyond_results_match_the_golden_values(reproduced):
    """Regression of the two strategies beyond the paper (tests/golden/beyond_metrics.json)."""
    _, summary, _ = reproduced
    golden = json.loads((REPO / "tests" / "golden" / "beyond_metrics.json").read_text())
    assert set(golden) == {"elasto_static_winch_ff", "elasto_dynamic_winch_ff"}
    for name, metrics in golden.items():
        for key, value in metrics.items():
            assert summary["results"][name][key] == pytest.approx(value, rel=1e-6), (name, key)


def test_paper_results_match_the_independent_implementation(reproduced):
    """An independent implementation with the same set-up (docs/model.md), to its printed digits."""
    from orchestrator.cdpr.reproduce import INDEPENDENT
    _, summary, _ = reproduced
    for name, metrics in INDEPENDENT.items():
        for key, value in metrics.items():
            assert abs(summary["results"][name][key] - value) <= 0.005, (name, key)


def test_paper_scenario_files_carry_the_paper_gains():
    for name, (kp, ki, kd) in MODEL_GAINS.items():
        s = load_scenario(paper_scenario_dir() / f"{name}.toml")
        assert s.controller.reference_model == name
        assert (s.controller.kp, s.controller.ki, s.controller.kd) == ((kp,) * 3, (ki,) * 3, (kd,) * 3)
        assert s.controller.winch_feedforward is False


def test_beyond_scenario_files_switch_the_winch_feedforward_on_with_the_paper_gains():
    for name, model in (("elasto_static_winch_ff", "elasto_static"),
                        ("elasto_dynamic_winch_ff", "elasto_dynamic")):
        s = load_scenario(beyond_scenario_dir() / f"{name}.toml")
        kp, ki, kd = MODEL_GAINS[model]
        assert s.name == name and s.controller.reference_model == model
        assert s.controller.winch_feedforward is True
        assert (s.controller.kp, s.controller.ki, s.controller.kd) == ((kp,) * 3, (ki,) * 3, (kd,) * 3)


# --- bad scenarios -----------------------------------------------------------------------------
BAD = [
    ("[scenario]\nnmae = 'x'\n", "unknown key 'nmae'"),
    ("[simulaton]\nstep_size = 1e-3\n", "unknown key 'simulaton'"),
    ("[simulation]\nstep_size = 'fast'\n", "[simulation] step_size: expected a number"),
    ("[simulation]\nstep_size = -1e-3\n", "it must be > 0"),
    ("[simulation]\nstop_time = 1.0005\n", "whole number of steps"),
    ("[simulation]\nalgorithm = 'euler'\n", "allowed values: gauss-seidel, jacobi"),
    ("[controller]\nreference_model = 'flexible'\n",
     "'flexible' is not one of the paper's reference models (rigid, elasto_static"),
    ("[controller]\nkp = []\n", "a list of numbers (one per winch)"),
    ("[controller]\nkp = -1.0\n", "gains must be >= 0"),
    ("[controller]\nwinch_feedforward = 1\n", "[controller] winch_feedforward: expected true or false"),
    ("[parameters.robot]\nm = 2.0\n", "unknown FMU instance 'robot'"),
    ("[simulation]\nrecord = ['x[1]']\n", "must be \"instance.variable\""),
    ("this is = not toml [", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_scenarios_name_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(path) in str(err.value)
    assert message in str(err.value)


@pytest.mark.parametrize("extra, message", [
    ({"parameters": {"plant": {"mass": 2.0}}}, "FMU instance 'plant' has no variable 'mass'"),
    ({"parameters": {"plant": {"m": "heavy"}}}, "is Real; got str"),
    ({"parameters": {"plant": {"m": -2.0}}}, "-2.0 is below its minimum"),
    ({"parameters": {"plant": {"x[1]": 2.0}}}, "only parameters and inputs can be set"),
    ({"parameters": {"pid": {"limit_torque": 1}}}, "is Boolean; got int"),
    ({"robot": {"stiffness": 1.0}}, "[robot] stiffness: no FMU has a parameter"),
    ({"simulation": {"record": ["plant.nothing"]}}, "has no variable 'nothing'"),
    ({"simulation": {"record": ["reference.model"]}}, "'reference.model' is Enumeration; only Real"),
    ({"controller": {"reference_model": "flexible", "kp": 1.0, "ki": 1.0, "kd": 1.0}},
     "'flexible' is not an item of the Enumeration 'ReferenceModel' of 'reference.model'; "
     "allowed values: rigid, elasto_static, elasto_dynamic, elasto_dynamic_open_loop"),
    ({"parameters": {"plant": {"q_init[1]": 0.1}}}, "is set at initialization from reference.q_ref[1]"),
    ({"parameters": {"plant": {"zeta[2]": 1.0}}}, "is a connected input, set from pid.zeta_m[2]"),
    ({"parameters": {"reference": {"model": 0}}}, "is set by [controller] reference_model"),
    ({"parameters": {"pid": {"Kp[1]": 1.0}}}, "is set by [controller] kp, ki, kd"),
    ({"parameters": {"reference": {"winch_feedforward": True}}},
     "is set by [controller] winch_feedforward"),
])
def test_bad_scenario_variables_are_reported_before_running(tmp_path, fmu_dir, extra, message):
    data = {"simulation": {"stop_time": 0.01, **extra.pop("simulation", {})}, **extra}
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        prepare(parse_scenario(data, source="s.toml"), fmu_dir, tmp_path / "r.csv", progress=False)


def test_a_scenario_with_three_mistakes_gets_three_messages(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[controller]\nkp = -1.0\n[simulation]\nalgorithm = 'euler'\n"
                    "step_size = 'fast'\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert [p.partition(": ")[2] for p in err.value.problems] == [
        "[controller] kp: gains must be >= 0, got -1.0",
        "[simulation] step_size: expected a number, got str 'fast'",
        "[simulation] algorithm: 'euler' is not allowed; allowed values: gauss-seidel, jacobi"]
    assert all(p.startswith(f"{path}: ") for p in err.value.problems)


def _renamed_reference(src: Path, dst: Path, renames: dict) -> Path:
    """A copy of the reference FMU whose Enumeration items carry other names and are listed
    in reverse order (their values unchanged)."""
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(src) as z:
        members = {info.filename: z.read(info) for info in z.infolist()}
    root = ET.fromstring(members["modelDescription.xml"])
    enumeration = root.find("TypeDefinitions/SimpleType/Enumeration")
    items = list(enumeration)
    for item in items:
        item.set("name", renames.get(item.get("name"), item.get("name")))
        enumeration.remove(item)
    enumeration.extend(reversed(items))
    members["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return dst


def test_the_reference_model_is_chosen_by_the_names_of_the_fmus_enumeration(tmp_path, fmu_dir):
    """The names and values come from the model description, not from the components package:
    a reference FMU that calls the models otherwise (and lists them in another order) is run
    by its own names, and the value set is the item's value."""
    renamed = _renamed_reference(fmu_dir / "CdprReference.fmu", tmp_path / "Renamed.fmu",
                                 {"rigid": "stiff", "elasto_static": "spring"})
    kp, ki, kd = MODEL_GAINS["elasto_static"]
    data = {"fmus": {"reference": str(renamed)}, "simulation": {"stop_time": 0.2},
            "controller": {"reference_model": "spring", "kp": kp, "ki": ki, "kd": kd}}
    theirs = run_scenario(parse_scenario(data, source="renamed.toml"), tmp_path / "theirs",
                          fmu_dir, progress=False)
    ours = run_scenario(scenario("elasto_static", stop=0.2), tmp_path / "ours", fmu_dir,
                        progress=False)
    assert theirs["status"] == "completed" and theirs["metrics"] == ours["metrics"]
    data["controller"]["reference_model"] = "elasto_static"
    with pytest.raises(ScenarioError, match="allowed values: elasto_dynamic_open_loop, "
                                            "elasto_dynamic, spring, stiff"):
        prepare(parse_scenario(data, source="renamed.toml"), fmu_dir, progress=False)


def test_gains_default_to_the_papers_for_the_chosen_model():
    s = parse_scenario({"controller": {"reference_model": "elasto_dynamic_open_loop"}})
    assert (s.controller.kp, s.controller.ki, s.controller.kd) == ((0.33,) * 3, (0.16,) * 3, (0.15,) * 3)
    s = parse_scenario({"controller": {"reference_model": "elasto_static", "kp": 1.0}})
    assert s.controller.kp == (1.0,) * 3 and s.controller.ki == (0.2,) * 3


def test_nanosecond_grid_needs_whole_nanoseconds():
    with pytest.raises(ScenarioError, match="whole number of nanoseconds"):
        parse_scenario({"simulation": {"step_size": 1.5e-10, "stop_time": 1.5e-9,
                                       "time_grid": "nanoseconds", "algorithm": "jacobi"}})
    with pytest.raises(ScenarioError, match="more than 1e9 steps"):
        parse_scenario({"simulation": {"step_size": 1e-6, "stop_time": 1e4}})


def test_a_failing_reference_is_named_with_its_reason(tmp_path, fmu_dir):
    """The reference is not the last instance: its messages must still reach its own name."""
    scen = scenario("elasto_static", stop=15.0, parameters={"reference": {"R_helix": 0.95,
                                                                         "cond_max": 1e9}})
    summary, res = run(tmp_path, scen, fmu_dir)
    assert summary["status"] == "failed"
    err = summary["error"]
    assert err["instance"] == "reference" and err["call"] == "fmi2DoStep"
    assert "below tau_min" in err["message"] and "tau_rg[" in err["message"]
    assert summary["rows_recorded"] == len(res) == summary["steps"] + 1


def test_an_initialization_error_names_the_fmu_that_failed(tmp_path, fmu_dir):
    scen = scenario("elasto_static", stop=1.0, parameters={"reference": {"R_helix": 3.0,
                                                                        "cond_max": 1e9}})
    summary = run_scenario(scen, tmp_path / "init", fmu_dir, progress=False)
    err = summary["error"]
    assert err["instance"] == "reference" and err["call"] == "fmi2ExitInitializationMode"
    assert "initialization failed" in err["message"] and "tau_rg[2]" in err["message"]
    assert summary["rows_recorded"] == 0 and "metrics" not in summary


def test_a_failed_run_never_reports_an_earlier_runs_rows(tmp_path, fmu_dir):
    out = tmp_path / "same"
    good = run_scenario(scenario("elasto_static", stop=0.2), out, fmu_dir, progress=False)
    assert good["rows_recorded"] == 201
    bad = run_scenario(scenario("elasto_static", stop=0.2, parameters={"reference": {
        "R_helix": 3.0, "cond_max": 1e9}}), out, fmu_dir, progress=False)
    assert bad["status"] == "failed" and bad["rows_recorded"] == 0 and "metrics" not in bad
    assert not (out / "results.csv").exists()


def test_cli_reports_an_unusable_output_folder_in_one_line(tmp_path, fmu_dir):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = cli("run", str(paper_scenario_dir() / "rigid.toml"), "--out", str(blocker),
               "--fmus", str(fmu_dir), "--quiet")
    assert proc.returncode == 1 and proc.stderr.startswith("error: ")
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_robot_table_sets_plant_and_reference(tmp_path, fmu_dir):
    summary, res = run(tmp_path, scenario("rigid", stop=0.01, robot={"m": 25.0}), fmu_dir)
    heavy = run(tmp_path, scenario("rigid", stop=0.01), fmu_dir, "light")[1]
    assert res["plant.x[3]"][0] < heavy["plant.x[3]"][0]  # the heavier EE sags more
    assert res["pid.zeta_m[1]"][0] > heavy["pid.zeta_m[1]"][0]  # and the feed-forward knows it


def test_a_replacement_fmu_is_checked_against_its_role(tmp_path, fmu_dir):
    scen = parse_scenario({"fmus": {"pid": str(fmu_dir / "CdprPlant.fmu")}}, source="swap.toml")
    with pytest.raises(ScenarioError) as err:  # the file's key that chose the FMU, one line each
        prepare(scen, fmu_dir, tmp_path / "r.csv", progress=False)
    msg = str(err.value)
    assert len(err.value.problems) >= 15
    for needed in ("q_ref[1]", "zeta_ff[3]", "zeta_m[2]"):
        assert f"'{needed}'" in msg
    assert msg.count("role 'pid'") >= 15  # every mismatch, not the first only
    assert all(p.startswith("swap.toml: [fmus] pid: ") for p in err.value.problems)


@pytest.fixture(scope="module")
def failing_plant(tmp_path_factory):
    # Built in a child process: once an FMU has run in this one, 'pythonfmu' may be the copy
    # that FMU carried (it is imported from the FMU's resources), which has no binaries.
    out = tmp_path_factory.mktemp("failing")
    src = out / "failing_plant.py"
    shutil.copy(REPO / "tests" / "data" / "failing_plant.py", src)
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(src), "-d", str(out)],
                          capture_output=True, text=True, cwd=out)
    assert proc.returncode == 0, proc.stderr
    return out / "FailingPlant.fmu"


def test_a_failing_fmu_stops_the_run_and_keeps_the_partial_csv(tmp_path, fmu_dir, failing_plant):
    scen = scenario("rigid", stop=2.0, fmus={"plant": str(failing_plant)})
    summary = run_scenario(scen, tmp_path / "fail", fmu_dir, progress=False)
    assert summary["status"] == "failed"
    err = summary["error"]
    assert err["instance"] == "plant" and err["call"] == "fmi2DoStep"
    assert err["time"] == pytest.approx(0.5)
    assert "deliberate failure" in err["message"] and "t = 0.5 s" in err["message"]
    on_disk = json.loads((tmp_path / "fail" / "summary.json").read_text())
    assert on_disk["status"] == "failed" and on_disk["time_reached_s"] == pytest.approx(0.5)
    res = Results.from_csv(tmp_path / "fail" / "results.csv")
    assert len(res) == 501 and res.time[-1] == pytest.approx(0.5)


# --- command line ------------------------------------------------------------------------------
def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", *args], capture_output=True,
                          text=True, cwd=cwd or REPO, timeout=300)


@pytest.mark.parametrize("command", [[], ["build"], ["run"], ["reproduce"], ["check"], ["export"]])
def test_every_command_has_help(command):
    proc = cli(*command, "--help")
    assert proc.returncode == 0 and "usage: cdpr-cosim" in proc.stdout


def test_cli_errors_are_one_line_without_traceback(tmp_path, fmu_dir):
    missing_fmu = tmp_path / "missing-fmu.toml"
    missing_fmu.write_text("[fmus]\nplant = 'nowhere.fmu'\n")
    for args in (["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path)],
                 ["run", str(missing_fmu), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir)]):
        proc = cli(*args)
        assert proc.returncode == 2  # bad input: nothing ran
        assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1
        assert "Traceback" not in proc.stderr


def test_cli_run_and_check(tmp_path, fmu_dir):
    scen = tmp_path / "short.toml"
    scen.write_text("[controller]\nreference_model = 'elasto_static'\n"
                    "[simulation]\nstop_time = 0.1\n")
    proc = cli("run", str(scen), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 100
    assert len(Results.from_csv(tmp_path / "out" / "results.csv")) == 101
    ok = cli("check", *[str(p) for p in sorted(fmu_dir.glob("*.fmu"))])
    assert ok.returncode == 0 and f"no problem found in {len(list(fmu_dir.glob('*.fmu')))} FMU(s)" in ok.stdout
    bad = tmp_path / "bad.fmu"
    bad.write_text("x")
    proc = cli("check", str(bad))
    assert proc.returncode == 1 and "bad.fmu: not an FMU" in proc.stdout


def test_cli_failed_run_exits_non_zero_and_says_where(tmp_path, fmu_dir, failing_plant):
    scen = tmp_path / "failing.toml"
    scen.write_text(f"[fmus]\nplant = {str(failing_plant)!r}\n[simulation]\nstop_time = 1.0\n")
    proc = cli("run", str(scen), "--out", str(tmp_path / "o"), "--fmus", str(fmu_dir), "--quiet")
    assert proc.returncode == 1
    assert "t = 0.5 s" in proc.stderr and "501 rows kept in" in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_results_round_trip_through_csv(tmp_path, fmu_dir):
    _, res = run(tmp_path, scenario("elasto_static", stop=0.05), fmu_dir)
    res.to_csv(tmp_path / "copy.csv")
    again = Results.from_csv(tmp_path / "copy.csv")
    assert list(again.columns) == list(res.columns)
    for name in res.columns:
        np.testing.assert_array_equal(again[name], res[name])


def test_reproduce_rebuilds_fmus_built_from_other_source(tmp_path, fmu_dir):
    from components.build import FINGERPRINT_MEMBER, fmus_up_to_date
    from orchestrator.cdpr.reproduce import ensure_fmus
    assert fmus_up_to_date(fmu_dir)
    stale = tmp_path / "fmus"
    shutil.copytree(fmu_dir, stale)
    with zipfile.ZipFile(stale / "CdprPid.fmu", "a") as z, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name": the later member wins on read
        z.writestr(FINGERPRINT_MEMBER, "an older build")
    assert not fmus_up_to_date(stale)
    ensure_fmus(stale)
    assert fmus_up_to_date(stale)


def test_scenario_dataclasses_are_frozen():
    s = Scenario(name="x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "y"


def test_closed_loop_baseline_matches_the_master(tmp_path, fmu_dir, robot, helix):
    """components.physics.closed_loop (the benchmark's no-FMI baseline) is the same loop."""
    from components.physics import closed_loop
    kp, ki, kd = MODEL_GAINS["elasto_dynamic"]
    ref = closed_loop.simulate("elasto_dynamic", robot, helix, params.PidGains(kp=kp, ki=ki, kd=kd),
                               stop_time=1.0)
    _, res = run(tmp_path, scenario("elasto_dynamic", stop=1.0), fmu_dir)
    assert np.max(np.abs(res.vector("plant", "x") - ref["x"])) < 1e-9
    assert np.max(np.abs(res.vector("reference", "x_rg") - ref["x_rg"])) < 1e-12
