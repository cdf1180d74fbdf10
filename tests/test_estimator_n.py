"""The estimator for N cables (issue 28): a 4-winch robot whose winch equation holds exactly
is identified, permuting its winches permutes the winch estimates and leaves the mass, and the
slave with N elements in every per-cable variable runs its model bit for bit."""
from __future__ import annotations

import math

import numpy as np
import pytest

from components.cdpr_estimator import CdprEstimator
from components.physics import estimator

from test_fmu_classes import make, setn

H = 1e-3
G = 9.81
#: robots/paper4.toml's exit points: the paper's three and (2, 2, 3.5) m.
PAPER4_EXITS = ((2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5), (2.0, 2.0, 3.5))
#: The true robot: 2 kg of payload on drums of different radii; J q'' and f_v q' are of the order
#: of r tau here (about 0.2 N m each along the path below), so that every unknown is excited.
MASS = 2.0
RADII = (0.05, 0.045, 0.055, 0.05)
INERTIA = (0.010, 0.012, 0.008, 0.011)
FRICTION = (0.020, 0.015, 0.025, 0.018)
#: An external force on the EE [N], so that tau_wrench is not zero.
F_EXT = (1.0, -2.0, 0.5)


CENTRE = (0.0, 0.0, 0.8)


def path(t: float):
    """A smooth path inside the paper4 workspace at incommensurate frequencies: x, x', x''."""
    amp, w, phase = (0.4, 0.35, 0.2), (1.1, 1.7, 2.3), (0.0, 0.5, 1.0)
    x = tuple(c + a * math.sin(f * t + p) for c, a, f, p in zip(CENTRE, amp, w, phase))
    v = tuple(a * f * math.cos(f * t + p) for a, f, p in zip(amp, w, phase))
    acc = tuple(-a * f * f * math.sin(f * t + p) for a, f, p in zip(amp, w, phase))
    return np.array(x), np.array(v), np.array(acc)


class Robot:
    """A point mass on N cables: exit points, drum radii and the true winch data."""

    def __init__(self, exits, radii, inertia, friction):
        self.b = np.array(exits, dtype=float)
        self.r, self.J, self.f_v = (np.array(a, dtype=float) for a in (radii, inertia, friction))
        w_plus = np.linalg.pinv(self.unit_vectors(np.array(CENTRE)).T)
        #: tau_accel_gain M = W^+ (W^+)^T at the path's centre (see inputs).
        self.gain = w_plus @ w_plus.T

    def unit_vectors(self, x):
        """The unit vectors u_i = (b_i - x) / L_i towards the exit points (rows)."""
        d = self.b - x
        return d / np.linalg.norm(d, axis=1)[:, None]

    def permuted(self, order):
        return Robot(self.b[order], self.r[order], self.J[order], self.f_v[order])

    def inputs(self, t: float, mass: float = MASS) -> estimator.EstimatorInputs:
        """What the reference FMU and the winches give at t with the EE along :func:`path`:
        the minimum-norm tensions tau = W^+ (m (x'' + g e_z) - f_ext) = m phi_x + tau_wrench and
        the torques of the winch equation zeta = r tau + J q'' + f_v q' (exact).

        The winches follow the cables, q = L / r: L' = -u . x' and
        L'' = (|x'|^2 - (u . x')^2) / L - u . x'' with u the unit vectors towards the exit
        points. The reference runs at half the winch speeds, q_ref' = q' / 2, and its tension
        per kilogram is that of the EE less the off-path term the estimator adds back,
        tau_per_kg = phi_x - M r (q'' - q_ref''). The law takes M (tau_accel_gain) as constant
        over its filter's memory (docs/estimator.md); here it is constant, W^+ (W^+)^T at the
        path's centre, so that the equation the estimator filters holds exactly."""
        x, v, acc = path(t)
        d = self.b - x
        length = np.linalg.norm(d, axis=1)
        u = d / length[:, None]
        w_plus = np.linalg.pinv(u.T)  # N x 3, W = u^T (3 x N)
        phi_x = w_plus @ (acc + np.array([0.0, 0.0, G]))
        wrench = -w_plus @ np.array(F_EXT)
        uv = u @ v
        l_rate = -uv
        l_accel = (v @ v - uv ** 2) / length - u @ acc
        q, qd, qdd = length / self.r, l_rate / self.r, l_accel / self.r
        tau = mass * phi_x + wrench
        zeta = self.r * tau + self.J * qdd + self.f_v * qd
        gain = self.gain
        per_kg = phi_x - gain @ (self.r * (qdd - qdd / 2.0))
        as_tuple = lambda a: tuple(float(z) for z in a)  # noqa: E731
        return estimator.EstimatorInputs(as_tuple(zeta), as_tuple(q), as_tuple(qd),
                                         as_tuple(per_kg), as_tuple(wrench), as_tuple(qd / 2.0),
                                         tuple(as_tuple(row) for row in gain))


