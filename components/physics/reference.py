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

from . import linalg
from .geometry import cable_vectors, cross, dot, length_accels, length_rates
from .model import Model
from .params import PAPER_GAINS, HelixParams, PidGains, RobotParams, vector
from .pid import pid_integrate, pid_output
from .plant import N_STATES, V, X, ee_acceleration, integrate, plant_rhs, rest_state, state_layout, static_equilibrium
from .tension import DISTRIBUTION_METHODS, distribute_tensions, mid_range_tensions
from .trajectory import helix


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
    tension_method : str
        Tension distribution of a redundant robot (N > 3), a name of
        :data:`~.tension.DISTRIBUTION_METHODS`, within the robot's [t_min, t_max]; for N = 3
        the tensions are unique and it changes nothing.
    """

    robot: RobotParams = field(default_factory=RobotParams)
    helix: HelixParams = field(default_factory=HelixParams)
    gains: PidGains = field(default_factory=PidGains)
    f_ext: tuple = (0.0, 0.0, 0.0)
    h_max: float = 1e-3
    cond_max: float = 1e3
    tau_min: float = 0.0
    winch_feedforward: bool = False
    tension_method: str = "qp"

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
        if self.gains.n != self.robot.n:
            out.append(f"the predictor's gains have {self.gains.n} elements per gain, the robot "
                       f"{self.robot.n} cables: they must have one per cable")
        if self.tension_method not in DISTRIBUTION_METHODS:
            out.append(f"tension_method = {self.tension_method!r} is unknown: allowed "
                       f"{', '.join(DISTRIBUTION_METHODS)}")
        return out


class FeedForward(NamedTuple):
    """Rigid inverse dynamics at one instant (paper eq. 2) and its time derivatives.

    Every per-cable field is a tuple of N floats (the EE's x, v, a: of three). The second
    derivatives (a, length_accels, tau_accel, qdd_rg) are computed only when the winch
    feed-forward needs them, and are None otherwise. For N > 3 the tensions are those of the
    tension distribution ``rp.tension_method`` and P = dtau/dw its derivative with respect to
    the wrench at the current active set (for N = 3, P = W^-1).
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
    tau_per_kg: tuple  # phi = P (a_rg + g e_z), tension per kg of payload [N/kg]
    tau_wrench: tuple  # psi = tau_rg - m phi (N = 3: -W^-1 w_e), the rest of the tension [N]
    accel_gain: tuple  # P (W^+)^T (N rows; N = 3: W^-1 W^-T): tension per kg per unit length acceleration [1]
    a: tuple | None = None  # desired EE acceleration [m/s^2]
    length_accels: tuple | None = None  # d2L/dt2 [m/s^2]
    tau_accel: tuple | None = None  # d2tau_rg/dt2 [N/s^2]
    qdd_rg: tuple | None = None  # rigid-model winch acceleration [rad/s^2]
    feasible: bool = True  # the distribution found tensions within [t_min, t_max]
    message: str = ""  # why not, when not feasible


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
    m, r, n = p.mass, p.r, p.n
    second = rp.winch_feedforward
    x, v, a, jerk, *snap = helix(t, rp.helix, 4 if second else 3)
    lengths, units = cable_vectors(x, p.b)
    l_rate = length_rates(units, v)
    l_acc = length_accels(lengths, units, v, a) if second else None
    feasible, message = True, ""
    if n == 3:
        rows, det = _inverse_wrench(t, x, units, rp.cond_max)
        tau = _tensions(t, x, a, rows, det, rp)
        tau_rate = _tension_rate(rows, det, units, lengths, l_rate, tau, v, jerk, m)
        per_kg, wrench, accel_gain = _tension_parts(a, rows, det, rp)
        tau_accel = (_tension_accel(rows, det, units, lengths, l_rate, l_acc, tau, tau_rate, v,
                                    a, snap[0], m) if second else None)
    else:
        dist = _distributed(t, x, v, a, jerk, snap[0] if second else None, lengths, units,
                            l_rate, l_acc, rp)
        tau, tau_rate, tau_accel = dist.tau, dist.tau_rate, dist.tau_accel
        per_kg, wrench, accel_gain = dist.per_kg, dist.wrench, dist.accel_gain
        feasible, message = dist.feasible, dist.message
    q0, l0 = p.q0, p.l0
    ff = FeedForward(
        t=t, x=x, v=v, lengths=lengths, length_rates=l_rate, tau=tau, tau_rate=tau_rate,
        zeta=tuple(r[i] * tau[i] for i in range(n)),
        q_rg=tuple(q0[i] + (l0[i] - lengths[i]) / r[i] for i in range(n)),
        qd_rg=tuple(-l_rate[i] / r[i] for i in range(n)),
        tau_per_kg=per_kg, tau_wrench=wrench, accel_gain=accel_gain, feasible=feasible,
        message=message)
    if not second:
        return ff
    return ff._replace(a=a, length_accels=l_acc, tau_accel=tau_accel,
                       qdd_rg=tuple(-l_acc[i] / r[i] for i in range(n)))


class _Distribution(NamedTuple):
    """The rigid inverse dynamics of a redundant robot at one instant (:func:`_distributed`)."""

    tau: tuple
    tau_rate: tuple
    tau_accel: tuple | None
    per_kg: tuple
    wrench: tuple
    accel_gain: tuple
    feasible: bool
    message: str


def _distributed(t: float, x, v, a, jerk, snap, lengths, units, l_rate, l_acc,
                 rp: ReferenceParams) -> _Distribution:
    """Tensions of a redundant robot (N > 3) from the tension distribution, and their derivatives.

    The distribution ``rp.tension_method`` solves W tau = w, w = m (a_rg - g) - w_e, within
    [t_min, t_max]. Its answer is that of an equality-constrained problem on its *active set*:
    the cables held at a bound B (``icf``, ``qp``: the tensions equal to a bound) keep
    tau_B, and the free cables F are the solution of W_F tau_F = w - W_B tau_B nearest to a
    target (the mid-range tensions for ``cf`` and ``icf``, 0 for ``qp``): with a multiplier
    lambda, the KKT system K (tau_F, lambda) = (target_F, w - W_B tau_B),
    K = [[I, -W_F^T], [W_F, 0]]. So, on that active set, tau = P w + c with P = dtau/dw,
    rows W_F^+ for F and 0 for B; tau_per_kg = P (a_rg + g e_z), tau_wrench = tau - m
    tau_per_kg, accel_gain = P (W^+)^T. The rates follow from differentiating the KKT system
    with W: K z' = (W_F'^T lambda, m jerk - W' tau) and
    K z'' = (W_F''^T lambda + 2 W_F'^T lambda', m snap - W'' tau - 2 W' tau'), with
    du_i/dt = -(v + u_i dL_i/dt) / L_i and d2u_i/dt2 = -(a + 2 du_i/dt dL_i/dt + u_i d2L_i/dt2) / L_i
    (tau_B' = 0).

    When no feasible tensions exist, ``cf`` and ``icf`` give their last candidate (which
    solves W tau = w) and ``qp`` the unbounded minimum-norm tensions W^+ w; ``feasible`` is
    False and ``message`` says why.

    Raises
    ------
    ReferenceModelError
        If W is ill-conditioned (cond_F(W) = ||W||_F ||W^+||_F > cond_max), no tensions make the
        wrench, or one is below tau_min.
    """
    p, fe = rp.robot, rp.f_ext
    n, m, g = p.n, p.mass, p.gravity
    W = [[u[k] for u in units] for k in range(3)]
    try:
        W_pinv = linalg.pseudo_inverse(W)  # N x 3
        cond = math.sqrt(n) * math.sqrt(sum(v * v for row in W_pinv for v in row))
    except linalg.SingularMatrixError:
        cond = math.inf
    if not cond <= rp.cond_max:
        raise ReferenceModelError(
            f"t = {t:.6g} s: wrench matrix W at x_rg = {list(x)} m is singular or "
            f"ill-conditioned (cond(W) = {cond:.4g} > cond_max = {rp.cond_max:.4g})")
    w = [m * a[0] - fe[0], m * a[1] - fe[1], m * a[2] - fe[2] + m * g]
    method = rp.tension_method
    sol = distribute_tensions(method, W, w, p.t_min, p.t_max)
    lo, hi = p.t_min, p.t_max
    if method == "qp":
        target = [0.0] * n
    else:
        target = mid_range_tensions(lo, hi)
    if not sol.feasible and method == "qp":
        tau = [sum(W_pinv[i][k] * w[k] for k in range(3)) for i in range(n)]
    else:
        tau = list(sol.tensions)
    if not all(math.isfinite(v) for v in tau):
        raise ReferenceModelError(f"t = {t:.6g} s: no cable tensions make the wrench at x_rg = "
                                  f"{list(x)} m: {sol.message}")
    fixed = set() if method == "cf" else {i for i in range(n) if tau[i] in (lo[i], hi[i])}
    free = [i for i in range(n) if i not in fixed]
    if min(tau) < rp.tau_min:
        i_min = min(range(n), key=tau.__getitem__)
        raise ReferenceModelError(
            f"t = {t:.6g} s: required tension tau_rg[{i_min + 1}] = {tau[i_min]:.6g} N is below "
            f"tau_min = {rp.tau_min:.6g} N at x_rg = {list(x)} m (a cable would have to push)")
    nf = len(free)
    W_F = [[W[k][i] for i in free] for k in range(3)]
    K = [[0.0] * (nf + 3) for _ in range(nf + 3)]
    for a_, i in enumerate(free):
        K[a_][a_] = 1.0
        for k in range(3):
            K[a_][nf + k] = -W_F[k][a_]
            K[nf + k][a_] = W_F[k][a_]
    try:
        lu, perm = linalg.lu_factor(K)
    except linalg.SingularMatrixError:
        raise ReferenceModelError(
            f"t = {t:.6g} s: the {nf} cables off their bounds at x_rg = {list(x)} m cannot make "
            "the wrench alone (their structure matrix has rank < 3)") from None
    rhs0 = [target[i] for i in free] + [w[k] - sum(W[k][j] * tau[j] for j in fixed)
                                         for k in range(3)]
    lam = linalg.lu_solve(lu, perm, rhs0)[nf:]
    # P: rows of W_F^+ for the free cables (the t-part of K^-1 [0; I]), 0 for the fixed ones.
    P = [[0.0] * 3 for _ in range(n)]
    for k in range(3):
        col = linalg.lu_solve(lu, perm, [0.0] * nf + [1.0 if c == k else 0.0 for c in range(3)])
        for a_, i in enumerate(free):
            P[i][k] = col[a_]
    per_kg_w = (a[0], a[1], a[2] + g)
    per_kg = tuple(dot(P[i], per_kg_w) for i in range(n))
    wrench = tuple(tau[i] - m * per_kg[i] for i in range(n))
    accel_gain = tuple(tuple(dot(P[i], W_pinv[j]) for j in range(n)) for i in range(n))
    du = [[-(v[k] + u[k] * dL) / L for k in range(3)] for u, dL, L in zip(units, l_rate, lengths)]

    def rates(dcols, first, second):
        """(tau', lambda') of K z' = (dW_F^T lambda + first, second - dW tau)."""
        top = [dot(dcols[i], lam) + f for i, f in zip(free, first)]
        bottom = [second[k] - sum(dcols[i][k] * tau[i] for i in range(n)) for k in range(3)]
        z = linalg.lu_solve(lu, perm, top + bottom)
        out = [0.0] * n
        for a_, i in enumerate(free):
            out[i] = z[a_]
        return out, z[nf:]

    tau_rate, lam_rate = rates(du, [0.0] * nf, [m * c for c in jerk])
    tau_accel = None
    if snap is not None:
        ddu = [[-(a[k] + 2.0 * du_i[k] * dL + u[k] * ddL) / L for k in range(3)]
               for u, du_i, dL, ddL, L in zip(units, du, l_rate, l_acc, lengths)]
        first = [2.0 * dot(du[i], lam_rate) for i in free]
        second = [m * snap[k] - 2.0 * sum(du[i][k] * tau_rate[i] for i in range(n))
                  for k in range(3)]
        tau_accel = tuple(rates(ddu, first, second)[0])
    return _Distribution(tuple(tau), tuple(tau_rate), tau_accel, per_kg, wrench, accel_gain,
                         sol.feasible, sol.message)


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
    for i in range(p.n):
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
                                 + ff.tau[i] * ff.length_accels[i]) / es / r[i] for i in range(p.n))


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
    return tuple(r[i] * ff.tau[i] + J[i] * qdd_ref[i] + fv[i] * qd_ref[i] for i in range(p.n))


