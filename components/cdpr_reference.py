"""Co-simulation slave (FMI 2.0 and FMI 3.0 FMUs): helix trajectory, feed-forward and reference models.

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
The output ``d_zeta_ff[i]`` is what the step's new estimates changed of zeta_rg (at the new
state, with the new estimates minus with the old ones), for the PID's bumpless transfer; 0 at
a step without a change. A change of q_ref is left to the PID: it is a new target.
"""
from __future__ import annotations

import dataclasses
import math

from .cdpr_variables import CdprSlave, declare_gains, declare_robot_parameters, robot_from_table
from .fmi_support import Enumeration, StepRefused, _Meta
from .physics import params as defaults
from .physics.params import HelixParams, PidGains, all_finite
from .physics import reference
from .physics.geometry import GeometryError, cable_vectors
from .physics import tension
from .physics.tension import DISTRIBUTION_METHODS, NO_UPPER_BOUND
from .physics.trajectory import start_point
from .pythonfmu_api import Boolean, Fmi2Causality, Fmi2Status, Fmi2Variability
from .robot_data import ROBOT

_DEFAULT_HELIX = HelixParams()
#: The reference models, in the order of the values physics.reference takes (its registry).
REFERENCE_MODEL = Enumeration("ReferenceModel", "reference model of paper §2",
                              tuple((name, cls.description) for name, cls in reference.MODELS.items()))
#: The tension distributions of a redundant robot (physics.tension's registry).
TENSION_METHOD = Enumeration("TensionMethod", "tension distribution of a redundant robot",
                             tuple((name, entry.description)
                                   for name, entry in DISTRIBUTION_METHODS.items()))


