"""The CDPR system of paper Fig. 1: its roles, their interfaces and the default wiring.

Any FMU can fill a role if it has the variables the role needs; the core's
:func:`~orchestrator.core.system.check_system` lists every mismatch before anything runs.
"""
from __future__ import annotations

from ..core.system import Connection, Port, System


def _ports(names, causalities, unit, type_="Real"):
    return [Port(f"{n}[{i}]", causalities, unit, type_) for n in names for i in (1, 2, 3)]


#: Our FMUs that can fill the plant role, by name (file ``<name>.fmu``); the first is the default.
PLANT_FMUS = ("CdprPlant", "CdprCablePlant")

#: What each role of the CDPR system must provide.
ROLES = {
    "reference": (
        _ports(["x_rg"], ("output",), "m") + _ports(["zeta_rg"], ("output",), "N.m")
        + _ports(["q_ref"], ("output",), "rad") + _ports(["qd_ref"], ("output",), "rad/s")
        + _ports(["l0"], ("calculatedParameter", "output"), "m")
    ),
    "pid": (
        _ports(["q_ref", "q_m"], ("input",), "rad") + _ports(["qd_ref", "qd_m"], ("input",), "rad/s")
        + _ports(["zeta_ff"], ("input",), "N.m") + _ports(["zeta_m"], ("output",), "N.m")
    ),
    "plant": (
        _ports(["zeta"], ("input",), "N.m") + _ports(["q"], ("output",), "rad")
        + _ports(["qd"], ("output",), "rad/s") + _ports(["x"], ("output",), "m")
        + _ports(["q_init"], ("parameter",), "rad") + _ports(["l0"], ("parameter",), "m")
    ),
}

#: Gauss-Seidel order of the CDPR system: reference, then PID, then plant (docs/master.md).
DEFAULT_ORDER = ("reference", "pid", "plant")


def _wire(src, src_names, dst, dst_names):
    return [Connection(src, f"{a}[{i}]", dst, f"{b}[{i}]")
            for a, b in zip(src_names, dst_names) for i in (1, 2, 3)]


#: Output-to-input connections exchanged at every communication point.
DEFAULT_CONNECTIONS = tuple(
    _wire("reference", ["q_ref", "qd_ref", "zeta_rg"], "pid", ["q_ref", "qd_ref", "zeta_ff"])
    + _wire("plant", ["q", "qd"], "pid", ["q_m", "qd_m"])
    + _wire("pid", ["zeta_m"], "plant", ["zeta"])
)

#: Values copied once, after the source's initialization and before the target's: the plant
#: starts with the winches at q_ref(0) and homes its cables on the reference's l0.
DEFAULT_INIT_COUPLINGS = tuple(_wire("reference", ["q_ref", "l0"], "plant", ["q_init", "l0"]))




def cdpr_system(fmus: dict) -> System:
    """The CDPR system with the FMUs of each role (role -> path), wired as in paper Fig. 1."""
    return System(fmus=dict(fmus), connections=DEFAULT_CONNECTIONS,
                  init_couplings=DEFAULT_INIT_COUPLINGS, order=DEFAULT_ORDER,
                  interfaces={role: (f"role '{role}'", ROLES[role]) for role in DEFAULT_ORDER})