def _predicted_correction_accel(ff: FeedForward, x_ed, v_ed, a_ed, p: RobotParams) -> tuple:
    """Second derivative of (L(x_ed) - L(x_rg)) / r [rad/s^2]."""
    lengths, units = cable_vectors(x_ed, p.b)
    acc = length_accels(lengths, units, v_ed, a_ed)
    return tuple((acc[i] - ff.length_accels[i]) / p.r[i] for i in range(p.n))


def _predicted_correction(ff: FeedForward, x_ed, v_ed, p: RobotParams) -> tuple[tuple, tuple]:
    """(L(x_ed) - L(x_rg)) / r and its rate [rad, rad/s]."""
    lengths, units = cable_vectors(x_ed, p.b)
    rates = length_rates(units, v_ed)
    return (tuple((lengths[i] - ff.lengths[i]) / p.r[i] for i in range(p.n)),
            tuple((rates[i] - ff.length_rates[i]) / p.r[i] for i in range(p.n)))


# --- closed-loop predictor -------------------------------------------------------------------
#: Predictor state of the paper robot: plant copy (12) followed by its PID integral (3); for
#: N cables, 6 + 2N followed by N.
PREDICTOR_STATES = N_STATES + 3


def predictor_initial_state(rp: ReferenceParams, t0: float = 0.0) -> list:
    """Predictor at rest: winches at the elasto-static q_ref(t0), EE at static equilibrium."""
    ff = feed_forward(t0, rp)
    q_es, _ = elasto_static_reference(ff, rp.robot)
    return rest_state(q_es, rp.robot, rp.f_ext) + [0.0] * rp.robot.n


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
    n = rp.robot.n
    layout = state_layout(n)
    y, integral = z[:layout.size], z[layout.size:]
    q, qd = y[layout.q], y[layout.qd]
    e = [q_es[i] - q[i] for i in range(n)]
    e_rate = [qd_es[i] - qd[i] for i in range(n)]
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
    tau : tuple of N floats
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


