"""FMI 2.0 co-simulation slave: the 'real' CDPR (EE on elastic cables, with winches).

Thin glue over :mod:`components.physics.plant`: it declares the variables, maps them to
arrays and calls the physics. The module name is unique among the project's FMUs so that
all three can be loaded in one Python process.
"""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from components.fmi_support import (CdprSlave, FmuInputError, StepRefused,
                                    declare_robot_parameters, robot_from_arrays)
from components.physics import params as P
from components.physics import plant as physics
from components.physics.geometry import GeometryError, cable_vectors
from components.physics.trajectory import start_point


def _default_l0() -> np.ndarray:
    """Cable lengths at the default trajectory start, where homing sets q = 0."""
    return cable_vectors(start_point(P.HelixParams()), np.array(P.DEFAULT_EXIT_POINTS))[0]


class CdprPlant(CdprSlave):
    """Point-mass EE on three elastic, unilateral cables driven by winches (paper eqs. 7-8)."""

    description = ("3-cable CDPR plant: point-mass end-effector on elastic unilateral cables "
                   "with winch dynamics (Baklouti et al., ROMANSY 2018, eqs. 7-8)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self.zeta = t.real("zeta", 3, "input", "N.m",
                           "motor torque zeta_m of winch {i} (positive winds cable in)")
        self.f_ext = t.real("f_ext", 3, "input", "N", "external force w_e on the EE along {axis}")
        self.q = t.real("q", 3, "output", "rad", "winch angle q_m of winch {i} (encoder)")
        self.qd = t.real("qd", 3, "output", "rad/s", "winch speed of winch {i} (encoder)")
        self.x = t.real("x", 3, "output", "m", "EE position x_ed^m, coordinate {axis}")
        self.v = t.real("v", 3, "output", "m/s", "EE velocity, coordinate {axis}")
        self.tau = t.real("tau", 3, "output", "N", "tension tau_ed of cable {i} (paper eq. 7)")
        self.robot_vars = declare_robot_parameters(t)
        self.l0 = t.real("l0", 3, "parameter", "m",
                         "unstretched length l0 of cable {i} at q = q0 (paper eq. 1)",
                         start=_default_l0(), low=1e-6)
        self.q_init = t.real("q_init", 3, "parameter", "rad",
                             "winch angle of winch {i} at t = 0; the EE starts at rest at the "
                             "static equilibrium these angles give")
        self.h_max = t.real("h_max", (), "parameter", "s",
                            "largest internal RK4 step; each communication step is split into "
                            "equal substeps no longer than this", start=1e-3, low=1e-9)
        self._y = np.zeros(physics.N_STATES)
        self._slack = np.zeros(3, dtype=bool)
        self._params: P.RobotParams | None = None

    def _build_params(self) -> P.RobotParams:
        problems = self.table.bound_problems()
        if not problems:
            params = robot_from_arrays(self.robot_vars, self.l0)
            problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    def _initialize(self):
        self._params = self._build_params()
        self._y = physics.rest_state(self.q_init.copy(), self._params, self.f_ext.copy())
        self._publish()

    def _step(self, current_time, step_size):
        u = np.concatenate([self.zeta, self.f_ext])
        y = physics.integrate_plant(current_time, self._y, step_size, u, self._params,
                                    float(self.h_max))
        try:
            physics.check_state(y, self._params)
        except GeometryError as exc:
            raise StepRefused(str(exc)) from None
        self._y = y
        self._publish(current_time + step_size)

    def _internal(self):
        return {"y": self._y, "slack": self._slack}

    def _restore(self, internal):
        self._y = np.array(internal["y"])
        self._slack = np.array(internal["slack"], dtype=bool)
        self._params = self._build_params() if self.ready else None

    def _publish(self, time=None):
        y = self._y
        self.x[:], self.v[:], self.q[:], self.qd[:] = y[physics.X], y[physics.V], y[physics.Q], y[physics.QD]
        _, tau = physics.plant_rhs(self._time, y, np.concatenate([self.zeta, self.f_ext]), self._params)
        self.tau[:] = tau
        slack = tau <= 0.0
        # During initialization mode the parameters may still change: warn from exit on.
        for i in np.flatnonzero(slack & ~self._slack & (not self._initializing)):
            self.log(f"{self.instance_name}: cable {i + 1} is slack (tension 0 N) at "
                     f"t = {self._time if time is None else time:.6g} s", Fmi2Status.warning)
        self._slack = slack
