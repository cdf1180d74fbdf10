"""Online identification of the payload mass and the winch data (docs/estimator.md).

The winch equation J q'' = zeta - r tau - f_v q' (docs/model.md) is linear in J and f_v, and
the tension is linear in the payload mass m: tau = P (m (x'' + g e_z) - w_e), with
P = d tau / d w the derivative of the tension distribution with respect to the wrench (W^-1 for
N = 3 cables). The reference model gives, at the desired pose x_rg, phi = P (a_rg + g e_z)
(tension per kilogram of payload), psi = -P w_e and M = P (W^+)^T (W^-1 W^-T for N = 3). An EE
off its path by dx has its cables longer by dL = -W^T dx, so P (x'' + g e_z) = phi - M dL'',
and dL'' = -r (q'' - q''_ref) to first order (the winches wind what the cables lose): the
tension per kilogram is phi_x = phi + M (r (q'' - q''_ref)). This correction is what makes the
mass visible at once when the payload is heavier than the model says: the EE sinks, and the
winches see it. Per winch i,

    zeta_i - r_i psi_i = m r_i phi_x,i + J_i q''_i + f_v,i q'_i,

1 + 2 N unknowns theta = (m, J_1..N, f_v,1..N) shared by N equations at each instant (seven and
three for the paper's robot). Every signal passes through the same filter
F(s) = 1 / (T s + 1)^2, so that no signal is differentiated: F[s q] = (F1[q] - F[q]) / T, with
F1 = 1 / (T s + 1) the filter's first stage, gives the filtered speed from the encoder angle,
and F[s q'] the filtered acceleration from the measured speed. The filtered equations are exact
wherever the unfiltered ones are.

The unknowns are estimated relative to their initial values, theta_k / theta_k,0, by recursive
least squares with exponential forgetting (lambda in (0, 1], one update every
``update_period``), in information form: with the regressor rows Phi (N x (1 + 2 N)) and the
measured y (N), both divided by the assumed torque residual sigma, and R_0 = P_0^-1 =
diag(prior_rsd^-2),

    R <- lambda R + (1 - lambda) R_0 + Phi^T Phi,   b <- lambda b + (1 - lambda) R_0 1 + Phi^T y,
    theta = R^-1 b,   P = R^-1.

What is forgotten goes back to the prior, so R stays above (1 - lambda^k) R_0 in directions
the data do not excite (no wind-up), and there an estimate relaxes to its initial value with
the forgetting time h / (1 - lambda). The information form has no cancellation (a covariance
update P - K S K^T loses the digits of P when one update is informative). It converges to the true theta if the regressor is persistently exciting (the sum of
Phi^T Phi over every window of some length stays above a positive multiple of the identity)
and the model holds; the relative standard deviation of estimate k is sqrt(P_kk s^2), with s^2
the forgetting-weighted mean square of the normalised residual. An estimate is published once
its relative standard deviation is below ``rsd_max`` and held otherwise, clipped to
[bound_low, bound_high] times its initial value.

Not observable from these signals: the cable stiffness E A (it does not enter the winch
equation at rest or in motion once tau is eliminated), the exit points and the drum radii
(only the products m r_i appear). Everything runs on plain floats, in the same order of
operations for every N (a loop over the winches).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .load_observer import ObserverParams, ObserverState, observer_step, weigh
from .model import Model
from .params import vector


class Unknowns(NamedTuple):
    """Where the unknowns of a robot with ``n`` winches sit in theta (and in R, b, P)."""

    count: int  # 1 + 2 n
    mass: int  # the payload mass m
    inertia: slice  # J of winches 1..n
    friction: slice  # f_v of winches 1..n


def unknowns_layout(n: int) -> Unknowns:
    """The order of the unknowns: the payload mass, then J of winches 1..n, then their f_v."""
    return Unknowns(1 + 2 * n, 0, slice(1, 1 + n), slice(1 + n, 1 + 2 * n))


#: The layout of the paper's robot (N = 3), for the callers that predate N cables; new code
#: uses unknowns_layout(p.n).
N_UNKNOWNS, MASS, INERTIA, FRICTION = unknowns_layout(3)
#: Filtered channels, N each: zeta_m, q_m, qd_m, phi, psi, qd_ref.
CHANNELS = ("zeta", "q", "qd", "phi", "psi", "qd_ref")
#: No update before WARM_UP filter time constants have passed: the filtered torque and
#: tensions rise from zero (F's step response reaches 80 % at 3 T), while the noise of the
#: differentiated speeds is there from the first step.
WARM_UP = 3.0
#: The channels that are only differentiated (their filters start settled on their first
#: value); the others enter as they are (their filters start at zero).
DIFFERENTIATED = ("q", "qd", "qd_ref")


class EstimatorInputs(NamedTuple):
    """What the estimator reads at a communication point (N floats each, one per winch)."""

    zeta: tuple  # commanded motor torque zeta_m [N m]
    q: tuple  # measured winch angle q_m [rad]
    qd: tuple  # measured winch speed qd_m [rad/s]
    phi: tuple  # rigid-model tension per kg of payload [N/kg]
    psi: tuple  # rigid-model tension that balances the external force [N]
    qd_ref: tuple  # reference winch speed [rad/s]
    accel_gain: tuple  # M = P (W^+)^T at x_rg, N rows of N [1]


@dataclass(frozen=True)
class EstimatorParams:
    """Settings of the estimator of a robot with N winches.

    N is the length of the first of J_init, f_v_init, r given as a sequence (3 when all are
    single numbers, which are repeated N times); the others must have as many elements.

    Attributes
    ----------
    m_init : float
        Initial payload mass estimate [kg].
    J_init, f_v_init : tuple of N floats
        Initial winch inertia [kg m^2] and viscous friction [N m s/rad] estimates.
    r : tuple of N floats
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
    weigh : bool
        Weigh the payload from the first step's torque balance at rest (:func:`weighed_start`)
        and start the regression's mass from it.
    """

    m_init: float = 20.0
    J_init: tuple = 1e-3  # a single number: the same for every winch
    f_v_init: tuple = 1e-3
    r: tuple = 0.05
    forgetting: float = 0.999
    filter_time: float = 0.02
    update_period: float = 0.005
    mass_prior_rsd: float = 1.0
    winch_prior_rsd: float = 0.05
    torque_noise: float = 1e-3
    rsd_max: float = 0.05
    bound_low: float = 0.5
    bound_high: float = 2.0
    weigh: bool = False

    def __post_init__(self):
        names = ("J_init", "f_v_init", "r")
        sizes = [len(v) for v in (getattr(self, k) for k in names) if hasattr(v, "__len__")]
        n = sizes[0] if sizes else 3
        for name in names:
            object.__setattr__(self, name, vector(getattr(self, name), n, name))

    @property
    def n(self) -> int:
        """Number of winches N."""
        return len(self.r)

    @property
    def unknowns(self) -> Unknowns:
        """Where the unknowns sit in theta."""
        return unknowns_layout(self.n)

    @property
    def initial(self) -> tuple:
        """The initial estimates, in the order of the unknowns."""
        return (self.m_init, *self.J_init, *self.f_v_init)

    @property
    def prior_rsd(self) -> tuple:
        """The relative standard deviation of each initial estimate."""
        return (self.mass_prior_rsd,) + (self.winch_prior_rsd,) * (2 * self.n)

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
    (12 N floats); ``info`` the information matrix R = P^-1 row-major ((1 + 2 N)^2 floats),
    ``vector`` b = R theta, ``theta`` the relative estimates and ``variance`` the diagonal of P,
    ``residual_var`` s^2 and ``residual_weight`` the weight of the innovations it averages
    (the initial s^2 = 1 counts as one), ``since_update`` the time since the last update and
    ``elapsed`` since the first step [s], and
    ``published`` the estimates last published (absolute, SI). With ``weigh``, ``weighing``
    holds, until the weighing, the torque zeta_m, speed qd_m, phi and psi of the first
    communication point (4 N floats; empty after it, and without ``weigh``), and
    ``prior_mass`` the mass's prior (relative mean, relative standard deviation; None: the
    parameters' mass_prior_rsd).
    """

    filters: tuple
    info: tuple
    vector: tuple
    theta: tuple
    variance: tuple
    residual_var: float
    residual_weight: float
    since_update: float
    elapsed: float
    published: tuple
    weighing: tuple = ()
    prior_mass: tuple = (1.0, None)


