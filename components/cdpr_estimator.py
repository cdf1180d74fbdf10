"""FMI 2.0 co-simulation slave: online estimate of the payload mass and of the winch data.

Thin glue over :mod:`.physics.estimator` (recursive least squares with forgetting on the
filtered winch equations; docs/estimator.md). The outputs are the estimator's state: they
change only in fmi2DoStep, never directly with the inputs, so that the loop reference -> PID
-> plant -> estimator -> reference has no algebraic loop. The filters start settled on the
inputs of the first step.
"""
from __future__ import annotations

from .cdpr_variables import CdprSlave
from .fmi_support import FmuInputError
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
        self._params: estimator.EstimatorParams | None = None
        self._state: estimator.EstimatorState | None = None  # None until the first step

    def _declare_inputs(self, t):
        self.zeta = t.real("zeta_m", 3, "input", "N.m", "commanded motor torque of winch {i}")
        self.q = t.real("q_m", 3, "input", "rad", "measured angle of winch {i}")
        self.qd = t.real("qd_m", 3, "input", "rad/s", "measured speed of winch {i}")
        self.phi = t.real("tau_per_kg", 3, "input", "N/kg",
                          "rigid-model tension of cable {i} per kg of payload (from the reference)")
        self.psi = t.real("tau_wrench", 3, "input", "N", "rigid-model tension of cable {i} "
                          "that balances the external force (from the reference)")
        self.qd_ref = t.real("qd_ref", 3, "input", "rad/s", "reference speed of winch {i} "
                             "(from the reference)")
        self.accel_gain = t.real("tau_accel_gain", (3, 3), "input", "1",
                                 "M = W^-1 W^-T at x_rg, row {i}, column {j} (from the reference)")

    def _declare_outputs(self, t):
        self.m_hat = t.real("m_hat", (), "output", "kg", "estimated payload mass",
                            start=defaults.DEFAULT_MASS)
        self.J_hat = t.real("J_hat", 3, "output", "kg.m2", "estimated inertia of winch {i}",
                            start=defaults.DEFAULT_WINCH_INERTIA)
        self.f_v_hat = t.real("f_v_hat", 3, "output", "N.m.s/rad",
                              "estimated viscous friction of winch {i}",
                              start=defaults.DEFAULT_VISCOUS_FRICTION)
        rsd = ("standard deviation of the {} estimate relative to its initial value (the "
               "estimate is published while it is at most rsd_max)")
        self.m_rsd = t.real("m_rsd", (), "output", "1", rsd.format("payload mass"),
                            start=_SETTINGS.mass_prior_rsd)
        self.J_rsd = t.real("J_rsd", 3, "output", "1", rsd.format("winch {i} inertia"),
                            start=_SETTINGS.winch_prior_rsd)
        self.f_v_rsd = t.real("f_v_rsd", 3, "output", "1", rsd.format("winch {i} friction"),
                              start=_SETTINGS.winch_prior_rsd)

    def _declare_parameters(self, t):
        self.m_init = t.real("m_init", (), "parameter", "kg", "initial payload mass estimate",
                             start=defaults.DEFAULT_MASS, low=1e-9)
        self.J_init = t.real("J_init", 3, "parameter", "kg.m2", "initial inertia estimate of "
                             "winch {i}", start=defaults.DEFAULT_WINCH_INERTIA, low=1e-12)
        self.f_v_init = t.real("f_v_init", 3, "parameter", "N.m.s/rad", "initial viscous "
                               "friction estimate of winch {i} (> 0: the estimate is relative "
                               "to it)", start=defaults.DEFAULT_VISCOUS_FRICTION, low=1e-12)
        self.r = t.real("r", 3, "parameter", "m/rad", "drum radius of winch {i} in the model: "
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

    def _build_params(self) -> estimator.EstimatorParams:
        p = estimator.EstimatorParams(
            m_init=self.m_init[0], J_init=self.J_init, f_v_init=self.f_v_init, r=self.r,
            forgetting=self.forgetting[0], filter_time=self.filter_time[0],
            update_period=self.update_period[0], mass_prior_rsd=self.mass_prior_rsd[0],
            winch_prior_rsd=self.winch_prior_rsd[0],
            torque_noise=self.torque_noise[0], rsd_max=self.rsd_max[0],
            bound_low=self.bound_low[0], bound_high=self.bound_high[0])
        problems = list(dict.fromkeys(self.table.bound_problems() + p.problems()))
        if problems:
            raise FmuInputError("; ".join(problems))
        return p

    def _inputs(self) -> estimator.EstimatorInputs:
        return estimator.EstimatorInputs(tuple(self.zeta), tuple(self.q), tuple(self.qd),
                                         tuple(self.phi), tuple(self.psi), tuple(self.qd_ref),
                                         self.table.value("tau_accel_gain"))

    def _initialize(self):
        self._params = self._build_params()
        self._state = None
        self._publish(self._params.initial, self._params.prior_rsd)

    def _step(self, current_time, step_size):
        inputs = self._inputs()
        state = self._state or estimator.initial_state(inputs, self._params)
        self._state = estimator.estimator_step(state, inputs, step_size, self._params)
        self._publish(self._state.published, estimator.relative_std(self._state))

    def _internal(self):
        return {"state": None if self._state is None else self._state._asdict()}

    def _restore(self, internal):
        saved = internal["state"]
        self._state = None if saved is None else estimator.EstimatorState(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()})
        self._params = self._build_params() if self.ready else None

    def _publish(self, values, rsd):
        self.m_hat[0], self.J_hat[:], self.f_v_hat[:] = values[0], values[1:4], values[4:7]
        self.m_rsd[0], self.J_rsd[:], self.f_v_rsd[:] = rsd[0], rsd[1:4], rsd[4:7]
