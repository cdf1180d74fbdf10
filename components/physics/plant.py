"""Elasto-dynamic model of the CDPR with winches (paper eqs. 7-8, design notes §1-3).

State vector y (12): EE position x [m], EE velocity v [m/s], winch angles q [rad], winch
speeds qd [rad/s]. Inputs u (6): motor torques zeta [N m], external force on the EE [N].
A positive torque winds cable in, so the unstretched length is l_u = l0 + r (q0 - q).
"""
from __future__ import annotations

import math

import numpy as np

from .geometry import GeometryError, cable_vectors, trilaterate
from .params import RobotParams

N_STATES = 12
X, V, Q, QD = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


def unstretched_length(q: np.ndarray, p: RobotParams) -> np.ndarray:
    """Unstretched cable length l_u = l0 + r (q0 - q) [m] (paper eq. 1)."""
    return p.l0 + p.r * (p.q0 - q)


def _ee_floats(x, v, l_u, lu_rate, f_ext, P):
    """Float core of :func:`ee_acceleration`; P is ``RobotParams.floats``."""
    b, m, g, es, _r, _J, _fv, c, _l0, _q0 = P
    x0, x1, x2 = x
    v0, v1, v2 = v
    fx, fy, fz = f_ext[0], f_ext[1], f_ext[2] - m * g
    tau = [0.0, 0.0, 0.0]
    for i in range(3):
        bx, by, bz = b[i]
        dx, dy, dz = bx - x0, by - x1, bz - x2
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        t = es * (L - l_u[i]) / L
        if c:
            t += c * (-(dx * v0 + dy * v1 + dz * v2) / L - lu_rate[i])
        if t < 0.0:
            t = 0.0
        k = t / L
        fx += k * dx
        fy += k * dy
        fz += k * dz
        tau[i] = t
    return (fx / m, fy / m, fz / m), tau


