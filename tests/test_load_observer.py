"""The load-torque observer, the weighing at rest and the bumpless transfer
(components/physics/load_observer.py, docs/estimator.md)."""
from __future__ import annotations

import dataclasses
import math

import pytest

from components.physics.load_observer import (ObserverParams, PayloadWeigher, bumpless_integral,
                                               observer_start, observer_step, weigh)
from components.physics.params import HelixParams, PidGains, RobotParams
from components.physics.pid import pid_output
from components.physics.plant import QD, Q, holding_torques, integrate, plant_rhs, rest_state
from components.physics.reference import (ELASTO_STATIC, ReferenceParams, feed_forward,
                                          feedforward_torque, reference_outputs)
from components.physics.sensing import SensingParams, measured_winches

J, R = 1e-3, 0.05


def winch_speed(t: float, qd0: float, zeta: float, load: float, f_v: float) -> float:
    """Analytic speed of J qdd = zeta - load - f_v qd with zeta and load constant."""
    if f_v == 0.0:
        return qd0 + (zeta - load) * t / J
    qd_inf = (zeta - load) / f_v
    return qd_inf + (qd0 - qd_inf) * math.exp(-f_v * t / J)


@pytest.mark.parametrize("f_v", [0.0, 1e-3])
def test_observer_follows_its_first_order_law_on_a_load_step(f_v):
    """A single winch, load stepping from 0 to 0.3 N m at t = 0 under a held torque: the
    estimate follows d + (d_hat0 - d)(1 - h/T)^k, with the winch's speed from its analytic
    solution. Exact for f_v = 0; otherwise the trapezoidal mean speed is off by at most
    h^2 |d3qd/dt3| / 12 with |d3qd/dt3| = (f_v / J) |qdd|, times f_v: the bound below (twice it)."""
    h, T, zeta, d = 1e-3, 5e-3, 0.2, 0.3
    tol = 1e-12 + 2.0 * f_v * h ** 2 * (f_v / J) * abs(zeta - d) / J / 12.0
    p = ObserverParams((J,), (f_v,), (R,), T)
    state = observer_start((zeta,), (0.0,))  # the load taken as the torque: d_hat0 = zeta
    for k in range(1, 31):
        state = observer_step(state, (zeta,), (winch_speed(k * h, 0.0, zeta, d, f_v),), h, p)
        expected = d + (zeta - d) * (1.0 - h / T) ** k
        assert state.load[0] == pytest.approx(expected, abs=tol), k


def test_deadbeat_observer_is_the_torque_balance_of_one_step():
    h, zeta, d = 1e-3, 0.2, 0.33
    p = ObserverParams((J,), (0.0,), (R,), h)
    state = observer_step(observer_start((zeta,), (0.0,)), (zeta,),
                          (winch_speed(h, 0.0, zeta, d, 0.0),), h, p)
    assert state.load[0] == pytest.approx(d, rel=1e-12)


def test_observer_refuses_a_step_longer_than_its_time_constant():
    p = ObserverParams((J,), (0.0,), (R,), 1e-3)
    with pytest.raises(ValueError, match="time_constant"):
        observer_step(observer_start((0.0,), (0.0,)), (0.0,), (0.0,), 2e-3, p)


def test_observer_params_name_every_problem():
    problems = ObserverParams((J, -1.0), (0.0,), (R, R), 0.0).problems()
    text = " ".join(problems)
    assert "inertia[2]" in text and "friction has 1 values" in text and "time_constant" in text


def test_weigh_recovers_the_mass_from_exact_tensions_with_an_external_force():
    rp = ReferenceParams(robot=RobotParams(mass=21.3), f_ext=(3.0, -2.0, 5.0))
    ff = feed_forward(0.4, rp)
    load = [R * t for t in ff.tau]  # tau_rg = m phi + psi, computed by the reference model
    result = weigh(load, ff.tau_per_kg, ff.tau_wrench, (R,) * 3)
    assert result.mass == pytest.approx(21.3, rel=1e-12)
    assert result.residual < 1e-12


