"""Co-simulation slave (FMI 2.0 and FMI 3.0 FMUs): per-winch PID with feed-forward (paper eqs. 3-4).

Thin glue over :mod:`.physics.pid`. The output zeta_m depends directly on the inputs set at
the current communication point (direct feedthrough, declared in ModelStructure); the
integral advances over each step with the error held. The input ``d_zeta_ff[i]`` (0 unless
the reference's estimates changed at this communication point) is the change of the feed-forward
zeta_ff that the new estimates made: with the Boolean parameter ``bumpless_transfer`` the
integral hands it over (limited bumpless transfer, :func:`.physics.pid.transferred_integral`).
"""
from __future__ import annotations

import math

from .cdpr_variables import CdprSlave, declare_gains
from .physics.params import PidGains
from .physics import pid
from .robot_data import ROBOT

#: Torque limit of a winch whose robot file gives none (``inf``), used once limit_torque is set.
DEFAULT_TORQUE_LIMIT = 10.0  # N.m


class CdprPid(CdprSlave):
    """zeta_m = zeta_ff + Kp e + Kd de/dt + Ki int(e), e = q_ref - q_m, per winch."""

    description = ("CDPR joint-space PID with feed-forward torque (Baklouti et al., "
                   "ROMANSY 2018, eqs. 3-4), optional torque limits with anti-windup")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        n = self.n_cables
        self.q_ref = t.real("q_ref", n, "input", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", n, "input", "rad/s", "rate of the reference angle of winch {i}")
        self.q_m = t.real("q_m", n, "input", "rad", "measured angle q_m of winch {i}")
        self.qd_m = t.real("qd_m", n, "input", "rad/s", "measured speed of winch {i}")
        self.zeta_ff = t.real("zeta_ff", n, "input", "N.m", "feed-forward torque zeta_rg of winch {i}")
        self.d_zeta_ff = t.real("d_zeta_ff", n, "input", "N.m", "change of zeta_ff of winch {i} "
                                "made by new estimates at this "
                                "communication point (bumpless transfer; 0: none)", start=0.0)
        self.zeta_m = t.real("zeta_m", n, "output", "N.m", "motor torque zeta_m of winch {i} (eq. 3)")
        self.kp, self.ki, self.kd = declare_gains(t, "")
        self.transfer_on = t.boolean("bumpless_transfer", "hand d_zeta_ff over from the integral "
                                     "(limited bumpless transfer of new estimates; default "
                                     "false: d_zeta_ff is ignored)", start=False)
        # The robot file's torque limits: on where it gives one (finite) for some winch.
        limits = ROBOT["torque_limit"]
        self.limit_on = t.boolean("limit_torque", "clip zeta_m to [-zeta_max, zeta_max] "
                                  "(with anti-windup)", start=any(map(math.isfinite, limits)))
        self.zeta_max = t.real("zeta_max", n, "parameter", "N.m",
                               "torque limit of winch {i}, used when limit_torque is true",
                               start=[z if math.isfinite(z) else DEFAULT_TORQUE_LIMIT for z in limits],
                               low=1e-12)
        t.feedthrough = {f"zeta_m[{i}]": [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q_m", "qd_m", "zeta_ff",
                                                         "d_zeta_ff")]
                         for i in range(1, n + 1)}
        # At initialization the integral is 0: Ki does not enter zeta_m yet.
        t.depends_initially(["zeta_m"], ["Kp", "Kd", "limit_torque", "zeta_max"], per_element=True)
        self._integral = (0.0,) * n

    def _model_parameters(self) -> PidGains:
        limit = tuple(self.zeta_max) if self.limit_on[0] else (math.inf,) * self.n_cables
        return PidGains(kp=self.kp, ki=self.ki, kd=self.kd, limit=limit)

    def _start(self):
        self._integral = (0.0,) * self.n_cables

    def _errors(self):
        q_ref, q_m, qd_ref, qd_m = self.q_ref, self.q_m, self.qd_ref, self.qd_m
        return ([a - b for a, b in zip(q_ref, q_m)], [a - b for a, b in zip(qd_ref, qd_m)])

    def _transferred(self):
        """The integral with the bumpless transfer of the inputs' d_zeta_ff (when it is on)."""
        if not self.transfer_on[0]:
            return self._integral
        return pid.transferred_integral(self._integral, self.d_zeta_ff, self._params)

    def _step(self, current_time, step_size):
        e, e_rate = self._errors()
        self._integral = pid.pid_integrate(e, e_rate, self._transferred(), self.zeta_ff,
                                           self._params, step_size)
        self._publish()

    def _inputs_changed(self):
        self._publish()

    def _save(self):
        return {"integral": list(self._integral)}

    def _load(self, saved):
        self._integral = tuple(saved["integral"])

    def _publish(self):
        e, e_rate = self._errors()
        self.zeta_m[:] = pid.pid_output(e, e_rate, self._transferred(), self.zeta_ff,
                                        self._params)
