"""The whole control loop of paper Fig. 1 in one process, without FMI.

The same discretisation as the Gauss-Seidel co-simulation (docs/master.md): at each
communication point t_k the PID sees the reference and the plant at t_k, its torque is held
over [t_k, t_k + h], the integral advances by forward Euler, and the plant is integrated by
RK4. It is the baseline that the benchmark compares the co-simulation against.
"""
from __future__ import annotations

from .params import HelixParams, PidGains, RobotParams
from .pid import pid_integrate, pid_output
from .plant import X, integrate, plant_rhs, rest_state, state_layout
from .reference import MODELS, REFERENCE_MODELS, ReferenceParams, feed_forward


def simulate(model: str, robot: RobotParams, helix: HelixParams, gains: PidGains,
             stop_time: float = 15.0, step: float = 1e-3, h_max: float = 1e-3,
             winch_feedforward: bool = False, tension_method: str = "qp") -> dict:
    """Run the CDPR loop from static equilibrium, for a robot of any N >= 3 cables.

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
    winch_feedforward : bool
        Add the winches' inverse dynamics to the feed-forward (beyond the paper's eq. 2).
    tension_method : str
        Tension distribution of the reference's rigid model for N > 3
        (:data:`~components.physics.tension.DISTRIBUTION_METHODS`); no effect for N = 3.

    Returns
    -------
    dict
        ``time`` (N+1 floats), ``x_rg`` and ``x`` (N+1 tuples of 3 floats) [m].
    """
    if model not in MODELS:
        raise ValueError(f"reference model {model!r} is not one of {REFERENCE_MODELS}")
    rp = ReferenceParams(robot=robot, helix=helix, gains=gains, h_max=h_max,
                         winch_feedforward=winch_feedforward, tension_method=tension_method)
    reference = MODELS[model](rp)
    layout = state_layout(robot.n)
    state = reference.initial_state()
    ff = feed_forward(0.0, rp)
    q_ref, _, _ = reference.reference(ff, state.internal)
    y = rest_state(q_ref, robot)
    integral = (0.0,) * robot.n
    f_ext = (0.0, 0.0, 0.0)
    n = int(round(stop_time / step))
    x, x_rg = [tuple(y[X])], [ff.x]
    for k in range(n):
        t = k * step
        q_ref, qd_ref, _ = reference.reference(ff, state.internal)
        q, qd = y[layout.q], y[layout.qd]
        e = [q_ref[i] - q[i] for i in range(robot.n)]
        e_rate = [qd_ref[i] - qd[i] for i in range(robot.n)]
        zeta_ff = reference.torque(ff, state.internal, qd_ref)
        zeta = pid_output(e, e_rate, integral, zeta_ff, gains)
        integral = pid_integrate(e, e_rate, integral, zeta_ff, gains, step)
        state = reference.advance(state, t, step, ff=ff)
        y = integrate(plant_rhs, t, y, step, (*zeta, *f_ext), robot, h_max)
        ff = feed_forward((k + 1) * step, rp)
        x.append(tuple(y[X]))
        x_rg.append(ff.x)
    return {"time": [k * step for k in range(n + 1)], "x_rg": x_rg, "x": x}
