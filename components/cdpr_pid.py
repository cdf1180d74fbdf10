"""FMI 2.0 co-simulation slave: per-winch PID with feed-forward (paper eqs. 3-4).

Thin glue over :mod:`.physics.pid`. The output zeta_m depends directly on the inputs set at
the current communication point (direct feedthrough, declared in ModelStructure); the
integral advances over each step with the error held.
"""
from __future__ import annotations

import math

from .cdpr_variables import CdprSlave, declare_gains
from .fmi_support import FmuInputError
from .physics.params import PidGains
from .physics import pid


class CdprPid(CdprSlave):
    """zeta_m = zeta_ff + Kp e + Kd de/dt + Ki int(e), e = q_ref - q_m, per winch."""

    description = ("CDPR joint-space PID with feed-forward torque (Baklouti et al., "
                   "ROMANSY 2018, eqs. 3-4), optional torque limits with anti-windup")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self.q_ref = t.real("q_ref", 3, "input", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", 3, "input", "rad/s", "rate of the reference angle of winch {i}")
        self.q_m = t.real("q_m", 3, "input", "rad", "measured angle q_m of winch {i}")
        self.qd_m = t.real("qd_m", 3, "input", "rad/s", "measured speed of winch {i}")
        self.zeta_ff = t.real("zeta_ff", 3, "input", "N.m", "feed-forward torque zeta_rg of winch {i}")
        self.zeta_m = t.real("zeta_m", 3, "output", "N.m", "motor torque zeta_m of winch {i} (eq. 3)")
        self.kp, self.ki, self.kd = declare_gains(t, "")
        self.limit_on = t.boolean("limit_torque", "clip zeta_m to [-zeta_max, zeta_max] "
                                  "(with anti-windup)", start=False)
        self.zeta_max = t.real("zeta_max", 3, "parameter", "N.m",
                               "torque limit of winch {i}, used when limit_torque is true",
                               start=10.0, low=1e-12)
        t.feedthrough = {f"zeta_m[{i}]": [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q_m", "qd_m", "zeta_ff")]
                         for i in (1, 2, 3)}
        # At initialization the integral is 0: Ki does not enter zeta_m yet.
        t.depends_initially(["zeta_m"], ["Kp", "Kd", "limit_torque", "zeta_max"], per_element=True)
        self._integral = (0.0, 0.0, 0.0)
        self._gains: PidGains | None = None

    def _build_gains(self) -> PidGains:
        limit = tuple(self.zeta_max) if self.limit_on[0] else (math.inf,) * 3
        gains = PidGains(kp=self.kp, ki=self.ki, kd=self.kd, limit=limit)
        # The declared bounds first; the physics' own checks (NaN, which no bound catches) only
        # when those hold, so that a value out of both is one message, not two.
        problems = self.table.bound_problems() or gains.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return gains

    def _initialize(self):
        self._gains = self._build_gains()
        self._integral = (0.0, 0.0, 0.0)
        self._publish()

    def _errors(self):
        q_ref, q_m, qd_ref, qd_m = self.q_ref, self.q_m, self.qd_ref, self.qd_m
        return ((q_ref[0] - q_m[0], q_ref[1] - q_m[1], q_ref[2] - q_m[2]),
                (qd_ref[0] - qd_m[0], qd_ref[1] - qd_m[1], qd_ref[2] - qd_m[2]))

    def _step(self, current_time, step_size):
        e, e_rate = self._errors()
        self._integral = pid.pid_integrate(e, e_rate, self._integral, self.zeta_ff,
                                           self._gains, step_size)
        self._publish()

    def _inputs_changed(self):
        self._publish()

    def _internal(self):
        return {"integral": list(self._integral)}

    def _restore(self, internal):
        self._integral = tuple(internal["integral"])
        self._gains = self._build_gains() if self.ready else None

    def _publish(self):
        e, e_rate = self._errors()
        self.zeta_m[:] = pid.pid_output(e, e_rate, self._integral, self.zeta_ff, self._gains)
