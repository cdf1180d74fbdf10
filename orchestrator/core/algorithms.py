"""Fixed-step coupling algorithms (after libcosim's ``algorithm`` interface).

Both keep a value bus: the latest value of every output that a connection or an observer
needs. They differ in when an FMU's inputs are taken from it.

Jacobi (libcosim's fixed-step algorithm)
    At each communication point t_k every FMU gets its inputs from the bus, every FMU steps
    to t_k + h, and only then are the outputs read back. An output with direct feedthrough
    (the PID's torque) is thus read before the inputs of t_k reach it: the plant steps on
    the torque computed from the measurements of t_(k-1), a delay of one step.

Gauss-Seidel (the default)
    At t_k the FMUs are visited in a fixed order (for the CDPR: reference, then PID, then
    plant). Each gets its inputs from the bus, and then its direct-feedthrough outputs are
    read back at once, so the next FMUs in the order see values of t_k. The PID's torque
    therefore uses q_ref(t_k) and q_m(t_k), and the plant holds it over [t_k, t_k + h]
    (the set-up of the independent numbers in docs/model.md). Then every FMU steps and its
    outputs are read.

In both, time is t0 + k h with an integer k (the execution owns it).
"""
from __future__ import annotations

from abc import ABC, abstractmethod


class _Bus:
    """Latest values of the outputs that connections and observers need, per instance.

    Value references and buffers are resolved once at set-up; a read is one fmi2GetReal per
    instance, a write one fmi2SetReal per instance (fmi3GetFloat64 and fmi3SetFloat64 in FMI 3.0). Values are plain lists of floats: on a few
    dozen numbers a step, numpy's per-call overhead would cost more than the copying.
    """

    def __init__(self, slaves, connections, watched):
        self.slaves = slaves
        reads = {name: [] for name in slaves}
        for c in connections:
            reads[c.source].append(c.source_var)
        for inst, names in watched.items():
            reads[inst].extend(names)
        self.read_names = {k: list(dict.fromkeys(v)) for k, v in reads.items()}
        self.position = {k: {n: i for i, n in enumerate(v)} for k, v in self.read_names.items()}
        self.readers = {k: slaves[k].real_reader([slaves[k].variable(n).value_reference for n in v])
                        for k, v in self.read_names.items()}
        self.steppers = {k: slaves[k].stepper() for k in slaves}
        self.values = {k: [0.0] * len(v) for k, v in self.read_names.items()}
        self.inputs = {}
        for inst in slaves:
            incoming = [c for c in connections if c.target == inst]
            if not incoming:
                continue
            writer = slaves[inst].real_writer(
                [slaves[inst].variable(c.target_var).value_reference for c in incoming])
            sources = [(c.source, self.position[c.source][c.source_var]) for c in incoming]
            self.inputs[inst] = (writer, sources)
        self.feedthrough = {k: slaves[k].has_feedthrough(self.read_names[k]) for k in slaves}

    def read(self, inst):
        if self.read_names[inst]:
            self.values[inst] = self.readers[inst]()

    def write_inputs(self, inst, zero=False):
        entry = self.inputs.get(inst)
        if entry is not None:
            writer, sources = entry
            if zero:
                writer([0.0] * len(sources))
            else:
                values = self.values
                writer([values[src][pos] for src, pos in sources])

    def gather(self, columns):
        """Values of (instance, variable) pairs, in order, as one list."""
        values = self.values
        return [values[inst][pos] for inst, pos in columns]

    def columns(self, variables):
        """Pre-resolve (instance, variable) pairs for :meth:`gather`."""
        return [(inst, self.position[inst][name]) for inst, name in variables]


class Algorithm(ABC):
    """A fixed-step coupling algorithm: ``setup``, then ``initialize``, then ``step``."""

    name = "abstract"

    def setup(self, slaves: dict, connections, order, watched: dict) -> None:
        """Resolve the value references of the connections and of the watched variables.

        Parameters
        ----------
        slaves : dict
            Instance name -> :class:`~.protocol.Slave`.
        connections : sequence of Connection
            Output -> input connections.
        order : sequence of str
            Instance order.
        watched : dict
            Instance name -> variable names that observers read.
        """
        self.order = list(order)
        bus = self.bus = _Bus(slaves, connections, watched)
        # The hot loop runs over these plans, in order, with nothing left to look up.
        self._writes = [(bus.inputs[i][0], bus.inputs[i][1]) for i in self.order if i in bus.inputs]
        self._steps = [bus.steppers[i] for i in self.order]
        self._reads = [(i, bus.readers[i]) for i in self.order if bus.read_names[i]]
        self._resolve_plan = [(bus.inputs.get(i), bus.readers[i] if bus.feedthrough[i] and
                               bus.read_names[i] else None, i) for i in self.order]

    def initialize(self) -> None:
        """Read every output once the FMUs have left initialization mode.

        Both algorithms then propagate feedthrough once, in order, so that every FMU starts
        from consistent values at t0 (the PID's torque is the feed-forward, not 0).
        """
        for inst in self.order:
            self.bus.read(inst)
        self._resolve()

    def _resolve(self) -> None:
        """Propagate direct feedthrough at the current communication point, in order."""
        values = self.bus.values
        for entry, reader, inst in self._resolve_plan:
            if entry is not None:
                writer, sources = entry
                writer([values[src][pos] for src, pos in sources])
            if reader is not None:
                values[inst] = reader()

    def _write_all(self) -> None:
        values = self.bus.values
        for writer, sources in self._writes:
            writer([values[src][pos] for src, pos in sources])

    def _step_and_read(self, time: float, step_size: float) -> None:
        for step in self._steps:
            step(time, step_size)
        values = self.bus.values
        for inst, reader in self._reads:
            values[inst] = reader()

    @abstractmethod
    def step(self, time: float, step_size: float) -> None:
        """Advance every FMU from ``time`` to ``time + step_size``."""

    def columns(self, variables):
        """Pre-resolved handle for :meth:`gather` of several (instance, variable) pairs."""
        return self.bus.columns(variables)

    def gather(self, columns) -> list:
        """Latest values of the pairs behind ``columns``, as one list of floats."""
        return self.bus.gather(columns)


class GaussSeidel(Algorithm):
    """Sequential coupling in a fixed order, feedthrough resolved at each communication point."""

    name = "gauss-seidel"

    def step(self, time, step_size):
        self._resolve()
        self._step_and_read(time, step_size)


class Jacobi(Algorithm):
    """Parallel-style coupling: every FMU steps on the values of the last communication point.

    Parameters
    ----------
    initial_inputs : {"resolved", "zero"}
        What the connected inputs hold in the first step: the outputs propagated once at t0
        (the default, as libcosim and fmu-manipulation-toolbox's container do with FMUs that
        compute their outputs in initialization mode), or 0.0 (as fmpy's SSP runner does).
    """

    name = "jacobi"
    INITIAL_INPUTS = ("resolved", "zero")

    def __init__(self, initial_inputs: str = "resolved"):
        if initial_inputs not in self.INITIAL_INPUTS:
            raise ValueError(f"initial_inputs = {initial_inputs!r}; allowed: {self.INITIAL_INPUTS}")
        self.initial_inputs = initial_inputs
        self._first = True

    def initialize(self):
        super().initialize()
        self._first = True

    def step(self, time, step_size):
        if self._first and self.initial_inputs == "zero":
            for inst in self.order:
                self.bus.write_inputs(inst, zero=True)
        else:
            self._write_all()
        self._first = False
        self._step_and_read(time, step_size)


ALGORITHMS = {GaussSeidel.name: GaussSeidel, Jacobi.name: Jacobi}
