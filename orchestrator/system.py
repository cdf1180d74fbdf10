"""A co-simulation system: FMU instances in roles, and the connections between them.

The CDPR system (paper Fig. 1) has three roles. Any FMU can fill a role if it has the
variables the role needs; :func:`check_role` lists every mismatch before anything is
connected.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .errors import InterfaceError


@dataclass(frozen=True)
class Port:
    """A variable a role needs: name, FMI type, allowed causalities, unit (None: any)."""

    name: str
    causalities: tuple[str, ...]
    unit: str | None
    type: str = "Real"


def _ports(names, causalities, unit, type_="Real"):
    return [Port(f"{n}[{i}]", causalities, unit, type_) for n in names for i in (1, 2, 3)]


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

#: Gauss-Seidel order of the CDPR system: reference, then PID, then plant (design notes §7).
DEFAULT_ORDER = ("reference", "pid", "plant")


@dataclass(frozen=True)
class Connection:
    """``source.output -> target.input`` (or a parameter set once, at initialization)."""

    source: str
    source_var: str
    target: str
    target_var: str

    def __str__(self):
        return f"{self.source}.{self.source_var} -> {self.target}.{self.target_var}"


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


@dataclass(frozen=True)
class System:
    """FMU files by instance name, their connections, and the order of the instances.

    Attributes
    ----------
    fmus : dict
        Instance name -> path of its ``.fmu`` file.
    connections : tuple of Connection
        Exchanged at every communication point.
    init_couplings : tuple of Connection
        Copied once during initialization (output or calculated parameter -> parameter).
    order : tuple of str
        Instance order: the initialization order, and the Gauss-Seidel order.
    """

    fmus: dict
    connections: tuple = DEFAULT_CONNECTIONS
    init_couplings: tuple = DEFAULT_INIT_COUPLINGS
    order: tuple = DEFAULT_ORDER
    roles: dict = field(default_factory=lambda: {r: r for r in DEFAULT_ORDER})


def check_role(role: str, variables: dict, label: str) -> list[str]:
    """Every way in which an FMU's variables miss the interface of ``role``.

    Parameters
    ----------
    role : str
        One of :data:`ROLES`.
    variables : dict
        Variable name -> fmpy ScalarVariable of the candidate FMU.
    label : str
        How to name the FMU in the messages.
    """
    problems = []
    for port in ROLES[role]:
        var = variables.get(port.name)
        if var is None:
            problems.append(f"{label}: role '{role}' needs {port.type} variable '{port.name}' "
                            f"({'/'.join(port.causalities)}, unit {port.unit}), which is missing")
            continue
        if var.type != port.type:
            problems.append(f"{label}: '{port.name}' is {var.type}, role '{role}' needs {port.type}")
        if var.causality not in port.causalities:
            problems.append(f"{label}: '{port.name}' has causality '{var.causality}', role "
                            f"'{role}' needs {' or '.join(port.causalities)}")
        unit = _unit(var)
        if port.unit is not None and unit is not None and unit != port.unit:
            problems.append(f"{label}: '{port.name}' has unit '{unit}', role '{role}' needs "
                            f"'{port.unit}'")
    return problems


def _unit(var):
    return getattr(var, "unit", None) or (var.declaredType.unit if var.declaredType else None)


def check_connections(connections, variables_of: dict, at_init: bool = False) -> list[str]:
    """Every connection whose ends are missing or differ in type, causality or unit."""
    problems = []
    src_ok = ("output", "calculatedParameter") if at_init else ("output",)
    dst_ok = ("parameter",) if at_init else ("input",)
    for c in connections:
        ends = []
        for inst, name, allowed, side in ((c.source, c.source_var, src_ok, "source"),
                                          (c.target, c.target_var, dst_ok, "target")):
            if inst not in variables_of:
                problems.append(f"connection {c}: no FMU instance '{inst}'")
                ends.append(None)
                continue
            var = variables_of[inst].get(name)
            if var is None:
                problems.append(f"connection {c}: {side} '{inst}' has no variable '{name}'")
            elif var.causality not in allowed:
                problems.append(f"connection {c}: {side} '{inst}.{name}' has causality "
                                f"'{var.causality}', needs {' or '.join(allowed)}")
            ends.append(var)
        src, dst = ends
        if src is not None and dst is not None:
            if src.type != dst.type:
                problems.append(f"connection {c}: types differ ({src.type} -> {dst.type})")
            su, du = _unit(src), _unit(dst)
            if su is not None and du is not None and su != du:
                problems.append(f"connection {c}: units differ ('{su}' -> '{du}')")
    return problems


def check_system(system: System, variables_of: dict) -> None:
    """Raise :class:`InterfaceError` listing every role and connection mismatch."""
    problems = []
    for inst, role in system.roles.items():
        if inst in variables_of:
            problems += check_role(role, variables_of[inst], f"FMU '{system.fmus[inst]}' ({inst})")
    problems += check_connections(system.connections, variables_of)
    problems += check_connections(system.init_couplings, variables_of, at_init=True)
    if problems:
        raise InterfaceError(problems)
