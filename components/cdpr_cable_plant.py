"""FMI 2.0 co-simulation slave: the CDPR plant with cables that have mass (lumped-mass chains).

Thin glue over :mod:`.physics.cable_plant`. It has every variable of :class:`CdprPlant` (the
same inputs, outputs and parameters, declared by CdprPlant) plus the cable's material density,
its linear density (calculated) and the number of lumped masses per cable.
"""
from __future__ import annotations

import math

from .cdpr_plant import CdprPlant, default_robot
from .fmi_support import FmuInputError
from .physics import cable_plant, plant

#: Default material density [kg/m3]: aluminium, the material of the paper's E = 70 GPa.
DEFAULT_DENSITY = 2700.0
DEFAULT_NODES = 8


def linear_density(density: float, diameter: float) -> float:
    """Cable mass per length mu = rho pi d^2 / 4 [kg/m] of a round cable."""
    return density * math.pi * (0.5 * diameter) ** 2


def _default_holding_torques() -> tuple[float, float, float]:
    """Motor torques r T_0 that hold the default cable plant at rest at q = 0 (its cables'
    weight included)."""
    robot = default_robot()
    params = cable_plant.CableParams(robot, linear_density(DEFAULT_DENSITY, 1e-3), DEFAULT_NODES)
    rest = cable_plant.rest_state((0.0, 0.0, 0.0), params)
    return tuple(robot.r[i] * t[0] for i, t in enumerate(cable_plant.tensions(rest, params)))


class CdprCablePlant(CdprPlant):
    """CdprPlant with each cable a chain of N point masses on elastic unilateral segments."""

    description = ("3-cable CDPR plant with massive cables: point-mass end-effector, each cable a "
                   "chain of N lumped masses on elastic unilateral segments under gravity, "
                   "winch dynamics (cable law of Baklouti et al., ROMANSY 2018, eq. 7)")
    tau_description = "tension of cable {i} at its exit point (its top segment), the winch's load"
    h_max_description = ("largest internal SDIRK2 step; each communication step is split into "
                         "equal substeps no longer than this (SDIRK2 is L-stable: h_max sets "
                         "the accuracy, not the stability)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        t = self.table
        self.zeta[:] = _default_holding_torques()
        self.rho = t.real("rho_cable", (), "parameter", "kg/m3",
                          "material density of the cables (2700 aluminium, 7850 steel)",
                          start=DEFAULT_DENSITY, low=1e-12)
        self.mu = t.real("mu_cable", (), "calculatedParameter", "kg/m",
                         "linear density mu = rho_cable pi d_cable^2 / 4 of each cable")
        self.n_nodes = t.integer("n_nodes", "lumped masses N per cable (N + 1 segments each)",
                                 DEFAULT_NODES, cable_plant.MIN_NODES, cable_plant.MAX_NODES)
        t.depends_initially(["mu_cable"], ["rho_cable", "d_cable"])
        t.depends_initially(["x", "tau"], ["rho_cable", "n_nodes"])
        self._state: cable_plant.CableState | None = None  # until initialization

    def _build_cable_params(self) -> cable_plant.CableParams:
        robot = self._build_params()
        mu = linear_density(self.rho[0], self.table.value("d_cable"))
        self.table.set_values("mu_cable", mu)
        params = cable_plant.CableParams(robot, mu, int(self.n_nodes[0]))
        problems = params.problems()
        if problems:
            raise FmuInputError("; ".join(problems))
        return params

    # --- the model: lumped-mass cables (physics.cable_plant); its state is a CableState -------
    def _model_params(self) -> cable_plant.CableParams:
        return self._build_cable_params()

    def _rest_state(self):
        return cable_plant.rest_state(self.q_init, self._params, self.f_ext)

    def _advance(self, state, current_time, step_size):
        u = (*self.zeta, *self.f_ext)
        n = plant.substeps(step_size, self.h_max[0])
        for _ in range(n):
            state = cable_plant.step(state, step_size / n, u, self._params)
        cable_plant.check_state(state, self._params)
        return state

    def _motion(self, state):
        return state.y

    def _cable_tensions(self, state):
        return [t[0] for t in cable_plant.tensions(state, self._params)]

    def _pack(self, state):
        return None if state is None else cable_plant.flatten(state)

    def _unpack(self, saved):
        return None if saved is None else cable_plant.unflatten(saved, int(self.n_nodes[0]))
