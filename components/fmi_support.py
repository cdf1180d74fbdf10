"""FMI glue for pythonfmu slaves: generic, no model in it (the CDPR declarations are in
:mod:`.cdpr_variables`).

pythonfmu 0.7 writes no units, no min/max and no ``ModelStructure/InitialUnknowns``, and its
FMU state holds registered variables only. This module supplies what is missing:

- :class:`VariableTable` registers arrays of FMI variables backed by Python lists, keeps
  their unit, bounds and description, and saves and restores the complete state (variables
  plus the slave's internal arrays);
- :func:`complete_model_description` adds ``UnitDefinitions``, units and bounds, output
  dependencies and ``InitialUnknowns`` with their dependencies to the XML that pythonfmu
  generates, and the ``TypeDefinitions`` of the Enumerations (:func:`declare_enumerations`;
  pythonfmu knows Integer variables only);
- :class:`GuardedSlave` is a base for slaves: the life cycle, the state, the status handling
  and the exchange with the C front end, around hooks that each slave fills with its model.

The FMI rules (the state machine, value references, causality, finiteness of the values set,
step sizes and communication points) are the C front end's (``components/native``): it checks
every call before the slave sees it, and holds every variable's value. It calls the slave once
per fmi2DoStep (:meth:`GuardedSlave._fmi_step`), handing over the values set since the last call
and taking back the computed ones, and once more before a get when values were set that the
outputs depend on (:meth:`GuardedSlave._fmi_sync`). The slaves keep only the model's own checks:
parameter bounds, outputs that the inputs make non-finite, and steps the model refuses. An FMU
built without a C compiler gets pythonfmu's binary instead, which calls the pythonfmu methods
(``get_real``, ``set_real``, ``do_step``, ...) one by one and checks none of the FMI rules.

Status codes: the C front end makes a Python exception ``fmi2Error`` and a step the slave
refuses ``fmi2Discard``. pythonfmu's own binary, which an FMU built
without a C compiler has, maps an exception to ``fmi2Fatal`` and then releases the instance's
Python objects twice (pythonfmu 0.7.0). So no exception may leave a slave method:
:func:`guarded` turns one into an error-level log message. Bad input is logged at once, with
the variable and the value, and the next ``fmi2DoStep`` returns ``fmi2Discard`` with the
state left as it was.
"""
from __future__ import annotations

import copy
import functools
import json
import math
import sys
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

from .pythonfmu_api import (Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Status,
                            Fmi2Variability, Integer, Real)

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 BaseUnit attributes).
UNITS = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad.s": {"rad": 1, "s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m": {"kg": 1, "m": -1},
    "kg/m3": {"kg": 1, "m": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/kg": {"m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m/rad": {"m": 1, "rad": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m/(rad.s)": {"kg": 1, "m": 2, "s": -3, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}

AXES = ("x", "y", "z")
CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "calculatedParameter": Fmi2Causality.calculatedParameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
}


class FmuInputError(ValueError):
    """A value given to the FMU is not acceptable; the message names it."""


