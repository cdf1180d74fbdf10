"""Co-simulation slave (FMI 2.0 and FMI 3.0 FMUs): the CDPR plant with cables that have mass (lumped-mass chains).

Thin glue over :mod:`.physics.cable_plant`. It has every variable of :class:`CdprPlant` (the
same inputs, outputs and parameters, declared by CdprPlant) plus the cable's material density,
its linear density (calculated) and the number of lumped masses per cable.
"""
from __future__ import annotations

import math

from .cdpr_plant import CdprPlant, default_robot
from .physics import cable_plant
from .robot_data import N_CABLES, ROBOT

#: Default material density [kg/m3]: aluminium, the material of the paper's E = 70 GPa.
DEFAULT_DENSITY = 2700.0
DEFAULT_NODES = 8


def linear_density(density: float, diameter: float) -> float:
    """Cable mass per length mu = rho pi d^2 / 4 [kg/m] of a round cable."""
    return density * math.pi * (0.5 * diameter) ** 2


def _default_holding_torques() -> tuple[float, ...]:
    """Motor torques r T_0 that hold the default cable plant at rest at q = 0 (its cables'
    weight included)."""
    robot = default_robot()
    params = cable_plant.CableParams(robot, linear_density(DEFAULT_DENSITY, ROBOT["diameter"]),
                                     DEFAULT_NODES)
    rest = cable_plant.rest_state((0.0,) * robot.n, params)
    return tuple(robot.r[i] * t[0] for i, t in enumerate(cable_plant.tensions(rest, params)))


class CdprCablePlant(CdprPlant):
    """CdprPlant with each cable a chain of N point masses on elastic unilateral segments."""

    description = (f"{N_CABLES}-cable CDPR plant with massive cables: point-mass end-effector, "
                   "each cable a chain of N lumped masses on elastic unilateral segments under gravity, "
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

    # --- the model: lumped-mass cables (physics.cable_plant.CablePlantModel) -------------------
    def _model_parameters(self) -> cable_plant.CablePlantParams:
        plant_params = super()._model_parameters()
        mu = linear_density(self.rho[0], self.table.value("d_cable"))
        self.table.set_values("mu_cable", mu)
        cables = cable_plant.CableParams(plant_params.robot, mu, int(self.n_nodes[0]))
        return cable_plant.CablePlantParams(cables, plant_params.q_init, plant_params.h_max)

    def _make_model(self, params):
        return cable_plant.CablePlantModel(params)