class CdprReference(CdprSlave):
    """Desired helix x_rg(t), rigid feed-forward zeta_rg and the reference winch angles q_ref."""

    description = ("CDPR reference model: helix trajectory (eq. 10), rigid feed-forward "
                   "(eq. 2) and rigid / elasto-static / elasto-dynamic reference winch angles")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        n = self.n_cables
        self.x_rg = t.real("x_rg", 3, "output", "m", "desired EE position x_rg, coordinate {axis}")
        self.v_rg = t.real("v_rg", 3, "output", "m/s", "desired EE velocity, coordinate {axis}")
        self.zeta_rg = t.real("zeta_rg", n, "output", "N.m",
                              "feed-forward motor torque zeta_rg = r tau_rg of winch {i} (eq. 2); "
                              "with winch_feedforward, r tau_rg + J qdd_ref + f_v qd_ref")
        self.tau_rg = t.real("tau_rg", n, "output", "N", "rigid-model tension tau_rg of cable {i} "
                             "(eq. 2; N > 3: from the tension distribution)")
        self.q_ref = t.real("q_ref", n, "output", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", n, "output", "rad/s", "rate of the reference angle of winch {i}")
        if n == 3:
            per_kg, wrench, gain = "W^-1 (a_rg + g e_z)", "-W^-1 w_e", "M = W^-1 W^-T"
        else:
            per_kg, wrench, gain = ("P (a_rg + g e_z), P = dtau/dw of the distribution",
                                    "tau_rg - m tau_per_kg", "M = P (W^+)^T")
        self.tau_per_kg = t.real("tau_per_kg", n, "output", "N/kg",
                                 "rigid-model tension of cable {i} per kg of payload, " + per_kg)
        self.tau_wrench = t.real("tau_wrench", n, "output", "N",
                                 "rigid-model tension of cable {i} that balances the external "
                                 "force, " + wrench)
        self.accel_gain = t.real("tau_accel_gain", (n, n), "output", "1",
                                 gain + " at x_rg, row {i}, column {j}: the tension per "
                                 "kg of cable {i} for a unit acceleration of cable {j}'s length")
        self.feasible = self._declare_boolean_output(
            "tensions_feasible", "whether the tension distribution found tensions within "
            "[t_min, t_max] (always true for N = 3 unless a bound is violated)")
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
        self.tension_method = t.enumeration(
            "tension_method", TENSION_METHOD, "tension distribution of the rigid model for a "
            "redundant robot (N > 3): qp (bounded minimum norm), icf (Pott's improved closed "
            "form) or cf (closed form); for N = 3 the tensions are unique and it changes nothing",
            start="qp")
        self.t_min = t.real("t_min", n, "parameter", "N", "lower tension bound t_min of cable {i} "
                            "kept by the tension distribution", start=ROBOT["t_min"], low=0.0)
        self.t_max = t.real("t_max", n, "parameter", "N", "upper tension bound t_max of cable {i} "
                            f"kept by the tension distribution; {NO_UPPER_BOUND:g} or more means "
                            "none (inf)", low=0.0,
                            start=[v if math.isfinite(v) else NO_UPPER_BOUND for v in ROBOT["t_max"]])
        self.kp, self.ki, self.kd = declare_gains(t, "predictor ")
        self.h_max = t.real("h_max", (), "parameter", "s", "largest internal RK4 step of the predictors",
                            start=1e-3, low=1e-9)
        self.cond_max = t.real("cond_max", (), "parameter", "1",
                               "largest accepted condition number of the wrench matrix W",
                               start=1e3, low=1.0)
        self.tau_min = t.real("tau_min", (), "parameter", "N",
                              "smallest accepted rigid-model cable tension", start=0.0, low=0.0)
        self.l0 = t.real("l0", n, "calculatedParameter", "m",
                         "cable length l0 of cable {i} at the trajectory start, where q = 0 (homing)")
        self.d_zeta_ff = t.real("d_zeta_ff", n, "output", "N.m", "change of zeta_rg of winch {i} "
                                "that new estimates made at this "
                                "communication point (0 without use_estimates, or when they "
                                "did not change): the PID's bumpless transfer")
        self._declare_initial_dependencies()
        self._state: reference.ReferenceState | None = None
        self._ff: reference.FeedForward | None = None  # feed-forward at self._time (derived)
        self._was_feasible = True

    def _declare_boolean_output(self, name, description) -> list:
        """A Boolean output (the table declares Reals and fixed parameters only)."""
        t = self.table
        arr = [True]
        t.arrays[name], t.shapes[name] = arr, ()
        self.register_variable(Boolean(name, causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description=description, getter=lambda: arr[0]))
        t.meta[name] = _Meta(None, None, None, "output")
        return arr

    def _declare_estimate_inputs(self, t):
        self.use_estimates = t.boolean("use_estimates", "take the payload mass and the winch "
                                       "data from the inputs m_hat, J_hat, f_v_hat (from the "
                                       "step after they are set) instead of m, J, f_v",
                                       start=False)
        self.m_hat = t.real("m_hat", (), "input", "kg", "estimated payload mass, used with "
                            "use_estimates", start=defaults.DEFAULT_MASS, low=1e-9)
        self.J_hat = t.real("J_hat", self.n_cables, "input", "kg.m2", "estimated inertia of winch {i}, "
                            "used with use_estimates", start=defaults.DEFAULT_WINCH_INERTIA,
                            low=1e-12)
        self.f_v_hat = t.real("f_v_hat", self.n_cables, "input", "N.m.s/rad", "estimated viscous friction "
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
        t.depends_initially(["d_zeta_ff"], [])  # 0 at t0: no estimate has changed yet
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
        # A redundant robot's tensions come from the distribution within the bounds; its active
        # set, which P = dt/dw and the bounds' share of tau_wrench = tau_rg - m tau_per_kg are
        # of, depends on the whole wrench (the loads).
        if self.n_cables > 3:
            bounds = ["t_min", "t_max", "tension_method"]
            for name in ("tau_rg", "tau_per_kg", "tau_wrench", "tau_accel_gain", "q_ref",
                         "qd_ref", "x_model", "zeta_rg"):
                t.depends_initially([name], bounds)
            t.depends_initially(["tau_per_kg", "tau_wrench", "tau_accel_gain"], loads)
        t.depends_initially(["tensions_feasible"], [*helix, *loads, "t_min", "t_max",
                                                    "tension_method"])

    def _model_parameters(self) -> reference.ReferenceParams:
        helix = HelixParams(a=[a[0] for a in self.a], radius=self.radius[0],
                              pitch=self.pitch[0], centre=[b[0] for b in self.beta],
                              duration=self.t_sim[0])
        self.l0[:] = cable_vectors(start_point(helix), self.table.value("b"))[0]
        robot = dataclasses.replace(
            robot_from_table(self.table, tuple(self.l0)), t_min=tuple(self.t_min),
            t_max=tuple(tension.upper_bound(v) for v in self.t_max))
        return reference.ReferenceParams(
            robot=robot, helix=helix, gains=PidGains(kp=self.kp, ki=self.ki, kd=self.kd),
            f_ext=self.f_ext, h_max=self.h_max[0], cond_max=self.cond_max[0],
            tau_min=self.tau_min[0], winch_feedforward=self.winch_ff[0],
            tension_method=TENSION_METHOD.items[self.tension_method[0]][0])

    def _with_estimates(self) -> reference.ReferenceParams:
        """The parameters with the estimates of the inputs (with use_estimates)."""
        estimates = (self.m_hat[0], *self.J_hat, *self.f_v_hat)
        if estimates == self._estimates:
            return self._params
        n = self.n_cables
        robot = dataclasses.replace(self._params.robot, mass=estimates[0],
                                    inertia=estimates[1:1 + n], friction=estimates[1 + n:])
        problems = robot.problems()
        if problems:
            raise StepRefused("the estimates are out of range: " + "; ".join(problems))
        self._estimates = estimates
        return dataclasses.replace(self._params, robot=robot)

    def _model(self) -> reference.ReferenceModel:
        return reference.model_class(self.model[0])(self._params)

    def _start(self):
        self.d_zeta_ff[:] = (0.0,) * self.n_cables
        self._estimates = None
        self._was_feasible = True
        self._state = self._model().initial_state(t0=self._time)
        self._ff = None

    def _step(self, current_time, step_size):
        before = self._params
        if self.use_estimates[0]:
            self._params = self._with_estimates()
        model = self._model()
        try:
            state = model.advance(self._state, current_time, step_size, ff=self._ff)
            state = state._replace(time=current_time + step_size)
            outputs = self._outputs(model, state)
            change = (self._share_change(before, state, outputs)
                      if self._params is not before else (0.0,) * self.n_cables)
        except (reference.ReferenceModelError, GeometryError, ValueError) as exc:
            raise StepRefused(str(exc)) from None
        self._state = state
        self._write(outputs)
        self.d_zeta_ff[:] = change

    def _share_change(self, before, state, outputs) -> tuple:
        """zeta_rg at ``state`` with the new estimates (``outputs``) minus with the parameters
        ``before`` them."""
        old = reference.model_class(self.model[0])(before).outputs(state)
        return tuple(a - b for a, b in zip(outputs["zeta_rg"], old["zeta_rg"]))

    def _save(self):
        if self._state is None:  # before initialization: no model state yet
            return {"z": None, "model_time": None}
        return {"z": list(self._state.internal), "model_time": self._state.time}

    def _load(self, saved):
        self._state = (None if saved["z"] is None
                       else reference.ReferenceState(float(saved["model_time"]), list(saved["z"])))
        self._estimates = None
        self._ff = None

    def _publish(self):
        self._write(self._outputs(self._model(), self._state))

    def _outputs(self, model, state) -> dict:
        """The outputs at ``state``; an error (and nothing written) when they are not finite."""
        out = model.outputs(state)
        q_ref, qd_ref, x_model, zeta = out["q_ref"], out["qd_ref"], out["x_model"], out["zeta_rg"]
        if not all_finite((*q_ref, *qd_ref, *x_model, *zeta)):
            raise reference.ReferenceModelError(
                f"t = {state.time:.6g} s: the reference model diverged (x_model = {list(x_model)} m)")
        return out

    def _write(self, out) -> None:
        ff = out["feed_forward"]
        self.x_rg[:], self.v_rg[:] = out["x_rg"], out["v_rg"]
        self.zeta_rg[:], self.tau_rg[:] = out["zeta_rg"], out["tau_rg"]
        self.tau_per_kg[:], self.tau_wrench[:] = out["tau_per_kg"], out["tau_wrench"]
        self.accel_gain[:] = out["tau_accel_gain"]
        self.q_ref[:], self.qd_ref[:], self.x_model[:] = out["q_ref"], out["qd_ref"], out["x_model"]
        self.feasible[0] = ff.feasible
        if not ff.feasible and self._was_feasible:
            self.log(f"{self.instance_name}: t = {ff.t:.6g} s: the tension distribution "
                     f"{self._params.tension_method} found no tensions within [t_min, t_max]: "
                     f"{ff.message}", Fmi2Status.warning)
        self._was_feasible = ff.feasible
        self._ff = ff