# --- the reference models: one class each, in one registry -----------------------------------
class ReferenceState(NamedTuple):
    """State of a reference model: the time and the model's internal state (the predictor's
    plant copy and PID integral, the open-loop EE's position and velocity, nothing for the
    static models)."""

    time: float
    internal: list


class ReferenceModel(Model):
    """A reference model of paper §2: how q_ref follows from the rigid feed-forward.

    A subclass is one model: registered with :func:`reference_model` (its name and place in
    :data:`REFERENCE_MODELS`, the FMU's enumeration), it says what the model is (the class
    attributes) and fills in the model-specific hooks; the base gives the :class:`.model.Model`
    interface (state: :class:`ReferenceState`; no inputs: the estimates enter through the
    parameters) and the winch feed-forward.

    Class attributes
    ----------------
    name : str
        Name in the registry (the FMU's enumeration item, the scenario's ``model``).
    description : str
        One line for the FMU's enumeration item.
    label : str
        Label in the figures.
    gains : tuple of 3 floats
        The paper's PID gains (Kp, Ki, Kd) for this model (from :data:`.params.PAPER_GAINS`).
    paper : dict or None
        What the paper gives for this model (Fig. 4 / §3.3): RMS of ||delta p|| [mm].
    independent : dict or None
        An independent implementation's numbers (docs/model.md, "Independent numbers").
    """

    name = ""
    description = ""
    label = ""
    gains: tuple = PAPER_GAINS["rigid"]
    paper: dict | None = None
    independent: dict | None = None

    def __init__(self, params: ReferenceParams):
        super().__init__(params)

    # --- hooks -------------------------------------------------------------------------------
    def initial_internal(self, t0: float) -> list:
        """Internal state at rest at t0 (empty for the static models)."""
        return []

    def advance_internal(self, t: float, z, h: float, ff: FeedForward) -> list:
        """The internal state at t + h; ``ff`` is the feed-forward at t."""
        return list(z)

    def reference(self, ff: FeedForward, z) -> tuple[tuple, tuple, tuple]:
        """(q_ref, qd_ref, x_model) at the instant of ``ff`` (see :func:`reference_outputs`)."""
        raise NotImplementedError

    def acceleration(self, ff: FeedForward, z) -> tuple:
        """d2q_ref/dt2 at the instant of ``ff`` (``ff`` with its second derivatives)."""
        raise NotImplementedError

    # --- shared ------------------------------------------------------------------------------
    def torque(self, ff: FeedForward, z, qd_ref) -> tuple:
        """Feed-forward torque zeta_ff (see :func:`feedforward_torque`)."""
        rp = self.params
        if not rp.winch_feedforward:
            return ff.zeta
        _require_second_order(ff)
        return winch_feedforward_torque(ff, qd_ref, self.acceleration(ff, z), rp.robot)

    # --- the Model interface -----------------------------------------------------------------
    def initial_state(self, inputs=None, t0: float = 0.0) -> ReferenceState:
        """The model at rest at t0."""
        return ReferenceState(t0, self.initial_internal(t0))

    def advance(self, state: ReferenceState, time: float, step: float, inputs=None,
                ff: FeedForward | None = None) -> ReferenceState:
        """The state ``step`` seconds after ``time``; ``ff``: the feed-forward at ``time``."""
        ff = feed_forward(time, self.params) if ff is None else ff
        return ReferenceState(time + step, self.advance_internal(time, state.internal, step, ff))

    def outputs(self, state: ReferenceState, inputs=None, ff: FeedForward | None = None) -> dict:
        """The reference's outputs at ``state``: the FMU's output names (``ff``: the
        feed-forward at ``state.time``, if known), plus ``feed_forward``."""
        ff = feed_forward(state.time, self.params) if ff is None else ff
        q_ref, qd_ref, x_model = self.reference(ff, state.internal)
        return {"x_rg": ff.x, "v_rg": ff.v, "zeta_rg": self.torque(ff, state.internal, qd_ref),
                "tau_rg": ff.tau, "q_ref": q_ref, "qd_ref": qd_ref, "x_model": x_model,
                "tau_per_kg": ff.tau_per_kg, "tau_wrench": ff.tau_wrench,
                "tau_accel_gain": [v for row in ff.accel_gain for v in row],
                "tensions_feasible": ff.feasible, "feed_forward": ff}

    def pack(self, state: ReferenceState):
        return {"time": state.time, "z": list(state.internal)}

    def unpack(self, saved) -> ReferenceState:
        return ReferenceState(float(saved["time"]), list(saved["z"]))


