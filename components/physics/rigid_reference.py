"""The reference models of paper §2 for a rigid platform in six degrees of freedom
(docs/rigid-body.md, "Reference models in six degrees of freedom").

The desired pose of the platform's reference point P comes from :mod:`.pose_path`. At each
instant:

- the rigid model's inverse dynamics give the wrench the cables must exert about P,
  w = [f; m_G + (R c) x f] with f = m (a_G - g) - f_e and
  m_G = I_w alpha + omega x I_w omega - m_e (I_w = R I_G R^T, world axes), the wrench of
  :func:`.rigid_body.rigid_rhs`' Newton-Euler equations moved from the centre of mass to P as
  :func:`.rigid_body.structure_matrix` takes it;
- a tension distribution of :mod:`.tension` gives the tensions t with W t = w inside the
  bounds (``qp``, the bounded minimum-norm tensions, by default);
- rigid: q_rg = q0 + (l0 - L) / r, the winch angles that make the unstretched lengths the
  geometric ones, as the point-mass reference does;
- elasto-static: the unstretched lengths that pull with t at the desired pose,
  l_u = L (1 - t / ES) (the paper's law tau = ES (L - l_u) / L solved for l_u), so
  q_es = q0 + (l0 - l_u) / r = q_rg + t L / (ES r);
- elasto-dynamic (closed-loop predictor): an internal copy of the elastic platform
  (:func:`.rigid_body.rigid_rhs`) and of the PID, driven by the feed-forward torques r t and
  tracking the elasto-static reference, predicts the pose; q_ref = q_es + (L(pose_ed) -
  L(pose_rg)) / r, as :func:`.reference.predictor_step` does for the point mass.

The feed-forward torque is zeta = r t (paper eq. 2). The rate of the tensions, which the rate
of the elasto-static reference needs, is a central difference of the distribution over
``rate_step`` seconds (an active-set distribution has no closed-form rate); every other rate
is analytic. Standard library only: this runs inside the FMUs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from . import rigid_body, rotation
from .geometry import cross
from .params import ParameterError, PidGains, vector
from .pid import pid_integrate, pid_output
from .pose_path import PosePathParams, PoseSample, pose_path
from .reference import ReferenceModelError
from .tension import DISTRIBUTION_METHODS, distribute_tensions

#: The reference models for a rigid platform, by name.
RIGID_REFERENCE_MODELS = ("rigid", "elasto_static", "elasto_dynamic")

#: Default joint gains (kp [N m/rad], ki [N m/(rad s)], kd [N m s/rad]) of the predictor's PID
#: copy, chosen for CoGiRo's winches (J = 0.03 kg m2, r = 0.0225 m/rad; docs/rigid-body.md).
DEFAULT_GAINS = (100.0, 50.0, 2.0)


def uniform_gains(n: int, kp: float, ki: float, kd: float, limit: float = math.inf) -> PidGains:
    """The same PID gains on each of ``n`` winches."""
    return PidGains(kp=(kp,) * n, ki=(ki,) * n, kd=(kd,) * n, limit=(limit,) * n)


@dataclass(frozen=True)
class RigidReferenceParams:
    """Everything the six-degree-of-freedom reference models need.

    Attributes
    ----------
    robot : RigidBodyParams
        The model of the robot (its t_min, t_max bound the distribution).
    path : PosePathParams
        The desired pose of P.
    gains : PidGains
        Gains of the predictor's copy of the PID (N winches).
    method : str
        Tension distribution, a name in ``tension.DISTRIBUTION_METHODS``.
    f_ext, m_ext : tuple of 3 floats
        External force at the centre of mass [N] and moment about it [N m], world axes.
    h_max : float
        Largest internal RK4 step of the predictor [s].
    rate_step : float
        Half-width of the central difference of the tensions' rate [s].
    """

    robot: rigid_body.RigidBodyParams
    path: PosePathParams = field(default_factory=PosePathParams)
    gains: PidGains | None = None
    method: str = "qp"
    f_ext: tuple = (0.0, 0.0, 0.0)
    m_ext: tuple = (0.0, 0.0, 0.0)
    h_max: float = 1e-3
    rate_step: float = 1e-5

    def __post_init__(self):
        setter = object.__setattr__
        setter(self, "f_ext", vector(self.f_ext, 3, "f_ext"))
        setter(self, "m_ext", vector(self.m_ext, 3, "m_ext"))
        if self.gains is None:
            setter(self, "gains", uniform_gains(self.robot.n, *DEFAULT_GAINS))
        for name in ("h_max", "rate_step"):
            setter(self, name, float(getattr(self, name)))

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = self.robot.problems() + self.path.problems() + self.gains.problems()
        if self.gains.n != self.robot.n:
            out.append(f"gains: {self.gains.n} winches, the robot has {self.robot.n} cables")
        if self.method not in DISTRIBUTION_METHODS:
            out.append(f"method = {self.method!r} is unknown: allowed "
                       f"{', '.join(DISTRIBUTION_METHODS)}")
        for name, unit in (("h_max", "s"), ("rate_step", "s")):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and > 0")
        for name, unit in (("f_ext", "N"), ("m_ext", "N.m")):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                out.append(f"{name} = {list(getattr(self, name))!r} {unit} must be finite")
        return out


def required_wrench(sample: PoseSample, p: rigid_body.RigidBodyParams, f_ext=(0.0, 0.0, 0.0),
                    m_ext=(0.0, 0.0, 0.0)) -> tuple:
    """The wrench [N, N m] the cables must exert about P for the motion ``sample``.

    a_G = a_P + alpha x (R c) + omega x (omega x R c); f = m (a_G + g e_z) - f_e;
    m_G = R (I_G alpha_b + omega_b x I_G omega_b) - m_e with omega_b = R^T omega,
    alpha_b = R^T alpha; w = [f; m_G + (R c) x f].
    """
    R = rotation.matrix(sample.quaternion)
    arm = rotation.rotate(R, p.centre_of_mass)
    omega, alpha = sample.omega, sample.alpha
    centripetal = cross(omega, cross(omega, arm))
    tangential = cross(alpha, arm)
    m = p.mass
    force = tuple(m * (sample.acceleration[k] + tangential[k] + centripetal[k]) - f_ext[k]
                  for k in range(3))
    force = (force[0], force[1], force[2] + m * p.gravity)
    omega_b, alpha_b = rotation.rotate_back(R, omega), rotation.rotate_back(R, alpha)
    spin = rotation.rotate(p.inertia, omega_b)
    body = rotation.rotate(p.inertia, alpha_b)
    gyro = cross(omega_b, spin)
    moment_g = rotation.rotate(R, (body[0] + gyro[0], body[1] + gyro[1], body[2] + gyro[2]))
    shift = cross(arm, force)
    return (*force, *(moment_g[k] - m_ext[k] + shift[k] for k in range(3)))


def length_rates(W, velocity, omega) -> tuple:
    """dL/dt = -W^T [v_P; omega] [m/s]: L_i = |b_i - x_P - R a_i| shortens as the attachment
    point moves towards b_i, at v_P + omega x R a_i."""
    twist = (*velocity, *omega)
    n = len(W[0])
    return tuple(-sum(W[k][i] * twist[k] for k in range(6)) for i in range(n))


class RigidFeedForward(NamedTuple):
    """The rigid inverse dynamics at one instant. Per-cable fields are tuples of N floats."""

    t: float
    pose: PoseSample        # the desired pose of P and its derivatives
    wrench: tuple           # w about P [N, N m] (6 floats)
    tensions: tuple         # t [N], W t = w
    tension_rates: tuple    # dt/dt [N/s] (central difference)
    lengths: tuple          # L at the desired pose [m]
    length_rates: tuple     # dL/dt [m/s]
    zeta: tuple             # feed-forward torques r t [N m]
    q_rg: tuple             # rigid-model winch angles q0 + (l0 - L) / r [rad]
    qd_rg: tuple            # their rates -dL/dt / r [rad/s]


def _tensions(t: float, rp: RigidReferenceParams):
    """(sample, W, wrench, tensions) at t; ReferenceModelError when no tensions hold it."""
    p = rp.robot
    sample = pose_path(t, rp.path)
    W = rigid_body.structure_matrix(sample.position, sample.quaternion, p)
    w = required_wrench(sample, p, rp.f_ext, rp.m_ext)
    solution = distribute_tensions(rp.method, W, w, p.t_min, p.t_max)
    if not solution.feasible:
        raise ReferenceModelError(
            f"t = {t:.6g} s: no tensions within [t_min, t_max] hold the platform at the desired "
            f"pose (P at {[round(v, 6) for v in sample.position]} m, roll-pitch-yaw "
            f"{[round(v, 6) for v in sample.angles]} rad), method {rp.method!r}: "
            f"{solution.message}")
    return sample, W, w, solution.tensions


def feed_forward(t: float, rp: RigidReferenceParams) -> RigidFeedForward:
    """The rigid inverse dynamics at ``t``: wrench, tensions and rigid winch angles.

    Raises
    ------
    ReferenceModelError
        If the distribution finds no tensions within the bounds at t or t +- rate_step.
    """
    p = rp.robot
    sample, W, w, tau = _tensions(t, rp)
    h = rp.rate_step
    after, before = _tensions(t + h, rp)[3], _tensions(t - h, rp)[3]
    tau_rate = tuple((a - b) / (2.0 * h) for a, b in zip(after, before))
    lengths = tuple(rigid_body.cable_lengths(sample.position, sample.quaternion, p))
    rates = length_rates(W, sample.velocity, sample.omega)
    r, l0, q0 = p.r, p.l0, p.q0
    n = p.n
    return RigidFeedForward(
        t=t, pose=sample, wrench=tuple(w), tensions=tuple(tau), tension_rates=tau_rate,
        lengths=lengths, length_rates=rates, zeta=tuple(r[i] * tau[i] for i in range(n)),
        q_rg=tuple(q0[i] + (l0[i] - lengths[i]) / r[i] for i in range(n)),
        qd_rg=tuple(-rates[i] / r[i] for i in range(n)))


def elasto_static_lengths(ff: RigidFeedForward, p: rigid_body.RigidBodyParams) -> tuple:
    """l_u = L (1 - t / ES) [m]: the unstretched lengths that pull with the feed-forward's
    tensions at the desired pose."""
    return tuple(L * (1.0 - t / p.es) for L, t in zip(ff.lengths, ff.tensions))


def elasto_static_reference(ff: RigidFeedForward,
                            p: rigid_body.RigidBodyParams) -> tuple[tuple, tuple]:
    """q_es = q_rg + t L / (ES r) and its rate [rad, rad/s] (paper eqs. 5-6 in six DoF)."""
    es, r = p.es, p.r
    q, qd = [], []
    for i in range(p.n):
        L, dL, t, dt = ff.lengths[i], ff.length_rates[i], ff.tensions[i], ff.tension_rates[i]
        q.append(ff.q_rg[i] + t * L / (es * r[i]))
        qd.append(ff.qd_rg[i] + (dt * L + t * dL) / (es * r[i]))
    return tuple(q), tuple(qd)


# --- closed-loop predictor -------------------------------------------------------------------
def predictor_size(n: int) -> int:
    """Length of the predictor's state: the platform copy (13 + 2N) and its PID integral (N)."""
    return rigid_body.state_layout(n).size + n