#: The smallest relative standard deviation of a weighed mass: the encoders' speed noise enters
#: the one-step torque balance as J sigma / h (about 0.05 % of the paper's payload with the
#: shipped encoders), the winch-cable mode's share of the first step as about 1 % of the
#: deficit, which the residual over the winches does not see when they share it alike.
WEIGH_RSD_MIN = 2e-3


def _channel_values(inputs: EstimatorInputs) -> list:
    return [*inputs.zeta, *inputs.q, *inputs.qd, *inputs.phi, *inputs.psi, *inputs.qd_ref]


def initial_state(inputs: EstimatorInputs, p: EstimatorParams) -> EstimatorState:
    """The state at the first step: the estimates at their initial values, P_0 =
    diag(prior_rsd^2), and the filters as if every signal had been zero before it.

    The winch equation holds from the first step on, not before: a filter settled on the
    first torque would carry a history in which it held (at rest, with the model's torque
    and not the one the payload needs), and bias the first estimates. Zero before the first
    step is exact instead, by linearity. The differentiated channels (angles, speeds) are
    continuous: their filters start settled on their first values, which is the same for
    their derivatives.
    """
    n, count = p.n, p.unknowns.count
    filters = []
    for k, value in enumerate(_channel_values(inputs)):
        start = value if CHANNELS[k // n] in DIFFERENTIATED else 0.0
        filters += [start, start]
    prior = [1.0 / v ** 2 for v in p.prior_rsd]
    info = tuple(prior[j] if j == k else 0.0 for j in range(count) for k in range(count))
    weighing = (*inputs.zeta, *inputs.qd, *inputs.phi, *inputs.psi) if p.weigh else ()
    return EstimatorState(tuple(filters), info, tuple(prior), (1.0,) * count,
                          tuple(v ** 2 for v in p.prior_rsd), 1.0, 1.0, 0.0, 0.0, p.initial,
                          weighing)


def _prior_info(state: EstimatorState, p: EstimatorParams) -> tuple[list, list]:
    """R_0's diagonal and the prior mean (relative), with the weighed mass's prior if any."""
    info = [1.0 / v ** 2 for v in p.prior_rsd]
    mean = [1.0] * p.unknowns.count
    theta_m, rsd_m = state.prior_mass
    if rsd_m is not None:
        info[p.unknowns.mass], mean[p.unknowns.mass] = 1.0 / rsd_m ** 2, theta_m
    return info, mean


def weighed_start(state: EstimatorState, inputs: EstimatorInputs, h: float,
                  p: EstimatorParams) -> EstimatorState:
    """The state once the payload is weighed, at the second communication point.

    The robot starts at rest in the static equilibrium of its true payload, so over the first
    step the load torque of winch i is r_i tau_i = r_i (m phi_i + psi_i) exactly: the deadbeat
    load observer of :mod:`.load_observer` (time constant h) gives it from the torque held over
    the step and the speeds at both ends, and :func:`~.load_observer.weigh` solves it for m by
    least squares. The weighed mass is published at once and becomes the regression's prior
    for m (mean m_w, relative standard deviation from the misfit over the winches, at least
    :data:`WEIGH_RSD_MIN`); the mass's row and column of R are the prior's again (nothing the
    regression may have learnt of m in the first step is kept), b's mass element R_0 m_w.
    J and f_v are left to the regression.
    """
    n, layout = p.n, p.unknowns
    zeta0, qd0 = state.weighing[:n], state.weighing[n:2 * n]
    phi0, psi0 = state.weighing[2 * n:3 * n], state.weighing[3 * n:]
    observer = ObserverParams(p.J_init, p.f_v_init, p.r, h)
    load = observer_step(ObserverState(zeta0, qd0), zeta0, inputs.qd, h, observer).load
    try:
        result = weigh(load, phi0, psi0, p.r)
    except ValueError:  # the payload loads no cable: nothing to weigh
        return state._replace(weighing=())
    g2 = sum((ri * phi) ** 2 for ri, phi in zip(p.r, phi0))
    sigma = math.sqrt(result.residual ** 2 * n / max(n - 1, 1) / g2)
    theta_m = min(max(result.mass / p.m_init, p.bound_low), p.bound_high)
    rsd_m = max(sigma / p.m_init, WEIGH_RSD_MIN * theta_m)
    count, k = layout.count, layout.mass
    info = list(state.info)
    for j in range(count):
        info[k * count + j] = info[j * count + k] = 0.0
    info[k * count + k] = 1.0 / rsd_m ** 2
    vector = list(state.vector)
    vector[k] = theta_m / rsd_m ** 2
    theta, variance = solve_estimates(_matrix(info), vector)
    published = list(state.published)
    published[k] = p.m_init * theta_m
    return state._replace(info=tuple(info), vector=tuple(vector), theta=theta,
                          variance=variance, published=tuple(published), weighing=(),
                          prior_mass=(theta_m, rsd_m))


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


def _stages(filters, channel: str, i: int, n: int) -> tuple[float, float]:
    """Both filter stages of winch i's signal on ``channel`` (n winches)."""
    k = 2 * (n * CHANNELS.index(channel) + i)
    return filters[k], filters[k + 1]


def _derivative(filters, channel: str, i: int, n: int, time_constant: float) -> float:
    """F[s u] = (F1[u] - F[u]) / T: the filtered time derivative of a channel."""
    first, second = _stages(filters, channel, i, n)
    return (first - second) / time_constant


def regression(filters, accel_gain, p: EstimatorParams) -> tuple[list, list]:
    """The filtered, normalised equations: (y, rows), y[i] = rows[i] . theta + residual.

    Row i holds the three non-zero regressors of winch i as {column: value}; every term is
    divided by the assumed torque residual ``p.torque_noise`` and the unknowns are relative.
    ``accel_gain`` is M (N rows of N), taken as constant over the filter's memory.
    """
    sigma, tc, r, n = p.torque_noise, p.filter_time, p.r, p.n
    layout = p.unknowns
    winch_accel = [_derivative(filters, "qd", j, n, tc) for j in range(n)]
    length_accel = [r[j] * (winch_accel[j] - _derivative(filters, "qd_ref", j, n, tc))
                    for j in range(n)]
    y, rows = [], []
    for i in range(n):
        phi = _stages(filters, "phi", i, n)[1] + sum(
            accel_gain[i][j] * length_accel[j] for j in range(n))
        y.append((_stages(filters, "zeta", i, n)[1] - r[i] * _stages(filters, "psi", i, n)[1])
                 / sigma)
        rows.append({layout.mass: r[i] * phi * p.m_init / sigma,
                     layout.inertia.start + i: winch_accel[i] * p.J_init[i] / sigma,
                     layout.friction.start + i:
                         _derivative(filters, "q", i, n, tc) * p.f_v_init[i] / sigma})
    return y, rows


def _cholesky(a) -> list:
    """Lower-triangular L with L L^T = a (a symmetric positive definite, as lists of rows)."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = a[i][j] - sum(low[i][k] * low[j][k] for k in range(j))
            low[i][j] = math.sqrt(acc) if i == j else acc / low[j][j]
    return low


def _lower_inverse(low) -> list:
    """The inverse of a lower-triangular matrix (lower-triangular too)."""
    n = len(low)
    inv = [[0.0] * n for _ in range(n)]
    for j in range(n):
        inv[j][j] = 1.0 / low[j][j]
        for i in range(j + 1, n):
            inv[i][j] = -sum(low[i][k] * inv[k][j] for k in range(j, i)) / low[i][i]
    return inv


def _whitened(inv_low, row: dict) -> list:
    """L^-1 phi for a sparse row phi {column: value}."""
    return [sum(inv_low[i][c] * v for c, v in row.items() if c <= i) for i in range(len(inv_low))]


def _normalized_innovation(info, theta, y, rows) -> float:
    """e^T S^-1 e / N with e = y - Phi theta and S = Phi R^-1 Phi^T + I, before the update
    (N = len(y) equations)."""
    n = len(y)
    inv_low = _lower_inverse(_cholesky(info))
    w = [_whitened(inv_low, row) for row in rows]
    s = [[sum(a * b for a, b in zip(w[i], w[j])) + (1.0 if i == j else 0.0) for j in range(n)]
         for i in range(n)]
    e = [y[i] - sum(theta[c] * v for c, v in rows[i].items()) for i in range(n)]
    s_low = _cholesky(s)
    z = []  # S^-1/2 e by forward substitution
    for i in range(n):
        z.append((e[i] - sum(s_low[i][k] * z[k] for k in range(i))) / s_low[i][i])
    return sum(v * v for v in z) / float(n)


def information_update(info, vector, y, rows, forgetting: float, prior_info,
                       prior_mean=None) -> tuple:
    """One update of the information matrix R = P^-1 and vector b = R theta.

    R <- lambda R + (1 - lambda) R_0 + Phi^T Phi and b <- lambda b + (1 - lambda) R_0 theta_0
    + Phi^T y, with theta_0 = ``prior_mean`` (1, the initial estimates, when None; the weighed
    mass with ``weigh``): exponential forgetting that forgets
    towards the prior, so that R never becomes singular in a direction the data do not
    excite (no wind-up). Returns (R, b) as lists.
    """
    n, lam = len(vector), forgetting
    info = [[lam * info[i][j] + ((1.0 - lam) * prior_info[i] if i == j else 0.0)
             for j in range(n)] for i in range(n)]
    if prior_mean is None:
        vector = [lam * vector[i] + (1.0 - lam) * prior_info[i] for i in range(n)]
    else:
        vector = [lam * vector[i] + (1.0 - lam) * prior_info[i] * prior_mean[i]
                  for i in range(n)]
    for row, value in zip(rows, y):
        for i, vi in row.items():
            vector[i] += vi * value
            for j, vj in row.items():
                info[i][j] += vi * vj
    return info, vector


def solve_estimates(info, vector) -> tuple[tuple, tuple]:
    """theta = R^-1 b and the diagonal of P = R^-1."""
    inv_low = _lower_inverse(_cholesky(info))
    n = len(info)
    half = [sum(inv_low[i][k] * vector[k] for k in range(i + 1)) for i in range(n)]
    theta = tuple(sum(inv_low[k][i] * half[k] for k in range(i, n)) for i in range(n))
    variance = tuple(sum(inv_low[k][i] ** 2 for k in range(i, n)) for i in range(n))
    return theta, variance


def relative_std(state: "EstimatorState") -> tuple:
    """Relative standard deviation of each estimate, sqrt(P_kk s^2)."""
    return tuple(math.sqrt(v * state.residual_var) for v in state.variance)


def _matrix(flat) -> list:
    """The rows of a square matrix stored row-major."""
    n = math.isqrt(len(flat))
    return [list(flat[i * n:(i + 1) * n]) for i in range(n)]


def _published(theta, rsd, previous, p: EstimatorParams) -> tuple:
    """Each estimate, within its bounds, once its relative standard deviation is at most
    rsd_max; the one published before otherwise."""
    return tuple(init * min(max(value, p.bound_low), p.bound_high) if rsd[k] <= p.rsd_max
                 else previous[k] for k, (value, init) in enumerate(zip(theta, p.initial)))


def estimator_step(state: EstimatorState, inputs: EstimatorInputs, h: float,
                   p: EstimatorParams) -> EstimatorState:
    """Advance the estimator over a communication step h [s], the inputs held over it.

    With ``weigh``, the step from the second communication point first weighs the payload
    (:func:`weighed_start`; ``inputs`` are then the second point's)."""
    if state.weighing and state.elapsed > 0.0:
        state = weighed_start(state, inputs, h, p)
    filters = filter_step(state.filters, inputs, h, p.filter_time)
    since, elapsed = state.since_update + h, state.elapsed + h
    warming_up = elapsed < WARM_UP * p.filter_time * (1.0 - 1e-9)
    if warming_up or since < p.update_period * (1.0 - 1e-9):
        return state._replace(filters=filters, since_update=since, elapsed=elapsed)
    y, rows = regression(filters, inputs.accel_gain, p)
    info = _matrix(state.info)
    innovation = _normalized_innovation(info, state.theta, y, rows)
    if state.prior_mass[1] is None:
        info, vector = information_update(info, state.vector, y, rows, p.forgetting,
                                          [1.0 / v ** 2 for v in p.prior_rsd])
    else:
        info, vector = information_update(info, state.vector, y, rows, p.forgetting,
                                          *_prior_info(state, p))
    theta, variance = solve_estimates(info, vector)
    weight = p.forgetting * state.residual_weight + 1.0
    s2 = state.residual_var + (innovation - state.residual_var) / weight
    new = EstimatorState(filters, tuple(v for r in info for v in r), tuple(vector), theta,
                         variance, s2, weight, 0.0, elapsed, state.published, state.weighing,
                         state.prior_mass)
    return new._replace(published=_published(theta, relative_std(new), state.published, p))


def pack_state(state: EstimatorState | None):
    """The state as JSON-able data (None before the first step stays None)."""
    if state is None:
        return None
    return {k: list(v) if isinstance(v, tuple) else v for k, v in state._asdict().items()}


def unpack_state(saved) -> EstimatorState | None:
    """The state from :func:`pack_state`'s data."""
    if saved is None:
        return None
    return EstimatorState(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()})


class EstimatorModel(Model):
    """The estimator behind :class:`~.model.Model`'s interface, for N = ``params.n`` winches.

    The state is an :class:`EstimatorState`, or None before the first step: the filters start
    from the inputs of the first step (:func:`initial_state`), and until then the outputs are
    the initial estimates with their prior uncertainty.

    Parameters
    ----------
    params : EstimatorParams
        The settings, already checked (``params.problems()`` is empty).
    """

    #: The outputs, in the order of the unknowns: estimates, then relative standard deviations.
    OUTPUTS = ("m_hat", "J_hat", "f_v_hat", "m_rsd", "J_rsd", "f_v_rsd")

    def initial_state(self, inputs: EstimatorInputs) -> EstimatorState:
        """The state at the first step (see :func:`initial_state`); ValueError naming the input
        whose size is not the robot's N."""
        n = self.params.n
        wrong = [f"{name} has {len(value)} elements, not N = {n}"
                 for name, value in zip(EstimatorInputs._fields, inputs) if len(value) != n]
        wrong += [f"accel_gain row {i + 1} has {len(row)} elements, not N = {n}"
                  for i, row in enumerate(inputs.accel_gain) if len(row) != n]
        if wrong:
            raise ValueError("estimator inputs: " + "; ".join(wrong))
        return initial_state(inputs, self.params)

    def advance(self, state: EstimatorState, time: float, step: float,
                inputs: EstimatorInputs) -> EstimatorState:
        """The state ``step`` seconds later (see :func:`estimator_step`)."""
        return estimator_step(state, inputs, step, self.params)

    def outputs(self, state: EstimatorState | None, inputs=None) -> dict:
        """m_hat, J_hat[N], f_v_hat[N] (published estimates, SI) and m_rsd, J_rsd[N],
        f_v_rsd[N] (their relative standard deviations)."""
        p = self.params
        if state is None:
            values, rsd = p.initial, p.prior_rsd
        else:
            values, rsd = state.published, relative_std(state)
        layout = p.unknowns
        out = {}
        for names, data in ((self.OUTPUTS[:3], values), (self.OUTPUTS[3:], rsd)):
            out[names[0]] = data[layout.mass]
            out[names[1]] = tuple(data[layout.inertia])
            out[names[2]] = tuple(data[layout.friction])
        return out

    def pack(self, state):
        return pack_state(state)

    def unpack(self, saved):
        return unpack_state(saved)
