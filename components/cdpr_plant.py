"""Co-simulation slave (FMI 2.0 and FMI 3.0 FMUs): the 'real' CDPR (EE on elastic cables, with winches).

Thin glue over :mod:`.physics.plant`: it declares the variables, maps them to lists and calls
the physics.
"""
from __future__ import annotations

from .cdpr_variables import CdprSlave, declare_robot_parameters, robot_from_table
from .fmi_support import StepRefused
from .physics.params import HelixParams, RobotParams, cable_stiffness_product
from .physics import plant
from .physics.sensing import SensingParams, measured_winches
from .physics.geometry import GeometryError, cable_vectors
from .physics.trajectory import start_point
from .pythonfmu_api import Fmi2Status
from .robot_data import N_CABLES, ROBOT


def _default_l0() -> tuple[float, ...]:
    """Cable lengths of the FMUs' robot (:mod:`.robot_data`) at the default trajectory start,
    where homing sets q = 0."""
    return cable_vectors(start_point(HelixParams()), ROBOT["exit_points"])[0]


def default_robot() -> RobotParams:
    """The robot of the parameters' start values (:mod:`.robot_data`), homed at the default
    trajectory start."""
    return RobotParams(b=ROBOT["exit_points"], mass=ROBOT["mass"], gravity=ROBOT["gravity"],
                       es=cable_stiffness_product(ROBOT["E"], ROBOT["diameter"]),
                       r=ROBOT["drum_radius"], inertia=ROBOT["winch_inertia"],
                       friction=ROBOT["viscous_friction"], damping=ROBOT["damping"],
                       l0=_default_l0())


def _default_holding_torques() -> tuple[float, ...]:
    """Motor torques that hold the default robot at rest at its default pose (q = 0, at the
    static equilibrium below the trajectory start), so that the plant run alone stands still."""
    robot = default_robot()
    return plant.holding_torques(plant.rest_state((0.0,) * robot.n, robot), robot)


class CdprPlant(CdprSlave):
    """Point-mass EE on N elastic, unilateral cables driven by winches (paper eqs. 7-8)."""

    description = (f"{N_CABLES}-cable CDPR plant: point-mass end-effector on elastic unilateral cables "
                   "with winch dynamics (Baklouti et al., ROMANSY 2018, eqs. 7-8)")
    #: What tau and h_max mean here (a plant with another model of the cables says its own).
    tau_description = "tension tau_ed of cable {i} (paper eq. 7)"
    h_max_description = ("largest internal RK4 step; each communication step is split into "
                         "equal substeps no longer than this")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        n = self.n_cables
        self.zeta = t.real("zeta", n, "input", "N.m",
                           "motor torque zeta_m of winch {i} (positive winds cable in); the "
                           "start value holds the default robot at rest at q = 0",
                           start=_default_holding_torques())
        self.f_ext = t.real("f_ext", 3, "input", "N", "external force w_e on the EE along {axis}")
        self.q = t.real("q", n, "output", "rad", "measured winch angle q_m of winch {i} (encoder: "
                        "quantized to encoder_counts, plus q_noise)")
        self.qd = t.real("qd", n, "output", "rad/s", "measured winch speed of winch {i} (plus "
                         "qd_noise)")
        self.x = t.real("x", 3, "output", "m", "EE position x_ed^m, coordinate {axis}")
        self.v = t.real("v", 3, "output", "m/s", "EE velocity, coordinate {axis}")
        self.tau = t.real("tau", n, "output", "N", self.tau_description)
        declare_robot_parameters(t)
        self.l0 = t.real("l0", n, "parameter", "m",
                         "unstretched length l0 of cable {i} at q = q0 (paper eq. 1)",
                         start=_default_l0(), low=1e-6)
        self.q_init = t.real("q_init", n, "parameter", "rad",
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
        self._model = None  # made from the checked parameters at initialization
        self._state = None  # the model's state
        self._sample = 0  # communication points since initialization: selects the noise
        self._sensing = SensingParams()
        self._slack = [False] * n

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

    # --- the model (physics.plant.PlantModel; CdprCablePlant runs another) ---------------------
    def _model_parameters(self) -> plant.PlantParams:
        return plant.PlantParams(robot_from_table(self.table, tuple(self.l0)),
                                 tuple(self.q_init), self.h_max[0])

    def _make_model(self, params):
        """The model that runs on the checked parameters."""
        return plant.PlantModel(params)

    def _inputs(self) -> plant.PlantInputs:
        return plant.PlantInputs(tuple(self.zeta), tuple(self.f_ext))

    # --- the life cycle (CdprSlave's) ----------------------------------------------------------
    def _start(self):
        self._model = self._make_model(self._params)
        self._sensing = self._sensing_params()
        self._sample = 0
        self._state = self._model.initial_state(self._inputs())

    def _step(self, current_time, step_size):
        try:
            state = self._model.advance(self._state, current_time, step_size, self._inputs())
        except (GeometryError, ValueError) as exc:
            raise StepRefused(str(exc)) from None
        self._state = state
        self._sample += 1
        self._publish(current_time + step_size)

    def _save(self):
        state = None if self._state is None else self._model.pack(self._state)
        return {"state": state, "slack": self._slack, "sample": self._sample}

    def _load(self, saved):
        self._slack = list(saved["slack"])
        self._sample = int(saved["sample"])

    def _restore(self, internal):
        super()._restore(internal)
        # The model and its state follow the parameters restored (none before initialization).
        self._sensing = self._sensing_params()
        ready = self._params is not None and internal["state"] is not None
        self._model = self._make_model(self._params) if ready else None
        self._state = self._model.unpack(internal["state"]) if ready else None

    def _publish(self, time=None):
        out = self._model.outputs(self._state, self._inputs())
        self.x[:], self.v[:] = out["x"], out["v"]
        self.q[:], self.qd[:] = measured_winches(out["q"], out["qd"], self._sensing, self._sample)
        self._report_tensions(out["tau"], time)

    def _report_tensions(self, tau, time) -> None:
        """Publish the tensions; warn when a cable goes slack (from exit of initialization on)."""
        self.tau[:] = tau
        slack = [t <= 0.0 for t in tau]
        # During initialization mode the parameters may still change: warn from exit on.
        if not self._initializing:
            for i in range(self.n_cables):
                if slack[i] and not self._slack[i]:
                    self.log(f"{self.instance_name}: cable {i + 1} is slack (tension 0 N) at "
                             f"t = {self._time if time is None else time:.6g} s", Fmi2Status.warning)
        self._slack = slack
