"""FMI 2.0 co-simulation slave: helix trajectory, feed-forward and reference models.

Thin glue over :mod:`.physics.reference`. The parameter ``model``, an FMI Enumeration
(``ReferenceModel``), selects the reference model (paper §2; the two elasto-dynamic readings:
docs/model.md):

- rigid (0): q_ref = q_rg;
- elasto_static (1): q_ref = q_rg + dl_es / r (eqs. 5-6);
- elasto_dynamic (2), closed-loop predictor: an internal copy of the plant and of the PID,
  driven by zeta_rg and tracking the elasto-static reference, predicts x_ed (eqs. 7-9);
- elasto_dynamic_open_loop (3): the EE on elastic cables whose unstretched lengths follow
  the rigid model (the literal reading of eqs. 7-9).

The Boolean parameter ``winch_feedforward`` (beyond the paper, default false) adds the
winches' inverse dynamics to the feed-forward: zeta_rg = r tau_rg + J qdd_ref + f_v qd_ref,
with this FMU's own ``r``, ``J``, ``f_v`` and the exact derivatives of the chosen q_ref.

With the Boolean parameter ``use_estimates`` (default false) the payload mass and the winch
data come from the inputs ``m_hat``, ``J_hat[i]``, ``f_v_hat[i]`` (CdprEstimator's outputs)
instead of the parameters ``m``, ``J[i]``, ``f_v[i]``, in every model, in the feed-forward and
in the predictors. An input set at a communication point enters the step that follows it: the
outputs never depend on these inputs directly (no algebraic loop through the estimator). At
initialization the parameters hold. The outputs ``tau_per_kg`` and ``tau_wrench`` are the parts
of the rigid-model tension, tau_rg = m tau_per_kg + tau_wrench, the estimator regresses on.
"""
from __future__ import annotations

import dataclasses

from .cdpr_variables import CdprSlave, declare_gains, declare_robot_parameters, robot_from_table
from .fmi_support import Enumeration, FmuInputError, StepRefused
from .physics import params as defaults
from .physics.params import HelixParams, PidGains, all_finite
from .physics import reference
from .physics.geometry import GeometryError, cable_vectors
from .physics.trajectory import start_point

_DEFAULT_HELIX = HelixParams()
_MODEL_TEXT = {
    "rigid": "rigid model: q_ref = q_rg (paper §2.1)",
    "elasto_static": "elasto-static model: q_ref = q_rg + dl_es / r (paper eqs. 5-6)",
    "elasto_dynamic": "elasto-dynamic model, closed-loop predictor: a copy of the plant and "
                      "of the PID, driven by zeta_rg, predicts x_ed (paper eqs. 7-9)",
    "elasto_dynamic_open_loop": "elasto-dynamic model, open loop: the EE on elastic cables "
                                "whose unstretched lengths follow the rigid model (eqs. 7-9 "
                                "read literally)",
}
#: The reference models, in the order of the values physics.reference takes.
REFERENCE_MODEL = Enumeration("ReferenceModel", "reference model of paper §2",
                              tuple((name, _MODEL_TEXT[name]) for name in reference.REFERENCE_MODELS))


