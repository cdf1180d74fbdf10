"""A rigid platform in six degrees of freedom on N elastic, unilateral cables with winches
(docs/rigid-body.md).

The cables and winches are those of the point-mass plant (:mod:`.plant`): the same cable law
(:func:`.plant.cable_tensions`), unstretched length (:func:`.plant.unstretched_length`) and
winch equation J q'' = zeta - r tau - f_v q'. Only the platform differs: a rigid body of mass m,
centre of mass c and inertia I_G about it (both in platform axes), each cable i attached at
a_i (platform axes, relative to the platform's reference point P).

State vector y (13 + 2N floats), see :func:`state_layout`: the centre of mass's position x_G
[m] and velocity v_G [m/s] (world axes), the orientation as a quaternion (w, x, y, z) (platform
axes to world axes), the angular velocity omega in platform axes [rad/s], the winch angles q
[rad] and speeds q' [rad/s]. The quaternion is the only orientation state, so there is no
singular orientation; the right-hand side uses the rotation of q / |q|, so a norm that drifts in
an integration changes nothing, and :func:`advance` renormalises it after every step. Inputs u
(N + 6): the motor torques zeta [N m], an external force on the platform at its centre of mass
[N] and an external moment about it [N m] (both world axes).

Newton-Euler about the centre of mass, with r_i = R (a_i - c) the arm of cable i::

    m v_G'        = sum_i tau_i u_i + f_e - m g e_z
    I_G omega'    = R^T (sum_i tau_i r_i x u_i + m_e) - omega x I_G omega
    q_orientation' = q_orientation (0, omega) / 2

The structure matrix (:func:`structure_matrix`) is the 6 x N matrix W = [u_i; (R a_i) x u_i]
of the wrench about P, the one :mod:`.tension` distributes tensions on.
Standard library only: this runs inside the FMUs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from . import linalg, rotation
from .geometry import GeometryError, cross, dot, solve3
from .params import (DEFAULT_CABLE_DAMPING, DEFAULT_CABLE_DIAMETER, DEFAULT_DRUM_RADIUS,
                     DEFAULT_GRAVITY, DEFAULT_VISCOUS_FRICTION, DEFAULT_WINCH_INERTIA,
                     DEFAULT_YOUNG_MODULUS, ParameterError, RobotParams, all_finite,
                     cable_stiffness_product, spans_a_triangle, vector)
from .plant import cable_tensions, integrate, strain_energy, unstretched_length

#: Fewest cables that can hold a rigid platform in every direction.
MIN_CABLES = 6
_ZERO = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RigidBodyParams:
    """Mechanical data of a CDPR with a rigid platform on N cables.

    Per-cable vectors have N elements (a single number is repeated N times); every cable has
    the same axial rigidity and damping. Shapes are checked on construction (ParameterError);
    values by :meth:`problems`.

    Attributes
    ----------
    b : tuple of N tuples of 3 floats
        Cable exit points [m], world axes.
    attachments : tuple of N tuples of 3 floats
        Cable attachment points a_i on the platform [m], platform axes, relative to P.
    mass : float
        Platform mass m [kg].
    inertia : tuple of 3 tuples of 3 floats
        Inertia I_G about the centre of mass, platform axes [kg m^2].
    centre_of_mass : tuple of 3 floats
        Centre of mass c in platform axes, relative to P [m].
    gravity : float
        g [m/s^2], along -z.
    es : float
        Axial rigidity ES of each cable [N].
    damping : float
        Kelvin-Voigt cable damping c [N s/m].
    r, winch_inertia, friction : tuple of N floats
        Cable length per winch radian [m/rad], winch inertia J [kg m^2], viscous winch friction
        f_v [N m s/rad].
    l0, q0 : tuple of N floats
        Unstretched length at q = q0 [m] and winch angle offset [rad]: l_u = l0 + r (q0 - q).
    t_min, t_max : tuple of N floats
        Tension bounds [N] of the tension distribution (the cables ignore them).
    cables : RobotParams
        Derived: the same cables and winches as the point-mass plant's parameters, which the
        plant's cable law and winch functions take.
    """

    b: tuple
    attachments: tuple
    mass: float
    inertia: tuple
    centre_of_mass: tuple = _ZERO
    gravity: float = DEFAULT_GRAVITY
    es: float = cable_stiffness_product(DEFAULT_YOUNG_MODULUS, DEFAULT_CABLE_DIAMETER)
    damping: float = DEFAULT_CABLE_DAMPING
    r: tuple = DEFAULT_DRUM_RADIUS
    winch_inertia: tuple = DEFAULT_WINCH_INERTIA
    friction: tuple = DEFAULT_VISCOUS_FRICTION
    l0: tuple = 0.0
    q0: tuple = 0.0
    t_min: tuple = 0.0
    t_max: tuple = math.inf
    cables: RobotParams = field(init=False, repr=False, compare=False)
    _arms: tuple = field(init=False, repr=False, compare=False)
    _inertia_inverse: tuple | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        rows = tuple(self.b)
        n = len(rows)
        if n < 3:
            raise ParameterError(f"exit points b must have shape (N, 3) with N >= {MIN_CABLES} "
                                 f"cables for a rigid platform, got {n} rows")
        attachments = tuple(self.attachments)
        if len(attachments) != n:
            raise ParameterError(f"attachments must have one row per cable: {n} exit points, "
                                 f"{len(attachments)} attachment points")
        setter = object.__setattr__
        setter(self, "b", tuple(vector(row, 3, f"exit point b_{i + 1}") for i, row in enumerate(rows)))
        setter(self, "attachments", tuple(vector(row, 3, f"attachment a_{i + 1}")
                                          for i, row in enumerate(attachments)))
        inertia = tuple(self.inertia)
        if len(inertia) != 3:
            raise ParameterError(f"inertia must be a 3 x 3 matrix, got {len(inertia)} rows")
        setter(self, "inertia", tuple(vector(row, 3, f"inertia row {i + 1}")
                                      for i, row in enumerate(inertia)))
        setter(self, "centre_of_mass", vector(self.centre_of_mass, 3, "centre_of_mass"))
        for name in ("r", "winch_inertia", "friction", "l0", "q0", "t_min", "t_max"):
            setter(self, name, vector(getattr(self, name), n, name))
        for name in ("mass", "gravity", "es", "damping"):
            setter(self, name, float(getattr(self, name)))
        setter(self, "cables", RobotParams(
            b=self.b, mass=self.mass, gravity=self.gravity, es=self.es, r=self.r,
            inertia=self.winch_inertia, friction=self.friction, damping=self.damping, l0=self.l0,
            q0=self.q0, t_min=self.t_min, t_max=self.t_max))
        c = self.centre_of_mass
        setter(self, "_arms", tuple((a[0] - c[0], a[1] - c[1], a[2] - c[2])
                                    for a in self.attachments))
        try:
            columns = [solve3(self.inertia, e) for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                        (0.0, 0.0, 1.0))]
            inverse = tuple(tuple(columns[j][i] for j in range(3)) for i in range(3))
        except ZeroDivisionError:
            inverse = None
        setter(self, "_inertia_inverse", inverse if inverse and all(
            all_finite(row) for row in inverse) else None)

    @property
    def n(self) -> int:
        """Number of cables N."""
        return len(self.b)

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = []
        if self.n < MIN_CABLES:
            out.append(f"{self.n} cables: a rigid platform needs at least {MIN_CABLES}")
        for name, value, unit in (("mass", self.mass, "kg"), ("gravity", self.gravity, "m/s2"),
                                  ("es", self.es, "N")):
            if not math.isfinite(value) or value <= 0.0:
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and > 0")
        if not math.isfinite(self.damping) or self.damping < 0.0:
            out.append(f"damping = {self.damping!r} N.s/m is out of range: must be finite and >= 0")
        for name, unit, strict in (("r", "m/rad", True), ("winch_inertia", "kg.m2", True),
                                   ("friction", "N.m.s/rad", False), ("l0", "m", True)):
            for i, value in enumerate(getattr(self, name)):
                if not math.isfinite(value) or (value <= 0.0 if strict else value < 0.0):
                    out.append(f"{name}[{i + 1}] = {value!r} {unit} is out of range: must be "
                               f"finite and {'>' if strict else '>='} 0")
        if not all_finite(self.q0):
            out.append(f"q0 = {list(self.q0)!r} rad must be finite")
        for i, (low, high) in enumerate(zip(self.t_min, self.t_max)):
            if not (math.isfinite(low) and low >= 0.0 and high >= low and not math.isnan(high)):
                out.append(f"tension bounds [t_min, t_max][{i + 1}] = [{low!r}, {high!r}] N are "
                           "out of range: need 0 <= t_min <= t_max (t_min finite, t_max may be inf)")
        if not all(all_finite(row) for row in self.b):
            out.append(f"exit points b = {[list(row) for row in self.b]!r} m must be finite")
        elif not spans_a_triangle(self.b):
            out.append(f"exit points b = {[list(row) for row in self.b]!r} m are collinear: "
                       "they must span a triangle")
        for i, a in enumerate(self.attachments):
            if not all_finite(a):
                out.append(f"attachment a_{i + 1} = {list(a)!r} m must be finite")
        if not all_finite(self.centre_of_mass):
            out.append(f"centre_of_mass = {list(self.centre_of_mass)!r} m must be finite")
        inertia = self.inertia
        shown = [list(row) for row in inertia]
        if not all(all_finite(row) for row in inertia):
            out.append(f"inertia = {shown!r} kg.m2 must be finite")
        elif any(abs(inertia[i][j] - inertia[j][i]) > 1e-12 * max(1.0, abs(inertia[i][j]))
                 for i in range(3) for j in range(i)):
            out.append(f"inertia = {shown!r} kg.m2 is not symmetric")
        else:
            try:
                linalg.cholesky(inertia)
            except linalg.SingularMatrixError:
                out.append(f"inertia = {shown!r} kg.m2 is not positive definite")
        return out


class StateLayout(NamedTuple):
    """Where the parts of the rigid plant's state y lie (slices of y)."""

    x: slice      # centre of mass position x_G [m], world axes
    v: slice      # its velocity v_G [m/s], world axes
    quat: slice   # orientation quaternion (w, x, y, z), platform to world axes
    omega: slice  # angular velocity [rad/s], platform axes
    q: slice      # winch angles [rad]
    qd: slice     # winch speeds [rad/s]
    size: int     # 13 + 2N


