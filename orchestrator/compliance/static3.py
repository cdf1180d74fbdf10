"""Static rules of FMI 3.0: what FMI 3.0.2 requires of an FMU's model description and binary.

Each rule is a small function registered with :func:`rule` into the one registry of static
rules (:data:`.static.RULES`, ids ``fmi3.*``); it receives the opened :class:`FMI3Model` and
yields ``(message, variable_name_or_None)`` pairs, one per problem. Its section cites FMI 3.0.2
(severities as for FMI 2.0: an error where the standard is violated).
"""
from __future__ import annotations

import re
from collections import defaultdict
from typing import NamedTuple

from . import binary
from .findings import ERROR, WARNING
from .static import RULES, Rule

#: Rules on the FMI 3.0 model description, in the order they run.
FMI3_RULES: list = []
#: The platform tuple of Linux on x86-64 (FMI 3.0 §2.5.1.4) and its library extension.
LINUX64 = ("x86_64-linux", ".so")


def rule(rule_id: str, severity: str, section: str, summary: str):
    """Register an FMI 3.0 rule function under ``rule_id`` (see :func:`.static.rule`)."""
    def register(fn):
        RULES[rule_id] = Rule(rule_id, severity, section, summary)
        FMI3_RULES.append((rule_id, fn))
        return fn
    return register


RULES["fmi3.schema"] = Rule("fmi3.schema", ERROR, "FMI 3.0 §2.4 (fmi3ModelDescription.xsd)",
                            "modelDescription.xml is valid against the FMI 3.0 XML schema (fmpy)")

#: The variable elements of FMI 3.0 (§2.4.7.4 and §2.4.7.5).
TYPES = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
         "UInt64", "Boolean", "String", "Binary", "Enumeration", "Clock")
FLOATS = ("Float32", "Float64")


class Var(NamedTuple):
    """One variable of an FMI 3.0 model description (attributes as written, or None)."""

    name: str
    line: int
    type: str
    vr: int | None
    causality: str
    variability: str
    initial: str | None
    start: str | None
    unit: str | None
    display_unit: str | None
    declared_type: str | None
    aliases: tuple
    clocks: str | None = None


class Entry(NamedTuple):
    """One element of ModelStructure: Output, InitialUnknown, ... with its references."""

    kind: str
    line: int
    vr: str | None
    dependencies: list | None


class FMI3Model(NamedTuple):
    """What the FMI 3.0 rules read: the root element, its variables and structure, the units,
    the type definitions and the archive's member names (and a reader of them)."""

    root: object
    variables: list
    structure: list
    units: dict          # unit name -> set of its DisplayUnit names
    types: dict          # type definition name -> (element, unit)
    members: list
    read: object


def _default_variability(tag: str, causality: str) -> str:
    """§2.4.7.4, ``variability``: the default is ``fixed`` for (structural, calculated)
    parameters, ``continuous`` for Float32/Float64, ``discrete`` for the other types."""
    if causality in ("parameter", "calculatedParameter", "structuralParameter"):
        return "fixed"
    return "continuous" if tag in FLOATS else "discrete"


def parse(md) -> FMI3Model:
    """The FMI 3.0 model of an opened FMU (:func:`.model.open_fmu`)."""
    root = md.root
    variables = []
    mv = root.find("ModelVariables")
    for el in (mv if mv is not None else ()):
        if el.tag not in TYPES:
            continue
        causality = el.get("causality", "local")
        vr = el.get("valueReference")
        variables.append(Var(
            el.get("name"), getattr(el, "sourceline", None) or 0, el.tag,
            int(vr) if vr is not None and vr.strip().isdigit() else None, causality,
            el.get("variability") or _default_variability(el.tag, causality), el.get("initial"),
            el.get("start") if el.get("start") is not None else (
                "" if el.find("Start") is not None else None),
            el.get("unit"), el.get("displayUnit"), el.get("declaredType"),
            tuple((a.get("name"), a.get("displayUnit")) for a in el.findall("Alias")),
            el.get("clocks")))
    structure = []
    ms = root.find("ModelStructure")
    for el in (ms if ms is not None else ()):
        if not isinstance(el.tag, str):
            continue
        deps = el.get("dependencies")
        structure.append(Entry(el.tag, getattr(el, "sourceline", None) or 0,
                               el.get("valueReference"),
                               None if deps is None else deps.split()))
    units = {}
    ud = root.find("UnitDefinitions")
    for u in (ud if ud is not None else ()):
        if u.tag == "Unit":
            units[u.get("name")] = {d.get("name") for d in u.findall("DisplayUnit")}
    types = {}
    td = root.find("TypeDefinitions")
    for t in (td if td is not None else ()):
        if isinstance(t.tag, str):
            types[t.get("name")] = (t.tag, t.get("unit"), t.get("displayUnit"))
    return FMI3Model(root, variables, structure, units, types, list(md.members), md.read)


