"""Per-winch PID feedback law (paper eqs. 3-4) with optional torque limits.

zeta_m = zeta_ff + Kp e + Kd de/dt + Ki I, with e = q_ref - q_m and de/dt = qd_ref - qd_m.
The integral I is advanced by forward Euler over each communication step. When a torque
limit is active and the error would drive the output further into it, the integral is
frozen (conditional-integration anti-windup). Vectors are sequences of N floats, one per winch.

When the feed-forward changes because its estimates did (an estimator's new payload mass), the
change d_zeta_ff of the feed-forward's share of the torque is taken off the integral as far as
the integral holds it (:func:`transferred_integral`): the limited bumpless transfer of
docs/estimator.md.
"""
from __future__ import annotations

from .load_observer import bumpless_integral
from .params import PidGains


def transferred_integral(integral, d_zeta_ff, g: PidGains) -> tuple[float, ...]:
    """The integral after the feed-forward's share of the torque changed by ``d_zeta_ff``.

    Ki I moves towards zero by at most |d_zeta_ff| and never past it (limited bumpless
    transfer): the motor torque does not jump when the integral held what the feed-forward
    now adds, and the feed-forward's new share enters at once when the integral is empty.
    An element with d_zeta_ff = 0 is left exactly as it is.
    """
    if not any(d_zeta_ff):
        return tuple(integral)
    return bumpless_integral(integral, d_zeta_ff, g.ki, limited=True)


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
