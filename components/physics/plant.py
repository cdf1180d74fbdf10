"""Elasto-dynamic model of the CDPR with winches (paper eqs. 7-8, design notes §1-3).

State vector y (12): EE position x [m], EE velocity v [m/s], winch angles q [rad], winch
speeds qd [rad/s]. Inputs u (6): motor torques zeta [N m], external force on the EE [N].
A positive torque winds cable in, so the unstretched length is l_u = l0 + r (q0 - q).
"""
from __future__ import annotations

import math

import numpy as np

from .geometry import GeometryError, cable_vectors, length_rates, trilaterate
from .params import RobotParams

N_STATES = 12
X, V, Q, QD = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


def unstretched_length(q: np.ndarray, p: RobotParams) -> np.ndarray:
    """Unstretched cable length l_u = l0 + r (q0 - q) [m] (paper eq. 1)."""
    return p.l0 + p.r * (p.q0 - q)


def cable_tension(lengths: np.ndarray, l_u: np.ndarray, stretch_rate: np.ndarray,
                  p: RobotParams) -> np.ndarray:
    """Unilateral cable tension [N] (paper eqs. 5, 7 plus optional Kelvin-Voigt damping).

    tau = ES (L - l_u) / L + c d(L - l_u)/dt, and 0 when that is negative: a cable cannot push.
    """
    tau = p.es * (lengths - l_u) / lengths
    if p.damping:
        tau = tau + p.damping * stretch_rate
    return np.maximum(tau, 0.0)


def ee_acceleration(x: np.ndarray, v: np.ndarray, l_u: np.ndarray, lu_rate: np.ndarray,
                    f_ext: np.ndarray, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """EE acceleration from m a = W tau + w_g + w_e (paper eq. 8).

    Returns
    -------
    accel : ndarray, shape (3,)
        EE acceleration [m/s^2].
    tau : ndarray, shape (3,)
        Cable tensions [N].
    """
    lengths, units = cable_vectors(x, p.b)
    tau = cable_tension(lengths, l_u, length_rates(units, v) - lu_rate, p)
    force = units.T @ tau + f_ext
    force[2] -= p.mass * p.gravity
    return force / p.mass, tau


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
    q, qd = y[Q], y[QD]
    l_u = unstretched_length(q, p)
    accel, tau = ee_acceleration(y[X], y[V], l_u, -p.r * qd, u[3:6], p)
    dy = np.empty(N_STATES)
    dy[X] = y[V]
    dy[V] = accel
    dy[Q] = qd
    dy[QD] = (u[0:3] - p.r * tau - p.friction * qd) / p.inertia
    return dy, tau


def rk4_step(rhs, t: float, y: np.ndarray, h: float, u: np.ndarray, p) -> np.ndarray:
    """One classical Runge-Kutta step of ``rhs(t, y, u, p) -> (dy, aux)`` with u held."""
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
