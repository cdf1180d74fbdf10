"""Nonlinear least squares for the calibration unknowns, and what the poses can tell apart.

The residuals are the measured minus the predicted rest values, each divided by its noise
level: (x_meas - x(q; theta)) / sigma_x and (zeta_meas - zeta(q; theta)) / sigma_zeta, with
the winch angles q taken as exact (encoders). The covariance of the estimate is
s^2 (J^T J)^-1 with s^2 the residual variance (sum of squares / (n - p)), so the reported
standard deviations rest on the scatter actually seen, not on the assumed noise levels.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from components.physics.geometry import GeometryError
from components.physics.params import RobotParams

from .model import (N_PARAMETERS, PARAMETER_NAMES, CalibrationError, Measurement, parameter_vector,
                    predict, robot_of)

#: A singular value of the column-scaled Jacobian below this fraction of the largest one
#: counts as zero: the finite-difference Jacobian is good to about 1e-10.
RANK_TOLERANCE = 1e-7
#: Components of a null-space direction smaller than this are left out of its description.
COMPONENT_SHOWN = 0.05


class Noise(NamedTuple):
    """Standard deviations of the measurements."""

    x: float  # instrument, per axis [m]
    zeta: float  # motor torque [N m]

    def weights(self) -> "Noise":
        """What the residuals are divided by: the noise levels, a level of 0 (noise-free
        measurements) replaced by its default (:data:`NOISE_FREE_WEIGHTS`)."""
        return Noise(self.x or NOISE_FREE_WEIGHTS.x, self.zeta or NOISE_FREE_WEIGHTS.zeta)


#: The weights of a noise level of 0: the default levels. Without noise the fit is exact
#: whatever the weights, and the reported deviations rest on the scatter seen (s^2).
NOISE_FREE_WEIGHTS = Noise(5e-5, 1e-3)


class Identifiability(NamedTuple):
    """What the Jacobian of the weighted residuals says about the unknowns."""

    rank: int
    condition: float  # of the Jacobian with unit-norm columns
    singular_values: tuple
    undetermined: tuple  # one text per null-space direction: "+0.71 r[1] -0.71 q0[1]"
    undetermined_parameters: tuple  # names taking part in any null-space direction


class Identification(NamedTuple):
    """The fitted parameters and their uncertainty."""

    robot: RobotParams
    theta: np.ndarray
    std: np.ndarray  # standard deviation of each unknown, in its unit
    residuals_x: np.ndarray  # (K, 3) measured - predicted EE position [m]
    residuals_zeta: np.ndarray  # (K, 3) measured - predicted torque [N m]
    residual_variance: float  # s^2 of the weighted residuals (about 1 if the noise is as assumed)
    identifiability: Identifiability
    iterations: int


def _typical(theta: np.ndarray) -> np.ndarray:
    """A size of each unknown for the difference steps: 1 m, 1 rad, or its own value."""
    floors = np.array([1.0] * 9 + [0.0] * 3 + [1.0] * 3 + [0.0, 0.0])
    return np.maximum(np.abs(theta), floors)


def _residuals(theta, q_all, meas: np.ndarray, base: RobotParams, noise: Noise) -> np.ndarray:
    robot = robot_of(theta, base)
    pred = np.array([np.concatenate(predict(q, robot)) for q in q_all])
    diff, weights = meas - pred, noise.weights()
    diff[:, :3] /= weights.x
    diff[:, 3:] /= weights.zeta
    return diff.ravel()


def _jacobian(fun, theta: np.ndarray) -> np.ndarray:
    """Central differences with steps of 1e-6 of each unknown's typical size."""
    steps = 1e-6 * _typical(theta)
    cols = []
    for j, h in enumerate(steps):
        up, down = theta.copy(), theta.copy()
        up[j] += h
        down[j] -= h
        cols.append((fun(up) - fun(down)) / (2.0 * h))
    return np.column_stack(cols)


