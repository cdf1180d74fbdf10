"""FMI 2.0 co-simulation slave: the 'real' CDPR (EE on elastic cables, with winches).

Thin glue over :mod:`.physics.plant`: it declares the variables, maps them to lists and calls
the physics.
"""
from __future__ import annotations

from .cdpr_variables import CdprSlave, declare_robot_parameters, robot_from_table
from .fmi_support import FmuInputError, StepRefused
from .physics.params import DEFAULT_EXIT_POINTS, HelixParams, RobotParams
from .physics import plant
from .physics.sensing import SensingParams, measured_winches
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
        self.q = t.real("q", 3, "output", "rad", "measured winch angle q_m of winch {i} (encoder: "
                        "quantized to encoder_counts, plus q_noise)")
        self.qd = t.real("qd", 3, "output", "rad/s", "measured winch speed of winch {i} (plus "
                         "qd_noise)")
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
        self._declare_sensing(t)
        # It starts at rest (qd = v = 0) at the static equilibrium of q_init, under gravity
        # and f_ext; the torque zeta acts on the winch accelerations only.
        t.depends_initially(["x", "tau"], ["b", "m", "g", "E", "d_cable", "r", "q0", "l0",
                                           "q_init", "f_ext"])
        t.depends_initially(["q"], ["q_init"], per_element=True)
        t.depends_initially(["q"], ["encoder_counts", "q_noise", "noise_seed"])
        t.depends_initially(["qd"], ["qd_noise", "noise_seed"])
        t.depends_initially(["v"], [])
        self._state = [0.0] * plant.N_STATES
        self._sample = 0  # communication points since initialization: selects the noise
        self._sensing = SensingParams()
        self._slack = [False, False, False]
        self._params: RobotParams | None = None

    def _declare_sensing(self, t):
        """Encoder resolution and measurement noise of q and qd (default: ideal sensors)."""
        self.counts = t.integer("encoder_counts", "encoder counts per revolution that quantize "
                                "the measured angle q (0: no quantization)", 0, 0, 2 ** 31 - 1)
        self.q_noise = t.real("q_noise", (), "parameter", "rad", "standard deviation of the "
                              "white noise on the measured angle q", start=0.0, low=0.0)
        self.qd_noise = t.real("qd_noise", (), "parameter", "rad/s", "standard deviation of "
                               "the white noise on the measured speed qd", start=0.0, low=0.0)
        self.seed = t.integer("noise_seed", "seed of the measurement noise", 0, 0, 2 ** 31 - 1)

    def _sensing_params(self) -> SensingParams:
        return SensingParams(self.counts[0], self.q_noise[0], self.qd_noise[0], self.seed[0])

    def _build_params(self) -> RobotParams:
        problems = self.table.bound_problems()
        if not problems:
            params = robot_from_table(self.table, tuple(self.l0))
            problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    # The life cycle, the same for every plant model; the model's own part is in the hooks
    # below (CdprCablePlant overrides them).
    def _initialize(self):
        self._params = self._model_params()
        self._sensing = self._sensing_params()
        self._sample = 0
        self._state = self._rest_state()
        self._publish()

    def _step(self, current_time, step_size):
        try:
            state = self._advance(self._state, current_time, step_size)
        except (GeometryError, ValueError) as exc:
            raise StepRefused(str(exc)) from None
        self._state = state
        self._sample += 1
        self._publish(current_time + step_size)

    def _internal(self):
        return {"state": self._pack(self._state), "slack": self._slack, "sample": self._sample}

    def _restore(self, internal):
        self._state = self._unpack(internal["state"])
        self._slack = list(internal["slack"])
        self._sample = int(internal["sample"])
        self._params = self._model_params() if self.ready else None
        self._sensing = self._sensing_params()

    def _publish(self, time=None):
        self._publish_motion(self._motion(self._state))
        self._report_tensions(self._cable_tensions(self._state), time)

    # --- the model: massless cables (physics.plant); its state is the list y -------------------
    def _model_params(self) -> RobotParams:
        return self._build_params()

    def _rest_state(self):
        return plant.rest_state(self.q_init, self._params, self.f_ext)

    def _advance(self, state, current_time, step_size):
        """The state a step later; GeometryError or ValueError if the step fails."""
        y = plant.integrate(plant.plant_rhs, current_time, state, step_size,
                            (*self.zeta, *self.f_ext), self._params, self.h_max[0])
        plant.check_state(y, self._params)
        return y

    def _motion(self, state):
        """The state's y (EE position and velocity, winch angles and speeds)."""
        return state

    def _cable_tensions(self, state):
        return plant.plant_rhs(self._time, state, (*self.zeta, *self.f_ext), self._params)[1]

    def _pack(self, state):
        return state

    def _unpack(self, saved):
        return list(saved)

    def _publish_motion(self, y) -> None:
        """Publish the EE's motion and the winches' as the encoders measure them."""
        self.x[:], self.v[:] = y[plant.X], y[plant.V]
        self.q[:], self.qd[:] = measured_winches(y[plant.Q], y[plant.QD], self._sensing,
                                                 self._sample)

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
