"""The payload in the torque from the first step (issue 32; docs/estimator.md): the estimator's
weighing at rest, and the PID's bumpless transfer through the slave classes in process."""
from __future__ import annotations

import dataclasses

import pytest

from components.cdpr_estimator import CdprEstimator
from components.cdpr_pid import CdprPid
from components.cdpr_reference import CdprReference
from components.physics.estimator import EstimatorInputs, EstimatorModel, EstimatorParams
from components.physics.params import HelixParams, PidGains, RobotParams
from components.physics.pid import pid_output
from components.physics.plant import QD, Q, holding_torques, integrate, plant_rhs, rest_state
from components.physics.reference import (ELASTO_STATIC, RIGID, ReferenceParams, feed_forward,
                                          feedforward_torque, reference_outputs)
from components.physics.sensing import SensingParams, measured_winches

from test_fmu_classes import get, make, setn

H = 1e-3


def _start(plant_mass: float, model_mass: float = 20.0):
    model = RobotParams(mass=model_mass)
    rp = ReferenceParams(robot=model, helix=HelixParams(), winch_feedforward=True)
    ff = feed_forward(0.0, rp)
    q_ref, qd_ref, _ = reference_outputs(ELASTO_STATIC, ff, [], model)
    zeta_ff = feedforward_torque(ELASTO_STATIC, ff, [], rp, qd_ref)
    plant = dataclasses.replace(model, mass=plant_mass)
    return model, plant, ff, rest_state(q_ref, plant), zeta_ff, qd_ref


def _inputs(zeta, y, ff, qd_ref, sensing, k) -> EstimatorInputs:
    q_m, qd_m = measured_winches(y[Q], y[QD], sensing, k)
    return EstimatorInputs(tuple(zeta), tuple(q_m), tuple(qd_m), tuple(ff.tau_per_kg),
                           tuple(ff.tau_wrench), tuple(qd_ref), ff.accel_gain)


def _two_steps(weigh: bool, sensing: SensingParams):
    """The estimator over the first two communication steps of a 22 kg plant held by the
    model's 20 kg torques (the inputs of each point as the Gauss-Seidel master gives them)."""
    model_robot, plant, ff, y, zeta, qd_ref = _start(22.0)
    model = EstimatorModel(EstimatorParams(weigh=weigh))
    first = _inputs(zeta, y, ff, qd_ref, sensing, 0)
    state = model.advance(model.initial_state(first), 0.0, H, first)
    after_first = model.outputs(state)["m_hat"]
    y = integrate(plant_rhs, 0.0, y, H, (*zeta, 0.0, 0.0, 0.0), plant, H)
    second = _inputs(zeta, y, ff, qd_ref, sensing, 1)
    state = model.advance(state, H, H, second)
    return after_first, model.outputs(state), state


@pytest.mark.parametrize("sensing, tol", [(SensingParams(), 0.03),
                                          (SensingParams(2 ** 18, 0.0, 2e-3, 1), 0.06)])
def test_the_estimator_publishes_the_weighed_payload_at_the_second_point(sensing, tol):
    """With weigh the published mass is the plant's 22 kg after the second step (the first
    step's torque balance: independent of the model's 20 kg), and 20 kg before it."""
    after_first, out, state = _two_steps(True, sensing)
    assert after_first == 20.0
    assert abs(out["m_hat"] - 22.0) < tol
    assert out["m_rsd"] < 0.05  # the weighing's uncertainty, not the 100 % prior
    assert state.prior_mass[0] * 20.0 == pytest.approx(out["m_hat"], rel=1e-12)


def test_without_weigh_the_estimate_is_the_model_after_two_steps():
    _, out, state = _two_steps(False, SensingParams())
    assert out["m_hat"] == 20.0 and out["m_rsd"] == 1.0
    assert state.prior_mass == (1.0, None)


def test_the_weighing_estimator_slave_publishes_at_the_second_point():
    """CdprEstimator with weigh = true, driven through its FMI setters in process."""
    model_robot, plant, ff, y, zeta, qd_ref = _start(22.0)
    est = make(CdprEstimator, weigh=True)
    est.enter_initialization_mode()
    est.exit_initialization_mode()
    published = []
    for k in range(3):
        values = _inputs(zeta, y, ff, qd_ref, SensingParams(), k)
        for name, vector in (("zeta_m", values.zeta), ("q_m", values.q), ("qd_m", values.qd),
                             ("tau_per_kg", values.phi), ("tau_wrench", values.psi),
                             ("qd_ref", values.qd_ref)):
            setn(est, {f"{name}[{i + 1}]": v for i, v in enumerate(vector)})
        setn(est, {f"tau_accel_gain[{i + 1},{j + 1}]": ff.accel_gain[i][j]
                   for i in range(3) for j in range(3)})
        est.do_step(k * H, H)
        published.append(get(est, "m_hat"))
        y = integrate(plant_rhs, k * H, y, H, (*zeta, 0.0, 0.0, 0.0), plant, H)
    assert published[0] == 20.0
    assert abs(published[1] - 22.0) < 0.03