PAPER4 = Robot(PAPER4_EXITS, RADII, INERTIA, FRICTION)


def settings(robot: Robot, **changes) -> estimator.EstimatorParams:
    """Initial estimates 20 % off the truth for m, J and f_v; priors wide enough to get there."""
    base = dict(m_init=0.8 * MASS, J_init=tuple(1.2 * robot.J), f_v_init=tuple(0.8 * robot.f_v),
                r=tuple(robot.r), winch_prior_rsd=1.0, bound_low=0.1, bound_high=10.0)
    return estimator.EstimatorParams(**{**base, **changes})


def run(robot: Robot, params: estimator.EstimatorParams, duration: float, h: float = H):
    model = estimator.EstimatorModel(params)
    state = None
    for k in range(int(round(duration / h))):
        inputs = robot.inputs(k * h)
        state = state or model.initial_state(inputs)
        state = model.advance(state, k * h, h, inputs)
    return model, state


@pytest.fixture(scope="module")
def identified():
    params = settings(PAPER4)
    model, state = run(PAPER4, params, 20.0)
    return params, model, state


def test_the_synthetic_robot_is_feasible_and_its_derivatives_are_right():
    """The test's own signals: positive minimum-norm tensions along the path, which balance the
    EE (W tau = m (x'' + g e_z) - f_ext), and the analytic q', q'' agree with central
    differences of q and q'."""
    dt = 1e-5
    for t in np.linspace(0.0, 20.0, 41):
        now, before, after = PAPER4.inputs(t), PAPER4.inputs(t - dt), PAPER4.inputs(t + dt)
        np.testing.assert_allclose((np.array(after.q) - before.q) / (2 * dt), now.qd, atol=1e-5)
        qdd = (np.array(after.qd) - before.qd) / (2 * dt)
        phi_x = np.array(now.phi) + np.array(now.accel_gain) @ (PAPER4.r * qdd / 2.0)
        tau = MASS * phi_x + np.array(now.psi)
        assert tau.min() > 0.0, (t, tau)
        x, _, acc = path(t)
        d = PAPER4.b - x
        force = (d / np.linalg.norm(d, axis=1)[:, None]).T @ tau
        np.testing.assert_allclose(force, MASS * (acc + [0.0, 0.0, G]) - F_EXT, atol=1e-6)
        zeta_check = PAPER4.r * tau + PAPER4.J * qdd + PAPER4.f_v * np.array(now.qd)
        np.testing.assert_allclose(zeta_check, now.zeta, atol=1e-6)


def test_a_four_winch_robot_is_identified(identified):
    """m, J[4] and f_v[4] from 20 % off to the truth within 1e-3 (relative).

    The winch equation holds exactly in continuous time; the estimator holds each sample over
    its 1 ms step, and its filter is exact for held inputs only. That discretisation is the only
    error left: it is O(h^2) (halving the step divides it by about four, see the next test) and
    measured at 2.9e-4 here, which the tolerance bounds with a margin. The reported
    uncertainty sees no noise, hence is far below it."""
    params, model, state = identified
    out = model.outputs(state)
    assert out["m_hat"] == pytest.approx(MASS, rel=1e-3)
    np.testing.assert_allclose(out["J_hat"], INERTIA, rtol=1e-3)
    np.testing.assert_allclose(out["f_v_hat"], FRICTION, rtol=1e-3)
    assert len(out["J_rsd"]) == len(out["f_v_rsd"]) == 4
    assert max(estimator.relative_std(state)) < 1e-3


def test_the_remaining_error_is_the_sampling_and_shrinks_with_the_step(identified):
    """At half the step the largest relative error of the 9 estimates is at most a third of the
    one at 1 ms (O(h^2): a quarter), so it is the discretisation, not the law."""
    params, _, state = identified
    truth = np.array((MASS, *INERTIA, *FRICTION)) / np.array(params.initial)
    error = np.max(np.abs(np.array(state.theta) - truth) / truth)
    _, fine = run(PAPER4, params, 20.0, h=H / 2)
    error_fine = np.max(np.abs(np.array(fine.theta) - truth) / truth)
    assert error_fine <= error / 3.0, (error, error_fine)