def identifiability(jac: np.ndarray, names=PARAMETER_NAMES) -> Identifiability:
    """Rank, condition number and null-space directions of ``jac`` with unit-norm columns.

    Scaling the columns removes the units; a direction v of the scaled null space changes
    the unknowns by v_j / ||J_j|| without changing any prediction (to first order), so the
    data cannot separate the unknowns that take part in it.
    """
    norms = np.linalg.norm(jac, axis=0)
    scaled = jac / np.where(norms > 0.0, norms, 1.0)
    _u, s, vt = np.linalg.svd(scaled, full_matrices=True)
    s_full = np.concatenate([s, np.zeros(len(names) - len(s))]) if len(s) < len(names) else s
    rank = int(np.sum(s_full > RANK_TOLERANCE * s_full[0])) if s_full[0] > 0 else 0
    directions, involved = [], []
    for v in vt[rank:]:
        v = v / v[np.argmax(np.abs(v))]  # largest component +1
        terms = [(c, n) for c, n in zip(v, names) if abs(c) >= COMPONENT_SHOWN]
        directions.append(" ".join(f"{c:+.2f} {n}" for c, n in terms))
        involved += [n for _c, n in terms if n not in involved]
    condition = float(s_full[0] / s_full[-1]) if s_full[-1] > 0 else float("inf")
    return Identifiability(rank, condition, tuple(float(v) for v in s_full), tuple(directions),
                           tuple(n for n in names if n in involved))


def rank_problem(ident: Identifiability) -> str | None:
    """The message for a rank-deficient design, or None."""
    if ident.rank == N_PARAMETERS:
        return None
    return (f"the poses cannot determine every unknown: the Jacobian has rank {ident.rank} of "
            f"{N_PARAMETERS}; undetermined: {', '.join(ident.undetermined_parameters)}; "
            f"inseparable combinations: {'; '.join(ident.undetermined)}; choose poses that "
            "span the workspace in x, y and z")


def design_identifiability(q_all, nominal: RobotParams, noise: Noise) -> Identifiability:
    """Identifiability of the poses (winch angles ``q_all``) at the nominal parameters,
    before anything is measured."""
    theta = parameter_vector(nominal)
    meas = np.zeros((len(q_all), 6))
    return identifiability(_jacobian(lambda t: _residuals(t, q_all, meas, nominal, noise), theta))


def identify(measurements: list[Measurement], nominal: RobotParams, noise: Noise) -> Identification:
    """Fit the unknowns to the measurements, starting from the nominal model.

    Raises
    ------
    CalibrationError
        If the fit leaves the region where the model has a taut equilibrium, there are no
        more measurements than unknowns, or the Jacobian at the solution is rank-deficient.
    """
    q_all = [m.q for m in measurements]
    meas = np.array([list(m.x) + list(m.zeta) for m in measurements])
    n_res = meas.size
    if n_res <= N_PARAMETERS:
        raise CalibrationError(f"{len(measurements)} poses give {n_res} measurements for "
                               f"{N_PARAMETERS} unknowns: at least {N_PARAMETERS // 6 + 1} poses "
                               "are needed")
    theta0 = parameter_vector(nominal)
    fun = lambda t: _residuals(t, q_all, meas, nominal, noise)  # noqa: E731
    try:
        sol = least_squares(fun, theta0, jac=lambda t: _jacobian(fun, t), method="lm",
                            x_scale=_typical(theta0), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    except GeometryError as exc:
        raise CalibrationError(f"the fit left the model's taut region: {exc}") from None
    jac = _jacobian(fun, sol.x)
    ident = identifiability(jac)
    problem = rank_problem(ident)
    if problem is not None:
        raise CalibrationError(problem)
    variance = float(sol.fun @ sol.fun) / (n_res - N_PARAMETERS)
    cov = variance * np.linalg.inv(jac.T @ jac)
    res, weights = fun(sol.x).reshape(-1, 6), noise.weights()
    return Identification(robot_of(sol.x, nominal), sol.x, np.sqrt(np.diag(cov)),
                          res[:, :3] * weights.x, res[:, 3:] * weights.zeta, variance, ident,
                          sol.nfev)
