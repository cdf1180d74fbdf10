"""Feed-forward and the reference models of paper §2 (docs/model.md).

- rigid (paper §2.1): q_ref = q_rg, the winch angles of the rigid inverse geometric model;
- elasto-static (paper §2.2, eqs. 5-6): q_ref = q_rg + dl_es / r, with dl_es the static
  elongation under the rigid-model tension tau_rg;
- elasto-dynamic, closed-loop predictor (the reading of docs/model.md): an internal copy of the
  complete CDPR model and of the PID, driven by zeta_rg and tracking the elasto-static
  reference, predicts the EE pose x_ed; q_ref = q_rg + (dl_es + L(x_ed) - L(x_rg)) / r;
- elasto-dynamic, open-loop (the literal reading of eqs. 7-9): the EE on elastic cables whose
  unstretched lengths follow l_rg(t) = L(x_rg(t)); q_ref = q_rg + (L(x_ed) - l_rg) / r.

Both elasto-dynamic variants start from static equilibrium and run causally: the state at
t + h depends on the trajectory up to t + h only. Everything runs on plain floats.

Beyond the paper, ``winch_feedforward`` adds the winches' inverse dynamics to the feed-forward
of eq. 2: zeta_ff = r tau_rg + J qdd_ref + f_v qd_ref (:func:`feedforward_torque`), with the
exact rate and acceleration of whichever q_ref the model gives (:func:`reference_acceleration`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from .geometry import cable_vectors, cross, dot, length_accels, length_rates
from .params import HelixParams, PidGains, RobotParams, vector
from .pid import pid_integrate, pid_output
from .plant import N_STATES, QD, Q, V, X, ee_acceleration, integrate, plant_rhs, rest_state, static_equilibrium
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
    f_ext : tuple of 3 floats
        External force w_e on the EE [N].
    h_max : float
        Largest internal RK4 step of the predictors [s].
    cond_max : float
        Largest accepted condition number of the wrench matrix.
    tau_min : float
        Smallest accepted rigid-model tension [N].
    winch_feedforward : bool
        Add the winches' inverse dynamics J qdd_ref + f_v qd_ref to the feed-forward of eq. 2
        (beyond the paper); also in the predictor's copy of the PID.
    """

    robot: RobotParams = field(default_factory=RobotParams)
    helix: HelixParams = field(default_factory=HelixParams)
    gains: PidGains = field(default_factory=PidGains)
    f_ext: tuple = (0.0, 0.0, 0.0)
    h_max: float = 1e-3
    cond_max: float = 1e3
    tau_min: float = 0.0
    winch_feedforward: bool = False

    def __post_init__(self):
        object.__setattr__(self, "f_ext", vector(self.f_ext, 3, "f_ext"))
        object.__setattr__(self, "winch_feedforward", bool(self.winch_feedforward))
        for name in ("h_max", "cond_max", "tau_min"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = self.robot.problems() + self.helix.problems() + self.gains.problems()
        if not math.isfinite(self.h_max) or self.h_max <= 0.0:
            out.append(f"h_max = {self.h_max!r} s is out of range: must be finite and > 0")
        if not self.cond_max > 1.0:
            out.append(f"cond_max = {self.cond_max!r} is out of range: must be > 1")
        if not math.isfinite(self.tau_min) or self.tau_min < 0.0:
            out.append(f"tau_min = {self.tau_min!r} N is out of range: must be finite and >= 0")
        if not all(math.isfinite(f) for f in self.f_ext):
            out.append(f"f_ext = {list(self.f_ext)!r} N must be finite")
        return out


class FeedForward(NamedTuple):
    """Rigid inverse dynamics at one instant (paper eq. 2) and its time derivatives.

    Every vector field is a tuple of three floats. The second derivatives (the last four
    fields) are computed only when the winch feed-forward needs them, and are None otherwise.
    """

    t: float
    x: tuple  # desired EE position x_rg [m]
    v: tuple  # desired EE velocity [m/s]
    lengths: tuple  # L(x_rg) [m]
    length_rates: tuple  # dL/dt [m/s]
    tau: tuple  # tau_rg [N]
    tau_rate: tuple  # dtau_rg/dt [N/s]
    zeta: tuple  # zeta_rg = r tau_rg [N m]
    q_rg: tuple  # rigid-model winch angle [rad]
    qd_rg: tuple  # its rate [rad/s]
    tau_per_kg: tuple  # phi = W^-1 (a_rg + g e_z), tension per kg of payload [N/kg]
    tau_wrench: tuple  # psi = -W^-1 w_e, tension that balances the external force [N]
    accel_gain: tuple  # W^-1 W^-T (3 rows): tension per kg per unit length acceleration [1]
    a: tuple | None = None  # desired EE acceleration [m/s^2]
    length_accels: tuple | None = None  # d2L/dt2 [m/s^2]
    tau_accel: tuple | None = None  # d2tau_rg/dt2 [N/s^2]
    qdd_rg: tuple | None = None  # rigid-model winch acceleration [rad/s^2]


def _inverse_wrench(t: float, x, units, cond_max: float) -> tuple[tuple, float]:
    """(rows, det): W^-1 = rows / det, its rows u_j x u_k; an error when cond_F(W) > cond_max."""
    u1, u2, u3 = units
    rows = row0, row1, row2 = (cross(u2, u3), cross(u3, u1), cross(u1, u2))
    det = dot(u1, row0)
    frob2 = dot(row0, row0) + dot(row1, row1) + dot(row2, row2)
    inv_norm = math.sqrt(frob2) / abs(det) if det else math.inf
    cond = math.sqrt(3.0) * inv_norm
    if not cond <= cond_max:
        raise ReferenceModelError(
            f"t = {t:.6g} s: wrench matrix W at x_rg = {list(x)} m is singular or "
            f"ill-conditioned (cond(W) = {cond:.4g} > cond_max = {cond_max:.4g})")
    return rows, det


def _tensions(t: float, x, a, rows, det: float, rp: ReferenceParams) -> tuple:
    """tau_rg = W^-1 (m a_rg - w_g - w_e); an error when one is below tau_min."""
    p, fe = rp.robot, rp.f_ext
    m = p.mass
    wrench = (m * a[0] - fe[0], m * a[1] - fe[1], m * a[2] - fe[2] + m * p.gravity)
    row0, row1, row2 = rows
    tau = (dot(row0, wrench) / det, dot(row1, wrench) / det, dot(row2, wrench) / det)
    if min(tau) < rp.tau_min:
        i_min = min(range(3), key=tau.__getitem__)
        raise ReferenceModelError(
            f"t = {t:.6g} s: required tension tau_rg[{i_min + 1}] = {tau[i_min]:.6g} N is below "
            f"tau_min = {rp.tau_min:.6g} N at x_rg = {list(x)} m (a cable would have to push)")
    return tau


def _tension_parts(a, rows, det: float, rp: ReferenceParams) -> tuple[tuple, tuple, tuple]:
    """What the payload estimator regresses on (docs/estimator.md).

    phi = W^-1 (a_rg + g e_z) [N/kg], the tension per kilogram of payload, and
    psi = -W^-1 w_e [N], so that tau_rg = m phi + psi; and M = W^-1 W^-T, which turns the
    cable-length accelerations of an EE off the path into tension per kilogram: at
    x = x_rg + dx, dL = -W^T dx, so W^-1 (x'' + g e_z) = phi - M dL''.
    """
    g, fe = rp.robot.gravity, rp.f_ext
    per_kg = (a[0], a[1], a[2] + g)
    det2 = det * det
    return (tuple(dot(row, per_kg) / det for row in rows),
            tuple(-dot(row, fe) / det for row in rows),
            tuple(tuple(dot(ri, rj) / det2 for rj in rows) for ri in rows))


def _tension_rate(rows, det: float, units, lengths, l_rate, tau, v, jerk, m: float) -> tuple:
    """dtau_rg/dt from d(W tau)/dt = m jerk: W dtau/dt = m jerk - dW/dt tau, with
    du_i/dt = -(v - u_i (u_i . v)) / L_i."""
    c0 = c1 = c2 = 0.0
    for u, dL, L, t_i in zip(units, l_rate, lengths, tau):
        k = t_i / L
        c0 += k * (v[0] + u[0] * dL)
        c1 += k * (v[1] + u[1] * dL)
        c2 += k * (v[2] + u[2] * dL)
    c = (m * jerk[0] + c0, m * jerk[1] + c1, m * jerk[2] + c2)
    row0, row1, row2 = rows
    return (dot(row0, c) / det, dot(row1, c) / det, dot(row2, c) / det)


def _tension_accel(rows, det: float, units, lengths, l_rate, l_acc, tau, tau_rate, v, a,
                   snap, m: float) -> tuple:
    """d2tau_rg/dt2 from W d2tau/dt2 = m snap - sum_i (d2u_i/dt2 tau_i + 2 du_i/dt dtau_i/dt)."""
    s = [m * c for c in snap]
    for u, L, dL, ddL, t_i, dt_i in zip(units, lengths, l_rate, l_acc, tau, tau_rate):
        du = [-(v[k] + u[k] * dL) / L for k in range(3)]
        for k in range(3):
            ddu = -(a[k] + 2.0 * du[k] * dL + u[k] * ddL) / L
            s[k] -= ddu * t_i + 2.0 * du[k] * dt_i
    return tuple(dot(row, s) / det for row in rows)


def feed_forward(t: float, rp: ReferenceParams) -> FeedForward:
    """Rigid inverse dynamics tau_rg = W^-1 (m a_rg - w_g - w_e) along the helix (paper eq. 2).

    W^-1 is formed explicitly from cross products of the unit vectors (its rows are
    u_j x u_k / det W), and the condition number is the Frobenius one,
    cond_F(W) = ||W||_F ||W^-1||_F = sqrt(3) ||W^-1||_F, an upper bound of the 2-norm one.

    The rate follows from d(W tau)/dt = m jerk. With ``rp.winch_feedforward`` the second
    derivatives are added, from d2(W tau)/dt2 = m snap (the helix's 4th derivative):
    W d2tau/dt2 = m snap - sum_i (d2u_i/dt2 tau_i + 2 du_i/dt dtau_i/dt), where
    du_i/dt = -(v + u_i dL_i/dt) / L_i and d2u_i/dt2 = -(a + 2 du_i/dt dL_i/dt + u_i d2L_i/dt2) / L_i
    (both from u_i L_i = b_i - x), and d2q_rg/dt2 = -(d2L/dt2) / r.

    Raises
    ------
    ReferenceModelError
        If W is singular or ill-conditioned (cond_F(W) > cond_max), or a required tension is
        below tau_min (a cable would have to push).
    """
    p = rp.robot
    m, r = p.mass, p.r
    second = rp.winch_feedforward
    x, v, a, jerk, *snap = helix(t, rp.helix, 4 if second else 3)
    lengths, units = cable_vectors(x, p.b)
    rows, det = _inverse_wrench(t, x, units, rp.cond_max)
    tau = _tensions(t, x, a, rows, det, rp)
    l_rate = length_rates(units, v)
    tau_rate = _tension_rate(rows, det, units, lengths, l_rate, tau, v, jerk, m)
    q0, l0 = p.q0, p.l0
    per_kg, wrench, accel_gain = _tension_parts(a, rows, det, rp)
    ff = FeedForward(
        t=t, x=x, v=v, lengths=lengths, length_rates=l_rate, tau=tau, tau_rate=tau_rate,
        zeta=(r[0] * tau[0], r[1] * tau[1], r[2] * tau[2]),
        q_rg=(q0[0] + (l0[0] - lengths[0]) / r[0], q0[1] + (l0[1] - lengths[1]) / r[1],
              q0[2] + (l0[2] - lengths[2]) / r[2]),
        qd_rg=(-l_rate[0] / r[0], -l_rate[1] / r[1], -l_rate[2] / r[2]),
        tau_per_kg=per_kg, tau_wrench=wrench, accel_gain=accel_gain)
    if not second:
        return ff
    l_acc = length_accels(lengths, units, v, a)
    tau_accel = _tension_accel(rows, det, units, lengths, l_rate, l_acc, tau, tau_rate, v, a,
                               snap[0], m)
    return ff._replace(a=a, length_accels=l_acc, tau_accel=tau_accel,
                       qdd_rg=tuple(-l_acc[i] / r[i] for i in range(3)))


def elasto_static_reference(ff: FeedForward, p: RobotParams) -> tuple[tuple, tuple]:
    """Elasto-static reference (paper eqs. 5-6): wind in the static elongation.

    The elongation solves tau_rg = ES dl / (l_u + dl) with the stretched length l_u + dl equal
    to L(x_rg), so dl_es = tau_rg L(x_rg) / ES, and the EE on massless elastic cables lands
    exactly on x_rg.

    Returns
    -------
    q_ref : tuple of 3 floats
        Reference winch angle [rad].
    qd_ref : tuple of 3 floats
        Its rate [rad/s].
    """
    es, r = p.es, p.r
    q, qd = [], []
    for i in range(3):
        dl = ff.tau[i] * ff.lengths[i] / es
        dl_rate = (ff.tau_rate[i] * ff.lengths[i] + ff.tau[i] * ff.length_rates[i]) / es
        q.append(ff.q_rg[i] + dl / r[i])
        qd.append(ff.qd_rg[i] + dl_rate / r[i])
    return tuple(q), tuple(qd)


def elasto_static_acceleration(ff: FeedForward, p: RobotParams) -> tuple:
    """Second derivative of the elasto-static reference of :func:`elasto_static_reference`.

    d2q_es/dt2 = d2q_rg/dt2 + d2dl_es/dt2 / r, with
    d2dl_es/dt2 = (d2tau_rg/dt2 L + 2 dtau_rg/dt dL/dt + tau_rg d2L/dt2) / ES.

    Raises
    ------
    ValueError
        If ``ff`` was computed without its second derivatives (``winch_feedforward`` off).
    """
    _require_second_order(ff)
    es, r = p.es, p.r
    return tuple(ff.qdd_rg[i] + (ff.tau_accel[i] * ff.lengths[i]
                                 + 2.0 * ff.tau_rate[i] * ff.length_rates[i]
                                 + ff.tau[i] * ff.length_accels[i]) / es / r[i] for i in range(3))


def _require_second_order(ff: FeedForward) -> None:
    if ff.tau_accel is None:
        raise ValueError(f"t = {ff.t:.6g} s: the feed-forward was computed without its second "
                         "derivatives; the winch feed-forward needs ReferenceParams("
                         "winch_feedforward=True)")


def winch_feedforward_torque(ff: FeedForward, qd_ref, qdd_ref, p: RobotParams) -> tuple:
    """Feed-forward with the winches' inverse dynamics (beyond the paper's eq. 2) [N m].

    zeta_ff,i = r_i tau_rg,i + J_i qdd_ref,i + f_v,i qd_ref,i: the torque that makes a winch
    of inertia J_i and viscous friction f_v_i (J qdd = zeta - r tau - f_v qd) follow q_ref(t)
    while its cable pulls with the rigid-model tension tau_rg.
    """
    r, J, fv = p.r, p.inertia, p.friction
    return tuple(r[i] * ff.tau[i] + J[i] * qdd_ref[i] + fv[i] * qd_ref[i] for i in range(3))


def _predicted_correction_accel(ff: FeedForward, x_ed, v_ed, a_ed, p: RobotParams) -> tuple:
    """Second derivative of (L(x_ed) - L(x_rg)) / r [rad/s^2]."""
    lengths, units = cable_vectors(x_ed, p.b)
    acc = length_accels(lengths, units, v_ed, a_ed)
    return tuple((acc[i] - ff.length_accels[i]) / p.r[i] for i in range(3))


def _predicted_correction(ff: FeedForward, x_ed, v_ed, p: RobotParams) -> tuple[tuple, tuple]:
    """(L(x_ed) - L(x_rg)) / r and its rate [rad, rad/s]."""
    lengths, units = cable_vectors(x_ed, p.b)
    rates = length_rates(units, v_ed)
    return (tuple((lengths[i] - ff.lengths[i]) / p.r[i] for i in range(3)),
            tuple((rates[i] - ff.length_rates[i]) / p.r[i] for i in range(3)))


# --- closed-loop predictor -------------------------------------------------------------------
#: Predictor state: plant copy (12) followed by its PID integral (3).
PREDICTOR_STATES = N_STATES + 3


def predictor_initial_state(rp: ReferenceParams, t0: float = 0.0) -> list:
    """Predictor at rest: winches at the elasto-static q_ref(t0), EE at static equilibrium."""
    ff = feed_forward(t0, rp)
    q_es, _ = elasto_static_reference(ff, rp.robot)
    return rest_state(q_es, rp.robot, rp.f_ext) + [0.0, 0.0, 0.0]


def predictor_step(t: float, z, h: float, rp: ReferenceParams, ff: FeedForward | None = None) -> list:
    """Advance the closed-loop predictor from t to t + h.

    Its PID copy sees its plant copy at t and holds its torque over the step, as the real
    loop does under Gauss-Seidel coupling. ``ff`` is the feed-forward at t, if already known.
    """
    ff = feed_forward(t, rp) if ff is None else ff
    q_es, qd_es = elasto_static_reference(ff, rp.robot)
    # With the winch feed-forward the PID copy gets the one that belongs to the reference it
    # tracks, the elasto-static one: r tau_rg + J qdd_es + f_v qd_es.
    zeta_ff = (winch_feedforward_torque(ff, qd_es, elasto_static_acceleration(ff, rp.robot), rp.robot)
               if rp.winch_feedforward else ff.zeta)
    y, integral = z[:N_STATES], z[N_STATES:]
    q, qd = y[Q], y[QD]
    e = [q_es[i] - q[i] for i in range(3)]
    e_rate = [qd_es[i] - qd[i] for i in range(3)]
    zeta = pid_output(e, e_rate, integral, zeta_ff, rp.gains)
    y = integrate(plant_rhs, t, y, h, (*zeta, *rp.f_ext), rp.robot, rp.h_max)
    return y + list(pid_integrate(e, e_rate, integral, zeta_ff, rp.gains, h))


# --- open-loop elasto-dynamic model ----------------------------------------------------------
#: Open-loop state: EE position (3) and velocity (3).
OPEN_LOOP_STATES = 6


def open_loop_rhs(t: float, s, f_ext, rp: ReferenceParams):
    """f(t, s, u, params) of the open-loop model: the EE on cables with l_u = L(x_rg(t)).

    Returns
    -------
    ds : list of 6 floats
        Derivative of (x, v).
    tau : tuple of 3 floats
        Cable tensions [N].
    """
    x_rg, v_rg = helix(t, rp.helix)[:2]
    l_u, units = cable_vectors(x_rg, rp.robot.b)
    a, tau = ee_acceleration(s[0:3], s[3:6], l_u, length_rates(units, v_rg), f_ext, rp.robot)
    return [s[3], s[4], s[5], a[0], a[1], a[2]], tau


def open_loop_initial_state(rp: ReferenceParams, t0: float = 0.0) -> list:
    """Open-loop model at rest: EE at the static equilibrium of the cable lengths l_rg(t0)."""
    ff = feed_forward(t0, rp)
    return [*static_equilibrium(ff.lengths, rp.robot, rp.f_ext), 0.0, 0.0, 0.0]


def open_loop_step(t: float, s, h: float, rp: ReferenceParams) -> list:
    """Advance the open-loop elasto-dynamic model from t to t + h (RK4, substeps <= h_max)."""
    return integrate(open_loop_rhs, t, s, h, rp.f_ext, rp, rp.h_max)


# --- dispatch -------------------------------------------------------------------------------
def initial_model_state(model: int, rp: ReferenceParams, t0: float = 0.0) -> list:
    """Internal state of the selected reference model at rest at t0 (empty for the static ones)."""
    if model == ELASTO_DYNAMIC:
        return predictor_initial_state(rp, t0)
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        return open_loop_initial_state(rp, t0)
    return []


def step_model_state(model: int, t: float, z, h: float, rp: ReferenceParams,
                     ff: FeedForward | None = None) -> list:
    """Advance the internal state of the selected reference model from t to t + h.

    ``ff`` is the feed-forward at t, if already known (it saves recomputing it).
    """
    if model == ELASTO_DYNAMIC:
        return predictor_step(t, z, h, rp, ff)
    if model == ELASTO_DYNAMIC_OPEN_LOOP:
        return open_loop_step(t, z, h, rp)
    return list(z)


def reference_outputs(model: int, ff: FeedForward, z, p: RobotParams) -> tuple[tuple, tuple, tuple]:
    """Reference winch angle, its rate, and the model's EE pose at the instant of ``ff``.

    Returns
    -------
    q_ref : tuple of 3 floats
        Reference winch angle [rad].
    qd_ref : tuple of 3 floats
        Its rate [rad/s].
    x_model : tuple of 3 floats
        EE position the reference model expects [m] (x_rg for the static models, x_ed for
        the elasto-dynamic ones).
    """
    if model == RIGID:
        return ff.q_rg, ff.qd_rg, ff.x
    if model == ELASTO_STATIC:
        q, qd = elasto_static_reference(ff, p)
        return q, qd, ff.x
    if model in (ELASTO_DYNAMIC, ELASTO_DYNAMIC_OPEN_LOOP):
        # The predictor's EE is its plant copy's (x, v); the open-loop state is (x, v).
        x_ed, v_ed = tuple(z[X]), tuple(z[V])
        dq, dqd = _predicted_correction(ff, x_ed, v_ed, p)
        base_q, base_qd = (elasto_static_reference(ff, p) if model == ELASTO_DYNAMIC
                           else (ff.q_rg, ff.qd_rg))
        return (tuple(base_q[i] + dq[i] for i in range(3)),
                tuple(base_qd[i] + dqd[i] for i in range(3)), x_ed)
    raise ValueError(f"reference model {model!r} is not one of 0..3 {REFERENCE_MODELS}")


def reference_acceleration(model: int, ff: FeedForward, z, rp: ReferenceParams) -> tuple:
    """Exact second derivative d2q_ref/dt2 [rad/s^2] of :func:`reference_outputs`' q_ref.

    - rigid: -(d2L/dt2)(x_rg) / r, from the helix's acceleration;
    - elasto-static: that plus d2dl_es/dt2 / r (:func:`elasto_static_acceleration`, which
      needs the helix's snap through d2tau_rg/dt2);
    - elasto-dynamic (both readings): the base model's plus (d2L/dt2(x_ed) - d2L/dt2(x_rg)) / r,
      where the acceleration of x_ed is the right-hand side of the model's own state at this
      instant (plant copy or open-loop EE). It depends on positions and velocities only (the
      motor torque acts on the winches, not on the EE), so it is exact at ``ff.t``.

    ``ff`` must carry its second derivatives (``rp.winch_feedforward`` true).
    """
    _require_second_order(ff)
    p = rp.robot
    if model == RIGID:
        return ff.qdd_rg
    if model == ELASTO_STATIC:
        return elasto_static_acceleration(ff, p)
    if model == ELASTO_DYNAMIC:
        # The torque input does not enter the EE acceleration: zeros stand in for it.
        a_ed = plant_rhs(ff.t, z[:N_STATES], (0.0, 0.0, 0.0, *rp.f_ext), p)[0][3:6]
        base = elasto_static_acceleration(ff, p)
    elif model == ELASTO_DYNAMIC_OPEN_LOOP:
        a_ed = open_loop_rhs(ff.t, z, rp.f_ext, rp)[0][3:6]
        base = ff.qdd_rg
    else:
        raise ValueError(f"reference model {model!r} is not one of 0..3 {REFERENCE_MODELS}")
    dqdd = _predicted_correction_accel(ff, tuple(z[X]), tuple(z[V]), a_ed, p)
    return tuple(base[i] + dqdd[i] for i in range(3))


def feedforward_torque(model: int, ff: FeedForward, z, rp: ReferenceParams, qd_ref) -> tuple:
    """Feed-forward torque zeta_ff sent to the PID [N m].

    The paper's zeta_rg = r tau_rg (eq. 2), or, with ``rp.winch_feedforward``,
    r tau_rg + J qdd_ref + f_v qd_ref (:func:`winch_feedforward_torque`) with the q_ref of the
    chosen model, its rate ``qd_ref`` (from :func:`reference_outputs`) and its exact
    acceleration (:func:`reference_acceleration`).
    """
    if not rp.winch_feedforward:
        return ff.zeta
    return winch_feedforward_torque(ff, qd_ref, reference_acceleration(model, ff, z, rp), rp.robot)