def _var(v: Var) -> str:
    return f"variable '{v.name}' (line {v.line})"


@rule("fmi3.instantiation-token", ERROR, "FMI 3.0 §2.4.1",
      "fmiVersion is 3.0 and an instantiationToken is given")
def instantiation_token(md: FMI3Model):
    """§2.4.1, ``fmiVersion``: "3.0"; ``instantiationToken``: "The instantiationToken ...
    must be passed to fmi3Instantiate*"; it is required."""
    version = md.root.get("fmiVersion")
    if not re.fullmatch(r"3\.0(\.\d+)?", version or "") and not (version or "").startswith("3.0-"):
        yield f'fmiVersion="{version}" is not an FMI 3.0 version', None
    if not (md.root.get("instantiationToken") or "").strip():
        yield "fmiModelDescription has no instantiationToken", None


@rule("fmi3.independent", ERROR, "FMI 3.0 §2.4.7.4",
      "exactly one variable is independent, a Float32 or Float64 without start value")
def independent(md: FMI3Model):
    """§2.4.7.4, causality ``independent``: "Exactly one variable of an FMU must be defined as
    independent"; it is a floating point variable, has no start value and no initial."""
    ind = [v for v in md.variables if v.causality == "independent"]
    if not ind:
        yield "no variable has causality=\"independent\" (exactly one must)", None
    for v in ind[1:]:
        yield f"{_var(v)}: a second independent variable (the first is '{ind[0].name}')", v.name
    for v in ind:
        if v.type not in FLOATS:
            yield f"{_var(v)}: the independent variable is a {v.type}, not a Float64/32", v.name
        if v.start is not None:
            yield f"{_var(v)}: the independent variable has a start value", v.name


@rule("fmi3.vr-unique", ERROR, "FMI 3.0 §2.4.7",
      "value references are unique among all variables (aliases are Alias elements)")
def vr_unique(md: FMI3Model):
    """§2.4.7, attribute ``valueReference``: the handle of the variable, unique among all
    variables of the FMU (FMI 3.0 declares aliases as ``<Alias>`` children of one variable,
    not as variables sharing a value reference)."""
    seen = {}
    for v in md.variables:
        if v.vr is None:
            yield f"{_var(v)}: valueReference is not a non-negative integer", v.name
        elif v.vr in seen:
            yield (f"{_var(v)}: valueReference {v.vr} is also that of '{seen[v.vr].name}'",
                   v.name)
        else:
            seen[v.vr] = v


@rule("fmi3.name-unique", ERROR, "FMI 3.0 §2.4.7",
      "variable names, and the names of their Alias elements, are unique")
def name_unique(md: FMI3Model):
    """§2.4.7, attribute ``name``: "The full, unique name of the variable"; an Alias's name
    is a name of the variable too."""
    seen = {}
    for v in md.variables:
        for name in (v.name, *(a for a, _d in v.aliases)):
            if name in seen:
                yield f"{_var(v)}: the name '{name}' is also that of line {seen[name]}", v.name
            else:
                seen[name] = v.line


#: Allowed (causality, variability) -> allowed explicit values of ``initial`` (FMI 3.0 §2.4.7.4,
#: the table of combinations of causality and variability and the table of initial); an empty
#: tuple: ``initial`` must not be given.
_INITIAL = {
    ("structuralParameter", "fixed"): ("exact",), ("structuralParameter", "tunable"): ("exact",),
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): ("exact",), ("input", "continuous"): ("exact",),
    ("output", "constant"): ("exact",),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",),
    ("local", "fixed"): ("calculated", "approx"), ("local", "tunable"): ("calculated", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
    ("independent", "continuous"): (),
}
#: The default of ``initial`` per (causality, variability) (FMI 3.0 §2.4.7.4).
_DEFAULT = {k: ("exact" if "exact" in v and k[0] not in ("output", "local") or k[1] == "constant"
                else "calculated") if v else None for k, v in _INITIAL.items()}


def initial_of(v: Var) -> str | None:
    """The ``initial`` of a variable, explicit or by the standard's default."""
    return v.initial or _DEFAULT.get((v.causality, v.variability))


@rule("fmi3.causality-variability", ERROR, "FMI 3.0 §2.4.7.4",
      "causality, variability and initial form a combination the standard's tables allow")
