"""FMI 2.0 co-simulation slave: the 'real' CDPR (EE on elastic cables, with winches).

Thin glue over :mod:`.physics.plant`: it declares the variables, maps them to lists and calls
the physics.
"""
from __future__ import annotations

from .cdpr_variables import CdprSlave, declare_robot_parameters, robot_from_table
from .fmi_support import FmuInputError, StepRefused
from .physics.params import DEFAULT_EXIT_POINTS, HelixParams, RobotParams
from .physics import plant
from .physics.geometry import GeometryError, cable_vectors
from .physics.trajectory import start_point
from .pythonfmu_api import Fmi2Status


def _default_l0() -> tuple[float, float, float]:
    """Cable lengths at the default trajectory start, where homing sets q = 0."""
    return cable_vectors(start_point(HelixParams()), DEFAULT_EXIT_POINTS)[0]


def default_robot() -> RobotParams:
    """The robot of the parameters' start values, homed at the default trajectory start."""
    return RobotParams(l0=_default_l0())


def _default_holding_torques() -> tuple[float, float, float]:
    """Motor torques that hold the default robot at rest at its default pose (q = 0, at the
    static equilibrium below the trajectory start), so that the plant run alone stands still."""
    robot = default_robot()
    return plant.holding_torques(plant.rest_state((0.0, 0.0, 0.0), robot), robot)


class CdprPlant(CdprSlave):
    """Point-mass EE on three elastic, unilateral cables driven by winches (paper eqs. 7-8)."""

    description = ("3-cable CDPR plant: point-mass end-effector on elastic unilateral cables "
                   "with winch dynamics (Baklouti et al., ROMANSY 2018, eqs. 7-8)")
    #: What tau and h_max mean here (a plant with another model of the cables says its own).
    tau_description = "tension tau_ed of cable {i} (paper eq. 7)"
    h_max_description = ("largest internal RK4 step; each communication step is split into "
                         "equal substeps no longer than this")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self.zeta = t.real("zeta", 3, "input", "N.m",
                           "motor torque zeta_m of winch {i} (positive winds cable in); the "
                           "start value holds the default robot at rest at q = 0",
                           start=_default_holding_torques())
        self.f_ext = t.real("f_ext", 3, "input", "N", "external force w_e on the EE along {axis}")
        self.q = t.real("q", 3, "output", "rad", "winch angle q_m of winch {i} (encoder)")
        self.qd = t.real("qd", 3, "output", "rad/s", "winch speed of winch {i} (encoder)")
        self.x = t.real("x", 3, "output", "m", "EE position x_ed^m, coordinate {axis}")
        self.v = t.real("v", 3, "output", "m/s", "EE velocity, coordinate {axis}")
        self.tau = t.real("tau", 3, "output", "N", self.tau_description)
        declare_robot_parameters(t)
        self.l0 = t.real("l0", 3, "parameter", "m",
                         "unstretched length l0 of cable {i} at q = q0 (paper eq. 1)",
                         start=_default_l0(), low=1e-6)
        self.q_init = t.real("q_init", 3, "parameter", "rad",
                             "winch angle of winch {i} at t = 0; the EE starts at rest at the "
                             "static equilibrium these angles give")
        self.h_max = t.real("h_max", (), "parameter", "s", self.h_max_description,
                            start=1e-3, low=1e-9)
        # It starts at rest (qd = v = 0) at the static equilibrium of q_init, under gravity
        # and f_ext; the torque zeta acts on the winch accelerations only.
        t.depends_initially(["x", "tau"], ["b", "m", "g", "E", "d_cable", "r", "q0", "l0",
                                           "q_init", "f_ext"])
        t.depends_initially(["q"], ["q_init"], per_element=True)
        t.depends_initially(["qd", "v"], [])
        self._y = [0.0] * plant.N_STATES
        self._slack = [False, False, False]
        self._params: RobotParams | None = None

    def _build_params(self) -> RobotParams:
        problems = self.table.bound_problems()
        if not problems:
            params = robot_from_table(self.table, tuple(self.l0))
            problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    def _initialize(self):
        self._params = self._build_params()
        self._y = plant.rest_state(self.q_init, self._params, self.f_ext)
        self._publish()

    def _step(self, current_time, step_size):
        try:
            y = plant.integrate(plant.plant_rhs, current_time, self._y, step_size,
                                (*self.zeta, *self.f_ext), self._params, self.h_max[0])
            plant.check_state(y, self._params)
        except (GeometryError, ValueError) as exc:
            raise StepRefused(str(exc)) from None
        self._y = y
        self._publish(current_time + step_size)

    def _internal(self):
        return {"y": self._y, "slack": self._slack}

    def _restore(self, internal):
        self._y = list(internal["y"])
        self._slack = list(internal["slack"])
        self._params = self._build_params() if self.ready else None

    def _publish(self, time=None):
        y = self._y
        self.x[:], self.v[:], self.q[:], self.qd[:] = y[plant.X], y[plant.V], y[plant.Q], y[plant.QD]
        _, tau = plant.plant_rhs(self._time, y, (*self.zeta, *self.f_ext), self._params)
        self._report_tensions(tau, time)

    def _report_tensions(self, tau, time) -> None:
        """Publish the tensions; warn when a cable goes slack (from exit of initialization on)."""
        self.tau[:] = tau
        slack = [t <= 0.0 for t in tau]
        # During initialization mode the parameters may still change: warn from exit on.
        if not self._initializing:
            for i in range(3):
                if slack[i] and not self._slack[i]:
                    self.log(f"{self.instance_name}: cable {i + 1} is slack (tension 0 N) at "
                             f"t = {self._time if time is None else time:.6g} s", Fmi2Status.warning)
        self._slack = slack