def state_layout(n: int) -> StateLayout:
    """The layout of the state of a rigid platform on ``n`` cables."""
    return StateLayout(slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13),
                       slice(13, 13 + n), slice(13 + n, 13 + 2 * n), 13 + 2 * n)


class Pose(NamedTuple):
    """Where the platform is: its reference point P [m] and orientation (unit quaternion)."""

    position: tuple
    quaternion: tuple


def rotation_of(orientation):
    """The rotation matrix of ``orientation``: a quaternion (4 numbers) or a matrix (3 rows)."""
    if len(orientation) == 4:
        return rotation.matrix(orientation)
    return tuple(tuple(float(v) for v in row) for row in orientation)


def _cables(origin, R, offsets, b):
    """Lengths, unit vectors (attachment to exit point) and arms R o_i of the cables of a
    platform whose point ``origin`` is where the offsets ``o_i`` (platform axes) start."""
    lengths, units, arms = [], [], []
    for i, (o, e) in enumerate(zip(offsets, b)):
        arm = rotation.rotate(R, o)
        d0, d1, d2 = e[0] - origin[0] - arm[0], e[1] - origin[1] - arm[1], e[2] - origin[2] - arm[2]
        L = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if L == 0.0:
            raise GeometryError(f"the attachment point a_{i + 1} of the platform coincides with "
                                f"its exit point b_{i + 1}")
        lengths.append(L)
        units.append((d0 / L, d1 / L, d2 / L))
        arms.append(arm)
    return lengths, units, arms


