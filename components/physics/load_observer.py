"""The payload from the first step: a load-torque observer on the winches (docs/estimator.md).

Each winch obeys J q'' = zeta - r tau - f_v q' (docs/model.md). Its load torque d = r tau is
seen from the commanded torque and the measured speed alone, through the discrete observer

    d_hat[k+1] = d_hat[k] + (h / T) (zeta[k] - f_v qd_bar[k] - J (qd[k+1] - qd[k]) / h - d_hat[k]),

with qd_bar[k] = (qd[k] + qd[k+1]) / 2. Over a step in which zeta is held and d is constant the
bracket is exactly d (the winch's speed changes by h (zeta - d - f_v qd_bar) / J, exactly when
f_v = 0 and to second order in h f_v / J otherwise), so the estimate follows the discrete
first-order law d_hat[k] = d + (d_hat[0] - d) (1 - h / T)^k; T = h is deadbeat: d_hat[k+1] is
the torque balance of step k. The speed noise sigma enters as about J sigma / T [N m].

The load is the tension, not the payload: a winch held by too small a torque unwinds until
its cable's tension matches the torque (the winch-cable mode, tens of Hz), and the payload then
sinks with tensions that balance the torque, not the weight. The tension is the payload's only
while the end-effector has not moved yet: at a start at rest, the first step's load is
tau(0) = m phi + psi exactly, with phi the rigid model's tension per kilogram at the (static)
start pose and psi the tension that balances the external force. :func:`weigh` solves that for
m by least squares over the winches; :class:`PayloadWeigher` runs the observer and publishes
the weighed mass after the first step, then holds it (the mass is constant; the regression of
:mod:`.estimator` refines m, J and f_v once the robot moves).

:func:`bumpless_integral` hands the PID integral's work to the feed-forward when the estimate
changes (no jump of the motor torque when the integral held what the feed-forward now adds).

Standard library only: this runs inside an FMU. Vectors are sequences of N floats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class ObserverParams:
    """Data of the load-torque observer.

    Attributes
    ----------
    inertia, friction, r : tuple of N floats
        The model's winch inertia J [kg m^2], viscous friction f_v [N m s/rad] and drum radius
        r [m/rad].
    time_constant : float
        Time constant T of the observer's first-order law [s]; T = h (the communication step)
        is deadbeat, T < h is refused by :func:`observer_step` (the law would oscillate).
    """

    inertia: tuple
    friction: tuple
    r: tuple
    time_constant: float = 1e-3

    def problems(self) -> list[str]:
        """Every setting out of range, each naming the parameter, its value and the range."""
        out = []
        n = len(self.inertia)
        for name, strict in (("inertia", True), ("friction", False), ("r", True)):
            values = getattr(self, name)
            if len(values) != n:
                out.append(f"{name} has {len(values)} values: must have one per winch ({n})")
            for i, v in enumerate(values):
                if not (math.isfinite(v) and (v > 0.0 if strict else v >= 0.0)):
                    out.append(f"{name}[{i + 1}] = {v!r} is out of range: must be finite and "
                               f"{'> 0' if strict else '>= 0'}")
        if not (math.isfinite(self.time_constant) and self.time_constant > 0.0):
            out.append(f"time_constant = {self.time_constant!r} s is out of range: must be "
                       "finite and > 0")
        return out


class ObserverState(NamedTuple):
    """What the observer carries between communication points."""

    load: tuple  # estimated load torque r tau per winch [N m]
    qd: tuple  # measured winch speed at the last communication point [rad/s]


def observer_start(zeta, qd) -> ObserverState:
    """The observer at the first communication point: the load taken as the torque (balanced)."""
    return ObserverState(tuple(float(z) for z in zeta), tuple(float(w) for w in qd))


def observer_step(state: ObserverState, zeta, qd_next, h: float, p: ObserverParams) -> ObserverState:
    """Advance the observer over a step h in which the torque ``zeta`` was held.

    Parameters
    ----------
    state : ObserverState
        The observer at t_k (its ``qd`` the speed measured at t_k).
    zeta : sequence of N floats
        Motor torque held over [t_k, t_k + h] [N m].
    qd_next : sequence of N floats
        Winch speed measured at t_k + h [rad/s].
    h : float
        Step [s].
    p : ObserverParams
        The model's winch data and the time constant.

    Raises
    ------
    ValueError
        If h is not positive or exceeds the time constant (gain h / T > 1).
    """
    if not h > 0.0:
        raise ValueError(f"step h = {h!r} s is out of range: must be > 0")
    gain = h / p.time_constant
    if gain > 1.0 + 1e-12:
        raise ValueError(f"step h = {h!r} s exceeds the observer's time_constant = "
                         f"{p.time_constant!r} s: the first-order law needs h <= T")
    gain = min(gain, 1.0)
    load = []
    for i, d in enumerate(state.load):
        w0, w1 = state.qd[i], float(qd_next[i])
        measured = zeta[i] - p.friction[i] * 0.5 * (w0 + w1) - p.inertia[i] * (w1 - w0) / h
        load.append(d + gain * (measured - d))
    return ObserverState(tuple(load), tuple(float(w) for w in qd_next))


class Weighing(NamedTuple):
    """A payload weighed from the winches' load torques."""

    mass: float  # least-squares payload mass [kg]
    residual: float  # RMS of the winches' torque misfit [N m]


