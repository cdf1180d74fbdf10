"""What the core asks of a slave, whatever the FMI version behind it.

The algorithms and the execution speak to an FMU instance only through :class:`Slave`: its
variables (:class:`Variable`, the core's own description), a reader and a writer of Real values
resolved once, a stepper, the feedthrough query, and the life cycle (instantiate, set up the
experiment, enter and exit initialization, step, get and set values, close). The FMI 2.0 and
FMI 3.0 implementations are in :mod:`.slave`; they alone touch the ctypes bindings
(:mod:`.fmi2_binding`, :mod:`.fmi3_binding`).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, NamedTuple

#: FMI 3.0 variable types -> the FMI 2.0 base type the core compares them as (an interface's
#: Port names FMI 2.0 types: a Float64 output connects to a Real input).
BASE_TYPE = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer",
             "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer",
             "Int64": "Integer", "UInt64": "Integer"}


def base_type(fmi_type: str) -> str:
    """``Real`` for Real, Float64 and Float32; ``Integer`` for the integer types; the type
    itself otherwise (Boolean, String, Enumeration, Binary, Clock)."""
    return BASE_TYPE.get(fmi_type, fmi_type)


class Variable(NamedTuple):
    """A model variable as the core sees it.

    Attributes
    ----------
    name : str
    value_reference : int
    type : str
        The type the model description declares (``Real`` in FMI 2.0, ``Float64`` in FMI 3.0).
    causality, variability : str
    unit : str or None
        Its own, or its declared type's.
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    unit: str | None

    @property
    def base_type(self) -> str:
        return base_type(self.type)


def variable_of(v) -> Variable:
    """The core's :class:`Variable` of an fmpy ``ModelVariable`` (FMI 2.0 or 3.0)."""
    unit = getattr(v, "unit", None) or (v.declaredType.unit if v.declaredType else None)
    return Variable(v.name, v.valueReference, v.type, v.causality, v.variability, unit)


class Slave(ABC):
    """One FMU instance as the core drives it."""

    name: str
    #: Variable name -> :class:`Variable`.
    variables: dict
    #: The FMI version of the FMU: 2 or 3.
    fmi: int

    def variable(self, name: str) -> Variable:
        """The variable called ``name``; a :class:`~.errors.CosimError` if there is none."""
        raise NotImplementedError

    @abstractmethod
    def real_reader(self, vrs) -> Callable[[], list]:
        """A function that reads the Real (Float64) values ``vrs`` as a list of floats."""

    @abstractmethod
    def real_writer(self, vrs) -> Callable:
        """A function that writes a sequence of floats to the Real (Float64) values ``vrs``."""

    @abstractmethod
    def stepper(self) -> Callable:
        """A function ``step(time, step_size)`` that does one communication step."""

    @abstractmethod
    def has_feedthrough(self, names) -> bool:
        """True if any of ``names`` is an output that depends directly on an input."""

    @abstractmethod
    def instantiate(self) -> None: ...

    @abstractmethod
    def setup(self, start_time: float, stop_time: float | None) -> None:
        """Fix the experiment's start and stop time (before initialization)."""

    @abstractmethod
    def enter_initialization(self) -> None: ...

    @abstractmethod
    def exit_initialization(self) -> None: ...

    @abstractmethod
    def do_step(self, time: float, step: float) -> None: ...

    @abstractmethod
    def set_value(self, name: str, value) -> None: ...

    @abstractmethod
    def get_value(self, name: str): ...

    @abstractmethod
    def close(self) -> None:
        """Terminate and free the instance; never raises."""

    @abstractmethod
    def drain_log(self) -> list[str]: ...