def cable_lengths(position, orientation, p: RigidBodyParams) -> list[float]:
    """Geometric cable lengths L_i = |b_i - x_P - R a_i| [m] at a pose of P."""
    return _cables(position, rotation_of(orientation), p.attachments, p.b)[0]


def structure_matrix(position, orientation, p: RigidBodyParams) -> list[list[float]]:
    """Structure matrix W (6 x N, by rows) at a pose: column i is [u_i; (R a_i) x u_i].

    W t is the wrench of tensions t on the platform, force and moment about P (world axes);
    W^T is minus the Jacobian of the cable lengths by (dx_P, dtheta) for a small rotation
    dtheta in world axes (R -> exp([dtheta]) R). The arm is R a_i, rotated before the cross
    product: R (a_i x u_i) would be wrong.

    Parameters
    ----------
    position : sequence of 3 floats
        The platform's reference point P [m].
    orientation : 4 floats (quaternion) or 3 x 3 rotation matrix
        Platform axes to world axes.
    p : RigidBodyParams
    """
    _lengths, units, arms = _cables(position, rotation_of(orientation), p.attachments, p.b)
    columns = [(*u, *cross(arm, u)) for u, arm in zip(units, arms)]
    return [[col[k] for col in columns] for k in range(6)]


def gravity_wrench(orientation, p: RigidBodyParams) -> tuple:
    """Gravity's wrench on the platform about P, (0, 0, -m g) and (R c) x (0, 0, -m g)."""
    force = (0.0, 0.0, -p.mass * p.gravity)
    return (*force, *cross(rotation.rotate(rotation_of(orientation), p.centre_of_mass), force))