#: The reference models by name, in the order of the FMU's enumeration: name -> class.
MODELS: dict[str, type[ReferenceModel]] = {}


def reference_model(name: str):
    """Register the decorated :class:`ReferenceModel` subclass under ``name`` (next value)."""
    def register(cls):
        if name in MODELS:
            raise ValueError(f"reference model {name!r} is registered twice")
        cls.name = name
        cls.index = len(MODELS)
        MODELS[name] = cls
        return cls
    return register


@reference_model("rigid")
class RigidModel(ReferenceModel):
    """q_ref = q_rg (paper §2.1)."""

    description = "rigid model: q_ref = q_rg (paper §2.1)"
    label = "rigid"
    gains = PAPER_GAINS["rigid"]
    paper = {"rms_norm_mm": 8.27}
    independent = {"rms_norm_mm": 8.56, "rms_z_mm": 8.17}

    def reference(self, ff, z):
        return ff.q_rg, ff.qd_rg, ff.x

    def acceleration(self, ff, z):
        return ff.qdd_rg


@reference_model("elasto_static")
class ElastoStaticModel(ReferenceModel):
    """q_ref = q_rg + dl_es / r (paper eqs. 5-6)."""

    description = "elasto-static model: q_ref = q_rg + dl_es / r (paper eqs. 5-6)"
    label = "elasto-static"
    gains = PAPER_GAINS["elasto_static"]
    paper = {"rms_norm_mm": 1.41}
    independent = {"rms_norm_mm": 1.43, "rms_z_mm": 0.16}

    def reference(self, ff, z):
        q, qd = elasto_static_reference(ff, self.params.robot)
        return q, qd, ff.x

    def acceleration(self, ff, z):
        return elasto_static_acceleration(ff, self.params.robot)


