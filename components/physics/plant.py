"""Elasto-dynamic model of the CDPR with winches (paper eqs. 7-8; docs/model.md), N cables.

State vector y (6 + 2N floats): EE position x [m], EE velocity v [m/s], winch angles q [rad],
winch speeds qd [rad/s]. Inputs u (N + 3): motor torques zeta [N m], external force on the EE
[N]. A positive torque winds cable in, so the unstretched length is l_u = l0 + r (q0 - q).
Everything runs on plain floats; vectors are sequences, results are tuples or lists.
:class:`PlantModel` is the model (:mod:`.model`) a slave runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .geometry import GeometryError, cable_vectors, dot, norm, solve3, trilaterate
from .model import Model
from .params import RobotParams, all_finite, spans_a_triangle

X, V = slice(0, 3), slice(3, 6)


class StateLayout(NamedTuple):
    """Where the parts of the plant state y of a robot with N cables lie (slices of y)."""

    x: slice   # EE position [m]
    v: slice   # EE velocity [m/s]
    q: slice   # winch angles [rad]
    qd: slice  # winch speeds [rad/s]
    size: int  # 6 + 2N


def state_layout(n: int) -> StateLayout:
    """The layout of the plant state of a robot with ``n`` cables."""
    return StateLayout(X, V, slice(6, 6 + n), slice(6 + n, 6 + 2 * n), 6 + 2 * n)


#: The paper robot's layout (N = 3): 12 states, q in y[6:9], qd in y[9:12].
N_STATES = 12
Q, QD = state_layout(3).q, state_layout(3).qd


def unstretched_length(q, p: RobotParams) -> tuple[float, ...]:
    """Unstretched cable length l_u = l0 + r (q0 - q) [m] (paper eq. 1)."""
    return tuple(p.l0[i] + p.r[i] * (p.q0[i] - q[i]) for i in range(p.n))


def cable_tensions(lengths, units, v, l_u, lu_rate, p: RobotParams) -> tuple[float, ...]:
    """Cable tensions [N] (paper eqs. 5, 7): tau = max(0, ES (L - l_u) / L + c d(L - l_u)/dt).

    ``lengths`` and ``units`` come from :func:`~.geometry.cable_vectors`; the damping term
    (Kelvin-Voigt, ``p.damping``) uses dL/dt = -u . v. (This runs four times per RK4 step.)
    """
    es, c = p.es, p.damping
    out = []
    for i, L in enumerate(lengths):
        t = es * (L - l_u[i]) / L
        if c:
            t += c * (-dot(units[i], v) - lu_rate[i])
        out.append(t if t > 0.0 else 0.0)
    return tuple(out)


def ee_acceleration(x, v, l_u, lu_rate, f_ext, p: RobotParams):
    """EE acceleration from m a = W tau + w_g + w_e (paper eq. 8).

    Parameters
    ----------
    x, v : sequence of 3 floats
        EE position [m] and velocity [m/s].
    l_u, lu_rate : sequence of N floats
        Unstretched cable lengths [m] and their rates [m/s].
    f_ext : sequence of 3 floats
        External force on the EE [N].
    p : RobotParams
        Robot data.

    Returns
    -------
    accel : tuple of 3 floats
        EE acceleration [m/s^2].
    tau : tuple of N floats
        Cable tensions [N].
    """
    lengths, units = cable_vectors(x, p.b)
    tau = cable_tensions(lengths, units, v, l_u, lu_rate, p)
    m = p.mass
    fx, fy, fz = f_ext[0], f_ext[1], f_ext[2] - m * p.gravity
    for t, (u0, u1, u2) in zip(tau, units):  # summed cable by cable, in the cables' order
        fx += t * u0
        fy += t * u1
        fz += t * u2
    return (fx / m, fy / m, fz / m), tau


def plant_rhs(t: float, y, u, p: RobotParams):
    """Time derivative of the plant state, f(t, y, u, params).

    Parameters
    ----------
    t : float
        Time [s] (the model is autonomous; kept for the f(t, x, u, params) signature).
    y : sequence of 6 + 2N floats
        State (x, v, q, qd).
    u : sequence of N + 3 floats
        Inputs (zeta [N m], f_ext [N]).
    p : RobotParams
        Robot data.

    Returns
    -------
    dy : list of 6 + 2N floats
        State derivative.
    tau : tuple of N floats
        Cable tensions [N].
    """
    n = p.n
    r, J, f_v, l0, q0 = p.r, p.inertia, p.friction, p.l0, p.q0
    q, w = y[6:6 + n], y[6 + n:6 + 2 * n]
    l_u = [l0[i] + r[i] * (q0[i] - q[i]) for i in range(n)]
    lu_rate = [-r[i] * w[i] for i in range(n)]
    accel, tau = ee_acceleration(y[0:3], y[3:6], l_u, lu_rate, u[n:n + 3], p)
    return [y[3], y[4], y[5], *accel, *w,
            *[(u[i] - r[i] * tau[i] - f_v[i] * w[i]) / J[i] for i in range(n)]], tau


def rk4_step(rhs, t: float, y, h: float, u, p) -> list:
    """One classical Runge-Kutta step of ``rhs(t, y, u, p) -> (dy, aux)`` with u held."""
    hh = 0.5 * h
    k1 = rhs(t, y, u, p)[0]
    k2 = rhs(t + hh, [a + hh * d for a, d in zip(y, k1)], u, p)[0]
    k3 = rhs(t + hh, [a + hh * d for a, d in zip(y, k2)], u, p)[0]
    k4 = rhs(t + h, [a + h * d for a, d in zip(y, k3)], u, p)[0]
    h6 = h / 6.0
    return [a + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4) for a, d1, d2, d3, d4 in zip(y, k1, k2, k3, k4)]


#: Most RK4 substeps one call of :func:`integrate` takes; a longer step is refused.
MAX_SUBSTEPS = 100_000


def substeps(h: float, h_max: float) -> int:
    """Number of equal internal steps of at most ``h_max`` that cover a step ``h``.

    Raises
    ------
    ValueError
        If that number exceeds :data:`MAX_SUBSTEPS` (or is not finite).
    """
    # The small slack keeps h = k * h_max (up to rounding) at exactly k substeps.
    n = h / h_max * (1.0 - 1e-12)
    if not n <= MAX_SUBSTEPS:
        raise ValueError(f"a step of {h!r} s with substeps of at most h_max = {h_max!r} s would "
                         f"take {n:.3g} RK4 substeps; at most {MAX_SUBSTEPS} are allowed")
    return max(1, math.ceil(n))


def integrate(rhs, t: float, y, h: float, u, p, h_max: float) -> list:
    """Advance ``y`` from t to t + h by RK4 with equal substeps of at most ``h_max``, u held."""
    n = substeps(h, h_max)
    dt = h / n
    for k in range(n):
        y = rk4_step(rhs, t + k * dt, y, dt, u, p)
    return list(y)


def ee_stiffness(x, l_u, p: RobotParams) -> tuple[tuple[float, ...], ...]:
    """Stiffness matrix K = -dF/dx of the cable forces on the EE at fixed l_u [N/m], by rows.

    K = sum_i k_i u_i u_i^T + (tau_i / L_i)(I - u_i u_i^T), with k_i = dtau_i/dL_i = ES l_u,i / L_i^2
    for a taut cable and 0 for a slack one.
    """
    lengths, units = cable_vectors(x, p.b)
    K = [[0.0] * 3 for _ in range(3)]
    for L, u, lu in zip(lengths, units, l_u):
        tau = p.es * (L - lu) / L
        if tau <= 0.0:
            continue
        k, s = p.es * lu / L ** 2, tau / L
        for a in range(3):
            for b in range(3):
                K[a][b] += (k - s) * u[a] * u[b] + (s if a == b else 0.0)
    return tuple(tuple(row) for row in K)


def static_equilibrium(l_u, p: RobotParams, f_ext=None, tol: float = 1e-10,
                       max_iter: int = 50) -> tuple[float, float, float]:
    """EE position at rest for given unstretched cable lengths.

    Newton's method on sum_i tau_i u_i + w_g + w_e = 0, started from the point where every
    cable is exactly at its unstretched length (trilateration), which lies just above the
    solution.

    Parameters
    ----------
    l_u : sequence of N floats
        Unstretched cable lengths [m].
    p : RobotParams
        Robot data.
    f_ext : sequence of 3 floats, optional
        External force on the EE [N]; zero by default.
    tol : float
        Tolerance on the force residual [N]; raised to 1.5e-15 ES, the rounding floor of the
        tensions, for stiff cables (thick or steel ones).
    max_iter : int
        Newton iterations before giving up.

    Returns
    -------
    tuple of 3 floats
        Equilibrium position [m].

    Raises
    ------
    GeometryError
        If no equilibrium with taut cables is found.
    """
    f_ext = (0.0, 0.0, 0.0) if f_ext is None else tuple(float(f) for f in f_ext)
    l_u = tuple(float(v) for v in l_u)
    tol = max(tol, 1.5e-15 * p.es)
    x = unstretched_point(p.b, l_u)
    # Start a hair below the unstretched point so that every cable is taut.
    x = (x[0], x[1], x[2] - 1e-6)
    redundant = p.n > 3
    if redundant:  # N unstretched lengths need not meet at one point: go down until all pull
        x = _lowered_until_taut(x, l_u, p)

    still = (0.0,) * p.n  # the winches' rates (read when the cables are damped)

    def residual_at(at):
        accel, _tau = ee_acceleration(at, (0.0, 0.0, 0.0), l_u, still, f_ext, p)
        return tuple(p.mass * a for a in accel)

    residual = residual_at(x)
    for _ in range(max_iter):
        size = max(abs(r) for r in residual)
        if size < tol:
            return x
        try:
            dx = solve3(ee_stiffness(x, l_u, p), residual)
        except ZeroDivisionError:
            break
        if not redundant:  # three cables: plain Newton (the start lies just above the solution)
            x = tuple(x[k] + dx[k] for k in range(3))
            residual = residual_at(x)
            continue
        # More cables: Newton with step halving, so that a cable going slack or taut between
        # two iterates cannot throw the iteration off.
        step = 1.0
        while step > 1e-9:
            trial = tuple(x[k] + step * dx[k] for k in range(3))
            trial_residual = residual_at(trial)
            if max(abs(r) for r in trial_residual) < size:
                break
            step *= 0.5
        else:
            break
        x, residual = trial, trial_residual
    raise GeometryError(f"no static equilibrium found for unstretched lengths {list(l_u)} m "
                        f"(force residual {max(abs(r) for r in residual):.3e} N)")


def unstretched_point(b, l_u, iterations: int = 20) -> tuple[float, float, float]:
    """The point below the exit points where every cable is at its unstretched length.

    Three cables: the lower intersection of their spheres (:func:`~.geometry.trilaterate`).
    More: that point for the first three exit points that span a triangle, then Gauss-Newton
    on the least-squares misfit of all N distances (cables of a consistent robot meet at one
    point; the equilibrium's Newton iteration starts here).
    """
    if len(b) == 3:
        return trilaterate(b, l_u)
    triple = _spanning_triple(b)
    x = trilaterate([b[i] for i in triple], [l_u[i] for i in triple])
    for _ in range(iterations):
        lengths, units = cable_vectors(x, b)
        # misfit r_i = L_i - l_u,i, dL_i/dx = -u_i: solve (U^T U) dx = U^T r.
        normal = [[sum(u[a] * u[c] for u in units) for c in range(3)] for a in range(3)]
        rhs = [sum(u[a] * (L - lu) for u, L, lu in zip(units, lengths, l_u)) for a in range(3)]
        try:
            dx = solve3(normal, rhs)
        except ZeroDivisionError:
            break
        x = (x[0] + dx[0], x[1] + dx[1], x[2] + dx[2])
        if norm(dx) < 1e-14 * (1.0 + norm(x)):
            break
    return x


def _lowered_until_taut(x, l_u, p: RobotParams, doublings: int = 60):
    """``x`` moved down (in steps that double from 1 um) until every cable is longer than its
    unstretched length, so that every cable pulls at the start of the equilibrium's Newton
    iteration."""
    drop = 1e-6
    for _ in range(doublings):
        lengths, _ = cable_vectors(x, p.b)
        if all(L > lu for L, lu in zip(lengths, l_u)):
            return x
        x = (x[0], x[1], x[2] - drop)
        drop *= 2.0
    return x


def _spanning_triple(b) -> tuple[int, int, int]:
    """Indices of the first three exit points that are not on one line."""
    n = len(b)
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                if spans_a_triangle((b[i], b[j], b[k])):
                    return i, j, k
    raise GeometryError("the exit points are collinear: they must span a triangle")


def strain_energy(lengths, l_u, p: RobotParams) -> tuple[float, ...]:
    """Strain energy [J] of each cable at fixed l_u, V = ES (dl - l_u ln(L / l_u)), 0 if slack.

    dV/dL equals the tension ES (L - l_u) / L, so V is the cable's potential when the winch
    is held. With the winch moving, the paper's law is not a potential in (L, l_u): it keeps
    ES / L, not ES / l_u, as the stiffness, so energy is exactly conserved only at fixed l_u.
    """
    return tuple(segment_strain_energy(p.es, L, lu) for L, lu in zip(lengths, l_u))


def segment_strain_energy(es: float, length: float, l_u: float) -> float:
    """Strain energy [J] of a cable (or segment) of length L and unstretched length l_u at fixed
    l_u: ES ((L - l_u) - l_u ln(L / l_u)), 0 if slack (its L-derivative is ES (L - l_u) / L)."""
    return es * ((length - l_u) - l_u * math.log(length / l_u)) if length > l_u else 0.0


def mechanical_energy(y, zeta, f_ext, p: RobotParams) -> float:
    """Total energy [J] with constant torques and force: kinetic + gravity + strain - input work."""
    layout = state_layout(p.n)
    x, v, q, qd = y[X], y[V], y[layout.q], y[layout.qd]
    lengths, _ = cable_vectors(x, p.b)
    l_u = unstretched_length(q, p)
    kinetic = 0.5 * p.mass * dot(v, v) + 0.5 * sum(J * w * w for J, w in zip(p.inertia, qd))
    potential = p.mass * p.gravity * x[2] + sum(strain_energy(lengths, l_u, p))
    return kinetic + potential - dot(zeta, q) - dot(f_ext, x)


def rest_state(q, p: RobotParams, f_ext=None) -> list:
    """Plant state at rest for winch angles q: EE at static equilibrium, all speeds zero."""
    q = [float(v) for v in q]
    x = static_equilibrium(unstretched_length(q, p), p, f_ext)
    return [*x, 0.0, 0.0, 0.0, *q, *([0.0] * len(q))]


def holding_torques(y, p: RobotParams, f_ext=None) -> tuple[float, ...]:
    """Motor torques [N m] that keep the winches of a rest state ``y`` still.

    At rest (q' = 0) the winch equation J q'' = zeta - r tau - f_v q' gives q'' = 0 for
    zeta = r tau, with tau the cable tensions of that state (paper eq. 7).
    """
    f_ext = (0.0, 0.0, 0.0) if f_ext is None else f_ext
    _dy, tau = plant_rhs(0.0, y, (*([0.0] * p.n), *f_ext), p)
    return tuple(p.r[i] * tau[i] for i in range(p.n))


def check_state(y, p: RobotParams) -> None:
    """Raise GeometryError if the EE left the region below the exit points or the state is not finite."""
    if not all_finite(y):
        raise GeometryError(f"plant state is not finite: {list(y)}")
    z_max = min(row[2] for row in p.b)
    if y[2] >= z_max:
        raise GeometryError(f"EE position {list(y[X])} m left the region below the exit points "
                            f"(z must stay < {z_max} m)")


# --- the model a slave runs -------------------------------------------------------------------
class PlantInputs(NamedTuple):
    """The plant's inputs, held over a step."""

    zeta: tuple   # motor torques [N m], one per winch
    f_ext: tuple  # external force on the EE [N]


@dataclass(frozen=True)
class PlantParams:
    """What :class:`PlantModel` runs on.

    Attributes
    ----------
    robot : RobotParams
        Robot data (N cables).
    q_init : tuple of N floats
        Winch angles at t = 0 [rad]; the EE starts at rest at their static equilibrium.
    h_max : float
        Largest internal RK4 step [s]; a step is split into equal substeps no longer.
    """

    robot: RobotParams
    q_init: tuple
    h_max: float

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        return self.robot.problems()


def motion_outputs(y, n: int, tau) -> dict:
    """The outputs of a plant state ``y`` of ``n`` cables with cable tensions ``tau``: x, v,
    q, qd (the true winch angles and speeds) and tau."""
    layout = state_layout(n)
    return {"x": y[layout.x], "v": y[layout.v], "q": y[layout.q], "qd": y[layout.qd],
            "tau": tau}


class PlantModel(Model):
    """The massless-cable plant as a :class:`~.model.Model`: state the list y (6 + 2N floats),
    inputs a :class:`PlantInputs`, outputs x, v, q, qd, tau (:func:`motion_outputs`)."""

    def initial_state(self, inputs) -> list:
        return rest_state(self.params.q_init, self.params.robot, inputs.f_ext)

    def advance(self, state, time, step, inputs) -> list:
        p = self.params
        y = integrate(plant_rhs, time, state, step, (*inputs.zeta, *inputs.f_ext), p.robot,
                      p.h_max)
        check_state(y, p.robot)
        return y

    def outputs(self, state, inputs) -> dict:
        robot = self.params.robot
        tau = plant_rhs(0.0, state, (*inputs.zeta, *inputs.f_ext), robot)[1]
        return motion_outputs(state, robot.n, tau)