def causality_variability(md: FMI3Model):
    """§2.4.7.4, the table of combinations of causality and variability (e.g. a parameter is
    fixed or tunable, an input discrete or continuous, only a Float variable continuous) and
    the table of ``initial`` (a parameter's initial is exact, the independent variable has
    none)."""
    for v in md.variables:
        allowed = _INITIAL.get((v.causality, v.variability))
        if allowed is None:
            yield (f"{_var(v)}: causality=\"{v.causality}\" with variability=\"{v.variability}\" "
                   f"is not an allowed combination", v.name)
            continue
        if v.variability == "continuous" and v.type not in FLOATS:
            yield f"{_var(v)}: a {v.type} variable cannot be continuous", v.name
        if v.initial is not None and v.initial not in allowed:
            what = f"one of {', '.join(allowed)}" if allowed else "not given"
            yield (f"{_var(v)}: initial=\"{v.initial}\" is not allowed for causality="
                   f"\"{v.causality}\", variability=\"{v.variability}\" (must be {what})", v.name)


@rule("fmi3.start", ERROR, "FMI 3.0 §2.4.7.5",
      'a start value is given when initial is "exact" or "approx" (inputs too), and not when '
      'it is "calculated"')
def start(md: FMI3Model):
    """§2.4.7.5, attribute ``start``: "If initial = exact or approx, a start value must be
    provided"; "If initial = calculated, it is not allowed to provide a start value". A Clock
    has no start value."""
    for v in md.variables:
        if (v.causality, v.variability) not in _INITIAL or v.type == "Clock" or \
                v.causality == "independent":
            continue
        init = initial_of(v)
        if v.start is None and init in ("exact", "approx"):
            yield f"{_var(v)}: no start value, but initial=\"{init}\" requires one", v.name
        elif v.start is not None and init == "calculated":
            yield f"{_var(v)}: has a start value, which initial=\"calculated\" forbids", v.name


@rule("fmi3.unit-declared", ERROR, "FMI 3.0 §2.4.3, §2.4.4",
      "units and display units used are declared in UnitDefinitions; declared types exist")
def unit_declared(md: FMI3Model):
    """§2.4.3: a ``unit`` is the name of a Unit of UnitDefinitions, a ``displayUnit`` the name
    of one of its DisplayUnit elements; §2.4.4: a ``declaredType`` names a type definition."""
    for name, (_tag, unit, _display) in md.types.items():
        if unit is not None and unit not in md.units:
            yield f"type definition '{name}': unit \"{unit}\" is not in UnitDefinitions", None
    for v in md.variables:
        declared = md.types.get(v.declared_type) if v.declared_type else None
        if v.declared_type and declared is None:
            yield f"{_var(v)}: declaredType=\"{v.declared_type}\" is not in TypeDefinitions", v.name
        if v.unit is not None and v.unit not in md.units:
            yield f"{_var(v)}: unit \"{v.unit}\" is not in UnitDefinitions", v.name
        unit = v.unit or (declared[1] if declared else None)
        for display in (v.display_unit, *(d for _a, d in v.aliases)):
            if display is None:
                continue
            if unit is None:
                yield f"{_var(v)}: displayUnit \"{display}\" without a unit", v.name
            elif unit in md.units and display not in md.units[unit]:
                yield (f"{_var(v)}: displayUnit \"{display}\" is not a DisplayUnit of unit "
                       f"\"{unit}\"", v.name)


def _entry(e: Entry) -> str:
    return f"ModelStructure/{e.kind} valueReference=\"{e.vr}\" (line {e.line})"


@rule("fmi3.outputs", ERROR, "FMI 3.0 §2.4.8",
      "ModelStructure lists each output once as an <Output>, and no other variable")
def outputs(md: FMI3Model):
    """§2.4.8, ``Output``: "ModelStructure/Output: all variables with causality = output"
    must be listed, each once, in the order of their definition; a listed variable is an
    output."""
    by_vr = {v.vr: v for v in md.variables if v.vr is not None}
    counts = defaultdict(int)
    for e in md.structure:
        if e.kind != "Output":
            continue
        v = by_vr.get(int(e.vr)) if (e.vr or "").isdigit() else None
        if v is None:
            continue  # reported by fmi3.structure-references
        counts[v.vr] += 1
        if v.causality != "output":
            yield f"{_entry(e)} lists {_var(v)}, whose causality is \"{v.causality}\"", v.name
    for v in md.variables:
        if v.causality == "output" and counts[v.vr] == 0:
            yield f"{_var(v)} is an output but not listed as ModelStructure/Output", v.name
        elif counts[v.vr] > 1:
            yield f"{_var(v)} is listed {counts[v.vr]} times as ModelStructure/Output", v.name


@rule("fmi3.structure-references", ERROR, "FMI 3.0 §2.4.8",
      "every valueReference and dependency in ModelStructure is that of a variable")
