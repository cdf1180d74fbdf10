"""The reference models for N >= 3 cables (issue 28): bit-identical for the paper robot, the
tension distribution for a redundant robot, and the models' registry."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from components.physics import params, reference, tension
from components.physics.closed_loop import simulate
from components.physics.params import HelixParams, PidGains, RobotParams

ROOT = Path(__file__).resolve().parents[1]
from base_tree import WHY_NOT, base_tree

#: The code before issue 28's N cables (commit b8ea44b).
BASE = base_tree()

# Every reference function on random inputs, printed as JSON (repr-exact floats).
_PROBE = textwrap.dedent('''
    import json, random, sys
    sys.path.insert(0, sys.argv[1])
    from components.physics import reference as r
    from components.physics.params import HelixParams, PidGains, RobotParams
    from components.physics.closed_loop import simulate
    rng = random.Random(28)
    out = []
    for case in range(12 if len(sys.argv) == 2 else 0):
        robot = RobotParams(mass=rng.uniform(5.0, 40.0), damping=rng.choice([0.0, 3.0]),
                            l0=(3.2, 3.5, 3.9), q0=[rng.uniform(-1, 1) for _ in range(3)])
        rp = r.ReferenceParams(robot=robot, f_ext=[rng.uniform(-5, 5) for _ in range(3)],
                               winch_feedforward=bool(case % 2),
                               gains=PidGains(kp=rng.uniform(0.3, 3), ki=0.2, kd=0.2))
        for t in (0.0, rng.uniform(0.0, 15.0), rng.uniform(0.0, 15.0)):
            ff = r.feed_forward(t, rp)
            row = {"ff": [list(v) if isinstance(v, tuple) else v for v in ff[:17]]}
            for m in range(4):
                z = r.initial_model_state(m, rp, t)
                z = r.step_model_state(m, t, z, 2e-3, rp, ff)
                ff2 = r.feed_forward(t + 2e-3, rp)
                q = r.reference_outputs(m, ff2, z, robot)
                row[m] = [z, q, r.feedforward_torque(m, ff2, z, rp, q[1])]
                if rp.winch_feedforward:
                    row[m].append(r.reference_acceleration(m, ff2, z, rp))
            out.append(row)
    if len(sys.argv) > 2:
        out = [simulate(m, RobotParams(), HelixParams(), PidGains(*gains),
                        stop_time=0.5, winch_feedforward=ff)
               for m, gains, ff in [("rigid", (3.0, 1.5, 1.5), False),
                                    ("elasto_static", (0.53, 0.2, 0.18), True),
                                    ("elasto_dynamic", (0.33, 0.16, 0.15), False),
                                    ("elasto_dynamic", (0.33, 0.16, 0.15), True),
                                    ("elasto_dynamic_open_loop", (0.33, 0.16, 0.15), True)]]
    print(json.dumps(out, default=list))
''')


def _probe(root, *extra):
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(root), *extra], capture_output=True,
                          text=True, cwd="/")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


needs_base = pytest.mark.skipif(BASE is None, reason=WHY_NOT)


@needs_base
def test_paper_robot_reference_functions_bit_identical_to_before():
    ours, before = _probe(ROOT), _probe(BASE)
    assert ours == before


@needs_base
def test_paper_robot_closed_loop_bit_identical_to_before():
    ours, before = _probe(ROOT, "sim"), _probe(BASE, "sim")
    assert ours == before


# --- the redundant robot: robots/paper4.toml's data ---------------------------------------
B4 = ((2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5), (2.0, 2.0, 3.5))


def robot4(order=range(4), **kw):
    helix = HelixParams()
    x0 = (1.0, -1.0, 0.25)
    b = [B4[i] for i in order]
    l0 = [math.dist(bi, x0) for bi in b]
    del helix
    return RobotParams(b=b, t_min=5.0, t_max=500.0, r=0.05, inertia=1e-3, friction=1e-3,
                       l0=l0, **kw)


def gains4(gains):
    # limit given: PidGains' default limit has 3 elements (params.py)
    return PidGains(*[[g] * 4 for g in gains], limit=math.inf)


def rp4(method, order=range(4), **kw):
    return reference.ReferenceParams(robot=robot4(order), gains=gains4((3.0, 1.5, 1.5)),
                                     tension_method=method, **kw)


METHODS = tuple(tension.DISTRIBUTION_METHODS)


@pytest.mark.parametrize("method", METHODS)
def test_redundant_tensions_balance_the_wrench(method):
    rp = rp4(method, f_ext=(1.0, -2.0, 0.5))
    for t in np.linspace(0.0, 15.0, 13):
        ff = reference.feed_forward(t, rp)
        x, a = ff.x, reference.helix(t, rp.helix, 3)[2]
        W = np.array(tension.structure_matrix(rp.robot.b, x))
        w = np.array(tension.required_wrench(20.0, a, (0, 0, -9.81), rp.f_ext))
        assert np.allclose(W @ np.array(ff.tau), w, rtol=1e-9, atol=1e-9 * np.abs(w).max())
        assert ff.feasible and all(5.0 - 1e-9 <= v <= 500.0 + 1e-9 for v in ff.tau)
        assert np.array(ff.tau) == pytest.approx(20.0 * np.array(ff.tau_per_kg) + ff.tau_wrench,
                                                 rel=1e-12, abs=1e-12)


def _distribution(rp, x, w):
    W = tension.structure_matrix(rp.robot.b, x)
    return np.array(tension.distribute_tensions(rp.tension_method, W, w, rp.robot.t_min,
                                                rp.robot.t_max).tensions)


@pytest.mark.parametrize("method", METHODS)
def test_tau_per_kg_is_the_distribution_derivative(method):
    """P = dtau/dw by central differences of the distribution; phi = P (a + g e_z);
    accel_gain = P (W^+)^T."""
    rp = rp4(method)
    for t in (1.0, 4.3, 9.7):
        ff = reference.feed_forward(t, rp)
        a = reference.helix(t, rp.helix, 3)[2]
        w0 = np.array(tension.required_wrench(20.0, a, (0, 0, -9.81)))
        h = 1e-5 * np.abs(w0).max()
        P = np.column_stack([(_distribution(rp, ff.x, w0 + h * e) - _distribution(rp, ff.x, w0 - h * e))
                             / (2 * h) for e in np.eye(3)])
        assert np.array(ff.tau_per_kg) == pytest.approx(P @ (np.array(a) + [0, 0, 9.81]), abs=1e-6)
        W = np.array(tension.structure_matrix(rp.robot.b, ff.x))
        assert np.array(ff.accel_gain) == pytest.approx(P @ np.linalg.pinv(W).T, abs=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_tension_rates_by_finite_differences(method):
    rp = rp4(method, winch_feedforward=True)
    h = 1e-4
    for t in (2.0, 7.5):
        ff = reference.feed_forward(t, rp)
        fp, fm = reference.feed_forward(t + h, rp), reference.feed_forward(t - h, rp)
        rate = (np.array(fp.tau) - np.array(fm.tau)) / (2 * h)
        accel = (np.array(fp.tau) - 2 * np.array(ff.tau) + np.array(fm.tau)) / h ** 2
        assert np.array(ff.tau_rate) == pytest.approx(rate, rel=1e-5, abs=1e-5)
        assert np.array(ff.tau_accel) == pytest.approx(accel, rel=1e-3, abs=1e-3)


@pytest.mark.parametrize("method", METHODS)
def test_permuting_cables_permutes_the_reference(method):
    order = (2, 0, 3, 1)
    a, b = rp4(method, winch_feedforward=True), rp4(method, order, winch_feedforward=True)
    for t in (0.5, 6.0):
        fa, fb = reference.feed_forward(t, a), reference.feed_forward(t, b)
        for field in ("tau", "tau_rate", "tau_accel", "tau_per_kg", "tau_wrench", "q_rg"):
            va, vb = np.array(getattr(fa, field)), np.array(getattr(fb, field))
            assert vb == pytest.approx(va[list(order)], rel=1e-9, abs=1e-9), field
        ga, gb = np.array(fa.accel_gain), np.array(fb.accel_gain)
        assert gb == pytest.approx(ga[np.ix_(order, order)], abs=1e-12)
        for name in reference.REFERENCE_MODELS:
            ma, mb = reference.MODELS[name](a), reference.MODELS[name](b)
            oa = ma.outputs(ma.advance(ma.initial_state(), 0.0, 0.01))
            ob = mb.outputs(mb.advance(mb.initial_state(), 0.0, 0.01))
            for key in ("q_ref", "qd_ref", "zeta_rg"):
                assert np.array(ob[key]) == pytest.approx(np.array(oa[key])[list(order)],
                                                           rel=1e-7, abs=1e-9), (name, key)


def test_infeasible_distribution_is_reported():
    rp = reference.ReferenceParams(robot=robot4(), gains=gains4((1.0, 1.0, 1.0)),
                                   tension_method="cf", f_ext=(0.0, 0.0, 0.0))
    heavy = dataclass_replace(rp, robot=dataclass_replace(rp.robot, t_max=(60.0,) * 4))
    ff = reference.feed_forward(0.0, heavy)
    assert not ff.feasible and ff.message
    assert reference.feed_forward(0.0, rp).feasible


def dataclass_replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


def _rms_error(result):
    err = np.array(result["x"]) - np.array(result["x_rg"])
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) * 1e3


@pytest.mark.parametrize("name", [
    "rigid", "elasto_static", "elasto_dynamic", "elasto_dynamic_open_loop"])
def test_four_cable_loop_tracks(name):
    gains = reference.MODELS[name].gains
    res = simulate(name, robot4(), HelixParams(), gains4(gains),
                   stop_time=2.0)
    rms = _rms_error(res)
    print(f"{name}: RMS ||x - x_rg|| over 2 s = {rms:.4f} mm")
    assert rms < 20.0


# --- the registry ---------------------------------------------------------------------------
def test_registry_order_and_what_derives_from_it():
    from components.cdpr_reference import REFERENCE_MODEL
    from orchestrator.cdpr import plotting
    assert reference.REFERENCE_MODELS == ("rigid", "elasto_static", "elasto_dynamic",
                                          "elasto_dynamic_open_loop")
    assert [reference.MODELS[n].index for n in reference.REFERENCE_MODELS] == [0, 1, 2, 3]
    assert tuple(name for name, _ in REFERENCE_MODEL.items) == reference.REFERENCE_MODELS
    for name, cls in reference.MODELS.items():
        assert plotting.LABELS[name] == cls.label
        assert cls.gains == params.PAPER_GAINS.get(name, params.PAPER_GAINS["elasto_dynamic"])


# --- the reference FMU's slave class for a 4-cable robot, in-process -----------------------
@pytest.fixture
def four_cable_slave(monkeypatch):
    """CdprReference as built for robots/paper4.toml (N = 4)."""
    from components import cdpr_reference, cdpr_variables
    robot = dict(cdpr_variables.ROBOT, exit_points=B4, drum_radius=(0.05,) * 4,
                 winch_inertia=(1e-3,) * 4, viscous_friction=(1e-3,) * 4,
                 torque_limit=(math.inf,) * 4, t_min=(5.0,) * 4, t_max=(500.0,) * 4)
    monkeypatch.setattr(cdpr_variables, "ROBOT", robot)
    monkeypatch.setattr(cdpr_variables, "N_CABLES", 4)
    monkeypatch.setattr(cdpr_reference, "ROBOT", robot)
    monkeypatch.setattr(cdpr_variables.CdprSlave, "n_cables", 4)
    return cdpr_reference.CdprReference


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("model", reference.REFERENCE_MODELS)
def test_four_cable_reference_slave(four_cable_slave, model, method):
    from test_fmu_classes import get, make
    slave = make(four_cable_slave, model=reference.REFERENCE_MODELS.index(model),
                 tension_method=list(tension.DISTRIBUTION_METHODS).index(method))
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.ready
    for k in range(20):
        assert slave.do_step(k * 0.01, 0.01)
        names = ([f"tau_rg[{i}]" for i in range(1, 5)] + [f"q_ref[{i}]" for i in range(1, 5)]
                 + [f"zeta_rg[{i}]" for i in range(1, 5)])
        assert all(math.isfinite(get(slave, n)) for n in names)
    tau = np.array([get(slave, f"tau_rg[{i}]") for i in range(1, 5)])
    per_kg = np.array([get(slave, f"tau_per_kg[{i}]") for i in range(1, 5)])
    wrench = np.array([get(slave, f"tau_wrench[{i}]") for i in range(1, 5)])
    x = [get(slave, f"x_rg[{i}]") for i in range(1, 4)]
    a = reference.helix(0.2, HelixParams(), 3)[2]
    W = np.array(tension.structure_matrix(B4, x))
    w = np.array(tension.required_wrench(20.0, a))
    assert np.abs(W @ tau - w).max() <= 1e-9 * np.abs(w).max()
    assert tau == pytest.approx(20.0 * per_kg + wrench, rel=1e-12)
    feasible = next(v for v in slave.vars.values() if v.name == "tensions_feasible")
    assert slave.get_boolean([feasible.value_reference]) == [True]