def unstretched_lengths(position, orientation, tensions, p: RigidBodyParams) -> tuple:
    """l_u,i = L_i (1 - t_i / ES) [m]: the unstretched lengths that pull with ``tensions`` at
    the pose (the cable law solved for l_u)."""
    lengths = cable_lengths(position, orientation, p)
    return tuple(L * (1.0 - t / p.es) for L, t in zip(lengths, tensions))


class PlatformWrench(NamedTuple):
    """Cable and external forces on the platform (world axes)."""

    force: tuple   # [N], gravity included
    moment: tuple  # [N m], about the centre of mass
    tau: tuple     # cable tensions [N]


def platform_wrench(x_g, R, v_g, omega_world, l_u, lu_rate, f_ext, m_ext,
                    p: RigidBodyParams) -> PlatformWrench:
    """The force and the moment about the centre of mass on the platform, and the tensions.

    The tensions are the point-mass plant's (:func:`.plant.cable_tensions`); that function
    takes the rate of the geometric length as -u_i . v for one velocity v, so it is given v = 0
    and the attachment point's own rate folded into the rate of l_u: its damping term
    c (dL/dt - dl_u/dt) is then c (-u_i . v_i - dl_u/dt), v_i the attachment point's velocity.
    """
    lengths, units, arms = _cables(x_g, R, p._arms, p.b)
    rates = [lu_rate[i] + dot(units[i], v_g) + dot(units[i], cross(omega_world, arms[i]))
             for i in range(len(units))] if p.damping else lu_rate
    tau = cable_tensions(lengths, units, _ZERO, l_u, rates, p.cables)
    fx, fy, fz = f_ext[0], f_ext[1], f_ext[2] - p.mass * p.gravity
    mx, my, mz = m_ext[0], m_ext[1], m_ext[2]
    for t, u, arm in zip(tau, units, arms):
        if t:
            fx += t * u[0]
            fy += t * u[1]
            fz += t * u[2]
            c = cross(arm, u)
            mx += t * c[0]
            my += t * c[1]
            mz += t * c[2]
    return PlatformWrench((fx, fy, fz), (mx, my, mz), tau)


def rigid_rhs(t: float, y, u, p: RigidBodyParams):
    """Time derivative of the rigid plant's state, f(t, y, u, params) for :func:`.plant.integrate`.

    Parameters
    ----------
    t : float
        Time [s] (the model is autonomous).
    y : sequence of 13 + 2N floats
        State (:func:`state_layout`).
    u : sequence of N + 6 floats
        Motor torques zeta [N m], external force [N] at the centre of mass and moment [N m]
        about it, world axes.
    p : RigidBodyParams

    Returns
    -------
    dy : list of 13 + 2N floats
    tau : tuple of N floats
        Cable tensions [N].
    """
    n = p.n
    quat, omega = y[6:10], y[10:13]
    q, qd = y[13:13 + n], y[13 + n:13 + 2 * n]
    R = rotation.matrix(quat)
    cables = p.cables
    r, J, f_v = cables.r, cables.inertia, cables.friction
    l_u = unstretched_length(q, cables)
    lu_rate = [-r[i] * qd[i] for i in range(n)]
    wrench = platform_wrench(y[0:3], R, y[3:6], rotation.rotate(R, omega), l_u, lu_rate,
                             u[n:n + 3], u[n + 3:n + 6], p)
    tau = wrench.tau
    m = p.mass
    moment = rotation.rotate_back(R, wrench.moment)
    spin = rotation.rotate(p.inertia, omega)
    gyro = cross(omega, spin)
    alpha = rotation.rotate(p._inertia_inverse, (moment[0] - gyro[0], moment[1] - gyro[1],
                                                 moment[2] - gyro[2]))
    return [y[3], y[4], y[5], wrench.force[0] / m, wrench.force[1] / m, wrench.force[2] / m,
            *rotation.rate(quat, omega), *alpha, *qd,
            *[(u[i] - r[i] * tau[i] - f_v[i] * qd[i]) / J[i] for i in range(n)]], tau


