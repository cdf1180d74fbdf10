"""What the CDPR slaves declare alike: the robot parameters, the PID gains, the base class.

The generic FMI glue is in :mod:`.fmi_support`; this module holds the CDPR's declarations
(docs/model.md) on top of it. The robot is :mod:`.robot_data`'s: N = ``N_CABLES`` elements in
every per-cable variable, its data as start values.
"""
from __future__ import annotations

from . import __version__
from .fmi_support import FmuInputError, GuardedSlave, VariableTable
from .physics import params
from .pythonfmu_api import DefaultExperiment
from .robot_data import N_CABLES, ROBOT


class CdprSlave(GuardedSlave):
    """Base of the CDPR slaves: author, version, the paper's experiment (0-15 s, 1 ms), and the
    life cycle of the model's parameters.

    The base owns the parameters' life cycle: at initialization and after a state is restored
    (once initialized) it builds them from the variables with :meth:`_model_parameters` and
    checks them (the declared bounds first, then the model's own ``problems()``, so that a value
    out of both is one message), raising :class:`~.fmi_support.FmuInputError` with every
    problem. Subclasses fill in:

    ``_model_parameters()``
        The model's parameter object (with a ``problems()`` method) from the variables.
    ``_start()``
        The initial state from ``self._params``; then the outputs are published.
    ``_publish()``
        Write the outputs from the state.
    ``_save()`` / ``_load(saved)``
        The model's state beyond the variables (JSON-able), for FMU states.
    """

    author = "cdpr-cosim"
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=15.0, step_size=1e-3)
    #: Number of cables N of the robot the FMU is built for.
    n_cables = N_CABLES

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._params = None

    # --- hooks ---------------------------------------------------------------------------------
    def _model_parameters(self):
        raise NotImplementedError

    def _start(self) -> None:
        raise NotImplementedError

    def _publish(self) -> None:
        raise NotImplementedError

    def _save(self) -> dict:
        return {}

    def _load(self, saved: dict) -> None:
        pass

    # --- the life cycle ------------------------------------------------------------------------
    def _checked_parameters(self):
        """The model's parameters, checked; FmuInputError naming every problem."""
        problems = self.table.bound_problems()
        parameters = None
        if not problems:
            parameters = self._model_parameters()
            problems = parameters.problems()
        if problems:
            raise FmuInputError("; ".join(dict.fromkeys(problems)))
        return parameters

    def _initialize(self):
        self._params = self._checked_parameters()
        self._start()
        self._publish()

    def _internal(self):
        return self._save()

    def _restore(self, internal):
        self._load(internal)
        self._params = self._checked_parameters() if self.ready else None


def declare_robot_parameters(table: VariableTable) -> dict[str, list]:
    """Declare the robot data of docs/model.md as fixed parameters.

    Used by the plant and by the reference model (whose predictors carry their own copy of the
    robot model). Returns the backing lists by parameter name.
    """
    exit_low, exit_high = -1e3, 1e3
    n = N_CABLES
    declared = {
        "b": table.real("b", (n, 3), "parameter", "m",
                        "cable exit point b_{i}, coordinate {axis} (paper §3)",
                        start=ROBOT["exit_points"], low=exit_low, high=exit_high),
        "m": table.real("m", (), "parameter", "kg", "end-effector mass m (paper §3)",
                        start=ROBOT["mass"], low=1e-9),
        "g": table.real("g", (), "parameter", "m/s2", "gravity acceleration g, along -z",
                        start=ROBOT["gravity"], low=1e-9),
        "E": table.real("E", (), "parameter", "Pa", "cable modulus of elasticity E (paper eq. 5)",
                        start=ROBOT["E"], low=1.0),
        "d_cable": table.real("d_cable", (), "parameter", "m", "cable diameter",
                              start=ROBOT["diameter"], low=1e-9),
        "c_damp": table.real("c_damp", (), "parameter", "N.s/m",
                             "Kelvin-Voigt cable damping (0 in the paper)",
                             start=ROBOT["damping"], low=0.0),
        "r": table.real("r", n, "parameter", "m/rad",
                        "drum radius incl. gear of winch {i}: cable length per winch radian (R of eq. 1)",
                        start=ROBOT["drum_radius"], low=1e-9),
        "J": table.real("J", n, "parameter", "kg.m2", "inertia J of winch {i} about its axis",
                        start=ROBOT["winch_inertia"], low=1e-12),
        "f_v": table.real("f_v", n, "parameter", "N.m.s/rad", "viscous friction f_v of winch {i}",
                          start=ROBOT["viscous_friction"], low=0.0),
        "q0": table.real("q0", n, "parameter", "rad",
                         "winch angle offset q0 of winch {i} (paper eq. 1; 0 after homing)",
                         start=0.0),
        "ES": table.real("ES", (), "calculatedParameter", "N",
                         "axial rigidity ES = E pi d_cable^2 / 4 of each cable"),
    }
    table.depends_initially(["ES"], ["E", "d_cable"])
    return declared


def declare_gains(table: VariableTable, whose: str) -> tuple[list, list, list]:
    """Declare Kp[i], Ki[i], Kd[i] (defaults: the paper's rigid-model gains).

    ``whose`` completes the descriptions ("" for the PID, "predictor " for the reference's copy).
    """
    kp, ki, kd = params.PAPER_GAINS["rigid"]
    n = N_CABLES
    return (table.real("Kp", n, "parameter", "N.m/rad", f"{whose}PID proportional gain Kp, winch {{i}}",
                       start=kp, low=0.0),
            table.real("Ki", n, "parameter", "N.m/(rad.s)", f"{whose}PID integral gain Ki, winch {{i}}",
                       start=ki, low=0.0),
            table.real("Kd", n, "parameter", "N.m.s/rad", f"{whose}PID derivative gain Kd, winch {{i}}",
                       start=kd, low=0.0))


def robot_from_table(table: VariableTable, l0) -> params.RobotParams:
    """Build :class:`~.physics.params.RobotParams` from the variables of
    :func:`declare_robot_parameters`, and publish the calculated ES."""
    es = params.cable_stiffness_product(table.value("E"), table.value("d_cable"))
    table.set_values("ES", es)
    return params.RobotParams(b=table.value("b"), mass=table.value("m"), gravity=table.value("g"),
                         es=es, r=table.value("r"), inertia=table.value("J"),
                         friction=table.value("f_v"), damping=table.value("c_damp"), l0=l0,
                         q0=table.value("q0"))