def test_weigh_refuses_a_payload_that_loads_no_cable():
    with pytest.raises(ValueError, match="tau_per_kg"):
        weigh((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (R,) * 3)


def start_of_the_helix(plant_mass: float, model_mass: float = 20.0):
    """The plant at rest with its payload at the model's reference; the model's feed-forward."""
    model = RobotParams(mass=model_mass)
    rp = ReferenceParams(robot=model, helix=HelixParams(), winch_feedforward=True)
    ff = feed_forward(0.0, rp)
    q_ref, qd_ref, _ = reference_outputs(ELASTO_STATIC, ff, [], model)
    zeta_ff = feedforward_torque(ELASTO_STATIC, ff, [], rp, qd_ref)
    plant = dataclasses.replace(model, mass=plant_mass)
    return model, plant, ff, rest_state(q_ref, plant), zeta_ff


@pytest.mark.parametrize("sensing, tol", [(SensingParams(), 0.03),
                                          (SensingParams(2 ** 18, 0.0, 2e-3, 1), 0.06)])
def test_weigher_finds_the_plants_payload_after_one_step(sensing, tol):
    """3-cable plant of 22 kg held by the model's 20 kg torques: after one step (the observer's
    time constant) the weighed mass is the plant's, to the winch-cable mode's share of the
    first step (about 1 % of the 2 kg deficit) and the encoder noise."""
    h = 1e-3
    model, plant, ff, y, zeta = start_of_the_helix(22.0)
    weigher = PayloadWeigher(ObserverParams(model.inertia, model.friction, model.r, h), 20.0)
    state = weigher.start(zeta, measured_winches(y[Q], y[QD], sensing, 0)[1])
    assert state.m_hat == 20.0
    y = integrate(plant_rhs, 0.0, y, h, (*zeta, 0.0, 0.0, 0.0), plant, h)
    state = weigher.step(state, zeta, measured_winches(y[Q], y[QD], sensing, 1)[1], h,
                         ff.tau_per_kg, ff.tau_wrench)
    assert state.weighed
    assert abs(state.m_hat - 22.0) < tol
    # then held: the load has become the torque's, not the payload's
    y = integrate(plant_rhs, h, y, h, (*zeta, 0.0, 0.0, 0.0), plant, h)
    later = weigher.step(state, zeta, measured_winches(y[Q], y[QD], sensing, 2)[1], h,
                         ff.tau_per_kg, ff.tau_wrench)
    assert later.m_hat == state.m_hat


def test_a_step_in_m_hat_at_rest_moves_no_winch_with_the_bumpless_transfer():
    """The robot settled at rest on 22 kg with the PID integral carrying what the 20 kg
    feed-forward lacks; m_hat steps to 22 kg. With the transfer the motor torque stays the
    plant's holding torque, so over the next step no winch moves; without it they do."""
    h = 1e-3
    gains = PidGains(kp=0.53, ki=0.2, kd=0.18)
    model, plant, ff, y, zeta_ff = start_of_the_helix(22.0)
    hold = holding_torques(y, plant)
    q_ref, qd_ref, _ = reference_outputs(ELASTO_STATIC, ff, [], model)
    e = [q_ref[i] - y[Q][i] for i in range(3)]
    e_rate = [qd_ref[i] - y[QD][i] for i in range(3)]
    integral = tuple((hold[i] - zeta_ff[i] - gains.kp[i] * e[i] - gains.kd[i] * e_rate[i])
                     / gains.ki[i] for i in range(3))
    before = pid_output(e, e_rate, integral, zeta_ff, gains)
    assert before == pytest.approx(hold, abs=1e-12)
    # the estimate steps: new feed-forward and new (elasto-static) reference
    heavy = dataclasses.replace(model, mass=22.0)
    rp = ReferenceParams(robot=heavy, helix=HelixParams(), winch_feedforward=True)
    ff22 = feed_forward(0.0, rp)
    q22, qd22, _ = reference_outputs(ELASTO_STATIC, ff22, [], heavy)
    zeta_ff22 = feedforward_torque(ELASTO_STATIC, ff22, [], rp, qd22)
    e22 = [q22[i] - y[Q][i] for i in range(3)]
    e22_rate = [qd22[i] - y[QD][i] for i in range(3)]
    change = [zeta_ff22[i] + gains.kp[i] * e22[i] + gains.kd[i] * e22_rate[i]
              - zeta_ff[i] - gains.kp[i] * e[i] - gains.kd[i] * e_rate[i] for i in range(3)]
    assert min(abs(c) for c in change) > 0.1  # the step is not small: 2 kg of torque
    moved = {}
    for label, new_integral in (("transfer", bumpless_integral(integral, change, gains.ki,
                                                                limited=False)),
                                ("none", integral)):
        zeta = pid_output(e22, e22_rate, new_integral, zeta_ff22, gains)
        after = integrate(plant_rhs, 0.0, y, h, (*zeta, 0.0, 0.0, 0.0), plant, h)
        moved[label] = max(abs(after[Q][i] - y[Q][i]) for i in range(3))
        if label == "transfer":
            assert zeta == pytest.approx(before, abs=1e-12)
    assert moved["transfer"] < 1e-12
    assert moved["none"] > 1e-5


def test_limited_transfer_hands_over_at_most_what_the_integral_holds():
    ki = (0.2, 0.2, 0.2, 0.0)
    integral = (1.0, 1.0, -1.0, 5.0)  # Ki I = 0.2, 0.2, -0.2 N m; the last gain is zero
    d_ff = (0.05, 0.5, 0.1, 1.0)
    out = bumpless_integral(integral, d_ff, ki, limited=True)
    assert out[0] == pytest.approx((0.2 - 0.05) / 0.2)  # takes off what the ff adds
    assert out[1] == pytest.approx(0.0, abs=1e-15)  # no more than it holds
    assert out[2] == -1.0  # it did not hold what the ff adds: untouched
    assert out[3] == 5.0
    full = bumpless_integral(integral, d_ff, ki, limited=False)
    assert full[1] == pytest.approx((0.2 - 0.5) / 0.2)
    assert bumpless_integral((0.0,) * 3, (0.3,) * 3, (0.2,) * 3) == (0.0, 0.0, 0.0)
