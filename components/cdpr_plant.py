"""FMI 2.0 co-simulation slave: the 'real' CDPR (EE on elastic cables, with winches).

Thin glue over :mod:`components.physics.plant`: it declares the variables, maps them to
arrays and calls the physics. The module name is unique among the project's FMUs so that
all three can be loaded in one Python process.
"""
from __future__ import annotations

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from components import __version__
from components.fmi_support import (FmuInputError, VariableTable, complete_model_description,
                                    declare_robot_parameters, guarded, refresh_initial_outputs,
                                    robot_from_arrays)
from components.physics import params as P
from components.physics import plant as physics
from components.physics.geometry import GeometryError, cable_vectors
from components.physics.trajectory import start_point


def _default_l0() -> np.ndarray:
    """Cable lengths at the default trajectory start, where homing sets q = 0."""
    return cable_vectors(start_point(P.HelixParams()), np.array(P.DEFAULT_EXIT_POINTS))[0]


class CdprPlant(Fmi2Slave):
    """Point-mass EE on three elastic, unilateral cables driven by winches (paper eqs. 7-8)."""

    author = "cdpr-cosim"
    description = ("3-cable CDPR plant: point-mass end-effector on elastic unilateral cables "
                   "with winch dynamics (Baklouti et al., ROMANSY 2018, eqs. 7-8)")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=15.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.failure: str | None = None  # why this instance can no longer step
        self._initializing = False  # between enter and exit of initialization mode
        self._init_key: bytes | None = None  # knowns behind the outputs computed in it
        t = self.table = VariableTable(self)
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
        self._time = 0.0
        self._slack = np.zeros(3, dtype=bool)
        self._params: P.RobotParams | None = None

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

    @guarded()
    def _get_fmu_state(self):
        return self.table.snapshot({"y": self._y, "time": self._time, "slack": self._slack,
                                    "initialized": self._params is not None,
                                    "failure": self.failure})

    @guarded()
    def _set_fmu_state(self, state):
        internal = self.table.restore(state)
        self.failure = internal["failure"]
        self._y = np.array(internal["y"])
        self._time = float(internal["time"])
        self._slack = np.array(internal["slack"], dtype=bool)
        self._params = self._build_params() if internal["initialized"] else None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def _build_params(self) -> P.RobotParams:
        problems = self.table.bound_problems()
        if not problems:
            params = robot_from_arrays(self.robot_vars, self.l0)
            problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    def enter_initialization_mode(self):
        self._initializing = True

    def _initialize(self):
        self._params = self._build_params()
        self._y = physics.rest_state(self.q_init.copy(), self._params, self.f_ext.copy())
        self._publish()

    @guarded(label="initialization")
    def exit_initialization_mode(self):
        self._initializing = False
        self.failure = None
        self._initialize()

    @guarded(False)
    def do_step(self, current_time, step_size):
        problems = self.table.check_step(self._time, current_time, step_size, self.failure)
        if problems:
            self.log(f"{self.instance_name}: step at t = {current_time!r} s refused: "
                     + "; ".join(problems), Fmi2Status.error)
            return False
        u = np.concatenate([self.zeta, self.f_ext])
        y = physics.integrate_plant(current_time, self._y, step_size, u, self._params,
                                    float(self.h_max))
        try:
            physics.check_state(y, self._params)
        except GeometryError as exc:
            self.log(f"{self.instance_name}: step from t = {current_time!r} s refused: {exc}",
                     Fmi2Status.error)
            return False
        self._y = y
        self._time = current_time + step_size
        self._publish()
        return True

    def _publish(self):
        y = self._y
        self.x[:], self.v[:], self.q[:], self.qd[:] = y[physics.X], y[physics.V], y[physics.Q], y[physics.QD]
        _, tau = physics.plant_rhs(self._time, y, np.concatenate([self.zeta, self.f_ext]), self._params)
        self.tau[:] = tau
        slack = tau <= 0.0
        # During initialization mode the parameters may still change: warn from exit on.
        for i in np.flatnonzero(slack & ~self._slack & (not self._initializing)):
            self.log(f"{self.instance_name}: cable {i + 1} is slack (tension 0 N) at "
                     f"t = {self._time:.6g} s", Fmi2Status.warning)
        self._slack = slack
