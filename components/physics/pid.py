"""Per-winch PID feedback law (paper eqs. 3-4) with optional torque limits.

zeta_m = zeta_ff + Kp e + Kd de/dt + Ki I, with e = q_ref - q_m and de/dt = qd_ref - qd_m.
The integral I is advanced by forward Euler over each communication step. When a torque
limit is active and the error would drive the output further into it, the integral is
frozen (conditional-integration anti-windup).
"""
from __future__ import annotations

import numpy as np

from .params import PidGains


def pid_unsaturated(e: np.ndarray, e_rate: np.ndarray, integral: np.ndarray,
                    zeta_ff: np.ndarray, g: PidGains) -> np.ndarray:
    """Torque before limiting [N m]."""
    return zeta_ff + g.kp * e + g.kd * e_rate + g.ki * integral


def pid_output(e: np.ndarray, e_rate: np.ndarray, integral: np.ndarray,
               zeta_ff: np.ndarray, g: PidGains) -> np.ndarray:
    """Motor torque zeta_m [N m] (paper eq. 3), clipped to the torque limits."""
    raw = pid_unsaturated(e, e_rate, integral, zeta_ff, g)
    return np.clip(raw, -g.limit, g.limit)


def pid_integrate(e: np.ndarray, e_rate: np.ndarray, integral: np.ndarray,
                  zeta_ff: np.ndarray, g: PidGains, h: float) -> np.ndarray:
    """Integral after a step h [s] with the error held; frozen where it would wind up.

    Returns
    -------
    ndarray, shape (3,)
        New integral of the error [rad s].
    """
    raw = pid_unsaturated(e, e_rate, integral, zeta_ff, g)
    winding_up = ((raw > g.limit) & (e > 0.0)) | ((raw < -g.limit) & (e < 0.0))
    return np.where(winding_up, integral, integral + h * e)
