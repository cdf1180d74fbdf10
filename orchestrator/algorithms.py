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
    (design notes §7). Then every FMU steps and its outputs are read.

In both, time is t0 + k h with an integer k (the execution owns it).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class _Bus:
    """Value references to read and write per instance, resolved once at set-up."""

    def __init__(self, slaves, connections, watched):
        self.slaves = slaves
        reads = {name: [] for name in slaves}
        for c in connections:
            reads[c.source].append(c.source_var)
        for inst, names in watched.items():
            reads[inst].extend(names)
        self.read_names = {k: list(dict.fromkeys(v)) for k, v in reads.items()}
        self.read_vrs = {k: [slaves[k].variable(n).valueReference for n in v]
                         for k, v in self.read_names.items()}
        self.position = {k: {n: i for i, n in enumerate(v)} for k, v in self.read_names.items()}
        self.values = {k: np.zeros(len(v)) for k, v in self.read_names.items()}
        self.inputs = {}
        for inst in slaves:
            incoming = [c for c in connections if c.target == inst]
            self.inputs[inst] = (
                [slaves[inst].variable(c.target_var).valueReference for c in incoming],
                [(c.source, self.position[c.source][c.source_var]) for c in incoming],
            )
        self.feedthrough = {k: _has_feedthrough(slaves[k], self.read_names[k]) for k in slaves}

    def read(self, inst):
        if self.read_vrs[inst]:
            self.values[inst][:] = self.slaves[inst].get_real(self.read_vrs[inst])

    def write_inputs(self, inst):
        vrs, sources = self.inputs[inst]
        if vrs:
            self.slaves[inst].set_real(vrs, [float(self.values[s][i]) for s, i in sources])

    def value(self, inst, name):
        return float(self.values[inst][self.position[inst][name]])


def _has_feedthrough(slave, names) -> bool:
    """True if any of ``names`` is an output that depends directly on an input."""
    deps = {}
    for unknown in slave.fmu.model_description.outputs:
        deps[unknown.variable.name] = unknown.dependencies
    for name in names:
        if name in deps:
            d = deps[name]
            # No dependencies attribute means 'may depend on every input' (FMI 2.0 §2.2.8).
            if d is None or any(v.causality == "input" for v in d):
                return True
    return False


class Algorithm(ABC):
    """A fixed-step coupling algorithm: ``setup``, then ``initialize``, then ``step``."""

    name = "abstract"

    def setup(self, slaves: dict, connections, order, watched: dict) -> None:
        """Resolve the value references of the connections and of the watched variables.

        Parameters
        ----------
        slaves : dict
            Instance name -> SlaveAdapter.
        connections : sequence of Connection
            Output -> input connections.
        order : sequence of str
            Instance order.
        watched : dict
            Instance name -> variable names that observers read.
        """
        self.order = list(order)
        self.bus = _Bus(slaves, connections, watched)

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
        for inst in self.order:
            self.bus.write_inputs(inst)
            if self.bus.feedthrough[inst]:
                self.bus.read(inst)

    @abstractmethod
    def step(self, time: float, step_size: float) -> None:
        """Advance every FMU from ``time`` to ``time + step_size``."""

    def value(self, inst: str, name: str) -> float:
        """Latest value of a watched or connected variable."""
        return self.bus.value(inst, name)


class GaussSeidel(Algorithm):
    """Sequential coupling in a fixed order, feedthrough resolved at each communication point."""

    name = "gauss-seidel"

    def step(self, time, step_size):
        self._resolve()
        slaves = self.bus.slaves
        for inst in self.order:
            slaves[inst].do_step(time, step_size)
        for inst in self.order:
            self.bus.read(inst)


class Jacobi(Algorithm):
    """Parallel-style coupling: every FMU steps on the values of the last communication point."""

    name = "jacobi"

    def step(self, time, step_size):
        slaves = self.bus.slaves
        for inst in self.order:
            self.bus.write_inputs(inst)
        for inst in self.order:
            slaves[inst].do_step(time, step_size)
        for inst in self.order:
            self.bus.read(inst)


ALGORITHMS = {GaussSeidel.name: GaussSeidel, Jacobi.name: Jacobi}