class CdprReference(CdprSlave):
    """Desired helix x_rg(t), rigid feed-forward zeta_rg and the reference winch angles q_ref."""

    description = ("CDPR reference model: helix trajectory (eq. 10), rigid feed-forward "
                   "(eq. 2) and rigid / elasto-static / elasto-dynamic reference winch angles")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self.x_rg = t.real("x_rg", 3, "output", "m", "desired EE position x_rg, coordinate {axis}")
        self.v_rg = t.real("v_rg", 3, "output", "m/s", "desired EE velocity, coordinate {axis}")
        self.zeta_rg = t.real("zeta_rg", 3, "output", "N.m",
                              "feed-forward motor torque zeta_rg = r tau_rg of winch {i} (eq. 2); "
                              "with winch_feedforward, r tau_rg + J qdd_ref + f_v qd_ref")
        self.tau_rg = t.real("tau_rg", 3, "output", "N", "rigid-model tension tau_rg of cable {i} (eq. 2)")
        self.q_ref = t.real("q_ref", 3, "output", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", 3, "output", "rad/s", "rate of the reference angle of winch {i}")
        self.tau_per_kg = t.real("tau_per_kg", 3, "output", "N/kg",
                                 "rigid-model tension of cable {i} per kg of payload, "
                                 "W^-1 (a_rg + g e_z)")
        self.tau_wrench = t.real("tau_wrench", 3, "output", "N",
                                 "rigid-model tension of cable {i} that balances the external "
                                 "force, -W^-1 w_e")
        self.accel_gain = t.real("tau_accel_gain", (3, 3), "output", "1",
                                 "M = W^-1 W^-T at x_rg, row {i}, column {j}: the tension per "
                                 "kg of cable {i} for a unit acceleration of cable {j}'s length")
        self._declare_estimate_inputs(t)
        self.x_model = t.real("x_model", 3, "output", "m",
                              "EE position the reference model expects (x_ed for the "
                              "elasto-dynamic models, x_rg otherwise), coordinate {axis}")
        self.model = t.enumeration("model", REFERENCE_MODEL, "reference model: rigid, "
                                   "elasto_static, elasto_dynamic (closed-loop predictor) or "
                                   "elasto_dynamic_open_loop", start="rigid")
        self.winch_ff = t.boolean("winch_feedforward",
                                  "beyond the paper: add the winches' inverse dynamics "
                                  "J qdd_ref + f_v qd_ref [N.m] to the feed-forward zeta_rg "
                                  "(also in the predictor's copy of the PID)", start=False)
        a_start = _DEFAULT_HELIX.a
        self.a = [t.real(f"a{k}", (), "parameter", "rad", f"helix polynomial coefficient a_{k} (eq. 10)",
                         start=a_start[k]) for k in range(6)]
        self.radius = t.real("R_helix", (), "parameter", "m", "helix radius R (eq. 10)",
                             start=_DEFAULT_HELIX.radius, low=0.0)
        self.pitch = t.real("p_t", (), "parameter", "m/rad", "helix pitch p_t (eq. 10)",
                            start=_DEFAULT_HELIX.pitch)
        self.beta = [t.real(f"beta{k}", (), "parameter", "m", f"helix constant beta_{k} (eq. 10)",
                            start=_DEFAULT_HELIX.centre[k]) for k in range(3)]
        self.t_sim = t.real("t_sim", (), "parameter", "s", "trajectory duration t_sim (eq. 10)",
                            start=_DEFAULT_HELIX.duration, low=1e-9)
        self.f_ext = t.real("f_ext", 3, "parameter", "N",
                            "external force w_e on the EE assumed by the feed-forward, along {axis}")
        declare_robot_parameters(t)
        self.kp, self.ki, self.kd = declare_gains(t, "predictor ")
        self.h_max = t.real("h_max", (), "parameter", "s", "largest internal RK4 step of the predictors",
                            start=1e-3, low=1e-9)
        self.cond_max = t.real("cond_max", (), "parameter", "1",
                               "largest accepted condition number of the wrench matrix W",
                               start=1e3, low=1.0)
        self.tau_min = t.real("tau_min", (), "parameter", "N",
                              "smallest accepted rigid-model cable tension", start=0.0, low=0.0)
        self.l0 = t.real("l0", 3, "calculatedParameter", "m",
                         "cable length l0 of cable {i} at the trajectory start, where q = 0 (homing)")
        self._declare_initial_dependencies()
        self._z: list = []
        self._params: reference.ReferenceParams | None = None
        self._ff: reference.FeedForward | None = None  # feed-forward at self._time (derived)

    def _declare_estimate_inputs(self, t):
        self.use_estimates = t.boolean("use_estimates", "take the payload mass and the winch "
                                       "data from the inputs m_hat, J_hat, f_v_hat (from the "
                                       "step after they are set) instead of m, J, f_v",
                                       start=False)
        self.m_hat = t.real("m_hat", (), "input", "kg", "estimated payload mass, used with "
                            "use_estimates", start=defaults.DEFAULT_MASS, low=1e-9)
        self.J_hat = t.real("J_hat", 3, "input", "kg.m2", "estimated inertia of winch {i}, "
                            "used with use_estimates", start=defaults.DEFAULT_WINCH_INERTIA,
                            low=1e-12)
        self.f_v_hat = t.real("f_v_hat", 3, "input", "N.m.s/rad", "estimated viscous friction "
                              "of winch {i}, used with use_estimates",
                              start=defaults.DEFAULT_VISCOUS_FRICTION, low=0.0)
        self._estimates: tuple | None = None  # the estimates self._params holds

    def _declare_initial_dependencies(self):
        """What each output depends on at t0, over every model and winch_feedforward.

        The helix gives x_rg and v_rg; the rigid inverse dynamics adds the geometry and the
        loads (tau_rg, zeta_rg = r tau_rg); the elastic models add ES, and the elasto-dynamic
        ones start their EE at the static equilibrium of their winch angles (x_model); the
        winch feed-forward adds the winches and, through the open-loop model's cable rates,
        the damping. The predictor's gains and every limit (h_max, cond_max, tau_min) do not
        change a value at t0.
        """
        helix = [f"a{k}" for k in range(6)] + ["R_helix", "p_t", "beta0", "beta1", "beta2", "t_sim"]
        loads = ["b", "m", "g", "f_ext"]
        elastic = [*loads, "r", "E", "d_cable", "model"]
        t = self.table
        t.depends_initially(["x_rg", "v_rg"], helix)
        t.depends_initially(["l0"], [*helix, "b"])
        t.depends_initially(["tau_rg"], [*helix, *loads])
        t.depends_initially(["tau_per_kg"], [*helix, "b", "g"])
        t.depends_initially(["tau_wrench"], [*helix, "b", "f_ext"])
        t.depends_initially(["tau_accel_gain"], [*helix, "b"])
        t.depends_initially(["q_ref"], [*helix, *elastic, "q0"])
        t.depends_initially(["qd_ref"], [*helix, *elastic])
        t.depends_initially(["x_model"], [*helix, *elastic, "q0"])
        t.depends_initially(["zeta_rg"], [*helix, *elastic, "q0", "J", "f_v", "c_damp",
                                          "winch_feedforward"])

    def _build_params(self) -> reference.ReferenceParams:
        problems = self.table.bound_problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        helix = HelixParams(a=[a[0] for a in self.a], radius=self.radius[0],
                              pitch=self.pitch[0], centre=[b[0] for b in self.beta],
                              duration=self.t_sim[0])
        self.l0[:] = cable_vectors(start_point(helix), self.table.value("b"))[0]
        params = reference.ReferenceParams(
            robot=robot_from_table(self.table, tuple(self.l0)), helix=helix,
            gains=PidGains(kp=self.kp, ki=self.ki, kd=self.kd),
            f_ext=self.f_ext, h_max=self.h_max[0], cond_max=self.cond_max[0],
            tau_min=self.tau_min[0], winch_feedforward=self.winch_ff[0])
        problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    def _with_estimates(self) -> reference.ReferenceParams:
        """The parameters with the estimates of the inputs (with use_estimates)."""
        estimates = (self.m_hat[0], *self.J_hat, *self.f_v_hat)
        if estimates == self._estimates:
            return self._params
        robot = dataclasses.replace(self._params.robot, mass=estimates[0],
                                    inertia=estimates[1:4], friction=estimates[4:7])
        problems = robot.problems()
        if problems:
            raise StepRefused("the estimates are out of range: " + "; ".join(problems))
        self._estimates = estimates
        return dataclasses.replace(self._params, robot=robot)

    def _initialize(self):
        self._estimates = None
        self._params = self._build_params()
        self._z = reference.initial_model_state(self.model[0], self._params, self._time)
        self._ff = self._publish(self._time, self._z)

    def _step(self, current_time, step_size):
        if self.use_estimates[0]:
            self._params = self._with_estimates()
        try:
            z = reference.step_model_state(self.model[0], current_time, self._z, step_size,
                                         self._params, self._ff)
            ff = self._publish(current_time + step_size, z)
        except (reference.ReferenceModelError, GeometryError, ValueError) as exc:
            raise StepRefused(str(exc)) from None
        self._z, self._ff = z, ff

    def _internal(self):
        return {"z": self._z}

    def _restore(self, internal):
        self._z = list(internal["z"])
        self._estimates = None
        self._params = self._build_params() if self.ready else None
        self._ff = None

    def _publish(self, time, z) -> reference.FeedForward:
        """Compute the outputs at ``time`` from state ``z``; nothing is written on failure."""
        p = self._params
        ff = reference.feed_forward(time, p)
        q_ref, qd_ref, x_model = reference.reference_outputs(self.model[0], ff, z, p.robot)
        zeta = reference.feedforward_torque(self.model[0], ff, z, p, qd_ref)
        if not all_finite((*q_ref, *qd_ref, *x_model, *zeta)):
            raise reference.ReferenceModelError(
                f"t = {time:.6g} s: the reference model diverged (x_model = {list(x_model)} m)")
        self.x_rg[:], self.v_rg[:] = ff.x, ff.v
        self.zeta_rg[:], self.tau_rg[:] = zeta, ff.tau
        self.tau_per_kg[:], self.tau_wrench[:] = ff.tau_per_kg, ff.tau_wrench
        self.accel_gain[:] = [v for row in ff.accel_gain for v in row]
        self.q_ref[:], self.qd_ref[:], self.x_model[:] = q_ref, qd_ref, x_model
        return ff
