"""The CDPR system of paper Fig. 1: its roles, their interfaces and the default wiring.

The estimator (docs/estimator.md) is an optional fourth role: with it, the reference takes the
estimated payload mass and winch data, one communication step late (the estimator's outputs
are its state, so the loop reference -> PID -> plant -> estimator -> reference has no
algebraic loop).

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
    "estimator": (
        _ports(["zeta_m"], ("input",), "N.m") + _ports(["q_m"], ("input",), "rad")
        + _ports(["qd_m"], ("input",), "rad/s") + _ports(["tau_per_kg"], ("input",), "N/kg")
        + _ports(["tau_wrench"], ("input",), "N") + _ports(["qd_ref"], ("input",), "rad/s")
        + [Port(f"tau_accel_gain[{i},{j}]", ("input",), "1") for i in (1, 2, 3) for j in (1, 2, 3)]
        + [Port("m_hat", ("output",), "kg")]
        + _ports(["J_hat"], ("output",), "kg.m2") + _ports(["f_v_hat"], ("output",), "N.m.s/rad")
    ),
}
#: What the reference must provide besides its role when an estimator is connected.
ESTIMATES_PORTS = ([Port("m_hat", ("input",), "kg")] + _ports(["J_hat"], ("input",), "kg.m2")
                   + _ports(["f_v_hat"], ("input",), "N.m.s/rad")
                   + _ports(["tau_per_kg"], ("output",), "N/kg") + _ports(["tau_wrench"], ("output",), "N")
                   + [Port(f"tau_accel_gain[{i},{j}]", ("output",), "1")
                      for i in (1, 2, 3) for j in (1, 2, 3)])

#: Gauss-Seidel order of the CDPR system: reference, then PID, then plant (docs/master.md),
#: then the estimator when there is one.
DEFAULT_ORDER = ("reference", "pid", "plant", "estimator")
#: The roles every CDPR system has.
REQUIRED_ROLES = ("reference", "pid", "plant")


def _wire(src, src_names, dst, dst_names):
    return [Connection(src, f"{a}[{i}]", dst, f"{b}[{i}]")
            for a, b in zip(src_names, dst_names) for i in (1, 2, 3)]


#: Output-to-input connections exchanged at every communication point.
DEFAULT_CONNECTIONS = tuple(
    _wire("reference", ["q_ref", "qd_ref", "zeta_rg"], "pid", ["q_ref", "qd_ref", "zeta_ff"])
    + _wire("plant", ["q", "qd"], "pid", ["q_m", "qd_m"])
    + _wire("pid", ["zeta_m"], "plant", ["zeta"])
    + _wire("pid", ["zeta_m"], "estimator", ["zeta_m"])
    + _wire("plant", ["q", "qd"], "estimator", ["q_m", "qd_m"])
    + _wire("reference", ["tau_per_kg", "tau_wrench", "qd_ref"], "estimator",
            ["tau_per_kg", "tau_wrench", "qd_ref"])
    + [Connection("reference", f"tau_accel_gain[{i},{j}]", "estimator", f"tau_accel_gain[{i},{j}]")
       for i in (1, 2, 3) for j in (1, 2, 3)]
    + [Connection("estimator", "m_hat", "reference", "m_hat")]
    + _wire("estimator", ["J_hat", "f_v_hat"], "reference", ["J_hat", "f_v_hat"])
)

#: Values copied once, after the source's initialization and before the target's: the plant
#: starts with the winches at q_ref(0) and homes its cables on the reference's l0.
DEFAULT_INIT_COUPLINGS = tuple(_wire("reference", ["q_ref", "l0"], "plant", ["q_init", "l0"]))


def connections_among(roles) -> tuple:
    """The default connections whose source and target are both among ``roles``."""
    return tuple(c for c in DEFAULT_CONNECTIONS if {c.source, c.target} <= set(roles))


def cdpr_system(fmus: dict) -> System:
    """The CDPR system with the FMUs of each role (role -> path), wired as in paper Fig. 1;
    the connections of a role that ``fmus`` leaves out (the estimator) are left out too."""
    roles = tuple(r for r in DEFAULT_ORDER if r in fmus)
    interfaces = {role: (f"role '{role}'", ROLES[role]) for role in roles}
    if "estimator" in fmus:
        interfaces["reference"] = ("role 'reference' with an estimator",
                                   ROLES["reference"] + ESTIMATES_PORTS)
    return System(fmus=dict(fmus), order=roles, interfaces=interfaces,
                  connections=connections_among(roles), init_couplings=DEFAULT_INIT_COUPLINGS)
