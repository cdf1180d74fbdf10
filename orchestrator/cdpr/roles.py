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


def _ports(names, causalities, unit, n, type_="Real"):
    return [Port(f"{name}[{i}]", causalities, unit, type_) for name in names for i in range(1, n + 1)]


def _square(name, causalities, unit, n):
    return [Port(f"{name}[{i},{j}]", causalities, unit) for i in range(1, n + 1)
            for j in range(1, n + 1)]


#: Our FMUs that can fill the plant role, by name (file ``<name>.fmu``); the first is the default.
PLANT_FMUS = ("CdprPlant", "CdprCablePlant")


def roles(n: int = 3) -> dict:
    """What each role of the CDPR system of ``n`` cables must provide: role -> ports."""
    return {
        "reference": (
            _ports(["x_rg"], ("output",), "m", 3) + _ports(["zeta_rg"], ("output",), "N.m", n)
            + _ports(["q_ref"], ("output",), "rad", n) + _ports(["qd_ref"], ("output",), "rad/s", n)
            + _ports(["l0"], ("calculatedParameter", "output"), "m", n)
        ),
        "pid": (
            _ports(["q_ref", "q_m"], ("input",), "rad", n)
            + _ports(["qd_ref", "qd_m"], ("input",), "rad/s", n)
            + _ports(["zeta_ff"], ("input",), "N.m", n) + _ports(["zeta_m"], ("output",), "N.m", n)
        ),
        "plant": (
            _ports(["zeta"], ("input",), "N.m", n) + _ports(["q"], ("output",), "rad", n)
            + _ports(["qd"], ("output",), "rad/s", n) + _ports(["x"], ("output",), "m", 3)
            + _ports(["q_init"], ("parameter",), "rad", n) + _ports(["l0"], ("parameter",), "m", n)
        ),
        "estimator": (
            _ports(["zeta_m"], ("input",), "N.m", n) + _ports(["q_m"], ("input",), "rad", n)
            + _ports(["qd_m"], ("input",), "rad/s", n)
            + _ports(["tau_per_kg"], ("input",), "N/kg", n)
            + _ports(["tau_wrench"], ("input",), "N", n) + _ports(["qd_ref"], ("input",), "rad/s", n)
            + _square("tau_accel_gain", ("input",), "1", n)
            + [Port("m_hat", ("output",), "kg")]
            + _ports(["J_hat"], ("output",), "kg.m2", n)
            + _ports(["f_v_hat"], ("output",), "N.m.s/rad", n)
        ),
    }


def estimates_ports(n: int = 3) -> list:
    """What the reference of ``n`` cables must provide besides its role when an estimator is
    connected (with the change of its torque share the PID's bumpless transfer takes)."""
    return ([Port("m_hat", ("input",), "kg")] + _ports(["J_hat"], ("input",), "kg.m2", n)
            + _ports(["f_v_hat"], ("input",), "N.m.s/rad", n)
            + _ports(["tau_per_kg"], ("output",), "N/kg", n)
            + _ports(["tau_wrench"], ("output",), "N", n)
            + _square("tau_accel_gain", ("output",), "1", n)
            + _ports(["d_zeta_ff"], ("output",), "N.m", n))


def transfer_ports(n: int = 3) -> list:
    """What the PID of ``n`` cables must provide besides its role when an estimator is
    connected: the input of the bumpless transfer (docs/estimator.md)."""
    return _ports(["d_zeta_ff"], ("input",), "N.m", n)


#: The roles of the paper robot (3 cables).
ROLES = roles(3)
#: What the paper robot's reference provides besides its role with an estimator.
ESTIMATES_PORTS = estimates_ports(3)

#: Gauss-Seidel order of the CDPR system: reference, then PID, then plant (docs/master.md),
#: then the estimator when there is one.
DEFAULT_ORDER = ("reference", "pid", "plant", "estimator")
#: The roles every CDPR system has.
REQUIRED_ROLES = ("reference", "pid", "plant")


