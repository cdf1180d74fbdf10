"""Online identification of the payload mass and the winch data (docs/estimator.md).

The winch equation J q'' = zeta - r tau - f_v q' (docs/model.md) is linear in J and f_v, and
the tension is linear in the payload mass m: tau = W^-1 (m (x'' + g e_z) - w_e). The reference
model gives, at the desired pose x_rg, phi = W^-1 (a_rg + g e_z) (tension per kilogram of
payload), psi = -W^-1 w_e and M = W^-1 W^-T. An EE off its path by dx has its cables longer by
dL = -W^T dx, so W^-1 (x'' + g e_z) = phi - M dL'', and dL'' = -r (q'' - q''_ref) to first
order (the winches wind what the cables lose): the tension per kilogram is
phi_x = phi + M (r (q'' - q''_ref)). This correction is what makes the mass visible at once
when the payload is heavier than the model says: the EE sinks, and the winches see it. Per
winch i,

    zeta_i - r_i psi_i = m r_i phi_x,i + J_i q''_i + f_v,i q'_i,

seven unknowns theta = (m, J_1..3, f_v,1..3) shared by three equations at each instant. Every
signal passes through the same filter F(s) = 1 / (T s + 1)^2, so that no signal is
differentiated: F[s q] = (F1[q] - F[q]) / T, with F1 = 1 / (T s + 1) the filter's first stage,
gives the filtered speed from the encoder angle, and F[s q'] the filtered acceleration from the
measured speed. The filtered equations are exact wherever the unfiltered ones are.

The unknowns are estimated relative to their initial values, theta_k / theta_k,0, by recursive
least squares with exponential forgetting (lambda in (0, 1], one update every
``update_period``): with the regressor rows Phi (3 x 7) and the measured y (3), both divided
by the assumed torque residual sigma,

    S = Phi P Phi^T + I,   K = P Phi^T S^-1,   theta += K (y - Phi theta),
    P = (P - K Phi P) / lambda   (lambda only while trace P < trace P_0: no wind-up).

It converges to the true theta if the regressor is persistently exciting (the sum of
Phi^T Phi over every window of some length stays above a positive multiple of the identity)
and the model holds; the relative standard deviation of estimate k is sqrt(P_kk s^2), with s^2
the forgetting-weighted mean square of the normalised residual. An estimate is published once
its relative standard deviation is below ``rsd_max`` and held otherwise. After each update
the estimates are projected onto [bound_low, bound_high] times their initial values (the
projection keeps the least-squares error from growing: the true value lies inside).

Not observable from these signals: the cable stiffness E A (it does not enter the winch
equation at rest or in motion once tau is eliminated), the exit points and the drum radii
(only the products m r_i appear). Everything runs on plain floats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .params import vector

#: Order of the unknowns: the payload mass, then J of winches 1-3, then f_v of winches 1-3.
N_UNKNOWNS = 7
MASS, INERTIA, FRICTION = 0, slice(1, 4), slice(4, 7)
#: Filtered channels, three each: zeta_m, q_m, qd_m, phi, psi, qd_ref.
CHANNELS = ("zeta", "q", "qd", "phi", "psi", "qd_ref")


class EstimatorInputs(NamedTuple):
    """What the estimator reads at a communication point (three floats each)."""

    zeta: tuple  # commanded motor torque zeta_m [N m]
    q: tuple  # measured winch angle q_m [rad]
    qd: tuple  # measured winch speed qd_m [rad/s]
    phi: tuple  # rigid-model tension per kg of payload [N/kg]
    psi: tuple  # rigid-model tension that balances the external force [N]
    qd_ref: tuple  # reference winch speed [rad/s]
    accel_gain: tuple  # M = W^-1 W^-T at x_rg, 3 rows of 3 [1]


@dataclass(frozen=True)
class EstimatorParams:
    """Settings of the estimator.

    Attributes
    ----------
    m_init : float
        Initial payload mass estimate [kg].
    J_init, f_v_init : tuple of 3 floats
        Initial winch inertia [kg m^2] and viscous friction [N m s/rad] estimates.
    r : tuple of 3 floats
        Drum radius of the model, cable length per winch radian [m/rad].
    forgetting : float
        Forgetting factor lambda per update, in (0, 1]; 1 never forgets.
    filter_time : float
        Time constant T of the regression filter 1/(T s + 1)^2 [s].
    update_period : float
        Time between least-squares updates [s].
    mass_prior_rsd, winch_prior_rsd : float
        Relative standard deviation of the initial estimate of the mass, and of each J and
        f_v: P_0 = diag(mass_prior_rsd^2, winch_prior_rsd^2, ...).
    torque_noise : float
        Assumed standard deviation of the torque residual [N m] (weights the data).
    rsd_max : float
        An estimate is published once its relative standard deviation is below this.
    bound_low, bound_high : float
        Published estimates stay within [bound_low, bound_high] times their initial value.
    """

    m_init: float = 20.0
    J_init: tuple = (1e-3,) * 3
    f_v_init: tuple = (1e-3,) * 3
    r: tuple = (0.05,) * 3
    forgetting: float = 0.995
    filter_time: float = 0.02
    update_period: float = 0.005
    mass_prior_rsd: float = 1.0
    winch_prior_rsd: float = 0.05
    torque_noise: float = 1e-3
    rsd_max: float = 0.05
    bound_low: float = 0.5
    bound_high: float = 2.0

    def __post_init__(self):
        for name in ("J_init", "f_v_init", "r"):
            object.__setattr__(self, name, vector(getattr(self, name), 3, name))

    @property
    def initial(self) -> tuple:
        """The initial estimates, in the order of the unknowns."""
        return (self.m_init, *self.J_init, *self.f_v_init)

    @property
    def prior_rsd(self) -> tuple:
        """The relative standard deviation of each initial estimate."""
        return (self.mass_prior_rsd,) + (self.winch_prior_rsd,) * 6

    def problems(self) -> list[str]:
        """Every setting out of range, each naming the parameter, its value and the range."""
        out = []
        if not 0.0 < self.forgetting <= 1.0:
            out.append(f"forgetting = {self.forgetting!r} is out of range: must be in (0, 1]")
        positive = {"filter_time": "s", "update_period": "s", "mass_prior_rsd": "1",
                    "winch_prior_rsd": "1",
                    "torque_noise": "N.m", "rsd_max": "1", "m_init": "kg"}
        for name, unit in positive.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and > 0")
        for name, unit in (("J_init", "kg.m2"), ("f_v_init", "N.m.s/rad"), ("r", "m/rad")):
            for i, value in enumerate(getattr(self, name)):
                if not (math.isfinite(value) and value > 0.0):
                    out.append(f"{name}[{i + 1}] = {value!r} {unit} is out of range: must be "
                               "finite and > 0")
        if not (math.isfinite(self.bound_low) and self.bound_low > 0.0):
            out.append(f"bound_low = {self.bound_low!r} is out of range: must be finite and > 0")
        if not (math.isfinite(self.bound_high) and self.bound_high > max(self.bound_low, 1.0)):
            out.append(f"bound_high = {self.bound_high!r} is out of range: must be finite, > 1 "
                       f"and > bound_low = {self.bound_low!r}")
        elif self.bound_low > 1.0:
            out.append(f"bound_low = {self.bound_low!r} is out of range: must be <= 1 (the "
                       "initial estimate must lie within the bounds)")
        return out


class EstimatorState(NamedTuple):
    """Everything the estimator carries from one communication point to the next.

    ``filters`` holds, per channel of :data:`CHANNELS` and winch, the filter's two stages
    (36 floats); ``theta`` the relative estimates, ``cov`` P row-major (49 floats),
    ``residual_var`` s^2 and ``residual_weight`` the weight of the residuals it averages
    (the initial s^2 = 1 counts as one), ``since_update`` the time since the last update [s], and
    ``published`` the estimates last published (absolute, SI).
    """

    filters: tuple
    theta: tuple
    cov: tuple
    residual_var: float
    residual_weight: float
    since_update: float
    published: tuple


def _channel_values(inputs: EstimatorInputs) -> list:
    return [*inputs.zeta, *inputs.q, *inputs.qd, *inputs.phi, *inputs.psi, *inputs.qd_ref]


def initial_state(inputs: EstimatorInputs, p: EstimatorParams) -> EstimatorState:
    """At rest: every filter settled on the first inputs, the estimates at their initial
    values with P_0 = diag(prior_rsd^2)."""
    filters = []
    for value in _channel_values(inputs):
        filters += [value, value]
    prior = p.prior_rsd
    cov = tuple(prior[j] ** 2 if j == k else 0.0
                for j in range(N_UNKNOWNS) for k in range(N_UNKNOWNS))
    return EstimatorState(tuple(filters), (1.0,) * N_UNKNOWNS, cov, 1.0, 1.0, 0.0, p.initial)


def filter_step(filters, inputs: EstimatorInputs, h: float, time_constant: float) -> tuple:
    """Both stages of F = 1/(T s + 1)^2 after a step h, each input held over the step (exact).

    With e1 = y1 - u and e2 = y2 - u: e1(h) = e1 exp(-h/T), e2(h) = (e2 + e1 h/T) exp(-h/T).
    """
    decay = math.exp(-h / time_constant)
    ramp = (h / time_constant) * decay
    out = []
    for k, u in enumerate(_channel_values(inputs)):
        e1, e2 = filters[2 * k] - u, filters[2 * k + 1] - u
        out += [u + e1 * decay, u + e2 * decay + e1 * ramp]
    return tuple(out)


def _stages(filters, channel: str, i: int) -> tuple[float, float]:
    k = 2 * (3 * CHANNELS.index(channel) + i)
    return filters[k], filters[k + 1]


def _derivative(filters, channel: str, i: int, time_constant: float) -> float:
    """F[s u] = (F1[u] - F[u]) / T: the filtered time derivative of a channel."""
    first, second = _stages(filters, channel, i)
    return (first - second) / time_constant


def regression(filters, accel_gain, p: EstimatorParams) -> tuple[list, list]:
    """The filtered, normalised equations: (y, rows), y[i] = rows[i] . theta + residual.

    Row i holds the three non-zero regressors of winch i as {column: value}; every term is
    divided by the assumed torque residual ``p.torque_noise`` and the unknowns are relative.
    ``accel_gain`` is M (3 rows), taken as constant over the filter's memory.
    """
    sigma, tc, r = p.torque_noise, p.filter_time, p.r
    winch_accel = [_derivative(filters, "qd", j, tc) for j in range(3)]
    length_accel = [r[j] * (winch_accel[j] - _derivative(filters, "qd_ref", j, tc))
                    for j in range(3)]
    y, rows = [], []
    for i in range(3):
        phi = _stages(filters, "phi", i)[1] + sum(
            accel_gain[i][j] * length_accel[j] for j in range(3))
        y.append((_stages(filters, "zeta", i)[1] - r[i] * _stages(filters, "psi", i)[1]) / sigma)
        rows.append({MASS: r[i] * phi * p.m_init / sigma,
                     1 + i: winch_accel[i] * p.J_init[i] / sigma,
                     4 + i: _derivative(filters, "q", i, tc) * p.f_v_init[i] / sigma})
    return y, rows


def _inverse3(s) -> list:
    (a, b, c), (d, e, f), (g, h, k) = s
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    return [[(e * k - f * h) / det, (c * h - b * k) / det, (b * f - c * e) / det],
            [(f * g - d * k) / det, (a * k - c * g) / det, (c * d - a * f) / det],
            [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det]]


def rls_update(theta, cov, y, rows, forgetting: float, cov_trace_max: float):
    """One recursive least-squares update with a 3-vector measurement.

    Returns
    -------
    theta : tuple of 7 floats
        Updated relative estimates.
    cov : tuple of 49 floats
        Updated P, row-major, symmetric.
    residual : list of 3 floats
        The a-posteriori residual y - Phi theta, with the updated theta (normalised).
    """
    n = N_UNKNOWNS
    P = [list(cov[j * n:(j + 1) * n]) for j in range(n)]
    pht = [[sum(P[j][c] * v for c, v in row.items()) for row in rows] for j in range(n)]
    s = [[sum(v * pht[c][b] for c, v in rows[a].items()) + (1.0 if a == b else 0.0)
          for b in range(3)] for a in range(3)]
    s_inv = _inverse3(s)
    gain = [[sum(pht[j][b] * s_inv[b][a] for b in range(3)) for a in range(3)] for j in range(n)]
    residual = [y[a] - sum(theta[c] * v for c, v in rows[a].items()) for a in range(3)]
    theta = tuple(theta[j] + sum(gain[j][a] * residual[a] for a in range(3)) for j in range(n))
    residual = [y[a] - sum(theta[c] * v for c, v in rows[a].items()) for a in range(3)]
    trace = sum(P[j][j] for j in range(n))
    scale = 1.0 / forgetting if trace < cov_trace_max else 1.0
    new = []
    for j in range(n):
        for k in range(n):
            pjk = P[j][k] - sum(gain[j][a] * pht[k][a] for a in range(3))
            pkj = P[k][j] - sum(gain[k][a] * pht[j][a] for a in range(3))
            new.append(0.5 * (pjk + pkj) * scale)
    return theta, tuple(new), residual


def relative_std(state: EstimatorState) -> tuple:
    """Relative standard deviation of each estimate, sqrt(P_kk s^2)."""
    n, s2 = N_UNKNOWNS, state.residual_var
    return tuple(math.sqrt(max(state.cov[k * n + k], 0.0) * s2) for k in range(n))


def _published(theta, rsd, previous, p: EstimatorParams) -> tuple:
    return tuple(init * value if rsd[k] <= p.rsd_max else previous[k]
                 for k, (value, init) in enumerate(zip(theta, p.initial)))


def estimator_step(state: EstimatorState, inputs: EstimatorInputs, h: float,
                   p: EstimatorParams) -> EstimatorState:
    """Advance the estimator over a communication step h [s], the inputs held over it."""
    filters = filter_step(state.filters, inputs, h, p.filter_time)
    since = state.since_update + h
    if since < p.update_period * (1.0 - 1e-9):
        return state._replace(filters=filters, since_update=since)
    y, rows = regression(filters, inputs.accel_gain, p)
    trace_max = sum(v * v for v in p.prior_rsd)
    theta, cov, residual = rls_update(state.theta, state.cov, y, rows, p.forgetting, trace_max)
    theta = tuple(min(max(v, p.bound_low), p.bound_high) for v in theta)
    weight = p.forgetting * state.residual_weight + 1.0
    s2 = state.residual_var + (sum(e * e for e in residual) / 3.0 - state.residual_var) / weight
    new = EstimatorState(filters, theta, cov, s2, weight, 0.0, state.published)
    return new._replace(published=_published(theta, relative_std(new), state.published, p))