class _ElastoDynamic(ReferenceModel):
    """Base of the elasto-dynamic readings: q_ref = base + (L(x_ed) - L(x_rg)) / r."""

    gains = PAPER_GAINS["elasto_dynamic"]

    def base(self, ff):
        """(q, qd) of the model the correction is added to."""
        raise NotImplementedError

    def base_acceleration(self, ff):
        raise NotImplementedError

    def ee_acceleration(self, ff, z):
        """Acceleration of x_ed at the instant of ``ff``."""
        raise NotImplementedError

    def reference(self, ff, z):
        # The predictor's EE is its plant copy's (x, v); the open-loop state is (x, v).
        p = self.params.robot
        x_ed, v_ed = tuple(z[X]), tuple(z[V])
        dq, dqd = _predicted_correction(ff, x_ed, v_ed, p)
        base_q, base_qd = self.base(ff)
        return (tuple(base_q[i] + dq[i] for i in range(p.n)),
                tuple(base_qd[i] + dqd[i] for i in range(p.n)), x_ed)

    def acceleration(self, ff, z):
        p = self.params.robot
        base = self.base_acceleration(ff)
        dqdd = _predicted_correction_accel(ff, tuple(z[X]), tuple(z[V]),
                                           self.ee_acceleration(ff, z), p)
        return tuple(base[i] + dqdd[i] for i in range(p.n))