def _settled_pid(gains: PidGains):
    """A CdprPid at rest on a 22 kg plant whose integral carries what the 20 kg
    feed-forward lacks (its torque is the plant's holding torque)."""
    model, plant, ff, y, zeta_ff, _ = _start(22.0)
    hold = holding_torques(y, plant)
    q_ref, qd_ref, _ = reference_outputs(ELASTO_STATIC, ff, [], model)
    e = [q_ref[i] - y[Q][i] for i in range(3)]
    e_rate = [qd_ref[i] - y[QD][i] for i in range(3)]
    integral = [(hold[i] - zeta_ff[i] - gains.kp[i] * e[i] - gains.kd[i] * e_rate[i])
                / gains.ki[i] for i in range(3)]
    pid = make(CdprPid, bumpless_transfer=True,
               **{f"{g}[{i}]": getattr(gains, g.lower())[i - 1]
                  for g in ("Kp", "Ki", "Kd") for i in (1, 2, 3)})
    pid.enter_initialization_mode()
    pid.exit_initialization_mode()
    pid._integral = tuple(integral)
    inputs = {}
    for i in range(3):
        inputs.update({f"q_ref[{i + 1}]": q_ref[i], f"qd_ref[{i + 1}]": qd_ref[i],
                       f"q_m[{i + 1}]": y[Q][i], f"qd_m[{i + 1}]": y[QD][i],
                       f"zeta_ff[{i + 1}]": zeta_ff[i]})
    setn(pid, inputs)
    return pid, model, plant, y, hold


def test_a_step_in_m_hat_at_rest_moves_no_winch_through_the_slaves():
    """The (rigid) reference slave steps m_hat from 20 to 22 kg; the PID slave takes its new
    q_ref, qd_ref, zeta_rg and d_zeta_ff. With the transfer its torque is still the holding torque
    (but for the rigid model's misfit: the winches move a hundredth of what they do without);
    fed d_zeta_ff = 0 the torque jumps by the 2 kg."""
    gains = PidGains(kp=0.53, ki=0.2, kd=0.18)
    pid, model, plant, y, hold = _settled_pid(gains)
    for i in (1, 2, 3):
        assert get(pid, f"zeta_m[{i}]") == pytest.approx(hold[i - 1], abs=1e-12)
    ref = make(CdprReference, model=0, winch_feedforward=True, use_estimates=True,
               **{f"{g}[{i}]": getattr(gains, g.lower())[i - 1]
                  for g in ("Kp", "Ki", "Kd") for i in (1, 2, 3)})
    ref.enter_initialization_mode()
    ref.exit_initialization_mode()
    ref.do_step(0.0, 0.0 + 1e-12)  # settles the reference on the model's 20 kg at t ~ 0
    assert all(get(ref, f"d_zeta_ff[{i}]") == 0.0 for i in (1, 2, 3))
    # the FMU's winch angles count from its homing at the helix start: the PID sees the
    # plant's angles in the same frame (the error, and so the holding torque, as before)
    old = {name: [get(ref, f"{name}[{i}]") for i in (1, 2, 3)] for name in ("q_ref", "zeta_rg")}
    offset = [old["q_ref"][i - 1] - get(pid, f"q_ref[{i}]") for i in (1, 2, 3)]
    zeta_phys = [get(pid, f"zeta_ff[{i}]") for i in (1, 2, 3)]
    setn(pid, {f"zeta_ff[{i}]": old["zeta_rg"][i - 1] for i in (1, 2, 3)})
    integral = [pid._integral[i] - (old["zeta_rg"][i] - zeta_phys[i]) / gains.ki[i]
                for i in range(3)]
    pid._integral = tuple(integral)  # the same holding torque with the rigid model's zeta_rg
    setn(pid, {f"zeta_ff[{i}]": old["zeta_rg"][i - 1] for i in (1, 2, 3)})
    setn(pid, {f"q_m[{i}]": get(pid, f"q_m[{i}]") + offset[i - 1] for i in (1, 2, 3)})
    setn(pid, {f"q_ref[{i}]": old["q_ref"][i - 1] for i in (1, 2, 3)})
    setn(ref, {"m_hat": 22.0})
    ref.do_step(1e-12, 1e-12)
    new = {name: [get(ref, f"{name}[{i}]") for i in (1, 2, 3)]
           for name in ("q_ref", "qd_ref", "zeta_rg", "d_zeta_ff")}
    # independent: the 22 kg model's feed-forward minus the 20 kg model's, from the physics
    heavy = ReferenceParams(robot=dataclasses.replace(model, mass=22.0), helix=HelixParams(),
                            winch_feedforward=True, gains=gains)
    light = dataclasses.replace(heavy, robot=model)
    shares = []
    for rp in (heavy, light):
        ff = feed_forward(2e-12, rp)
        q, qd, _ = reference_outputs(RIGID, ff, [], rp.robot)
        shares.append(feedforward_torque(RIGID, ff, [], rp, qd))
    assert new["d_zeta_ff"] == pytest.approx([a - b for a, b in zip(*shares)], abs=1e-9)
    assert min(abs(d) for d in new["d_zeta_ff"]) > 0.1  # 2 kg of torque
    moved = {}
    for label, d_zeta in (("transfer", new["d_zeta_ff"]), ("none", [0.0] * 3)):
        setn(pid, {f"{name}[{i}]": (new[name] if name != "zeta_ff" else new["zeta_rg"])[i - 1]
                   for name in ("q_ref", "qd_ref", "zeta_ff") for i in (1, 2, 3)})
        setn(pid, {f"d_zeta_ff[{i}]": d_zeta[i - 1] for i in (1, 2, 3)})
        zeta = [get(pid, f"zeta_m[{i}]") for i in (1, 2, 3)]
        after = integrate(plant_rhs, 0.0, y, H, (*zeta, 0.0, 0.0, 0.0), plant, H)
        moved[label] = max(abs(after[Q][i] - y[Q][i]) for i in range(3))
        if label == "transfer":
            # the integral hands over at most what it holds: what the 22 kg rigid model's
            # torque misses of the plant's holding torque (its stretch, 0.02 %) stays
            misfit = [abs(hold[i] - new["zeta_rg"][i]) for i in range(3)]
            for i in range(3):
                assert abs(zeta[i] - hold[i]) <= misfit[i] + 1e-9
    assert moved["transfer"] < 1e-2 * moved["none"]
    assert moved["none"] > 1e-5