def weigh(load, tau_per_kg, tau_wrench, r) -> Weighing:
    """The payload whose rigid-model tensions best explain the load torques.

    Solves r_i tau_i = r_i (m phi_i + psi_i) for m by least squares over the winches:
    m = sum_i g_i (d_i - r_i psi_i) / sum_i g_i^2 with g_i = r_i phi_i.

    Parameters
    ----------
    load : sequence of N floats
        Load torques r tau [N m] (from the observer).
    tau_per_kg, tau_wrench : sequence of N floats
        phi [N/kg] and psi [N] of the reference model at the pose (outputs ``tau_per_kg``,
        ``tau_wrench``).
    r : sequence of N floats
        Drum radii [m/rad].

    Raises
    ------
    ValueError
        If every phi is zero (the payload does not load the cables).
    """
    g = [ri * phi for ri, phi in zip(r, tau_per_kg)]
    y = [d - ri * psi for d, ri, psi in zip(load, r, tau_wrench)]
    gg = sum(v * v for v in g)
    if not gg > 0.0:
        raise ValueError(f"tau_per_kg = {list(tau_per_kg)!r} N/kg: the payload loads no cable, "
                         "so it cannot be weighed")
    m = sum(a * b for a, b in zip(g, y)) / gg
    residual = math.sqrt(sum((yi - m * gi) ** 2 for yi, gi in zip(y, g)) / len(g))
    return Weighing(m, residual)


class WeigherState(NamedTuple):
    """The observer and the published mass."""

    observer: ObserverState
    m_hat: float  # published payload mass [kg]
    weighed: bool  # whether the start's weighing has been published


class PayloadWeigher:
    """Weigh the payload at a start at rest, from the first step's winch torque balance.

    At the first communication point the robot is at rest with the torque ``zeta`` it was
    given (the model's payload). Over the first step the observer (deadbeat when T = h) finds
    the load r tau(0), which is the true payload's: the end-effector has not moved yet. The
    weighed mass is published at the second communication point and then held.

    Parameters
    ----------
    params : ObserverParams
        The winches' model; the time constant should be the communication step.
    m_init : float
        The model's payload [kg], published until the weighing.
    """

    def __init__(self, params: ObserverParams, m_init: float):
        problems = params.problems()
        if not (math.isfinite(m_init) and m_init > 0.0):
            problems.append(f"m_init = {m_init!r} kg is out of range: must be finite and > 0")
        if problems:
            raise ValueError("; ".join(problems))
        self.params, self.m_init = params, float(m_init)

    def start(self, zeta, qd) -> WeigherState:
        """The state at the first communication point (t_0, the robot at rest)."""
        return WeigherState(observer_start(zeta, qd), self.m_init, False)

    def step(self, state: WeigherState, zeta, qd_next, h: float, tau_per_kg,
             tau_wrench) -> WeigherState:
        """Advance over a step with ``zeta`` held; ``tau_per_kg``, ``tau_wrench`` at the start."""
        observer = observer_step(state.observer, zeta, qd_next, h, self.params)
        if state.weighed:
            return state._replace(observer=observer)
        mass = weigh(observer.load, tau_per_kg, tau_wrench, self.params.r).mass
        return WeigherState(observer, mass, True)


def bumpless_integral(integral, d_zeta_ff, ki, limited: bool = True) -> tuple:
    """The PID integral after the feed-forward changed by ``d_zeta_ff`` (bumpless transfer).

    The integral term Ki I takes off what the feed-forward adds, so that zeta_m = zeta_ff +
    Kp e + Kd e' + Ki I does not jump: I <- I - d_zeta_ff / Ki. With ``limited`` it hands over
    at most what it holds: Ki I moves towards zero by at most |d_zeta_ff| and never changes
    sign. The torque then does not jump when the integral held exactly the feed-forward's
    correction (a robot settled at rest with the old estimate), and still takes the new
    estimate at once when the integral is empty (the start).

    Parameters
    ----------
    integral : sequence of N floats
        The PID integral I [rad s].
    d_zeta_ff : sequence of N floats
        Change of the feed-forward torque [N m].
    ki : sequence of N floats
        Integral gains [N m/(rad s)]; a zero gain leaves its integral as it is.
    limited : bool
        Hand over only what the integral holds.
    """
    out = []
    for i, value in enumerate(integral):
        k = ki[i]
        if k == 0.0 or d_zeta_ff[i] == 0.0:  # nothing to hand over: the integral as it is
            out.append(value)
            continue
        held, change = k * value, -d_zeta_ff[i]
        if limited:
            if held * change >= 0.0:  # the feed-forward adds what the integral does not hold
                change = 0.0
            elif abs(change) > abs(held):
                change = -held
        out.append((held + change) / k)
    return tuple(out)
