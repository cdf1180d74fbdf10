"""A co-simulation system: FMU instances, the connections between them, and the interfaces
they must offer. Nothing in it knows what the FMUs model.

:func:`check_system` lists every mismatch, of every instance's interface (:class:`Port`) and
of every connection, before anything is instantiated.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .errors import InterfaceError
from .protocol import base_type


@dataclass(frozen=True)
class Port:
    """A variable an instance must provide: name, FMI type, allowed causalities, unit (None: any)."""

    name: str
    causalities: tuple[str, ...]
    unit: str | None
    type: str = "Real"


@dataclass(frozen=True)
class Connection:
    """``source.output -> target.input`` (or a parameter set once, at initialization)."""

    source: str
    source_var: str
    target: str
    target_var: str

    def __str__(self):
        return f"{self.source}.{self.source_var} -> {self.target}.{self.target_var}"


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
        Copied once during initialization (output or calculated parameter -> parameter), after
        the source's initialization and before the target's.
    order : tuple of str
        Instance order: the initialization order, and the Gauss-Seidel order.
    interfaces : dict
        Instance name -> (label, sequence of :class:`Port`): what the instance must provide
        (label names the interface in messages, e.g. an application's role).
    """

    fmus: dict
    connections: tuple = ()
    init_couplings: tuple = ()
    order: tuple = ()
    interfaces: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.order:
            object.__setattr__(self, "order", tuple(self.fmus))


def check_interface(label: str, ports, variables: dict, fmu_label: str) -> list[str]:
    """Every way in which an FMU's variables miss an interface.

    Parameters
    ----------
    label : str
        Name of the interface in the messages (for instance a role).
    ports : sequence of Port
        What the interface needs.
    variables : dict
        Variable name -> fmpy ModelVariable (FMI 2.0 or 3.0) of the candidate FMU; FMI 3.0
        types are compared as their FMI 2.0 base types (Float64 as Real).
    fmu_label : str
        How to name the FMU in the messages.
    """
    problems = []
    for port in ports:
        var = variables.get(port.name)
        if var is None:
            problems.append(f"{fmu_label}: {label} needs {port.type} variable '{port.name}' "
                            f"({'/'.join(port.causalities)}, unit {port.unit}), which is missing")
            continue
        if base_type(var.type) != port.type:
            problems.append(f"{fmu_label}: '{port.name}' is {var.type}, {label} needs {port.type}")
        if var.causality not in port.causalities:
            problems.append(f"{fmu_label}: '{port.name}' has causality '{var.causality}', "
                            f"{label} needs {' or '.join(port.causalities)}")
        unit = _unit(var)
        if port.unit is not None and unit is not None and unit != port.unit:
            problems.append(f"{fmu_label}: '{port.name}' has unit '{unit}', {label} needs "
                            f"'{port.unit}'")
    return problems


def _unit(var):
    declared = getattr(var, "declaredType", None)
    return getattr(var, "unit", None) or (declared.unit if declared else None)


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
            if base_type(src.type) != base_type(dst.type):
                problems.append(f"connection {c}: types differ ({src.type} -> {dst.type})")
            su, du = _unit(src), _unit(dst)
            if su is not None and du is not None and su != du:
                problems.append(f"connection {c}: units differ ('{su}' -> '{du}')")
    return problems


def check_system(system: System, variables_of: dict) -> None:
    """Raise :class:`InterfaceError` listing every interface and connection mismatch."""
    problems = []
    for inst, (label, ports) in system.interfaces.items():
        if inst in variables_of:
            problems += check_interface(label, ports, variables_of[inst],
                                        f"FMU '{system.fmus[inst]}' ({inst})")
    problems += check_connections(system.connections, variables_of)
    problems += check_connections(system.init_couplings, variables_of, at_init=True)
    if problems:
        raise InterfaceError(problems)