@reference_model("elasto_dynamic")
class ElastoDynamicModel(_ElastoDynamic):
    """Closed-loop predictor: a copy of the plant and of the PID predicts x_ed."""

    description = ("elasto-dynamic model, closed-loop predictor: a copy of the plant and "
                   "of the PID, driven by zeta_rg, predicts x_ed (paper eqs. 7-9)")
    label = "elasto-dynamic (predictor)"
    paper = {"rms_norm_mm": 0.31}
    independent = {"rms_norm_mm": 0.46, "rms_z_mm": 0.08}

    def initial_internal(self, t0):
        return predictor_initial_state(self.params, t0)

    def advance_internal(self, t, z, h, ff):
        return predictor_step(t, z, h, self.params, ff)

    def base(self, ff):
        return elasto_static_reference(ff, self.params.robot)

    def base_acceleration(self, ff):
        return elasto_static_acceleration(ff, self.params.robot)

    def ee_acceleration(self, ff, z):
        rp = self.params
        n = rp.robot.n
        # The torque input does not enter the EE acceleration: zeros stand in for it.
        return plant_rhs(ff.t, z[:state_layout(n).size], ((0.0,) * n + tuple(rp.f_ext)),
                         rp.robot)[0][3:6]


@reference_model("elasto_dynamic_open_loop")
class OpenLoopModel(_ElastoDynamic):
    """The EE on elastic cables whose unstretched lengths follow the rigid model."""

    description = ("elasto-dynamic model, open loop: the EE on elastic cables whose "
                   "unstretched lengths follow the rigid model (eqs. 7-9 read literally)")
    label = "elasto-dynamic (open-loop)"
    independent = {"rms_norm_mm": 2.12, "rms_z_mm": 0.25}

    def initial_internal(self, t0):
        return open_loop_initial_state(self.params, t0)

    def advance_internal(self, t, z, h, ff):
        return open_loop_step(t, z, h, self.params)

    def base(self, ff):
        return ff.q_rg, ff.qd_rg

    def base_acceleration(self, ff):
        return ff.qdd_rg

    def ee_acceleration(self, ff, z):
        return open_loop_rhs(ff.t, z, self.params.f_ext, self.params)[0][3:6]