def ee_acceleration(x: np.ndarray, v: np.ndarray, l_u: np.ndarray, lu_rate: np.ndarray,
                    f_ext: np.ndarray, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """EE acceleration from m a = W tau + w_g + w_e (paper eq. 8).

    Parameters
    ----------
    x, v : ndarray, shape (3,)
        EE position [m] and velocity [m/s].
    l_u, lu_rate : ndarray, shape (3,)
        Unstretched cable lengths [m] and their rates [m/s].
    f_ext : ndarray, shape (3,)
        External force on the EE [N].
    p : RobotParams
        Robot data.

    Returns
    -------
    accel : ndarray, shape (3,)
        EE acceleration [m/s^2].
    tau : ndarray, shape (3,)
        Cable tensions [N] (tau = max(0, ES (L - l_u) / L + c d(L - l_u)/dt)).
    """
    a, tau = _ee_floats(np.asarray(x, dtype=float).tolist(), np.asarray(v, dtype=float).tolist(),
                        np.asarray(l_u, dtype=float).tolist(),
                        np.asarray(lu_rate, dtype=float).tolist(),
                        np.asarray(f_ext, dtype=float).tolist(), p.floats)
    return np.array(a), np.array(tau)


def _plant_floats(y, zeta, f_ext, P):
    """Float core of :func:`plant_rhs`: (dy, tau) as lists."""
    _b, _m, _g, _es, r, J, fv, _c, l0, q0 = P
    w = y[9:12]
    l_u = [l0[i] + r[i] * (q0[i] - y[6 + i]) for i in range(3)]
    lu_rate = [-r[i] * w[i] for i in range(3)]
    a, tau = _ee_floats(y[0:3], y[3:6], l_u, lu_rate, f_ext, P)
    return [y[3], y[4], y[5], a[0], a[1], a[2], w[0], w[1], w[2],
            (zeta[0] - r[0] * tau[0] - fv[0] * w[0]) / J[0],
            (zeta[1] - r[1] * tau[1] - fv[1] * w[1]) / J[1],
            (zeta[2] - r[2] * tau[2] - fv[2] * w[2]) / J[2]], tau


def plant_rhs(t: float, y: np.ndarray, u: np.ndarray, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Time derivative of the plant state.

    Parameters
    ----------
    t : float
        Time [s] (the model is autonomous; kept for the f(t, x, u, params) signature).
    y : ndarray, shape (12,)
        State (x, v, q, qd).
    u : ndarray, shape (6,)
        Inputs (zeta [N m], f_ext [N]).
    p : RobotParams
        Robot data.

    Returns
    -------
    dy : ndarray, shape (12,)
        State derivative.
    tau : ndarray, shape (3,)
        Cable tensions [N].
    """
    u = np.asarray(u, dtype=float).tolist()
    dy, tau = _plant_floats(np.asarray(y, dtype=float).tolist(), u[0:3], u[3:6], p.floats)
    return np.array(dy), np.array(tau)


def rk4_floats(f, t: float, y: list, h: float) -> list:
    """One classical Runge-Kutta step of ``f(t, y) -> dy`` on lists of floats."""
    hh = 0.5 * h
    k1 = f(t, y)
    k2 = f(t + hh, [a + hh * d for a, d in zip(y, k1)])
    k3 = f(t + hh, [a + hh * d for a, d in zip(y, k2)])
    k4 = f(t + h, [a + h * d for a, d in zip(y, k3)])
    h6 = h / 6.0
    return [a + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4) for a, d1, d2, d3, d4 in zip(y, k1, k2, k3, k4)]


def integrate_floats(f, t: float, y: list, h: float, h_max: float) -> list:
    """Advance ``y`` from t to t + h by RK4 with equal substeps of at most ``h_max``."""
    n = substeps(h, h_max)
    dt = h / n
    for k in range(n):
        y = rk4_floats(f, t + k * dt, y, dt)
    return y


def integrate_plant(t: float, y: np.ndarray, h: float, u: np.ndarray, p: RobotParams,
                    h_max: float) -> np.ndarray:
    """Advance the plant state from t to t + h with the inputs u held (RK4, substeps <= h_max).

    The same scheme as ``integrate(plant_rhs, ...)``, run on plain floats for speed.
    """
    u = np.asarray(u, dtype=float).tolist()
    zeta, f_ext, P = u[0:3], u[3:6], p.floats
    return np.array(integrate_floats(lambda _t, z: _plant_floats(z, zeta, f_ext, P)[0], t,
                                     np.asarray(y, dtype=float).tolist(), h, h_max))


def rk4_step(rhs, t: float, y: np.ndarray, h: float, u: np.ndarray, p) -> np.ndarray:
    """One classical Runge-Kutta step of any ``rhs(t, y, u, p) -> (dy, aux)`` with u held.

    The readable numpy form of the scheme; the FMUs use :func:`integrate_plant`, and the tests
    check one against the other.
    """
    k1 = rhs(t, y, u, p)[0]
    k2 = rhs(t + 0.5 * h, y + (0.5 * h) * k1, u, p)[0]
    k3 = rhs(t + 0.5 * h, y + (0.5 * h) * k2, u, p)[0]
    k4 = rhs(t + h, y + h * k3, u, p)[0]
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def substeps(h: float, h_max: float) -> int:
    """Number of equal internal steps of at most ``h_max`` that cover a step ``h``."""
    # The small slack keeps h = k * h_max (up to rounding) at exactly k substeps.
    return max(1, math.ceil(h / h_max * (1.0 - 1e-12)))


def integrate(rhs, t: float, y: np.ndarray, h: float, u: np.ndarray, p, h_max: float) -> np.ndarray:
    """Advance ``y`` from t to t + h by RK4 with equal substeps of at most ``h_max``."""
    n = substeps(h, h_max)
    dt = h / n
    for k in range(n):
        y = rk4_step(rhs, t + k * dt, y, dt, u, p)
    return y


def ee_stiffness(x: np.ndarray, l_u: np.ndarray, p: RobotParams) -> np.ndarray:
    """Stiffness matrix K = -dF/dx of the cable forces on the EE at fixed l_u [N/m].

    K = sum_i k_i u_i u_i^T + (tau_i / L_i)(I - u_i u_i^T), with k_i = dtau_i/dL_i = ES l_u,i / L_i^2
    for a taut cable and 0 for a slack one.
    """
    lengths, units = cable_vectors(x, p.b)
    tau = p.es * (lengths - l_u) / lengths
    taut = tau > 0.0
    k = np.where(taut, p.es * l_u / lengths ** 2, 0.0)
    tau = np.where(taut, tau, 0.0)
    K = np.zeros((3, 3))
    eye = np.eye(3)
    for i in range(3):
        uu = np.outer(units[i], units[i])
        K += k[i] * uu + tau[i] / lengths[i] * (eye - uu)
    return K


def static_equilibrium(l_u: np.ndarray, p: RobotParams, f_ext: np.ndarray | None = None,
                       tol: float = 1e-10, max_iter: int = 50) -> np.ndarray:
    """EE position at rest for given unstretched cable lengths.

    Newton's method on sum_i tau_i u_i + w_g + w_e = 0, started from the point where every
    cable is exactly at its unstretched length (trilateration), which lies just above the
    solution.

    Parameters
    ----------
    l_u : ndarray, shape (3,)
        Unstretched cable lengths [m].
    p : RobotParams
        Robot data.
    f_ext : ndarray, shape (3,), optional
        External force on the EE [N]; zero by default.
    tol : float
        Tolerance on the force residual [N].
    max_iter : int
        Newton iterations before giving up.

    Returns
    -------
    ndarray, shape (3,)
        Equilibrium position [m].

    Raises
    ------
    GeometryError
        If no equilibrium with taut cables is found.
    """
    f_ext = np.zeros(3) if f_ext is None else np.asarray(f_ext, dtype=float)
    x = trilaterate(p.b, l_u)
    # Start a hair below the unstretched point so that every cable is taut.
    x = x - np.array([0.0, 0.0, 1e-6])
    zero = np.zeros(3)
    for _ in range(max_iter):
        accel, _tau = ee_acceleration(x, zero, l_u, zero, f_ext, p)
        residual = p.mass * accel
        if np.max(np.abs(residual)) < tol:
            return x
        x = x + np.linalg.solve(ee_stiffness(x, l_u, p), residual)
    raise GeometryError(f"no static equilibrium found for unstretched lengths {l_u.tolist()} m "
                        f"(force residual {np.max(np.abs(residual)):.3e} N)")


def strain_energy(lengths: np.ndarray, l_u: np.ndarray, p: RobotParams) -> np.ndarray:
    """Strain energy [J] of each cable at fixed l_u, V = ES (dl - l_u ln(L / l_u)), 0 if slack.

    dV/dL equals the tension ES (L - l_u) / L, so V is the cable's potential when the winch
    is held. With the winch moving, the paper's law is not a potential in (L, l_u): it keeps
    ES / L, not ES / l_u, as the stiffness, so energy is exactly conserved only at fixed l_u.
    """
    dl = lengths - l_u
    return np.where(dl > 0.0, p.es * (dl - l_u * np.log(lengths / l_u)), 0.0)


def mechanical_energy(y: np.ndarray, zeta: np.ndarray, f_ext: np.ndarray, p: RobotParams) -> float:
    """Total energy [J] with constant torques and force: kinetic + gravity + strain - input work."""
    x, v, q, qd = y[X], y[V], y[Q], y[QD]
    lengths, _ = cable_vectors(x, p.b)
    l_u = unstretched_length(q, p)
    kinetic = 0.5 * p.mass * (v @ v) + 0.5 * np.sum(p.inertia * qd ** 2)
    potential = p.mass * p.gravity * x[2] + np.sum(strain_energy(lengths, l_u, p))
    return float(kinetic + potential - zeta @ q - f_ext @ x)


def rest_state(q: np.ndarray, p: RobotParams, f_ext: np.ndarray | None = None) -> np.ndarray:
    """Plant state at rest for winch angles q: EE at static equilibrium, all speeds zero."""
    y = np.zeros(N_STATES)
    y[Q] = q
    y[X] = static_equilibrium(unstretched_length(np.asarray(q, dtype=float), p), p, f_ext)
    return y


def check_state(y: np.ndarray, p: RobotParams) -> None:
    """Raise GeometryError if the EE left the region below the exit points or the state is not finite."""
    if not np.all(np.isfinite(y)):
        raise GeometryError(f"plant state is not finite: {y.tolist()}")
    if y[2] >= np.min(p.b[:, 2]):
        raise GeometryError(f"EE position {y[X].tolist()} m left the region below the exit points "
                            f"(z must stay < {np.min(p.b[:, 2])} m)")
