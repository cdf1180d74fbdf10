"""FMI 2.0 co-simulation slave: per-winch PID with feed-forward (paper eqs. 3-4).

Thin glue over :mod:`components.physics.pid`. The output zeta_m depends directly on the
inputs set at the current communication point (direct feedthrough, declared in
ModelStructure); the integral advances over each step with the error held.
"""
from __future__ import annotations

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from components import __version__
from components.fmi_support import (FmuInputError, VariableTable, complete_model_description,
                                    guarded, refresh_initial_outputs)
from components.physics import params as P
from components.physics import pid as physics

_DEFAULT_GAINS = P.PAPER_GAINS["rigid"]


class CdprPid(Fmi2Slave):
    """zeta_m = zeta_ff + Kp e + Kd de/dt + Ki int(e), e = q_ref - q_m, per winch."""

    author = "cdpr-cosim"
    description = ("CDPR joint-space PID with feed-forward torque (Baklouti et al., "
                   "ROMANSY 2018, eqs. 3-4), optional torque limits with anti-windup")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=15.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.failure: str | None = None  # why this instance can no longer step
        self._initializing = False  # between enter and exit of initialization mode
        self._init_key: bytes | None = None  # knowns behind the outputs computed in it
        t = self.table = VariableTable(self)
        self.q_ref = t.real("q_ref", 3, "input", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", 3, "input", "rad/s", "rate of the reference angle of winch {i}")
        self.q_m = t.real("q_m", 3, "input", "rad", "measured angle q_m of winch {i}")
        self.qd_m = t.real("qd_m", 3, "input", "rad/s", "measured speed of winch {i}")
        self.zeta_ff = t.real("zeta_ff", 3, "input", "N.m", "feed-forward torque zeta_rg of winch {i}")
        self.zeta_m = t.real("zeta_m", 3, "output", "N.m", "motor torque zeta_m of winch {i} (eq. 3)")
        self.kp = t.real("Kp", 3, "parameter", "N.m/rad", "proportional gain Kp of winch {i}",
                         start=_DEFAULT_GAINS[0], low=0.0)
        self.ki = t.real("Ki", 3, "parameter", "N.m/(rad.s)", "integral gain Ki of winch {i}",
                         start=_DEFAULT_GAINS[1], low=0.0)
        self.kd = t.real("Kd", 3, "parameter", "N.m.s/rad", "derivative gain Kd of winch {i}",
                         start=_DEFAULT_GAINS[2], low=0.0)
        self.limit_on = t.boolean("limit_torque", "clip zeta_m to [-zeta_max, zeta_max] "
                                  "(with anti-windup)", start=False)
        self.zeta_max = t.real("zeta_max", 3, "parameter", "N.m",
                               "torque limit of winch {i}, used when limit_torque is true",
                               start=10.0, low=1e-12)
        t.feedthrough = {f"zeta_m[{i}]": [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q_m", "qd_m", "zeta_ff")]
                         for i in (1, 2, 3)}
        self._integral = np.zeros(3)
        self._time = 0.0
        self._gains: P.PidGains | None = None

    # --- FMI glue -------------------------------------------------------------------------
    def to_xml(self, model_options=None):
        return complete_model_description(self.table, super().to_xml(model_options or {}))

    @guarded(lambda self, vrs: [float("nan")] * len(vrs), sticky=False)
    def get_real(self, vrs):
        if self._initializing:
            refresh_initial_outputs(self)
        return self.table.get_reals(vrs)

    @guarded(sticky=False)
    def set_real(self, vrs, values):
        self.table.set_reals(vrs, values)
        if self._gains is not None:
            self._publish()

    @guarded()
    def _get_fmu_state(self):
        return self.table.snapshot({"integral": self._integral, "time": self._time,
                                    "initialized": self._gains is not None,
                                    "failure": self.failure})

    @guarded()
    def _set_fmu_state(self, state):
        internal = self.table.restore(state)
        self.failure = internal["failure"]
        self._integral = np.array(internal["integral"])
        self._time = float(internal["time"])
        self._gains = self._build_gains() if internal["initialized"] else None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def _build_gains(self) -> P.PidGains:
        limit = self.zeta_max.copy() if self.limit_on[0] else np.full(3, np.inf)
        gains = P.PidGains(kp=self.kp.copy(), ki=self.ki.copy(), kd=self.kd.copy(), limit=limit)
        problems = self.table.bound_problems() + gains.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return gains

    def enter_initialization_mode(self):
        self._initializing = True

    def _initialize(self):
        self._gains = self._build_gains()
        self._integral[:] = 0.0
        self._publish()

    @guarded(label="initialization")
    def exit_initialization_mode(self):
        self._initializing = False
        self.failure = None
        self._initialize()

    def _errors(self):
        return self.q_ref - self.q_m, self.qd_ref - self.qd_m

    @guarded(False)
    def do_step(self, current_time, step_size):
        problems = self.table.check_step(self._time, current_time, step_size, self.failure)
        if problems:
            self.log(f"{self.instance_name}: step at t = {current_time!r} s refused: "
                     + "; ".join(problems), Fmi2Status.error)
            return False
        e, e_rate = self._errors()
        self._integral = physics.pid_integrate(e, e_rate, self._integral, self.zeta_ff,
                                               self._gains, step_size)
        self._time = current_time + step_size
        self._publish()
        return True

    def _publish(self):
        e, e_rate = self._errors()
        self.zeta_m[:] = physics.pid_output(e, e_rate, self._integral, self.zeta_ff, self._gains)