#: Names of the reference models, in the order of the FMU's enumeration (values 0, 1, ...).
REFERENCE_MODELS = tuple(MODELS)
RIGID, ELASTO_STATIC, ELASTO_DYNAMIC, ELASTO_DYNAMIC_OPEN_LOOP = (
    MODELS[name].index for name in ("rigid", "elasto_static", "elasto_dynamic",
                                    "elasto_dynamic_open_loop"))


def model_class(model: int | str) -> type[ReferenceModel]:
    """The class of a reference model given by name or by enumeration value."""
    if isinstance(model, str) and model in MODELS:
        return MODELS[model]
    if not isinstance(model, str) and model in range(len(REFERENCE_MODELS)):
        return MODELS[REFERENCE_MODELS[model]]
    raise ValueError(f"reference model {model!r} is not one of 0..{len(MODELS) - 1} "
                     f"{REFERENCE_MODELS}")


# --- function interface (by enumeration value), for callers that hold the parts ------------
def initial_model_state(model: int, rp: ReferenceParams, t0: float = 0.0) -> list:
    """Internal state of the selected reference model at rest at t0 (empty for the static ones)."""
    return model_class(model)(rp).initial_internal(t0)


def step_model_state(model: int, t: float, z, h: float, rp: ReferenceParams,
                     ff: FeedForward | None = None) -> list:
    """Advance the internal state of the selected reference model from t to t + h.

    ``ff`` is the feed-forward at t, if already known (it saves recomputing it).
    """
    cls = model_class(model)
    if cls.advance_internal is ReferenceModel.advance_internal:
        return list(z)
    return cls(rp).advance_internal(t, z, h, feed_forward(t, rp) if ff is None else ff)


def reference_outputs(model: int, ff: FeedForward, z, p: RobotParams) -> tuple[tuple, tuple, tuple]:
    """Reference winch angle, its rate, and the model's EE pose at the instant of ``ff``.

    Returns
    -------
    q_ref : tuple of N floats
        Reference winch angle [rad].
    qd_ref : tuple of N floats
        Its rate [rad/s].
    x_model : tuple of 3 floats
        EE position the reference model expects [m] (x_rg for the static models, x_ed for
        the elasto-dynamic ones).
    """
    gains = PidGains(0.0, 0.0, 0.0, (math.inf,) * p.n)
    return model_class(model)(ReferenceParams(robot=p, gains=gains)).reference(ff, z)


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
    cls = model_class(model)
    _require_second_order(ff)
    return cls(rp).acceleration(ff, z)


def feedforward_torque(model: int, ff: FeedForward, z, rp: ReferenceParams, qd_ref) -> tuple:
    """Feed-forward torque zeta_ff sent to the PID [N m].

    The paper's zeta_rg = r tau_rg (eq. 2), or, with ``rp.winch_feedforward``,
    r tau_rg + J qdd_ref + f_v qd_ref (:func:`winch_feedforward_torque`) with the q_ref of the
    chosen model, its rate ``qd_ref`` (from :func:`reference_outputs`) and its exact
    acceleration (:func:`reference_acceleration`).
    """
    return model_class(model)(rp).torque(ff, z, qd_ref)
