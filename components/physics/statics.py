"""Elasto-static equilibrium of a point-mass platform on N elastic cables.

A cable of axial rigidity EA and unstretched length l_u, stretched to L, pulls with the paper's
law (eq. 5, as :func:`~.plant.cable_tensions`) tau = max(0, EA (L - l_u) / L). Holding the
platform at a pose x0 with tensions t (from a tension distribution, :mod:`.tension`) fixes the
unstretched lengths l_u = L (1 - t / EA); a change of the load then moves the platform to the
x where the cables balance it again, W(x) tau(x) = w. The stiffness matrix of that equilibrium,

    K = -d(W tau)/dx = sum_i [ EA l_u,i / L_i^2 u_i u_i^T + tau_i / L_i (I - u_i u_i^T) ],

(the elastic and the geometric part) gives the linear prediction dx = K^-1 dw of a small extra
load dw. Standard library only.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from . import linalg
from .geometry import GeometryError


class Equilibrium(NamedTuple):
    """A static equilibrium of the platform.

    Attributes
    ----------
    x : tuple of 3 floats
        Platform position [m].
    tensions : tuple of N floats
        Cable tensions there [N].
    iterations : int
        Newton iterations taken.
    residual : float
        Norm of the force left unbalanced [N].
    """

    x: tuple
    tensions: tuple
    iterations: int
    residual: float


def _cables(exit_points, x):
    """Lengths and unit vectors (platform towards exit point) of every cable at x."""
    lengths, units = [], []
    for i, b in enumerate(exit_points):
        d = (b[0] - x[0], b[1] - x[1], b[2] - x[2])
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if length == 0.0:
            raise GeometryError(f"x = {list(x)} m coincides with exit point b_{i + 1}")
        lengths.append(length)
        units.append((d[0] / length, d[1] / length, d[2] / length))
    return lengths, units


def unstretched_lengths(exit_points, x, tensions, ea) -> tuple:
    """l_u,i = L_i (1 - t_i / EA_i) [m]: the lengths that pull with ``tensions`` at ``x``
    (the paper's law, eq. 5, solved for l_u)."""
    lengths, _ = _cables(exit_points, x)
    return tuple(L * (1.0 - t / e) for L, t, e in zip(lengths, tensions, ea))


def cable_forces(exit_points, x, l_u, ea) -> tuple:
    """Tensions tau_i = max(0, EA_i (L_i - l_u,i) / L_i) [N] and the force W tau [N] of the
    cables on the platform at ``x``."""
    lengths, units = _cables(exit_points, x)
    tau = tuple(max(0.0, e * (L - lu) / L) for L, lu, e in zip(lengths, l_u, ea))
    force = tuple(math.fsum(t * u[k] for t, u in zip(tau, units)) for k in range(3))
    return tau, force


#: Relative shortening below which a cable counts as just taut (its length equal to l_u to
#: rounding): it then adds its stretching stiffness, as a cable that starts to pull does.
TAUT_TOLERANCE = 1e-12


def stiffness(exit_points, x, l_u, ea) -> list[list[float]]:
    """K = -d(W tau)/dx [N/m] at ``x`` (module docstring); slack cables add nothing, a cable at
    exactly its unstretched length adds the stiffness of its stretching side."""
    lengths, units = _cables(exit_points, x)
    k = [[0.0] * 3 for _ in range(3)]
    for L, u, lu, e in zip(lengths, units, l_u, ea):
        if L < lu * (1.0 - TAUT_TOLERANCE):
            continue
        tau = max(0.0, e * (L - lu) / L)
        axial, lateral = e * lu / (L * L), tau / L
        for r in range(3):
            for c in range(3):
                k[r][c] += (axial - lateral) * u[r] * u[c] + (lateral if r == c else 0.0)
    return k


def equilibrium(exit_points, l_u, ea, load, x_guess, tol: float = 1e-9,
                max_iterations: int = 50) -> Equilibrium:
    """The position where the cables of unstretched lengths ``l_u`` balance ``load``.

    Solves W(x) tau(x) + load = 0 by Newton's method with the stiffness matrix, from
    ``x_guess`` (each step halved until the unbalanced force decreases).

    Parameters
    ----------
    exit_points : N sequences of 3 floats
        Exit points b_i [m].
    l_u, ea : sequences of N floats
        Unstretched lengths [m] and axial rigidities [N].
    load : sequence of 3 floats
        Every force on the platform but the cables' [N], e.g. m g.
    x_guess : sequence of 3 floats
        Where to start [m].
    tol : float
        Largest unbalanced force accepted [N].

    Raises
    ------
    ArithmeticError
        If Newton's method does not converge (the message gives the residual).
    """
    x = tuple(float(v) for v in x_guess)

    def residual(at):
        tau, force = cable_forces(exit_points, at, l_u, ea)
        r = tuple(force[k] + load[k] for k in range(3))
        return tau, r, math.sqrt(sum(v * v for v in r))

    tau, r, size = residual(x)
    for it in range(max_iterations + 1):
        if size <= tol:
            return Equilibrium(x, tau, it, size)
        if it == max_iterations:
            break
        try:
            dx = linalg.solve(stiffness(exit_points, x, l_u, ea), list(r))
        except linalg.SingularMatrixError:
            break
        step = 1.0
        while step > 1e-6:
            trial = tuple(x[k] + step * dx[k] for k in range(3))
            t_tau, t_r, t_size = residual(trial)
            if t_size < size:
                x, tau, r, size = trial, t_tau, t_r, t_size
                break
            step *= 0.5
        else:
            break
    raise ArithmeticError(f"the elasto-static equilibrium did not converge: {size:.3g} N left "
                          f"unbalanced at x = {list(x)} m")
