"""Feed-forward and the reference models of paper §2 (design notes §5).

- rigid (paper §2.1): q_ref = q_rg, the winch angles of the rigid inverse geometric model;
- elasto-static (paper §2.2, eqs. 5-6): q_ref = q_rg + dl_es / r, with dl_es the static
  elongation under the rigid-model tension tau_rg;
- elasto-dynamic, closed-loop predictor (design notes §5): an internal copy of the complete
  CDPR model and of the PID, driven by zeta_rg and tracking the elasto-static reference,
  predicts the EE pose x_ed; q_ref = q_rg + (dl_es + L(x_ed) - L(x_rg)) / r;
- elasto-dynamic, open-loop (the literal reading of eqs. 7-9): the EE on elastic cables whose
  unstretched lengths follow l_rg(t) = L(x_rg(t)); q_ref = q_rg + (L(x_ed) - l_rg) / r.

Both elasto-dynamic variants start from static equilibrium and run causally: the state at
t + h depends on the trajectory up to t + h only.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import cable_vectors, length_rates, unit_rates
from .params import HelixParams, PidGains, RobotParams
from .pid import pid_integrate, pid_output
from .plant import (N_STATES, QD, Q, V, X, ee_acceleration, integrate, plant_rhs, rest_state,
                    static_equilibrium)
from .trajectory import helix

#: Values of the reference-model selector, in the order of the FMU's enumeration.
REFERENCE_MODELS = ("rigid", "elasto_static", "elasto_dynamic", "elasto_dynamic_open_loop")
RIGID, ELASTO_STATIC, ELASTO_DYNAMIC, ELASTO_DYNAMIC_OPEN_LOOP = range(4)


class ReferenceModelError(ValueError):
    """The feed-forward cannot be computed: singular wrench matrix or a cable would push."""


@dataclass(frozen=True)
class ReferenceParams:
    """Everything the reference model needs.

    Attributes
    ----------
    robot : RobotParams
        The model of the robot used by the feed-forward and the predictors.
    helix : HelixParams
        Desired trajectory.
    gains : PidGains
        Gains of the predictor's copy of the PID.
    f_ext : ndarray, shape (3,)
        External force w_e on the EE [N].
    h_max : float
        Largest internal RK4 step of the predictors [s].
    cond_max : float
        Largest accepted condition number of the wrench matrix.
    tau_min : float
        Smallest accepted rigid-model tension [N].
    """

    robot: RobotParams = field(default_factory=RobotParams)
    helix: HelixParams = field(default_factory=HelixParams)
    gains: PidGains = field(default_factory=PidGains)
    f_ext: np.ndarray = field(default_factory=lambda: np.zeros(3))
    h_max: float = 1e-3
    cond_max: float = 1e3
    tau_min: float = 0.0

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = self.robot.problems() + self.helix.problems() + self.gains.problems()
        if not np.isfinite(self.h_max) or self.h_max <= 0.0:
            out.append(f"h_max = {self.h_max!r} s is out of range: must be finite and > 0")
        if not self.cond_max > 1.0:
            out.append(f"cond_max = {self.cond_max!r} is out of range: must be > 1")
        if not np.isfinite(self.tau_min) or self.tau_min < 0.0:
            out.append(f"tau_min = {self.tau_min!r} N is out of range: must be finite and >= 0")
        if not np.all(np.isfinite(self.f_ext)):
            out.append(f"f_ext = {np.asarray(self.f_ext).tolist()!r} N must be finite")
        return out


@dataclass(frozen=True)
class FeedForward:
    """Rigid inverse dynamics at one instant (paper eq. 2) and its time derivatives."""

    t: float
    x: np.ndarray  # desired EE position x_rg [m]
    v: np.ndarray  # desired EE velocity [m/s]
    lengths: np.ndarray  # L(x_rg) [m]
    length_rates: np.ndarray  # dL/dt [m/s]
    tau: np.ndarray  # tau_rg [N]
    tau_rate: np.ndarray  # dtau_rg/dt [N/s]
    zeta: np.ndarray  # zeta_rg = r tau_rg [N m]
    q_rg: np.ndarray  # rigid-model winch angle [rad]
    qd_rg: np.ndarray  # its rate [rad/s]


def feed_forward(t: float, rp: ReferenceParams) -> FeedForward:
    """Rigid inverse dynamics tau_rg = W^-1 (m a_rg - w_g - w_e) along the helix.

    Raises
    ------
    ReferenceModelError
        If W is singular or ill-conditioned (cond(W) > cond_max), or a required tension is
        below tau_min (a cable would have to push).
    """
    p = rp.robot
    traj = helix(t, rp.helix)
    x, v, a, jerk = traj
    lengths, units = cable_vectors(x, p.b)
    W = units.T
    cond = np.linalg.cond(W)
    if not np.isfinite(cond) or cond > rp.cond_max:
        raise ReferenceModelError(
            f"t = {t:.6g} s: wrench matrix W at x_rg = {x.tolist()} m is singular or "
            f"ill-conditioned (cond(W) = {cond:.4g} > cond_max = {rp.cond_max:.4g})")
    wrench = p.mass * a - rp.f_ext
    wrench[2] += p.mass * p.gravity
    tau = np.linalg.solve(W, wrench)
    if np.min(tau) < rp.tau_min:
        i = int(np.argmin(tau))
        raise ReferenceModelError(
            f"t = {t:.6g} s: required tension tau_rg[{i + 1}] = {tau[i]:.6g} N is below "
            f"tau_min = {rp.tau_min:.6g} N at x_rg = {x.tolist()} m (a cable would have to push)")
    W_rate = unit_rates(lengths, units, v).T
    tau_rate = np.linalg.solve(W, p.mass * jerk - W_rate @ tau)
    l_rate = length_rates(units, v)
    q_rg = p.q0 + (p.l0 - lengths) / p.r
    return FeedForward(t=t, x=x, v=v, lengths=lengths, length_rates=l_rate, tau=tau,
                       tau_rate=tau_rate, zeta=p.r * tau, q_rg=q_rg, qd_rg=-l_rate / p.r)


def elasto_static_reference(ff: FeedForward, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Elasto-static reference (paper eqs. 5-6): wind in the static elongation.

    The elongation solves tau_rg = ES dl / (l_u + dl) with the stretched length l_u + dl equal
    to L(x_rg), so dl_es = tau_rg L(x_rg) / ES, and the EE on massless elastic cables lands
    exactly on x_rg.

    Returns
    -------
    q_ref : ndarray, shape (3,)
        Reference winch angle [rad].
    qd_ref : ndarray, shape (3,)
        Its rate [rad/s].
    """
    dl = ff.tau * ff.lengths / p.es
    dl_rate = (ff.tau_rate * ff.lengths + ff.tau * ff.length_rates) / p.es
    return ff.q_rg + dl / p.r, ff.qd_rg + dl_rate / p.r