def renormalised(y) -> list:
    """``y`` with its quaternion scaled to unit norm."""
    out = list(y)
    out[6:10] = rotation.normalised(out[6:10])
    return out


def advance(y, t: float, h: float, u, p: RigidBodyParams, h_max: float) -> list:
    """Advance the state from t to t + h by :func:`.plant.integrate` (RK4, u held), then
    renormalise the quaternion."""
    return renormalised(integrate(rigid_rhs, t, y, h, u, p, h_max))


def state_from_pose(pose: Pose, q, p: RigidBodyParams, qd=None, velocity=_ZERO,
                    omega=_ZERO) -> list:
    """The state of a platform at ``pose`` (of P), with the centre of mass's ``velocity``
    [m/s], the angular velocity ``omega`` in platform axes [rad/s] and winch angles and speeds."""
    quat = rotation.normalised(pose.quaternion)
    offset = rotation.rotate(rotation.matrix(quat), p.centre_of_mass)
    x_g = tuple(pose.position[k] + offset[k] for k in range(3))
    qd = [0.0] * p.n if qd is None else list(qd)
    return [*x_g, *velocity, *quat, *omega, *q, *qd]


def pose_of_state(y, p: RigidBodyParams) -> Pose:
    """The pose of P in state ``y``: x_P = x_G - R c."""
    quat = rotation.normalised(y[6:10])
    offset = rotation.rotate(rotation.matrix(quat), p.centre_of_mass)
    return Pose(tuple(y[k] - offset[k] for k in range(3)), quat)


def _residual(x_g, quat, l_u, f_ext, m_ext, p):
    zero = [0.0] * p.n
    w = platform_wrench(x_g, rotation.matrix(quat), _ZERO, _ZERO, l_u, zero, f_ext, m_ext, p)
    return [*w.force, *w.moment]


def static_equilibrium(l_u, p: RigidBodyParams, start: Pose, f_ext=_ZERO, m_ext=_ZERO,
                       tol: float = 1e-9, max_iter: int = 50) -> Pose:
    """The pose at rest for unstretched lengths ``l_u``: Newton's method on the six equations
    force = 0, moment about the centre of mass = 0.

    The unknowns are a displacement of the centre of mass and a small rotation dtheta in world
    axes (R -> exp([dtheta]) R); the 6 x 6 Jacobian is taken by central differences, and a step
    is halved until it reduces the largest residual. With slack cables the platform has other
    equilibria: start near the one wanted.

    Parameters
    ----------
    l_u : sequence of N floats
        Unstretched cable lengths [m].
    p : RigidBodyParams
    start : Pose
        Where the iteration starts (near the solution, every cable taut).
    f_ext, m_ext : sequence of 3 floats
        External force at the centre of mass [N] and moment about it [N m], world axes.
    tol : float
        Tolerance on the residual [N, N m]; raised to 1.5e-15 ES, the rounding floor of the
        tensions, for stiff cables.
    max_iter : int

    Returns
    -------
    Pose
        Of P.

    Raises
    ------
    GeometryError
        If no equilibrium with taut cables is found.
    """
    l_u = tuple(float(v) for v in l_u)
    tol = max(tol, 1.5e-15 * p.es)
    y = state_from_pose(start, [0.0] * p.n, p)
    x_g, quat = tuple(y[0:3]), tuple(y[6:10])
    residual = [math.inf] * 6
    h = 1e-7

    def moved(x, qt, step):
        return (tuple(x[k] + step[k] for k in range(3)),
                rotation.multiply(rotation.from_rotation_vector(step[3:6]), qt))

    for _ in range(max_iter):
        residual = _residual(x_g, quat, l_u, f_ext, m_ext, p)
        if max(abs(r) for r in residual) < tol:
            return pose_of_state([*x_g, 0.0, 0.0, 0.0, *quat], p)
        columns = []
        for j in range(6):
            e = [0.0] * 6
            e[j] = h
            plus = _residual(*moved(x_g, quat, e), l_u, f_ext, m_ext, p)
            e[j] = -h
            minus = _residual(*moved(x_g, quat, e), l_u, f_ext, m_ext, p)
            columns.append([(a - b) / (2.0 * h) for a, b in zip(plus, minus)])
        jacobian = [[columns[j][i] for j in range(6)] for i in range(6)]
        try:
            step = linalg.solve(jacobian, [-r for r in residual])
        except linalg.SingularMatrixError:
            break
        # Backtracking: halve the step while it does not reduce the residual (a cable that
        # goes slack makes the equations non-smooth).
        size = max(abs(r) for r in residual)
        for _halving in range(30):
            x_new, quat_new = moved(x_g, quat, step)
            if max(abs(r) for r in _residual(x_new, quat_new, l_u, f_ext, m_ext, p)) < size:
                break
            step = [0.5 * s for s in step]
        x_g, quat = x_new, rotation.normalised(quat_new)
    raise GeometryError(f"no static equilibrium of the rigid platform found for unstretched "
                        f"lengths {list(l_u)} m (residual {max(abs(r) for r in residual):.3e})")