def test_the_transfer_is_committed_once_by_the_step():
    """The integral the PID steps from is the transferred one; the next point's d_zeta_ff = 0
    leaves it (no second hand-over)."""
    gains = PidGains(kp=0.53, ki=0.2, kd=0.18)
    pid, *_ = _settled_pid(gains)
    before = pid._integral
    setn(pid, {f"d_zeta_ff[{i}]": 0.01 * gains.ki[i - 1] * before[i - 1] for i in (1, 2, 3)})
    pid.do_step(0.0, H)
    setn(pid, {f"d_zeta_ff[{i}]": 0.0 for i in (1, 2, 3)})
    e = [get(pid, f"q_ref[{i}]") - get(pid, f"q_m[{i}]") for i in (1, 2, 3)]
    for i in range(3):
        assert pid._integral[i] == pytest.approx(0.99 * before[i] + H * e[i], rel=1e-12)
    z2 = [get(pid, f"zeta_m[{i}]") for i in (1, 2, 3)]
    e_rate = [get(pid, f"qd_ref[{i}]") - get(pid, f"qd_m[{i}]") for i in (1, 2, 3)]
    expected = pid_output(e, e_rate, pid._integral,
                          [get(pid, f"zeta_ff[{i}]") for i in (1, 2, 3)], gains)
    assert z2 == pytest.approx(list(expected), abs=1e-12)


def test_without_bumpless_transfer_the_pid_ignores_d_zeta_ff():
    """The transfer is opt-in (the shipped scenarios' results stay as they were): with
    bumpless_transfer false, d_zeta_ff changes neither the torque nor the integral."""
    pid = make(CdprPid)
    pid.enter_initialization_mode()
    pid.exit_initialization_mode()
    pid._integral = (0.02, 0.03, 0.04)
    setn(pid, {f"d_zeta_ff[{i}]": 0.5 for i in (1, 2, 3)})
    before = [get(pid, f"zeta_m[{i}]") for i in (1, 2, 3)]
    setn(pid, {f"d_zeta_ff[{i}]": 0.0 for i in (1, 2, 3)})
    assert [get(pid, f"zeta_m[{i}]") for i in (1, 2, 3)] == before
    setn(pid, {f"d_zeta_ff[{i}]": 0.5 for i in (1, 2, 3)})
    assert pid.do_step(0.0, 1e-3)  # e = 0: an integral unchanged unless a transfer took from it
    assert pid._integral == (0.02, 0.03, 0.04)
    pid.set_boolean([next(v.value_reference for v in pid.vars.values()
                          if v.name == "bumpless_transfer")], [True])
    assert pid.do_step(1e-3, 1e-3)
    assert pid._integral != (0.02, 0.03, 0.04)  # the check can fail: with it on, it takes