def _predicted_correction(ff: FeedForward, x_ed: np.ndarray, v_ed: np.ndarray,
                          p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(L(x_ed) - L(x_rg)) / r and its rate [rad, rad/s]."""
    lengths, units = cable_vectors(x_ed, p.b)
    return ((lengths - ff.lengths) / p.r,
            (length_rates(units, v_ed) - ff.length_rates) / p.r)


# --- closed-loop predictor -------------------------------------------------------------------
#: Predictor state: plant copy (12) followed by its PID integral (3).
PREDICTOR_STATES = N_STATES + 3


def predictor_initial_state(rp: ReferenceParams) -> np.ndarray:
    """Predictor at rest: winches at the elasto-static q_ref(0), EE at static equilibrium."""
    ff = feed_forward(0.0, rp)
    q_es, _ = elasto_static_reference(ff, rp.robot)
    z = np.zeros(PREDICTOR_STATES)
    z[:N_STATES] = rest_state(q_es, rp.robot, rp.f_ext)
    return z


def predictor_step(t: float, z: np.ndarray, h: float, rp: ReferenceParams) -> np.ndarray:
    """Advance the closed-loop predictor from t to t + h.

    Its PID copy sees its plant copy at t and holds its torque over the step, as the real
    loop does under Gauss-Seidel coupling.
    """
    ff = feed_forward(t, rp)
    q_es, qd_es = elasto_static_reference(ff, rp.robot)
    y, integral = z[:N_STATES], z[N_STATES:]
    e, e_rate = q_es - y[Q], qd_es - y[QD]
    zeta = pid_output(e, e_rate, integral, ff.zeta, rp.gains)
    u = np.concatenate([zeta, rp.f_ext])
    out = np.empty(PREDICTOR_STATES)
    out[:N_STATES] = integrate(plant_rhs, t, y, h, u, rp.robot, rp.h_max)
    out[N_STATES:] = pid_integrate(e, e_rate, integral, ff.zeta, rp.gains, h)
    return out


# --- open-loop elasto-dynamic model ----------------------------------------------------------
#: Open-loop state: EE position (3) and velocity (3).
OPEN_LOOP_STATES = 6


def open_loop_rhs(t: float, s: np.ndarray, u: np.ndarray,
                  rp: ReferenceParams) -> tuple[np.ndarray, np.ndarray]:
    """EE on elastic cables whose unstretched lengths follow l_rg(t) = L(x_rg(t))."""
    traj = helix(t, rp.helix)
    lengths, units = cable_vectors(traj[0], rp.robot.b)
    accel, tau = ee_acceleration(s[0:3], s[3:6], lengths, length_rates(units, traj[1]),
                                 u, rp.robot)
    return np.concatenate([s[3:6], accel]), tau


def open_loop_initial_state(rp: ReferenceParams) -> np.ndarray:
    """Open-loop model at rest: EE at the static equilibrium of the cable lengths l_rg(0)."""
    ff = feed_forward(0.0, rp)
    s = np.zeros(OPEN_LOOP_STATES)
    s[0:3] = static_equilibrium(ff.lengths, rp.robot, rp.f_ext)
    return s


def open_loop_step(t: float, s: np.ndarray, h: float, rp: ReferenceParams) -> np.ndarray:
    """Advance the open-loop elasto-dynamic model from t to t + h."""
    return integrate(open_loop_rhs, t, s, h, rp.f_ext, rp, rp.h_max)


# --- dispatch -------------------------------------------------------------------------------
def initial_model_state(model: int, rp: ReferenceParams) -> np.ndarray:
    """Internal state of the selected reference model at t = 0 (empty for the static ones)."""
    if model == ELASTO_DYNAMIC:
        return predictor_initial_state(rp)
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        return open_loop_initial_state(rp)
    return np.zeros(0)


def step_model_state(model: int, t: float, z: np.ndarray, h: float,
                     rp: ReferenceParams) -> np.ndarray:
    """Advance the internal state of the selected reference model from t to t + h."""
    if model == ELASTO_DYNAMIC:
        return predictor_step(t, z, h, rp)
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        return open_loop_step(t, z, h, rp)
    return z


def reference_outputs(model: int, ff: FeedForward, z: np.ndarray,
                      p: RobotParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference winch angle, its rate, and the model's EE pose at the instant of ``ff``.

    Returns
    -------
    q_ref : ndarray, shape (3,)
        Reference winch angle [rad].
    qd_ref : ndarray, shape (3,)
        Its rate [rad/s].
    x_model : ndarray, shape (3,)
        EE position the reference model expects [m] (x_rg for the static models, x_ed for
        the elasto-dynamic ones).
    """
    if model == RIGID:
        return ff.q_rg, ff.qd_rg, ff.x
    if model == ELASTO_STATIC:
        q, qd = elasto_static_reference(ff, p)
        return q, qd, ff.x
    if model == ELASTO_DYNAMIC:
        q, qd = elasto_static_reference(ff, p)
        dq, dqd = _predicted_correction(ff, z[X], z[V], p)
        return q + dq, qd + dqd, z[X].copy()
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        dq, dqd = _predicted_correction(ff, z[0:3], z[3:6], p)
        return ff.q_rg + dq, ff.qd_rg + dqd, z[0:3].copy()
    raise ValueError(f"reference model {model!r} is not one of 0..3 {REFERENCE_MODELS}")
