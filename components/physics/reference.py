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

import math
from dataclasses import dataclass, field

import numpy as np

from .geometry import cable_vectors, length_rates
from .params import HelixParams, PidGains, RobotParams
from .pid import pid_integrate, pid_output
from .plant import (N_STATES, QD, Q, V, X, _ee_floats, integrate_floats, integrate_plant,
                    rest_state, static_equilibrium)
from .trajectory import helix_floats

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


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def feed_forward(t: float, rp: ReferenceParams) -> FeedForward:
    """Rigid inverse dynamics tau_rg = W^-1 (m a_rg - w_g - w_e) along the helix.

    W^-1 is formed explicitly from cross products of the unit vectors (its rows are
    u_j x u_k / det W), and the condition number is the Frobenius one,
    cond_F(W) = ||W||_F ||W^-1||_F = sqrt(3) ||W^-1||_F, an upper bound of the 2-norm one.

    Raises
    ------
    ReferenceModelError
        If W is singular or ill-conditioned (cond_F(W) > cond_max), or a required tension is
        below tau_min (a cable would have to push).
    """
    p = rp.robot
    b, m, g, es, r, _J, _fv, _c, l0, q0 = p.floats
    x, v, a, jerk = helix_floats(t, rp.helix)
    units, lengths = [], []
    for i in range(3):
        d = (b[i][0] - x[0], b[i][1] - x[1], b[i][2] - x[2])
        L = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        lengths.append(L)
        units.append((d[0] / L, d[1] / L, d[2] / L))
    u1, u2, u3 = units
    rows = (_cross(u2, u3), _cross(u3, u1), _cross(u1, u2))
    det = u1[0] * rows[0][0] + u1[1] * rows[0][1] + u1[2] * rows[0][2]
    frob2 = sum(c0 * c0 + c1 * c1 + c2 * c2 for c0, c1, c2 in rows)
    inv_norm = math.sqrt(frob2) / abs(det) if det else math.inf
    cond = math.sqrt(3.0) * inv_norm
    if not cond <= rp.cond_max:
        raise ReferenceModelError(
            f"t = {t:.6g} s: wrench matrix W at x_rg = {list(x)} m is singular or "
            f"ill-conditioned (cond(W) = {cond:.4g} > cond_max = {rp.cond_max:.4g})")
    fe = rp.f_ext
    w0, w1, w2 = m * a[0] - fe[0], m * a[1] - fe[1], m * a[2] - fe[2] + m * g
    tau = [(row[0] * w0 + row[1] * w1 + row[2] * w2) / det for row in rows]
    i_min = min(range(3), key=tau.__getitem__)
    if tau[i_min] < rp.tau_min:
        raise ReferenceModelError(
            f"t = {t:.6g} s: required tension tau_rg[{i_min + 1}] = {tau[i_min]:.6g} N is below "
            f"tau_min = {rp.tau_min:.6g} N at x_rg = {list(x)} m (a cable would have to push)")
    # d(W tau)/dt = m jerk  =>  W dtau/dt = m jerk - dW/dt tau, with
    # du_i/dt = -(v - u_i (u_i . v)) / L_i.
    proj = [u[0] * v[0] + u[1] * v[1] + u[2] * v[2] for u in units]
    c0 = c1 = c2 = 0.0
    for u, pr, L, t_i in zip(units, proj, lengths, tau):
        k = t_i / L
        c0 += k * (v[0] - u[0] * pr)
        c1 += k * (v[1] - u[1] * pr)
        c2 += k * (v[2] - u[2] * pr)
    c0, c1, c2 = m * jerk[0] + c0, m * jerk[1] + c1, m * jerk[2] + c2
    tau_rate = [(row[0] * c0 + row[1] * c1 + row[2] * c2) / det for row in rows]
    lengths = np.array(lengths)
    l_rate = -np.array(proj)
    r = np.array(r)
    tau = np.array(tau)
    return FeedForward(t=t, x=np.array(x), v=np.array(v), lengths=lengths, length_rates=l_rate,
                       tau=tau, tau_rate=np.array(tau_rate), zeta=r * tau,
                       q_rg=np.array(q0) + (np.array(l0) - lengths) / r, qd_rg=-l_rate / r)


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