def _wire(src, src_names, dst, dst_names, n):
    return [Connection(src, f"{a}[{i}]", dst, f"{b}[{i}]")
            for a, b in zip(src_names, dst_names) for i in range(1, n + 1)]


def connections(n: int = 3) -> tuple:
    """Output-to-input connections of the CDPR system of ``n`` cables, exchanged at every
    communication point."""
    return tuple(
        _wire("reference", ["q_ref", "qd_ref", "zeta_rg"], "pid", ["q_ref", "qd_ref", "zeta_ff"], n)
        + _wire("plant", ["q", "qd"], "pid", ["q_m", "qd_m"], n)
        + _wire("pid", ["zeta_m"], "plant", ["zeta"], n)
        + _wire("pid", ["zeta_m"], "estimator", ["zeta_m"], n)
        + _wire("plant", ["q", "qd"], "estimator", ["q_m", "qd_m"], n)
        + _wire("reference", ["tau_per_kg", "tau_wrench", "qd_ref"], "estimator",
                ["tau_per_kg", "tau_wrench", "qd_ref"], n)
        + [Connection("reference", f"tau_accel_gain[{i},{j}]", "estimator", f"tau_accel_gain[{i},{j}]")
           for i in range(1, n + 1) for j in range(1, n + 1)]
        + [Connection("estimator", "m_hat", "reference", "m_hat")]
        + _wire("estimator", ["J_hat", "f_v_hat"], "reference", ["J_hat", "f_v_hat"], n)
        + _wire("reference", ["d_zeta_ff"], "pid", ["d_zeta_ff"], n)
    )

#: The connections that only exist with an estimator (the estimates' bumpless transfer),
#: though their source and target are not the estimator.
_WITH_ESTIMATOR = ("d_zeta_ff",)


def init_couplings(n: int = 3) -> tuple:
    """Values copied once, after the source's initialization and before the target's: the
    plant starts with the winches at q_ref(0) and homes its cables on the reference's l0."""
    return tuple(_wire("reference", ["q_ref", "l0"], "plant", ["q_init", "l0"], n))


#: The paper robot's connections and initial couplings (3 cables).
DEFAULT_CONNECTIONS = connections(3)
DEFAULT_INIT_COUPLINGS = init_couplings(3)


def connections_among(roles, n: int = 3) -> tuple:
    """The default connections (of ``n`` cables) whose source and target are both among
    ``roles``."""
    return tuple(c for c in connections(n) if {c.source, c.target} <= set(roles)
                 and ("estimator" in roles or c.source_var.split("[")[0] not in _WITH_ESTIMATOR))


def cable_count(variables: dict) -> int:
    """The number of cables N of a CDPR system, from the variables of its FMUs (instance ->
    names): the reference's q_ref[i] (else the PID's zeta_m[i], the plant's zeta[i]); 3 when
    none has them (a role's check names what is missing)."""
    for inst, name in (("reference", "q_ref"), ("pid", "zeta_m"), ("plant", "zeta")):
        names = variables.get(inst) or {}
        n = 0
        while f"{name}[{n + 1}]" in names:
            n += 1
        if n:
            return n
    return 3


def cdpr_system(fmus: dict, n: int = 3) -> System:
    """The CDPR system of ``n`` cables with the FMUs of each role (role -> path), wired as in
    paper Fig. 1; the connections of a role that ``fmus`` leaves out (the estimator) are left
    out too."""
    present = tuple(r for r in DEFAULT_ORDER if r in fmus)
    needs = roles(n)
    interfaces = {role: (f"role '{role}'", needs[role]) for role in present}
    if "estimator" in fmus:
        interfaces["reference"] = ("role 'reference' with an estimator",
                                   needs["reference"] + estimates_ports(n))
        interfaces["pid"] = ("role 'pid' with an estimator", needs["pid"] + transfer_ports(n))
    return System(fmus=dict(fmus), order=present, interfaces=interfaces,
                  connections=connections_among(present, n), init_couplings=init_couplings(n))