def structure_references(md: FMI3Model):
    """§2.4.8: the ``valueReference`` of an Output, ContinuousStateDerivative, ClockedState,
    InitialUnknown or EventIndicator, and each entry of its ``dependencies``, is the value
    reference of a variable of ModelVariables."""
    known = {v.vr for v in md.variables}
    for e in md.structure:
        if not (e.vr or "").isdigit() or int(e.vr) not in known:
            yield f"{_entry(e)}: no variable has this valueReference", None
        bad = [d for d in e.dependencies or () if not d.isdigit() or int(d) not in known]
        if bad:
            yield f"{_entry(e)}: dependencies {' '.join(bad)} are no variable's", None


@rule("fmi3.initial-unknowns", ERROR, "FMI 3.0 §2.4.8",
      "InitialUnknown lists the unclocked outputs with initial approx/calculated and the "
      "calculated parameters")
def initial_unknowns(md: FMI3Model):
    """§2.4.8, ``InitialUnknown``: the list holds (among others) "all variables with causality
    = output and (initial = approx or calculated)" and "all variables with causality =
    calculatedParameter". A clocked variable (one with a ``clocks`` attribute, §2.4.7.4) has a
    value only when its clock ticks, in Clock activation mode, not in Initialization Mode: it is
    no initial unknown (the Reference FMU Clocks lists only its unclocked output)."""
    listed = {int(e.vr) for e in md.structure if e.kind == "InitialUnknown"
              and (e.vr or "").isdigit()}
    for v in md.variables:
        if v.type == "Clock" or v.clocks:
            continue
        if ((v.causality == "output" and initial_of(v) in ("approx", "calculated"))
                or v.causality == "calculatedParameter") and v.vr not in listed:
            yield f"{_var(v)} must be listed as ModelStructure/InitialUnknown", v.name


@rule("fmi3.model-identifier", ERROR, "FMI 3.0 §2.4.2, §2.5",
      "a CoSimulation modelIdentifier is a C name and names the binary "
      "binaries/x86_64-linux/<modelIdentifier>.so where that folder exists")
def model_identifier(md: FMI3Model):
    """§2.4.2, ``modelIdentifier``: "Short class name according to C syntax ... used as the
    name of the binary"; §2.5: ``binaries/<platformTuple>/<modelIdentifier>.<ext>``."""
    platform, ext = LINUX64
    folder = [m for m in md.members if m.startswith(f"binaries/{platform}/") and
              not m.endswith("/")]
    for tag in ("CoSimulation", "ModelExchange", "ScheduledExecution"):
        el = md.root.find(tag)
        if el is None:
            continue
        mi = el.get("modelIdentifier")
        if mi is None or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", mi):
            yield f"{tag}: modelIdentifier=\"{mi}\" is not a valid C name", None
        elif folder and f"binaries/{platform}/{mi}{ext}" not in md.members:
            yield (f"{tag}: binaries/{platform}/ has no {mi}{ext} (it has "
                   f"{', '.join(sorted(m.rsplit('/', 1)[1] for m in folder))})", None)


def fmi3_functions() -> tuple:
    """Every function fmi3Functions.h declares (FMI 3.0 §2.2), as fmpy's binding lists them."""
    from fmpy.fmi3 import _FMU3
    return tuple(sorted(n for n in dir(_FMU3) if n.startswith("fmi3")))


@rule("fmi3.binary-symbols", ERROR, "FMI 3.0 §2.5",
      "the x86_64-linux library exports every function of fmi3Functions.h")
def binary_symbols(md: FMI3Model):
    """§2.5: "The FMU must implement all API functions declared in fmi3Functions.h, even if
    they are only needed for interface types or capabilities that the FMU does not
    support"."""
    platform, ext = LINUX64
    seen = set()
    for tag in ("CoSimulation", "ModelExchange", "ScheduledExecution"):
        el = md.root.find(tag)
        member = f"binaries/{platform}/{el.get('modelIdentifier')}{ext}" if el is not None else None
        if member is None or member in seen or member not in md.members:
            continue
        seen.add(member)
        try:
            info = binary.read_library(md.read(member), "ELF")
        except ValueError as exc:
            yield f"{member}: {exc}", None
            continue
        missing = [f for f in fmi3_functions() if f not in info.symbols]
        if missing:
            yield f"{member} does not export {', '.join(missing)}", None


@rule("interop.fmi3-cosimulation", WARNING, "FMI 3.0 §4.4",
      "the FMU has a CoSimulation interface (a co-simulation master needs one)")
def cosimulation(md: FMI3Model):
    """§2.4.1: an FMU has at least one of ModelExchange, CoSimulation, ScheduledExecution; a
    co-simulation master can only use CoSimulation."""
    if md.root.find("CoSimulation") is None:
        yield "no CoSimulation element: a co-simulation master cannot run this FMU", None