def _is_number(value) -> bool:
    """Whether a decoded JSON value is a number (an int or a float, not a boolean)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_real(value) -> bool:
    """Whether a decoded JSON value is a number a float holds (an int may be too large)."""
    if not _is_number(value):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


def guarded(fallback=None, label=None, sticky=True):
    """Decorate a slave method so that an exception becomes an error log, never a raise.

    With ``sticky`` the failure is remembered in ``slave.failure`` and ``do_step`` refuses to
    run from then on. ``fallback`` is returned instead (a callable is called with the
    method's arguments); ``label`` names the operation in the message.
    """
    def decorate(method):
        what = label or method.__name__

        @functools.wraps(method)
        def wrapper(self, *args):
            try:
                return method(self, *args)
            except Exception as exc:  # noqa: BLE001 - nothing may reach pythonfmu's C side
                message = f"{what} failed: {exc}"
                if sticky:
                    self.failure = message
                self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
                return fallback(self, *args) if callable(fallback) else fallback
        return wrapper
    return decorate


@dataclass
class _Meta:
    unit: str | None
    low: float | None
    high: float | None
    causality: str


@dataclass(frozen=True)
class Enumeration:
    """An FMI 2.0 Enumeration type (``TypeDefinitions/SimpleType``).

    Attributes
    ----------
    name : str
        Type name (the variables' ``declaredType``).
    description : str
        What the type stands for.
    items : tuple of (str, str)
        (name, description) of each item; item k has the value k (k = 0, 1, ...).
    """

    name: str
    description: str
    items: tuple

    def value(self, item: str) -> int:
        """The value of the item named ``item``."""
        return [name for name, _ in self.items].index(item)


def _index_names(name: str, shape: tuple[int, ...]) -> list[tuple[str, int, tuple[int, ...]]]:
    """(FMI name, flat index, 0-based index tuple) of every element of an array variable."""
    if shape == ():
        return [(name, 0, ())]
    if len(shape) == 1:
        return [(f"{name}[{i + 1}]", i, (i,)) for i in range(shape[0])]
    return [(f"{name}[{i + 1},{j + 1}]", i * shape[1] + j, (i, j))
            for i in range(shape[0]) for j in range(shape[1])]


def _flat(start, size: int) -> list:
    """``start`` (a number, a sequence, or rows of a matrix) as a flat list of ``size`` values."""
    if isinstance(start, (int, float, bool)):
        return [start] * size
    flat = [v for row in start for v in (row if hasattr(row, "__len__") else (row,))]
    if len(flat) != size:
        raise ValueError(f"start value has {len(flat)} elements, {size} expected")
    return flat


class VariableTable:
    """FMI variables of one slave, each an element of a flat Python list.

    A scalar variable is a list of one element, ``name[i]`` an element of a list of n, and
    ``name[i,j]`` element ``i * ncols + j`` of a row-major list; :meth:`value` returns them
    as a float, a tuple or a tuple of rows.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave
        The slave that registers the variables.
    """

    def __init__(self, slave):
        self._slave = slave
        self.arrays: dict[str, list] = {}
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.meta: dict[str, _Meta] = {}
        self.by_vr: dict[int, tuple[str, str, int]] = {}
        #: output -> the inputs it depends on at a communication point (direct feedthrough)
        self.feedthrough: dict[str, list[str]] = {}
        #: initial unknown -> the further knowns (parameters, inputs) it depends on in
        #: initialization mode; see :meth:`depends_initially`
        self.initial_knowns: dict[str, list[str]] = {}
        self._real_loc: dict[int, tuple[list, int]] = {}  # vr -> (list, index)
        self._known: list[list] = []  # arrays of parameters and inputs
        self.nonfinite: list[str] = []  # outputs made non-finite by the inputs last set
        self._outputs: list[list] = []  # arrays of outputs
        self._integers: list[str] = []
        self.enumerations: dict[str, Enumeration] = {}  # variable name -> its type

    def real(self, name: str, shape: tuple[int, ...] | int, causality: str, unit: str,
             description: str, start=0.0, low: float | None = None, high: float | None = None,
             variability: str | None = None) -> list:
        """Register Real variables ``name``, ``name[i]`` or ``name[i,j]`` and return their list.

        ``description`` may use ``{i}``, ``{j}`` (1-based) and, when the last dimension has 3
        elements, ``{axis}`` (x, y, z).
        """
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        size = 1
        for n in shape:
            size *= n
        arr = [float(v) for v in _flat(start, size)]
        self.arrays[name] = arr
        self.shapes[name] = shape
        if causality in ("parameter", "input"):
            self._known.append(arr)
        elif causality == "output":
            self._outputs.append(arr)
        if variability is None:
            variability = {"parameter": "fixed", "calculatedParameter": "fixed"}.get(
                causality, "continuous")
        for full, k, idx in _index_names(name, shape):
            fields = {"i": idx[0] + 1 if idx else "", "j": idx[1] + 1 if len(idx) > 1 else "",
                      "axis": AXES[idx[-1]] if idx and shape[-1] == len(AXES) else ""}
            var = Real(full, causality=CAUSALITY[causality],
                       variability=getattr(Fmi2Variability, variability),
                       description=description.format(**fields),
                       initial=(Fmi2Initial.calculated if causality == "calculatedParameter"
                                else None),
                       getter=(lambda a=arr, k=k: a[k]),
                       setter=(lambda val, a=arr, k=k: a.__setitem__(k, val)))
            self._slave.register_variable(var)
            self.meta[full] = _Meta(unit, low, high, causality)
            self.by_vr[var.value_reference] = (full, name, k)
            self._real_loc[var.value_reference] = (arr, k)
        return arr

    def depends_initially(self, unknowns, knowns, per_element: bool = False) -> None:
        """Declare what the arrays ``unknowns`` depend on in initialization mode (FMI 2.0
        §2.2.8: the knowns there are the inputs and the variables with initial = "exact").

        Each element depends on every element of the arrays ``knowns``; with ``per_element``,
        element i depends only on element i of a known of its own length. A term that is zero
        by construction at initialization (a speed at rest, an integral not yet begun) makes
        no dependency. The feedthrough inputs (:attr:`feedthrough`) are added on their own.
        """
        for name in unknowns:
            for full, k, _idx in _index_names(name, self.shapes[name]):
                deps = self.initial_knowns.setdefault(full, [])
                for known in knowns:
                    elements = _index_names(known, self.shapes[known])
                    same = per_element and len(elements) == len(self.arrays[name])
                    deps += [e[0] for e in (elements[k:k + 1] if same else elements)]

    def initial_dependencies(self, name: str) -> list[str]:
        """The knowns an initial unknown depends on in initialization mode: its feedthrough
        inputs and what :meth:`depends_initially` declared (which must cover it)."""
        if name not in self.initial_knowns:
            raise ValueError(f"initial unknown {name} has no declared dependencies: declare them "
                             "with VariableTable.depends_initially")
        return list(dict.fromkeys(self.feedthrough.get(name, []) + self.initial_knowns[name]))

    def value(self, name: str):
        """Current value of a registered variable: a float, a tuple, or a tuple of rows."""
        arr, shape = self.arrays[name], self.shapes[name]
        if shape == ():
            return arr[0]
        if len(shape) <= 1:
            return tuple(arr)
        cols = shape[1]
        return tuple(tuple(arr[i * cols:(i + 1) * cols]) for i in range(shape[0]))

    def set_values(self, name: str, values) -> None:
        """Overwrite a registered array (an output or calculated parameter) in place."""
        self.arrays[name][:] = _flat(values, len(self.arrays[name]))

    def integer(self, name: str, description: str, start: int, low: int, high: int) -> list:
        """Register a fixed Integer parameter and return its one-element list."""
        self._integers.append(name)
        return self._fixed(Integer, int, name, description, start, low, high)

    def enumeration(self, name: str, kind: Enumeration, description: str, start: str) -> list:
        """Register a fixed parameter of the Enumeration ``kind`` (its value: the item's, set
        with fmi2SetInteger) and return its one-element list; ``start`` names an item."""
        self.enumerations[name] = kind
        return self.integer(name, description, kind.value(start), 0, len(kind.items) - 1)

    def boolean(self, name: str, description: str, start: bool) -> list:
        """Register a fixed Boolean parameter and return its one-element list."""
        return self._fixed(Boolean, bool, name, description, start, None, None)

    def _fixed(self, kind, convert, name, description, start, low, high) -> list:
        arr = [convert(start)]
        self.arrays[name] = arr
        self.shapes[name] = ()
        self._known.append(arr)
        var = kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                   description=description, getter=lambda: arr[0],
                   setter=lambda val: arr.__setitem__(0, convert(val)))
        self._slave.register_variable(var)
        self.meta[name] = _Meta(None, low, high, "parameter")
        return arr

    def get_reals(self, vrs) -> list[float]:
        """Values of Real variables (what pythonfmu's get_real does, without its type checks)."""
        try:
            return [a[k] for a, k in map(self._real_loc.__getitem__, vrs)]
        except KeyError as exc:
            raise TypeError(f"value reference {exc.args[0]} is not a Real variable") from None

    def locations(self, vrs) -> list[tuple[list, int]]:
        """Where the values of these Real variables live: (list, index) each."""
        return [self._real_loc[vr] for vr in vrs]

    def store_reals(self, vrs, values) -> None:
        """Store Real values; the C front end has checked them (the value reference, the
        causality, finiteness)."""
        loc = self._real_loc
        for vr, value in zip(vrs, values):
            a, k = loc[vr]
            a[k] = value

    def known_key(self) -> tuple:
        """A fingerprint of every parameter and input value (to skip needless recomputation)."""
        return tuple(v for a in self._known for v in a)

    # --- the model's own checks ---------------------------------------------------------
    def nonfinite_outputs(self) -> list[str]:
        """Outputs whose current value is not finite, as ``name = value``."""
        for arr in self._outputs:
            for v in arr:
                if v - v != 0.0:  # inf or nan: now find which
                    return [f"{full} = {self.arrays[name][k]!r}"
                            for full, name, k in self.by_vr.values()
                            if self.meta[full].causality == "output"
                            and not math.isfinite(self.arrays[name][k])]
        return []

    def bound_problems(self) -> list[str]:
        """Every parameter outside its declared [min, max]."""
        out = []
        for vr, (full, name, k) in self.by_vr.items():
            meta = self.meta[full]
            if meta.causality != "parameter":
                continue
            value = self.arrays[name][k]
            if (meta.low is not None and value < meta.low) or (meta.high is not None and value > meta.high):
                out.append(f"{full} = {value!r} {meta.unit} is out of range "
                           f"[{meta.low if meta.low is not None else '-inf'}, "
                           f"{meta.high if meta.high is not None else 'inf'}]")
        for name in self._integers:
            meta, value = self.meta[name], self.arrays[name][0]
            if not meta.low <= value <= meta.high:
                out.append(f"{name} = {value} is out of range [{meta.low}, {meta.high}]")
        return out

    # --- state ---------------------------------------------------------------------------
    def snapshot(self, internal: dict) -> dict:
        """Deep copy of every variable array and of the slave's internal state."""
        state = {"__vars__": {k: list(v) for k, v in self.arrays.items()}}
        for key, value in internal.items():
            state[key] = copy.deepcopy(value)
        return state

    def restore(self, state: dict) -> dict:
        """Copy saved variable values back in place; return the saved internal entries."""
        for key, value in state["__vars__"].items():
            self.arrays[key][:] = value
        return {k: v for k, v in state.items() if k != "__vars__"}


def complete_model_description(table: VariableTable, root: Element) -> Element:
    """Add units, bounds, output dependencies and InitialUnknowns (with their dependencies)
    to pythonfmu's XML."""
    used = sorted({m.unit for m in table.meta.values() if m.unit is not None})
    children = list(root)
    position = [c.tag for c in children].index("CoSimulation") + 1
    units_node = Element("UnitDefinitions")
    for name in used:
        unit = SubElement(units_node, "Unit", {"name": name})
        SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    root.insert(position, units_node)

    variables = root.find("ModelVariables")
    index_of = {}
    outputs, initial_unknowns = [], []
    for index, sv in enumerate(variables, start=1):
        name = sv.get("name")
        index_of[name] = index
        meta = table.meta[name]
        typed = sv[0]
        if meta.unit is not None:
            typed.set("unit", meta.unit)
        if meta.low is not None:
            typed.set("min", repr(float(meta.low)) if typed.tag == "Real" else str(meta.low))
        if meta.high is not None:
            typed.set("max", repr(float(meta.high)) if typed.tag == "Real" else str(meta.high))
        if meta.causality == "output":
            outputs.append(name)
            initial_unknowns.append(name)
        elif meta.causality == "calculatedParameter":
            initial_unknowns.append(name)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    if outputs:
        node = SubElement(structure, "Outputs")
        for name in outputs:
            deps = table.feedthrough.get(name, [])
            attrib = {"index": str(index_of[name]),
                      "dependencies": " ".join(str(index_of[d]) for d in deps)}
            if deps:
                attrib["dependenciesKind"] = " ".join("dependent" for _ in deps)
            SubElement(node, "Unknown", attrib)
    if initial_unknowns:
        node = SubElement(structure, "InitialUnknowns")
        for name in sorted(initial_unknowns, key=index_of.get):
            deps = sorted(index_of[d] for d in table.initial_dependencies(name))
            SubElement(node, "Unknown", {"index": str(index_of[name]),
                                         "dependencies": " ".join(map(str, deps))})
    declare_enumerations(table, root)
    return root


def declare_enumerations(table: VariableTable, root: Element) -> None:
    """Write the table's Enumeration types into ``TypeDefinitions`` (after the unit
    definitions) and declare each of their variables as an ``Enumeration`` of its type.

    pythonfmu writes these variables as Integer: their values, start and bounds stay as they
    are (FMI 2.0 sets and gets an Enumeration with the Integer functions).
    """
    if not table.enumerations:
        return
    node = Element("TypeDefinitions")
    for kind in {k.name: k for k in table.enumerations.values()}.values():
        simple = SubElement(node, "SimpleType", {"name": kind.name, "description": kind.description})
        items = SubElement(simple, "Enumeration")
        for value, (name, description) in enumerate(kind.items):
            SubElement(items, "Item", {"name": name, "value": str(value), "description": description})
    tags = [child.tag for child in root]
    root.insert(tags.index("UnitDefinitions" if "UnitDefinitions" in tags else "CoSimulation") + 1, node)
    for sv in root.find("ModelVariables"):
        kind = table.enumerations.get(sv.get("name"))
        if kind is not None:
            sv[0].tag = "Enumeration"
            sv[0].set("declaredType", kind.name)


class StepRefused(Exception):
    """Raised by a slave's ``_step`` to refuse a step; the state must be left untouched."""


class GuardedSlave(Fmi2Slave):
    """A pythonfmu slave that never lets an exception out; subclasses fill in the hooks.

    Hooks
    -----
    ``_initialize()``
        Compute the state and outputs from the parameters (called at exit of initialization
        mode, and lazily while in it when an output is read).
    ``_step(t, h)``
        Advance from t to t + h and publish the outputs; raise :class:`StepRefused` to refuse.
    ``_internal()`` / ``_restore(internal)``
        The slave's state beyond its variables, for fmi2GetFMUstate / fmi2SetFMUstate.
    ``_inputs_changed()``
        Called after the importer set Reals (outputs with direct feedthrough follow).
    """

    #: pythonfmu's categories, and the one in which the C front end names the Python runtime
    #: it uses and how it found it.
    log_categories = {**Fmi2Slave.log_categories,
                      "logRuntime": "The Python runtime the FMU's front end uses, and where it "
                                    "was found."}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # pythonfmu puts the resources folder first on sys.path at every instantiation: keep
        # one entry, not one per instance ever made.
        resources = kwargs.get("resources")
        while resources is not None and sys.path.count(resources) > 1:
            sys.path.reverse()
            sys.path.remove(resources)
            sys.path.reverse()
        self.table = VariableTable(self)
        self.failure: str | None = None  # why this instance can no longer step
        self.ready = False  # initialized successfully
        self._time = 0.0
        self._initializing = False  # between enter and exit of initialization mode
        self._init_key: tuple | None = None  # knowns behind the outputs computed in it

    # --- hooks -----------------------------------------------------------------------------
    def _initialize(self) -> None:
        raise NotImplementedError

    def _step(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    def _internal(self) -> dict:
        return {}

    def _restore(self, internal: dict) -> None:
        pass

    def _inputs_changed(self) -> None:
        pass

    # --- the exchange with the C front end --------------------------------------------------
    def _fmi_bind(self, real_vrs, integer_vrs, boolean_vrs, computed_real_vrs,
                  computed_integer_vrs, computed_boolean_vrs) -> None:
        """Told once by the front end which variables it holds (all of each type, in its order)
        and which of them the model computes (those it takes back after every exchange)."""
        self._fmi_all = (self.table.locations(real_vrs), list(integer_vrs), list(boolean_vrs))
        self._fmi_computed_at = (self.table.locations(computed_real_vrs),
                                 list(computed_integer_vrs), list(computed_boolean_vrs))

    def _fmi_read(self, where) -> tuple[list, list, list]:
        reals, integers, booleans = where
        return ([a[k] for a, k in reals],
                Fmi2Slave.get_integer(self, integers) if integers else [],
                Fmi2Slave.get_boolean(self, booleans) if booleans else [])

    def _fmi_values(self):
        """Every variable's value, as bound (after instantiation, a reset, a state restored)."""
        return self._fmi_read(self._fmi_all)

    def _fmi_computed(self):
        """The computed variables' values, as bound."""
        return self._fmi_read(self._fmi_computed_at)

    def _fmi_apply(self, real_vrs, real_values, integer_vrs, integer_values, boolean_vrs,
                   boolean_values) -> None:
        """The values the importer set since the last exchange (checked by the front end)."""
        if integer_vrs:
            Fmi2Slave.set_integer(self, integer_vrs, integer_values)
        if boolean_vrs:
            Fmi2Slave.set_boolean(self, boolean_vrs, boolean_values)
        if real_vrs:
            self._store_reals(real_vrs, real_values)

    def _store_reals(self, vrs, values) -> None:
        """Reals set by the importer; once initialized, the outputs follow them."""
        self.table.store_reals(vrs, values)
        if self.ready:
            self._after_inputs()

    @guarded(lambda self, *args: (True, *self._fmi_computed()), sticky=False)
    def _fmi_sync(self, *values):
        """Apply the values set, bring the computed ones up to date (in initialization mode from
        the knowns, after it the outputs that depend on the inputs), and return them."""
        self._fmi_apply(*values)
        if self._initializing:
            self._refresh_initial_outputs()
        return (True, *self._fmi_computed())

    @guarded(lambda self, *args: (False, *self._fmi_computed()))
    def _fmi_step(self, current_time, step_size, *values):
        """fmi2DoStep in one call: apply the values set, step, return (taken, computed values)."""
        self._fmi_apply(*values)
        return (self._take_step(current_time, step_size), *self._fmi_computed())

    # --- the model's step ---------------------------------------------------------------------
    def _after_inputs(self) -> None:
        """Outputs that depend on the inputs follow them; one made non-finite refuses steps."""
        self._inputs_changed()
        self.table.nonfinite = self.table.nonfinite_outputs()
        if self.table.nonfinite:
            self.log(f"{self.instance_name}: the inputs set give non-finite outputs "
                     f"({', '.join(self.table.nonfinite)}); steps are refused until the "
                     "inputs give finite ones", Fmi2Status.error)

    def _take_step(self, current_time: float, step_size: float) -> bool:
        """Advance by one communication step, unless the model refuses (then say why, and leave
        the state as it was)."""
        problems = [self.failure] if self.failure else []
        problems += [f"output {entry} is not finite (from the inputs set)"
                     for entry in self.table.nonfinite]
        if not problems:
            try:
                self._step(current_time, step_size)
            except StepRefused as exc:
                problems = [str(exc)]
        if problems:
            self.log(f"{self.instance_name}: step from t = {current_time!r} s refused: "
                     + "; ".join(problems), Fmi2Status.error)
            return False
        self._time = current_time + step_size
        return True

    # --- pythonfmu's interface (its binary, and its builder's start values) ---------------------
    def to_xml(self, model_options=None):
        return complete_model_description(self.table, super().to_xml(model_options or {}))

    @guarded(lambda self, vrs: [float("nan")] * len(vrs), sticky=False)
    def get_real(self, vrs):
        if self._initializing:
            self._refresh_initial_outputs()
        return self.table.get_reals(vrs)

    @guarded(sticky=False)
    def set_real(self, vrs, values):
        self._store_reals(vrs, values)

    # pythonfmu raises TypeError/KeyError for a value reference of another type or none; an
    # exception here would reach its C layer (fmi2Fatal, and a crash at the next call).
    @guarded(lambda self, vrs: [0] * len(vrs), sticky=False)
    def get_integer(self, vrs):
        return super().get_integer(vrs)

    @guarded(lambda self, vrs: [False] * len(vrs), sticky=False)
    def get_boolean(self, vrs):
        return super().get_boolean(vrs)

    @guarded(lambda self, vrs: [""] * len(vrs), sticky=False)
    def get_string(self, vrs):
        return super().get_string(vrs)

    @guarded(sticky=False)
    def set_string(self, vrs, values):
        super().set_string(vrs, values)

    @guarded(sticky=False)
    def set_integer(self, vrs, values):
        super().set_integer(vrs, values)

    @guarded(sticky=False)
    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)

    @guarded(False)
    def do_step(self, current_time, step_size):
        return self._take_step(current_time, step_size)

    # --- life cycle and state ----------------------------------------------------------------
    #: What every state of :meth:`_get_fmu_state` holds besides the slave's own entries.
    _STATE_KEYS = ("__vars__", "time", "failure", "ready", "initializing")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes, slave: GuardedSlave | None = None):
        """The state in serialized bytes, decoded and checked at once; None when they are not a
        state of this FMU (the C front end then refuses fmi2DeSerializeFMUstate with fmi2Error).

        The one judge of "a state of this FMU": with ``slave`` (the C front end passes the
        instance) also against its variable table and its internal keys, every problem logged
        in one message. What the slave's own entries hold (their lengths follow the parameters
        the state restores) is for its ``_restore`` to judge. pythonfmu's own binary passes no
        slave: then only the entries every state holds are checked.
        """
        try:
            decoded = json.loads(state.decode("utf-8"))
        except Exception:  # noqa: BLE001 - nothing may reach the C side
            return None
        if not isinstance(decoded, dict):
            return None
        try:
            problems = GuardedSlave._state_problems(decoded, slave)
        except Exception as exc:  # noqa: BLE001 - nothing may reach the C side
            problems = [f"the state cannot be checked ({type(exc).__name__}: {exc})"]
        if problems and slave is not None:
            slave.log(f"{slave.instance_name}: fmi2DeSerializeFMUstate refused: the bytes decode, "
                      f"but not to a state of this FMU: {'; '.join(problems)}", Fmi2Status.error)
        return None if problems else decoded

    @staticmethod
    def _state_problems(state: dict, slave: GuardedSlave | None) -> list[str]:
        """Why the decoded ``state`` is not one of ``slave``'s (of any slave, without one)."""
        problems = [f"entry {k!r} is missing" for k in GuardedSlave._STATE_KEYS if k not in state]
        time = state.get("time", 0.0)
        if not (_is_real(time) and math.isfinite(time)):
            problems.append(f"time = {time!r} is not a finite number")
        if not (state.get("failure") is None or isinstance(state["failure"], str)):
            problems.append(f"failure = {state['failure']!r} is neither null nor a text")
        problems += [f"{k} = {state[k]!r} is not a boolean" for k in ("ready", "initializing")
                     if k in state and not isinstance(state[k], bool)]
        saved = state.get("__vars__", {})
        if not isinstance(saved, dict):
            return problems + [f"__vars__ = {saved!r:.60} is not an object of variables"]
        if slave is None:
            return problems
        arrays = slave.table.arrays
        problems += [f"variable {name!r} is missing" for name in arrays if name not in saved]
        for name, values in saved.items():
            if name not in arrays:
                problems.append(f"unknown variable {name!r}")
            elif not isinstance(values, list) or len(values) != len(arrays[name]):
                problems.append(f"variable {name!r} has "
                                + (f"{len(values)} values" if isinstance(values, list)
                                   else f"the value {values!r:.60}")
                                + f", not {len(arrays[name])}")
            elif values:  # (a zero-length array has no element to tell its type, nor to check)
                kind = type(arrays[name][0])
                fits = {bool: lambda v: isinstance(v, bool),
                        int: lambda v: isinstance(v, int) and not isinstance(v, bool)}.get(
                            kind, _is_real)
                problems += [f"variable {name!r}[{k}] = {v!r:.60} is not a "
                             + {bool: "boolean", int: "whole number"}.get(kind, "number")
                             for k, v in enumerate(values) if not fits(v)]
        own = set(slave._internal())
        problems += [f"internal entry {k!r} is missing" for k in sorted(own) if k not in state]
        problems += [f"unknown entry {k!r}" for k in state
                     if k not in own and k not in GuardedSlave._STATE_KEYS]
        return problems

    @guarded()
    def _get_fmu_state(self):
        return self._snapshot_fmu_state()

    def _snapshot_fmu_state(self):
        """The body of :meth:`_get_fmu_state`, unguarded: it raises what goes wrong."""
        internal = self._internal()
        clash = sorted(set(internal) & set(self._STATE_KEYS))
        if clash:  # a slave's own entry would overwrite the base's (and be lost on restore)
            raise RuntimeError(f"{type(self).__name__}._internal() uses the reserved state "
                               f"entries {clash}")
        return self.table.snapshot({"time": self._time, "failure": self.failure,
                                    "ready": self.ready, "initializing": self._initializing,
                                    **internal})

    @guarded(False, sticky=False)
    def _set_fmu_state(self, state) -> bool:
        """Restore ``state``, one of :meth:`_get_fmu_state` or of :meth:`_fmu_state_from_bytes`
        (which judged it a state of this FMU); False (logged, the instance left as it was) if
        the slave cannot restore it, or no backup of the current state can be taken first.
        Should the backup not restore either, that is logged too, and the instance refuses to
        step (its state is neither)."""
        backup = self._snapshot_fmu_state()  # raising here: False, nothing changed
        try:
            self._apply_fmu_state(state)
        except Exception as exc:  # noqa: BLE001 - the C side answers fmi2Error
            why = f"the slave cannot restore the state ({type(exc).__name__}: {exc})"
            try:
                self._apply_fmu_state(backup)  # as it was
            except Exception as again:  # noqa: BLE001
                self.failure = (f"fmi2SetFMUstate: {why}, nor the state it had before "
                                f"({type(again).__name__}: {again})")
                self.log(f"{self.instance_name}: fmi2SetFMUstate refused: {why}, nor the state "
                         f"it had before ({type(again).__name__}: {again}); the instance is in "
                         "neither state and refuses to step", Fmi2Status.error)
                return False
            self.log(f"{self.instance_name}: fmi2SetFMUstate refused: {why}; the instance is as "
                     "it was", Fmi2Status.error)
            return False
        return True

    def _apply_fmu_state(self, state) -> None:
        internal = self.table.restore(state)
        self._time = float(internal.pop("time"))
        self.failure = internal.pop("failure")
        self.ready = bool(internal.pop("ready"))
        # A state saved after initialization restores a stepping instance, also into one that
        # is in initialization mode: its outputs must not be recomputed from rest then.
        self._initializing = bool(internal.pop("initializing", False)) and not self.ready
        self._init_key = None
        self._restore(internal)
        self.table.nonfinite = self.table.nonfinite_outputs() if self.ready else []

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def enter_initialization_mode(self):
        self._initializing = True

    def _refresh_initial_outputs(self) -> None:
        """Compute the outputs during initialization mode, when the knowns changed.

        FMI 2.0 lets an importer read the initial unknowns in initialization mode (libcosim
        does, to propagate start values through connections before the first step). A failure
        here is not reported: exit_initialization_mode reports it, with the final values.
        """
        key = self.table.known_key()
        if key == self._init_key:
            return
        try:
            self._initialize()
            self._init_key = key
        except Exception:  # noqa: BLE001 - reported later by exit_initialization_mode
            self._init_key = None

    @guarded(label="initialization")
    def exit_initialization_mode(self):
        self._initializing = False
        self.failure = None
        self.ready = False
        self._initialize()
        self.ready = True
        self.table.nonfinite = self.table.nonfinite_outputs()