def predictor_initial_state(rp: RigidReferenceParams, t0: float = 0.0) -> list:
    """The predictor at rest: winches at the elasto-static q_ref(t0), the platform at its
    static equilibrium (searched from the desired pose), PID integral zero."""
    p = rp.robot
    ff = feed_forward(t0, rp)
    q_es, _ = elasto_static_reference(ff, p)
    start = rigid_body.Pose(ff.pose.position, ff.pose.quaternion)
    return rigid_body.rest_state(q_es, p, start, rp.f_ext, rp.m_ext) + [0.0] * p.n


def predictor_step(t: float, z, h: float, rp: RigidReferenceParams,
                   ff: RigidFeedForward | None = None) -> list:
    """Advance the closed-loop predictor from t to t + h: its PID copy sees the platform copy
    at t, tracks the elasto-static reference and holds its torque (feed-forward r t plus
    feedback) over the step, as the real loop does under Gauss-Seidel coupling."""
    p = rp.robot
    ff = feed_forward(t, rp) if ff is None else ff
    q_es, qd_es = elasto_static_reference(ff, p)
    layout = rigid_body.state_layout(p.n)
    y, integral = list(z[:layout.size]), z[layout.size:]
    q, qd = y[layout.q], y[layout.qd]
    e = [q_es[i] - q[i] for i in range(p.n)]
    e_rate = [qd_es[i] - qd[i] for i in range(p.n)]
    zeta = pid_output(e, e_rate, integral, ff.zeta, rp.gains)
    y = rigid_body.advance(y, t, h, (*zeta, *rp.f_ext, *rp.m_ext), p, rp.h_max)
    return y + list(pid_integrate(e, e_rate, integral, ff.zeta, rp.gains, h))


