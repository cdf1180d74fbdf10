"""Co-simulation slave (FMI 2.0 and FMI 3.0 FMUs): online estimate of the payload mass and of the winch data.

Thin glue over :mod:`.physics.estimator`'s model (recursive least squares with forgetting on
the filtered winch equations; docs/estimator.md), for the robot's N winches. The outputs are
the estimator's state: they change only in fmi2DoStep, never directly with the inputs, so that
the loop reference -> PID -> plant -> estimator -> reference has no algebraic loop. The filters
start settled on the inputs of the first step.
"""
from __future__ import annotations

from .cdpr_variables import CdprSlave
from .physics import estimator
from .physics import params as defaults

#: The estimator's default settings (the parameters' start values).
_SETTINGS = estimator.EstimatorParams()


class CdprEstimator(CdprSlave):
    """Estimates m, J[i], f_v[i] from zeta_m, q_m, qd_m and the reference's tension parts."""

    description = ("CDPR payload and winch identification: recursive least squares with "
                   "forgetting on the filtered winch equations J q'' = zeta - r tau - f_v q', "
                   "tau = m tau_per_kg + tau_wrench")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self._declare_inputs(t)
        self._declare_outputs(t)
        self._declare_parameters(t)
        t.depends_initially(["m_hat"], ["m_init"])
        t.depends_initially(["J_hat"], ["J_init"], per_element=True)
        t.depends_initially(["f_v_hat"], ["f_v_init"], per_element=True)
        t.depends_initially(["m_rsd"], ["mass_prior_rsd"])
        t.depends_initially(["J_rsd", "f_v_rsd"], ["winch_prior_rsd"])
        self._model: estimator.EstimatorModel | None = None  # made from self._params
        self._state: estimator.EstimatorState | None = None  # None until the first step

    def _declare_inputs(self, t):
        n = self.n_cables
        self.zeta = t.real("zeta_m", n, "input", "N.m", "commanded motor torque of winch {i}")
        self.q = t.real("q_m", n, "input", "rad", "measured angle of winch {i}")
        self.qd = t.real("qd_m", n, "input", "rad/s", "measured speed of winch {i}")
        self.phi = t.real("tau_per_kg", n, "input", "N/kg",
                          "rigid-model tension of cable {i} per kg of payload (from the reference)")
        self.psi = t.real("tau_wrench", n, "input", "N", "rigid-model tension of cable {i} "
                          "that balances the external force (from the reference)")
        self.qd_ref = t.real("qd_ref", n, "input", "rad/s", "reference speed of winch {i} "
                             "(from the reference)")
        self.accel_gain = t.real("tau_accel_gain", (n, n), "input", "1",
                                 "M = P (W^+)^T at x_rg (W^-1 W^-T for 3 cables), row {i}, "
                                 "column {j} (from the reference)")

    def _declare_outputs(self, t):
        n = self.n_cables
        self.m_hat = t.real("m_hat", (), "output", "kg", "estimated payload mass",
                            start=defaults.DEFAULT_MASS)
        self.J_hat = t.real("J_hat", n, "output", "kg.m2", "estimated inertia of winch {i}",
                            start=defaults.DEFAULT_WINCH_INERTIA)
        self.f_v_hat = t.real("f_v_hat", n, "output", "N.m.s/rad",
                              "estimated viscous friction of winch {i}",
                              start=defaults.DEFAULT_VISCOUS_FRICTION)
        rsd = ("standard deviation of the {} estimate relative to its initial value (the "
               "estimate is published while it is at most rsd_max)")
        self.m_rsd = t.real("m_rsd", (), "output", "1", rsd.format("payload mass"),
                            start=_SETTINGS.mass_prior_rsd)
        self.J_rsd = t.real("J_rsd", n, "output", "1", rsd.format("winch {i} inertia"),
                            start=_SETTINGS.winch_prior_rsd)
        self.f_v_rsd = t.real("f_v_rsd", n, "output", "1", rsd.format("winch {i} friction"),
                              start=_SETTINGS.winch_prior_rsd)

    def _declare_parameters(self, t):
        n = self.n_cables
        self.m_init = t.real("m_init", (), "parameter", "kg", "initial payload mass estimate",
                             start=defaults.DEFAULT_MASS, low=1e-9)
        self.J_init = t.real("J_init", n, "parameter", "kg.m2", "initial inertia estimate of "
                             "winch {i}", start=defaults.DEFAULT_WINCH_INERTIA, low=1e-12)
        self.f_v_init = t.real("f_v_init", n, "parameter", "N.m.s/rad", "initial viscous "
                               "friction estimate of winch {i} (> 0: the estimate is relative "
                               "to it)", start=defaults.DEFAULT_VISCOUS_FRICTION, low=1e-12)
        self.r = t.real("r", n, "parameter", "m/rad", "drum radius of winch {i} in the model: "
                        "cable length per winch radian", start=defaults.DEFAULT_DRUM_RADIUS,
                        low=1e-9)
        self.forgetting = t.real("forgetting", (), "parameter", "1", "forgetting factor "
                                 "lambda per update, in (0, 1]; 1 never forgets",
                                 start=_SETTINGS.forgetting, high=1.0)
        self.filter_time = t.real("filter_time", (), "parameter", "s", "time constant T of "
                                  "the regression filter 1/(T s + 1)^2",
                                  start=_SETTINGS.filter_time, low=1e-9)
        self.update_period = t.real("update_period", (), "parameter", "s", "time between "
                                    "least-squares updates", start=_SETTINGS.update_period,
                                    low=1e-9)
        self.mass_prior_rsd = t.real("mass_prior_rsd", (), "parameter", "1", "relative "
                                     "standard deviation of the initial mass estimate",
                                     start=_SETTINGS.mass_prior_rsd, low=1e-12)
        self.winch_prior_rsd = t.real("winch_prior_rsd", (), "parameter", "1", "relative "
                                      "standard deviation of the initial J and f_v estimates",
                                      start=_SETTINGS.winch_prior_rsd, low=1e-12)
        self.torque_noise = t.real("torque_noise", (), "parameter", "N.m", "assumed standard "
                                   "deviation of the torque residual (weights the data)",
                                   start=_SETTINGS.torque_noise, low=1e-15)
        self.rsd_max = t.real("rsd_max", (), "parameter", "1", "an estimate is published "
                              "once its relative standard deviation is below this",
                              start=_SETTINGS.rsd_max, low=1e-15)
        self.bound_low = t.real("bound_low", (), "parameter", "1", "smallest estimate, a "
                                "fraction of the initial one", start=_SETTINGS.bound_low,
                                low=1e-9, high=1.0)
        self.bound_high = t.real("bound_high", (), "parameter", "1", "largest estimate, a "
                                 "multiple of the initial one", start=_SETTINGS.bound_high,
                                 low=1.0)
        self.weigh = t.boolean("weigh", "weigh the payload from the first step's torque balance "
                               "at rest, publish it at the second communication point and "
                               "start the regression's mass from it",
                               start=_SETTINGS.weigh)

    def _model_parameters(self) -> estimator.EstimatorParams:
        return estimator.EstimatorParams(
            m_init=self.m_init[0], J_init=self.J_init, f_v_init=self.f_v_init, r=self.r,
            forgetting=self.forgetting[0], filter_time=self.filter_time[0],
            update_period=self.update_period[0], mass_prior_rsd=self.mass_prior_rsd[0],
            winch_prior_rsd=self.winch_prior_rsd[0],
            torque_noise=self.torque_noise[0], rsd_max=self.rsd_max[0],
            bound_low=self.bound_low[0], bound_high=self.bound_high[0],
            weigh=bool(self.weigh[0]))

    def _estimator(self) -> estimator.EstimatorModel:
        """The model of the current parameters (made again when they are checked anew)."""
        if self._model is None or self._model.params is not self._params:
            self._model = estimator.EstimatorModel(self._params)
        return self._model

    def _inputs(self) -> estimator.EstimatorInputs:
        return estimator.EstimatorInputs(tuple(self.zeta), tuple(self.q), tuple(self.qd),
                                         tuple(self.phi), tuple(self.psi), tuple(self.qd_ref),
                                         self.table.value("tau_accel_gain"))

    def _start(self):
        self._state = None

    def _step(self, current_time, step_size):
        model, inputs = self._estimator(), self._inputs()
        state = self._state or model.initial_state(inputs)
        self._state = model.advance(state, current_time, step_size, inputs)
        self._publish()

    def _save(self):
        return {"state": estimator.pack_state(self._state)}

    def _load(self, saved):
        self._state = estimator.unpack_state(saved["state"])

    def _publish(self):
        out = self._estimator().outputs(self._state)
        self.m_hat[0], self.J_hat[:], self.f_v_hat[:] = out["m_hat"], out["J_hat"], out["f_v_hat"]
        self.m_rsd[0], self.J_rsd[:], self.f_v_rsd[:] = out["m_rsd"], out["J_rsd"], out["f_v_rsd"]
