"""The one interface every model of the physics offers its slave (and any other caller).

A model holds its parameters (a frozen dataclass with ``problems()``, checked before the model
is made) and works on a state it does not keep: the caller holds the state, so that a slave can
save and restore it (FMU states) and a study can run many states on one model. Standard library
only.

A model offers:

``initial_state(inputs)``
    The state at t = 0 from the parameters and the inputs at that instant.
``advance(state, time, step, inputs)``
    The state ``step`` seconds later, inputs held over the step; raises
    :class:`~.geometry.GeometryError` or ``ValueError`` when it cannot.
``outputs(state, inputs)``
    The model's outputs at that state, a dict from name to float or sequence of floats.
``pack(state)`` / ``unpack(saved)``
    The state as JSON-able data (lists, floats, bools) and back.
"""
from __future__ import annotations


class Model:
    """Base of the physics' models; see the module docstring for the interface.

    Parameters
    ----------
    params
        The model's parameters (already checked: ``params.problems()`` is empty).
    """

    def __init__(self, params):
        self.params = params

    def initial_state(self, inputs):
        """The state at t = 0 (from the parameters and the inputs then)."""
        raise NotImplementedError

    def advance(self, state, time: float, step: float, inputs):
        """The state ``step`` seconds after ``time``, the inputs held."""
        raise NotImplementedError

    def outputs(self, state, inputs) -> dict:
        """Output name -> value (float or sequence of floats) at ``state``."""
        raise NotImplementedError

    def pack(self, state):
        """The state as JSON-able data (the default: a list of floats)."""
        return list(state)

    def unpack(self, saved):
        """The state from :meth:`pack`'s data."""
        return list(saved)