def state_lengths(y, p: rigid_body.RigidBodyParams) -> tuple[tuple, tuple]:
    """The cable lengths [m] and their rates [m/s] of a platform state ``y``: dL_i/dt =
    -u_i . (v_G + omega x R (a_i - c)), the velocity of the attachment point."""
    layout = rigid_body.state_layout(p.n)
    pose = rigid_body.pose_of_state(y, p)
    R = rotation.matrix(pose.quaternion)
    W = rigid_body.structure_matrix(pose.position, pose.quaternion, p)
    omega = rotation.rotate(R, y[layout.omega])
    v_p = tuple(y[layout.v][k] - c for k, c in enumerate(cross(omega, rotation.rotate(
        R, p.centre_of_mass))))
    lengths = rigid_body.cable_lengths(pose.position, pose.quaternion, p)
    return tuple(lengths), length_rates(W, v_p, omega)


def reference_outputs(model: str, ff: RigidFeedForward, z, p: rigid_body.RigidBodyParams):
    """Reference winch angles, their rates and the pose the model expects.

    Parameters
    ----------
    model : str
        A name in ``RIGID_REFERENCE_MODELS``.
    ff : RigidFeedForward
        The feed-forward at this instant.
    z : sequence of floats
        The predictor's state (``elasto_dynamic``; ignored otherwise).

    Returns
    -------
    q_ref, qd_ref : tuple of N floats
        [rad], [rad/s].
    pose : rigid_body.Pose
        The desired pose for the static models, the predictor's for ``elasto_dynamic``.
    """
    desired = rigid_body.Pose(ff.pose.position, ff.pose.quaternion)
    if model == "rigid":
        return ff.q_rg, ff.qd_rg, desired
    if model == "elasto_static":
        return (*elasto_static_reference(ff, p), desired)
    if model == "elasto_dynamic":
        q_es, qd_es = elasto_static_reference(ff, p)
        y = z[:rigid_body.state_layout(p.n).size]
        lengths, rates = state_lengths(y, p)
        return (tuple(q_es[i] + (lengths[i] - ff.lengths[i]) / p.r[i] for i in range(p.n)),
                tuple(qd_es[i] + (rates[i] - ff.length_rates[i]) / p.r[i] for i in range(p.n)),
                rigid_body.pose_of_state(y, p))
    raise ParameterError(f"reference model = {model!r} is unknown: allowed "
                         f"{', '.join(RIGID_REFERENCE_MODELS)}")