def rest_state(q, p: RigidBodyParams, start: Pose, f_ext=_ZERO, m_ext=_ZERO) -> list:
    """The state at rest for winch angles ``q``: the platform at its static equilibrium (found
    from ``start``), every speed zero."""
    q = [float(v) for v in q]
    pose = static_equilibrium(unstretched_length(q, p.cables), p, start, f_ext, m_ext)
    return state_from_pose(pose, q, p)


def holding_torques(y, p: RigidBodyParams, f_ext=_ZERO, m_ext=_ZERO) -> tuple:
    """Motor torques zeta = r tau [N m] that keep the winches of a rest state still."""
    _dy, tau = rigid_rhs(0.0, y, (*([0.0] * p.n), *f_ext, *m_ext), p)
    return tuple(p.r[i] * tau[i] for i in range(p.n))


def mechanical_energy(y, zeta, f_ext, p: RigidBodyParams) -> float:
    """Total energy [J] with constant torques and force (no external moment): kinetic
    (translation, rotation, winches) + gravity + strain (:func:`.plant.strain_energy`, exact at
    fixed l_u) - the work of the torques and of the force."""
    layout = state_layout(p.n)
    x_g, v_g, omega = y[layout.x], y[layout.v], y[layout.omega]
    q, qd = y[layout.q], y[layout.qd]
    pose = pose_of_state(y, p)
    lengths = cable_lengths(pose.position, pose.quaternion, p)
    l_u = unstretched_length(q, p.cables)
    kinetic = (0.5 * p.mass * dot(v_g, v_g) + 0.5 * dot(omega, rotation.rotate(p.inertia, omega))
               + 0.5 * sum(J * w * w for J, w in zip(p.winch_inertia, qd)))
    potential = p.mass * p.gravity * x_g[2] + sum(strain_energy(lengths, l_u, p.cables))
    return kinetic + potential - dot(zeta, q) - dot(f_ext, x_g)


def params_from_description(robot, l0) -> RigidBodyParams:
    """The :class:`RigidBodyParams` of a rigid robot read from a robot file (an object with the
    attributes of ``orchestrator.cdpr.robot_file.RobotDescription``) with unstretched lengths
    ``l0`` [m] at q = 0.

    Raises
    ------
    ParameterError
        If the robot is not rigid, or its cables differ in EA or damping.
    """
    if robot.model != "rigid":
        raise ParameterError(f"robot '{robot.name}': model = \"{robot.model}\", not \"rigid\"")
    cables = robot.cables
    for attr in ("ea", "damping"):
        if len({getattr(c, attr) for c in cables}) > 1:
            raise ParameterError(f"robot '{robot.name}': the cables' {attr} differ; the rigid "
                                 "plant takes one value for every cable")
    return RigidBodyParams(
        b=[c.exit_point for c in cables], attachments=[c.attachment for c in cables],
        mass=robot.mass, inertia=robot.inertia, centre_of_mass=robot.centre_of_mass,
        gravity=robot.gravity, es=cables[0].ea, damping=cables[0].damping,
        r=[c.drum_radius for c in cables], winch_inertia=[c.winch_inertia for c in cables],
        friction=[c.viscous_friction for c in cables], l0=l0,
        t_min=[c.t_min for c in cables], t_max=[c.t_max for c in cables])
