"""The whole control loop of paper Fig. 1 in one process, without FMI.

The same discretisation as the Gauss-Seidel co-simulation (design notes §7): at each
communication point t_k the PID sees the reference and the plant at t_k, its torque is held
over [t_k, t_k + h], the integral advances by forward Euler, and the plant is integrated by
RK4. It is the baseline that the benchmark compares the co-simulation against.
"""
from __future__ import annotations

import numpy as np

from .params import HelixParams, PidGains, RobotParams
from .pid import pid_integrate, pid_output
from .plant import QD, Q, X, integrate_plant, rest_state
from .reference import (REFERENCE_MODELS, ReferenceParams, feed_forward, initial_model_state,
                        reference_outputs, step_model_state)


def simulate(model: str, robot: RobotParams, helix: HelixParams, gains: PidGains,
             stop_time: float = 15.0, step: float = 1e-3, h_max: float = 1e-3) -> dict:
    """Run the CDPR loop from static equilibrium.

    Parameters
    ----------
    model : str
        One of :data:`~components.physics.reference.REFERENCE_MODELS`.
    robot : RobotParams
        The robot, used for the plant and for the reference model alike.
    helix : HelixParams
        Desired trajectory.
    gains : PidGains
        PID gains (also those of the predictor's copy).
    stop_time, step : float
        Duration and communication step [s].
    h_max : float
        Largest internal RK4 step [s].

    Returns
    -------
    dict
        ``time`` (N+1,), ``x_rg`` and ``x`` (N+1, 3) [m].
    """
    index = REFERENCE_MODELS.index(model)
    rp = ReferenceParams(robot=robot, helix=helix, gains=gains, h_max=h_max)
    z = initial_model_state(index, rp)
    ff = feed_forward(0.0, rp)
    q_ref, _, _ = reference_outputs(index, ff, z, robot)
    y = rest_state(q_ref, robot)
    integral = np.zeros(3)
    f_ext = np.zeros(3)
    n = int(round(stop_time / step))
    x, x_rg = np.empty((n + 1, 3)), np.empty((n + 1, 3))
    x[0], x_rg[0] = y[X], ff.x
    for k in range(n):
        t = k * step
        q_ref, qd_ref, _ = reference_outputs(index, ff, z, robot)
        e, e_rate = q_ref - y[Q], qd_ref - y[QD]
        zeta = pid_output(e, e_rate, integral, ff.zeta, gains)
        integral = pid_integrate(e, e_rate, integral, ff.zeta, gains, step)
        z = step_model_state(index, t, z, step, rp, ff)
        y = integrate_plant(t, y, step, np.concatenate([zeta, f_ext]), robot, h_max)
        ff = feed_forward((k + 1) * step, rp)
        x[k + 1], x_rg[k + 1] = y[X], ff.x
    return {"time": np.arange(n + 1) * step, "x_rg": x_rg, "x": x}
