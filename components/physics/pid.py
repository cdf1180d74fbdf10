"""Per-winch PID feedback law (paper eqs. 3-4) with optional torque limits.

zeta_m = zeta_ff + Kp e + Kd de/dt + Ki I, with e = q_ref - q_m and de/dt = qd_ref - qd_m.
The integral I is advanced by forward Euler over each communication step. When a torque
limit is active and the error would drive the output further into it, the integral is
frozen (conditional-integration anti-windup). Vectors are sequences of N floats, one per winch.
"""
from __future__ import annotations

from .params import PidGains


def pid_unsaturated(e, e_rate, integral, zeta_ff, g: PidGains) -> tuple[float, ...]:
    """Torque before limiting [N m], one per winch."""
    return tuple(zeta_ff[i] + kp * e[i] + kd * e_rate[i] + ki * integral[i]
                 for i, (kp, kd, ki) in enumerate(zip(g.kp, g.kd, g.ki)))


def pid_output(e, e_rate, integral, zeta_ff, g: PidGains) -> tuple[float, ...]:
    """Motor torque zeta_m [N m] (paper eq. 3), clipped to the torque limits."""
    raw = pid_unsaturated(e, e_rate, integral, zeta_ff, g)
    return tuple(min(max(value, -limit), limit) for value, limit in zip(raw, g.limit))


def pid_integrate(e, e_rate, integral, zeta_ff, g: PidGains, h: float) -> tuple[float, ...]:
    """Integral after a step h [s] with the error held; frozen where it would wind up.

    Returns
    -------
    tuple of N floats
        New integral of the error [rad s].
    """
    raw = pid_unsaturated(e, e_rate, integral, zeta_ff, g)
    out = []
    for i in range(g.n):
        winding_up = (raw[i] > g.limit[i] and e[i] > 0.0) or (raw[i] < -g.limit[i] and e[i] < 0.0)
        out.append(integral[i] if winding_up else integral[i] + h * e[i])
    return tuple(out)
