"""FMI 2.0 co-simulation slave: helix trajectory, feed-forward and reference models.

Thin glue over :mod:`components.physics.reference`. The parameter ``model`` selects the
reference model (paper §2, design notes §5):

- 0 rigid: q_ref = q_rg;
- 1 elasto-static: q_ref = q_rg + dl_es / r (eqs. 5-6);
- 2 elasto-dynamic, closed-loop predictor: an internal copy of the plant and of the PID,
  driven by zeta_rg and tracking the elasto-static reference, predicts x_ed (eqs. 7-9);
- 3 elasto-dynamic, open-loop: the EE on elastic cables whose unstretched lengths follow
  the rigid model (the literal reading of eqs. 7-9).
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
from components.physics import reference as physics
from components.physics.geometry import GeometryError, cable_vectors
from components.physics.trajectory import start_point

_DEFAULT_HELIX = P.HelixParams()
_DEFAULT_GAINS = P.PAPER_GAINS["rigid"]


class CdprReference(Fmi2Slave):
    """Desired helix x_rg(t), rigid feed-forward zeta_rg and the reference winch angles q_ref."""

    author = "cdpr-cosim"
    description = ("CDPR reference model: helix trajectory (eq. 10), rigid feed-forward "
                   "(eq. 2) and rigid / elasto-static / elasto-dynamic reference winch angles")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=15.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.failure: str | None = None  # why this instance can no longer step
        self._initializing = False  # between enter and exit of initialization mode
        self._init_key: bytes | None = None  # knowns behind the outputs computed in it
        t = self.table = VariableTable(self)
        self.x_rg = t.real("x_rg", 3, "output", "m", "desired EE position x_rg, coordinate {axis}")
        self.v_rg = t.real("v_rg", 3, "output", "m/s", "desired EE velocity, coordinate {axis}")
        self.zeta_rg = t.real("zeta_rg", 3, "output", "N.m",
                              "feed-forward motor torque zeta_rg = r tau_rg of winch {i} (eq. 2)")
        self.tau_rg = t.real("tau_rg", 3, "output", "N", "rigid-model tension tau_rg of cable {i} (eq. 2)")
        self.q_ref = t.real("q_ref", 3, "output", "rad", "reference angle q_ref of winch {i}")
        self.qd_ref = t.real("qd_ref", 3, "output", "rad/s", "rate of the reference angle of winch {i}")
        self.x_model = t.real("x_model", 3, "output", "m",
                              "EE position the reference model expects (x_ed for the "
                              "elasto-dynamic models, x_rg otherwise), coordinate {axis}")
        self.model = t.integer("model", "reference model: 0 rigid, 1 elasto-static, "
                               "2 elasto-dynamic closed-loop predictor, 3 elasto-dynamic open-loop",
                               start=physics.RIGID, low=0, high=len(physics.REFERENCE_MODELS) - 1)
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
        self.robot_vars = declare_robot_parameters(t)
        self.kp = t.real("Kp", 3, "parameter", "N.m/rad", "predictor PID proportional gain, winch {i}",
                         start=_DEFAULT_GAINS[0], low=0.0)
        self.ki = t.real("Ki", 3, "parameter", "N.m/(rad.s)", "predictor PID integral gain, winch {i}",
                         start=_DEFAULT_GAINS[1], low=0.0)
        self.kd = t.real("Kd", 3, "parameter", "N.m.s/rad", "predictor PID derivative gain, winch {i}",
                         start=_DEFAULT_GAINS[2], low=0.0)
        self.h_max = t.real("h_max", (), "parameter", "s", "largest internal RK4 step of the predictors",
                            start=1e-3, low=1e-9)
        self.cond_max = t.real("cond_max", (), "parameter", "1",
                               "largest accepted condition number of the wrench matrix W",
                               start=1e3, low=1.0)
        self.tau_min = t.real("tau_min", (), "parameter", "N",
                              "smallest accepted rigid-model cable tension", start=0.0, low=0.0)
        self.l0 = t.real("l0", 3, "calculatedParameter", "m",
                         "cable length l0 of cable {i} at the trajectory start, where q = 0 (homing)")
        self._z = np.zeros(0)
        self._time = 0.0
        self._params: physics.ReferenceParams | None = None
        self._ff: physics.FeedForward | None = None  # feed-forward at self._time (derived)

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
        return self.table.snapshot({"z": self._z, "time": self._time,
                                    "initialized": self._params is not None,
                                    "failure": self.failure})

    @guarded()
    def _set_fmu_state(self, state):
        internal = self.table.restore(state)
        self.failure = internal["failure"]
        self._z = np.array(internal["z"])
        self._time = float(internal["time"])
        self._params = self._build_params() if internal["initialized"] else None
        self._ff = None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def _build_params(self) -> physics.ReferenceParams:
        problems = self.table.bound_problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        helix = P.HelixParams(a=np.array([float(a[()]) for a in self.a]), radius=float(self.radius[()]),
                              pitch=float(self.pitch[()]),
                              centre=np.array([float(b[()]) for b in self.beta]),
                              duration=float(self.t_sim[()]))
        self.l0[:] = cable_vectors(start_point(helix), self.robot_vars["b"])[0]
        params = physics.ReferenceParams(
            robot=robot_from_arrays(self.robot_vars, self.l0), helix=helix,
            gains=P.PidGains(kp=self.kp.copy(), ki=self.ki.copy(), kd=self.kd.copy()),
            f_ext=self.f_ext.copy(), h_max=float(self.h_max[()]), cond_max=float(self.cond_max[()]),
            tau_min=float(self.tau_min[()]))
        problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    def enter_initialization_mode(self):
        self._initializing = True

    def _initialize(self):
        self._params = self._build_params()
        self._z = physics.initial_model_state(int(self.model[0]), self._params)
        self._ff = self._publish(self._time, self._z)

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
        try:
            z = physics.step_model_state(int(self.model[0]), current_time, self._z, step_size,
                                         self._params, self._ff)
            ff = self._publish(current_time + step_size, z)
        except (physics.ReferenceModelError, GeometryError) as exc:
            self.log(f"{self.instance_name}: step from t = {current_time!r} s refused: {exc}",
                     Fmi2Status.error)
            return False
        self._z = z
        self._time = current_time + step_size
        self._ff = ff
        return True

    def _publish(self, time, z) -> physics.FeedForward:
        """Compute the outputs at ``time`` from state ``z``; nothing is written on failure."""
        p = self._params
        ff = physics.feed_forward(time, p)
        q_ref, qd_ref, x_model = physics.reference_outputs(int(self.model[0]), ff, z, p.robot)
        if not (np.all(np.isfinite(q_ref)) and np.all(np.isfinite(x_model))):
            raise physics.ReferenceModelError(
                f"t = {time:.6g} s: the reference model diverged (x_model = {x_model.tolist()} m)")
        self.x_rg[:], self.v_rg[:] = ff.x, ff.v
        self.zeta_rg[:], self.tau_rg[:] = ff.zeta, ff.tau
        self.q_ref[:], self.qd_ref[:], self.x_model[:] = q_ref, qd_ref, x_model
        return ff