def predictor_initial_state(rp: ReferenceParams, t0: float = 0.0) -> np.ndarray:
    """Predictor at rest: winches at the elasto-static q_ref(t0), EE at static equilibrium."""
    ff = feed_forward(t0, rp)
    q_es, _ = elasto_static_reference(ff, rp.robot)
    z = np.zeros(PREDICTOR_STATES)
    z[:N_STATES] = rest_state(q_es, rp.robot, rp.f_ext)
    return z


def predictor_step(t: float, z: np.ndarray, h: float, rp: ReferenceParams,
                   ff: FeedForward | None = None) -> np.ndarray:
    """Advance the closed-loop predictor from t to t + h.

    Its PID copy sees its plant copy at t and holds its torque over the step, as the real
    loop does under Gauss-Seidel coupling. ``ff`` is the feed-forward at t, if already known.
    """
    ff = feed_forward(t, rp) if ff is None else ff
    q_es, qd_es = elasto_static_reference(ff, rp.robot)
    y, integral = z[:N_STATES], z[N_STATES:]
    e, e_rate = q_es - y[Q], qd_es - y[QD]
    zeta = pid_output(e, e_rate, integral, ff.zeta, rp.gains)
    u = np.concatenate([zeta, rp.f_ext])
    out = np.empty(PREDICTOR_STATES)
    out[:N_STATES] = integrate_plant(t, y, h, u, rp.robot, rp.h_max)
    out[N_STATES:] = pid_integrate(e, e_rate, integral, ff.zeta, rp.gains, h)
    return out


# --- open-loop elasto-dynamic model ----------------------------------------------------------
#: Open-loop state: EE position (3) and velocity (3).
OPEN_LOOP_STATES = 6


def _open_loop_floats(t, s, f_ext, P, helix_params):
    x_rg, v_rg = helix_floats(t, helix_params)[:2]
    b = P[0]
    l_u, lu_rate = [], []
    for i in range(3):
        d = (b[i][0] - x_rg[0], b[i][1] - x_rg[1], b[i][2] - x_rg[2])
        L = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        l_u.append(L)
        lu_rate.append(-(d[0] * v_rg[0] + d[1] * v_rg[1] + d[2] * v_rg[2]) / L)
    a, tau = _ee_floats(s[0:3], s[3:6], l_u, lu_rate, f_ext, P)
    return [s[3], s[4], s[5], a[0], a[1], a[2]], tau


def open_loop_initial_state(rp: ReferenceParams, t0: float = 0.0) -> np.ndarray:
    """Open-loop model at rest: EE at the static equilibrium of the cable lengths l_rg(t0)."""
    ff = feed_forward(t0, rp)
    s = np.zeros(OPEN_LOOP_STATES)
    s[0:3] = static_equilibrium(ff.lengths, rp.robot, rp.f_ext)
    return s


def open_loop_step(t: float, s: np.ndarray, h: float, rp: ReferenceParams) -> np.ndarray:
    """Advance the open-loop elasto-dynamic model from t to t + h (RK4, substeps <= h_max)."""
    f_ext, P, hp = rp.f_ext.tolist(), rp.robot.floats, rp.helix
    return np.array(integrate_floats(lambda t, z: _open_loop_floats(t, z, f_ext, P, hp)[0], t,
                                     np.asarray(s, dtype=float).tolist(), h, rp.h_max))


# --- dispatch -------------------------------------------------------------------------------
def initial_model_state(model: int, rp: ReferenceParams, t0: float = 0.0) -> np.ndarray:
    """Internal state of the selected reference model at rest at t0 (empty for the static ones)."""
    if model == ELASTO_DYNAMIC:
        return predictor_initial_state(rp, t0)
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        return open_loop_initial_state(rp, t0)
    return np.zeros(0)


def step_model_state(model: int, t: float, z: np.ndarray, h: float,
                     rp: ReferenceParams, ff: FeedForward | None = None) -> np.ndarray:
    """Advance the internal state of the selected reference model from t to t + h.

    ``ff`` is the feed-forward at t, if already known (it saves recomputing it).
    """
    if model == ELASTO_DYNAMIC:
        return predictor_step(t, z, h, rp, ff)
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