def test_permuting_the_winches_permutes_their_estimates(identified):
    """The robot with its cables in another order (exit points, radii, true and initial winch
    data, hence every signal): J_hat, f_v_hat and their deviations come out in that order,
    m_hat the same (to rounding: the sums run in another order)."""
    params, model, state = identified
    order = [2, 0, 3, 1]
    robot = PAPER4.permuted(order)
    permuted = settings(robot, J_init=tuple(np.array(params.J_init)[order]),
                        f_v_init=tuple(np.array(params.f_v_init)[order]))
    out, out_p = model.outputs(state), run(robot, permuted, 20.0)
    out_p = out_p[0].outputs(out_p[1])
    assert out_p["m_hat"] == pytest.approx(out["m_hat"], rel=1e-9)
    assert out_p["m_rsd"] == pytest.approx(out["m_rsd"], rel=1e-6)
    for name in ("J_hat", "f_v_hat"):
        np.testing.assert_allclose(out_p[name], np.array(out[name])[order], rtol=1e-9)
    for name in ("J_rsd", "f_v_rsd"):
        np.testing.assert_allclose(out_p[name], np.array(out[name])[order], rtol=1e-6)


def test_settings_take_n_from_the_per_winch_values():
    p = estimator.EstimatorParams(J_init=(1e-3,) * 4, r=0.05)
    assert (p.n, p.r, p.f_v_init) == (4, (0.05,) * 4, (1e-3,) * 4)
    assert len(p.initial) == len(p.prior_rsd) == p.unknowns.count == 9
    assert p.unknowns.inertia == slice(1, 5) and p.unknowns.friction == slice(5, 9)
    with pytest.raises(ValueError, match="r must have 4 elements, got 3"):
        estimator.EstimatorParams(J_init=(1e-3,) * 4, r=(0.05,) * 3)
    problems = estimator.EstimatorParams(f_v_init=(1e-3, 1e-3, 1e-3, -1.0)).problems()
    assert problems == ["f_v_init[4] = -1.0 N.m.s/rad is out of range: must be finite and > 0"]


def test_inputs_of_another_size_are_refused_by_name():
    model = estimator.EstimatorModel(settings(PAPER4))
    good = PAPER4.inputs(0.0)
    bad = good._replace(psi=good.psi[:3], accel_gain=good.accel_gain[:3] + ((0.0,) * 3,))
    with pytest.raises(ValueError, match=r"psi has 3 elements, not N = 4; accel_gain row 4 "
                                         r"has 3 elements"):
        model.initial_state(bad)


class CdprEstimator4(CdprEstimator):
    """The estimator slave as built for a robot of four cables."""

    n_cables = 4


INPUTS = ("zeta_m", "q_m", "qd_m", "tau_per_kg", "tau_wrench", "qd_ref")


def _set_inputs(slave, inputs: estimator.EstimatorInputs) -> None:
    values = {}
    for name, data in zip(INPUTS, inputs):
        values.update({f"{name}[{i + 1}]": v for i, v in enumerate(data)})
    values.update({f"tau_accel_gain[{i + 1},{j + 1}]": v
                   for i, row in enumerate(inputs.accel_gain) for j, v in enumerate(row)})
    setn(slave, values)


def _outputs(slave) -> list:
    return [slave.m_hat[0], *slave.J_hat, *slave.f_v_hat, slave.m_rsd[0], *slave.J_rsd,
            *slave.f_v_rsd]


@pytest.mark.parametrize("cls, robot", [(CdprEstimator, None), (CdprEstimator4, PAPER4)],
                         ids=["3 cables", "4 cables"])
def test_the_slave_runs_its_model_bit_for_bit(cls, robot):
    """N elements in every per-cable variable, and over 600 steps (updates every 5 ms, the
    estimates published) exactly the outputs of EstimatorModel fed the same inputs; the
    initial outputs are the initial estimates."""
    n = cls.n_cables
    robot = robot or Robot(PAPER4_EXITS[:3], RADII[:3], INERTIA[:3], FRICTION[:3])
    params = settings(robot)
    scalars = ("m_init", "winch_prior_rsd", "bound_low", "bound_high")
    slave = make(cls, rsd_max=0.5, **{name: getattr(params, name) for name in scalars},
                 **{f"{name}[{i + 1}]": getattr(params, name)[i]
                    for name in ("J_init", "f_v_init", "r") for i in range(n)})
    for name in ("zeta_m", "J_hat", "f_v_rsd", "J_init", "r"):
        assert len(slave.table.arrays[name]) == n, name
    assert len(slave.table.arrays["tau_accel_gain"]) == n * n
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert _outputs(slave) == [*params.initial, *params.prior_rsd]
    model = estimator.EstimatorModel(estimator.EstimatorParams(
        **{**params.__dict__, "rsd_max": 0.5}))
    state = None
    for k in range(600):
        inputs = robot.inputs(k * H)
        _set_inputs(slave, inputs)
        slave.do_step(k * H, H)
        state = state or model.initial_state(inputs)
        state = model.advance(state, k * H, H, inputs)
        out = model.outputs(state)
        expected = [out["m_hat"], *out["J_hat"], *out["f_v_hat"], out["m_rsd"], *out["J_rsd"],
                    *out["f_v_rsd"]]
        assert _outputs(slave) == expected, k
    assert state.published != params.initial  # the estimates moved
