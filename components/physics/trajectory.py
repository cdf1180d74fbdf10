"""Circular helix of paper eq. 10 with analytic derivatives up to the jerk."""
from __future__ import annotations

import numpy as np

from .params import HelixParams


def helix_angle(t: float, p: HelixParams) -> np.ndarray:
    """Helix angle t_a [rad] and its first three time derivatives.

    The polynomial argument s = t / t_sim is clamped to [0, 1]; outside the trajectory the
    angle is held and its derivatives are zero.

    Returns
    -------
    ndarray, shape (4,)
        (t_a, dt_a/dt, d2t_a/dt2, d3t_a/dt3) in rad, rad/s, rad/s^2, rad/s^3.
    """
    a = p.a
    T = p.duration
    s = t / T
    if s <= 0.0 or s >= 1.0:
        s = min(max(s, 0.0), 1.0)
        value = a[0] + s * (a[1] + s * (a[2] + s * (a[3] + s * (a[4] + s * a[5]))))
        return np.array([value, 0.0, 0.0, 0.0])
    value = a[0] + s * (a[1] + s * (a[2] + s * (a[3] + s * (a[4] + s * a[5]))))
    d1 = a[1] + s * (2 * a[2] + s * (3 * a[3] + s * (4 * a[4] + s * 5 * a[5])))
    d2 = 2 * a[2] + s * (6 * a[3] + s * (12 * a[4] + s * 20 * a[5]))
    d3 = 6 * a[3] + s * (24 * a[4] + s * 60 * a[5])
    return np.array([value, d1 / T, d2 / T ** 2, d3 / T ** 3])


def helix(t: float, p: HelixParams) -> np.ndarray:
    """Desired EE position, velocity, acceleration and jerk at time t.

    Parameters
    ----------
    t : float
        Time [s].
    p : HelixParams
        Helix definition.

    Returns
    -------
    ndarray, shape (4, 3)
        Rows: x_rg [m], dx_rg/dt [m/s], d2x_rg/dt2 [m/s^2], d3x_rg/dt3 [m/s^3].
    """
    th, w, al, je = helix_angle(t, p)
    R = p.radius
    c, s = np.cos(th), np.sin(th)
    out = np.empty((4, 3))
    out[0] = (R * c + p.centre[0], R * s + p.centre[1], p.pitch * th + p.centre[2])
    out[1] = (-R * s * w, R * c * w, p.pitch * w)
    out[2] = (-R * c * w * w - R * s * al, -R * s * w * w + R * c * al, p.pitch * al)
    out[3] = (R * s * w ** 3 - 3 * R * c * w * al - R * s * je,
              -R * c * w ** 3 - 3 * R * s * w * al + R * c * je,
              p.pitch * je)
    return out


def start_point(p: HelixParams) -> np.ndarray:
    """EE position at t = 0 [m] (the homing pose, where q = 0)."""
    return helix(0.0, p)[0]
