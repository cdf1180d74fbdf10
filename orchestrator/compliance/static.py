"""Static rules: what FMI 2.0 requires of an FMU's archive, model description and binary.

Each rule is a small function registered with :func:`rule`; it receives the opened
:class:`~.model.Model` and yields ``(message, variable_name_or_None)`` pairs, one per
problem. Its docstring cites the section of the FMI 2.0 standard (2.0.4 numbering) that it
enforces. fmpy's own validator runs too; its messages that duplicate a rule here are dropped.
"""
from __future__ import annotations

import re
from collections import defaultdict

from ..core import archive as fmu_archive
from . import binary
from .findings import ERROR, RECOMMENDATION, WARNING, Rule
from .model import Model, effective

#: Every rule, in the order they run and are listed: id -> Rule.
RULES: dict[str, Rule] = {}
#: Rules on the model description's content; they run only on a schema-valid description.
MODEL_RULES: list = []
#: Rules on the archive and the binaries; they run whenever the description can be parsed.
ARCHIVE_RULES: list = []


def rule(rule_id: str, severity: str, section: str, summary: str, *, archive: bool = False):
    """Register a rule function under ``rule_id``.

    Parameters
    ----------
    rule_id : str
        Stable identifier, e.g. ``fmi2.vr-unique``.
    severity : str
        ``"error"``, ``"warning"`` or ``"recommendation"``.
    section : str
        Citation, e.g. ``"FMI 2.0 §2.2.7"``.
    summary : str
        One line: what the rule requires.
    archive : bool
        True for a rule that does not need a schema-valid model description.
    """
    def register(fn):
        RULES[rule_id] = Rule(rule_id, severity, section, summary)
        (ARCHIVE_RULES if archive else MODEL_RULES).append((rule_id, fn))
        return fn
    return register


def declare(rule_id: str, severity: str, section: str, summary: str) -> None:
    """Register a rule that is checked outside this module's rule functions (no function)."""
    RULES[rule_id] = Rule(rule_id, severity, section, summary)


# Rules checked while opening the FMU and by fmpy's validator (see __init__.check_fmu).
declare("fmi2.archive", ERROR, "FMI 2.0 §2.3",
        "the file is a ZIP archive with a well-formed modelDescription.xml at its root")
declare("fmi2.version", ERROR, "FMI 2.0 §2.2.1", 'fmiVersion is "2.0"')
declare("fmi2.schema", ERROR, "FMI 2.0 §2.2 (fmi2ModelDescription.xsd)",
        "modelDescription.xml is valid against the FMI 2.0 XML schema (fmpy)")
declare("fmi2.variable-name", ERROR, "FMI 2.0 §2.2.9",
        "variable names follow the declared variableNamingConvention (fmpy)")
# The archive's entries: the rule's owner is orchestrator.core.archive (the master refuses
# such an FMU with it too); fmpy's backslash message is the same rule's and is dropped.
declare("fmi2.zip-paths", ERROR, fmu_archive.SECTION, fmu_archive.SUMMARY)
declare("fmi2.archive-integrity", ERROR, fmu_archive.SECTION, fmu_archive.INTEGRITY_SUMMARY)
declare("fmpy.validation", ERROR, "fmpy.validation",
        "anything else fmpy's validate_fmu reports (kept only when no other error explains it)")


def _var(v) -> str:
    return f"variable '{v.name}' (line {v.line})"


# --- ScalarVariable attributes (§2.2.7) ---------------------------------------------------
#: Allowed (causality, variability) -> allowed explicit values of ``initial`` (FMI 2.0 §2.2.7,
#: the table of combinations of causality and variability, and the table of initial).
#: An empty tuple: ``initial`` must not be given.
_INITIAL = {
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): (), ("input", "continuous"): (),
    ("output", "constant"): ("exact",),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",),
    ("local", "fixed"): ("calculated", "approx"), ("local", "tunable"): ("calculated", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
    ("independent", "continuous"): (),
}
#: The default of ``initial`` per (causality, variability) (FMI 2.0 §2.2.7).
_INITIAL_DEFAULT = {
    ("parameter", "fixed"): "exact", ("parameter", "tunable"): "exact",
    ("calculatedParameter", "fixed"): "calculated", ("calculatedParameter", "tunable"): "calculated",
    ("output", "constant"): "exact", ("local", "constant"): "exact",
    ("local", "fixed"): "calculated", ("local", "tunable"): "calculated",
    ("output", "discrete"): "calculated", ("output", "continuous"): "calculated",
    ("local", "discrete"): "calculated", ("local", "continuous"): "calculated",
}


def initial_of(v) -> str | None:
    """The ``initial`` of a variable, explicit or by the standard's default."""
    return v.initial or _INITIAL_DEFAULT.get((v.causality, v.variability))


@rule("fmi2.name-unique", ERROR, "FMI 2.0 §2.2.7", "variable names are unique")
def name_unique(md: Model):
    """§2.2.7, attribute ``name``: "The full, unique name of the variable."."""
    seen = {}
    for v in md.variables:
        if v.name in seen:
            yield f"{_var(v)}: the name is also that of line {seen[v.name].line}", v.name
        else:
            seen[v.name] = v


@rule("fmi2.causality-variability", ERROR, "FMI 2.0 §2.2.7",
      "the combination of causality and variability is one the standard allows")
def causality_variability(md: Model):
    """§2.2.7, table "combinations of variability/causality": e.g. a parameter is fixed or
    tunable, an input discrete or continuous, the independent variable continuous."""
    for v in md.variables:
        if (v.causality, v.variability) not in _INITIAL:
            implicit = "" if v.explicit_variability else " (the default)"
            yield (f"{_var(v)}: causality=\"{v.causality}\" with variability=\"{v.variability}\""
                   f"{implicit} is not an allowed combination", v.name)


@rule("fmi2.variability-type", ERROR, "FMI 2.0 §2.2.7",
      'only Real variables have variability="continuous"')
def variability_type(md: Model):
    """§2.2.7, attribute ``variability``: "Only a variable of type = Real can be
    continuous." (``continuous`` is the default when the attribute is absent)."""
    for v in md.variables:
        if v.variability == "continuous" and v.type not in (None, "Real"):
            implicit = "" if v.explicit_variability else " (the default, the attribute is absent)"
            yield f"{_var(v)}: a {v.type} variable cannot be continuous{implicit}", v.name


@rule("fmi2.initial", ERROR, "FMI 2.0 §2.2.7",
      "an explicit initial is one the standard allows for the causality and variability")
def initial_allowed(md: Model):
    """§2.2.7, table of ``initial``: e.g. a parameter is ``exact``, a calculated parameter
    ``calculated`` or ``approx``; inputs and the independent variable have no ``initial``."""
    for v in md.variables:
        allowed = _INITIAL.get((v.causality, v.variability))
        if v.initial is None or allowed is None:
            continue  # no attribute, or an illegal combination reported by its own rule
        if v.initial not in allowed:
            what = (f"one of {', '.join(allowed)}" if allowed else "not given")
            yield (f"{_var(v)}: initial=\"{v.initial}\" is not allowed for causality="
                   f"\"{v.causality}\", variability=\"{v.variability}\" (must be {what})", v.name)


@rule("fmi2.start-required", ERROR, "FMI 2.0 §2.2.7",
      'a start value is given when initial is "exact" or "approx", or causality is "input"')
def start_required(md: Model):
    """§2.2.7, attribute ``start``: a start value must be given if ``initial`` is ``exact``
    or ``approx`` (a parameter's and a constant's default), or ``causality = "input"``."""
    for v in md.variables:
        if (v.causality, v.variability) not in _INITIAL:
            continue
        if v.start is None and (initial_of(v) in ("exact", "approx") or v.causality == "input"):
            why = (f"causality=\"{v.causality}\"" if v.causality == "input"
                   else f"initial=\"{initial_of(v)}\"")
            yield f"{_var(v)}: no start value, but {why} requires one", v.name


@rule("fmi2.start-forbidden", ERROR, "FMI 2.0 §2.2.7",
      'no start value when initial is "calculated" or causality is "independent"')
def start_forbidden(md: Model):
    """§2.2.7, attribute ``start``: with ``initial = "calculated"`` (explicit or by default)
    and for the independent variable, a start value is not allowed."""
    for v in md.variables:
        if (v.causality, v.variability) not in _INITIAL or v.start is None:
            continue
        if v.causality == "independent" or initial_of(v) == "calculated":
            why = ("causality=\"independent\"" if v.causality == "independent"
                   else "initial=\"calculated\"" + ("" if v.initial else " (the default)"))
            yield f"{_var(v)}: has start=\"{v.start}\", which {why} forbids", v.name


@rule("fmi2.independent", ERROR, "FMI 2.0 §2.2.7",
      "at most one variable is independent, and it is a Real")
def independent(md: Model):
    """§2.2.7, causality ``independent``: "All variables are a function of this independent
    variable ... at most one ScalarVariable can be defined as independent" and it is a Real."""
    ind = [v for v in md.variables if v.causality == "independent"]
    for v in ind[1:]:
        yield f"{_var(v)}: a second independent variable (the first is '{ind[0].name}')", v.name
    for v in ind:
        if v.type not in (None, "Real"):
            yield f"{_var(v)}: the independent variable is a {v.type}, not a Real", v.name


def _alias_sets(md: Model):
    groups = defaultdict(list)
    for v in md.variables:
        if v.vr is not None and v.base_type is not None:
            groups[(v.base_type, v.vr)].append(v)
    return {k: g for k, g in groups.items() if len(g) > 1}


@rule("fmi2.vr-unique", ERROR, "FMI 2.0 §2.2.7",
      "a value reference is unique per base type, except among aliases (same variability)")
def vr_unique(md: Model):
    """§2.2.7, attribute ``valueReference``: "it is unique for a particular base data type
    (Real, Integer/Enumeration, Boolean, String) with exception of variables that have
    identical values (such variables are also called alias variables)". Variables whose
    values change at different times (different variability) cannot have identical values."""
    for (base, vr), group in _alias_sets(md).items():
        first = group[0]
        for v in group[1:]:
            if v.variability != first.variability:
                yield (f"{_var(v)}: {base} valueReference {vr} is also that of '{first.name}', "
                       f"but their variabilities differ ({v.variability} vs "
                       f"{first.variability}), so they cannot be aliases", v.name)


@rule("fmi2.alias", ERROR, "FMI 2.0 §2.2.7",
      "aliases (same value reference) agree: one start value, same unit, at most one input")
def alias(md: Model):
    """§2.2.7, alias variables have identical values: they cannot have different start
    values or units, and two inputs cannot set one value."""
    for (base, vr), group in _alias_sets(md).items():
        if len({v.variability for v in group}) > 1:
            continue  # reported by fmi2.vr-unique
        first = group[0]
        starts = {v.start for v in group if v.start is not None}
        if len(starts) > 1:
            yield (f"aliases of {base} valueReference {vr} ({', '.join(v.name for v in group)}) "
                   f"have different start values ({', '.join(sorted(starts))})", first.name)
        units = {effective(md, v, "unit") for v in group if base == "Real"}
        if len(units) > 1:
            yield (f"aliases of {base} valueReference {vr} ({', '.join(v.name for v in group)}) "
                   f"have different units", first.name)
        inputs = [v.name for v in group if v.causality == "input"]
        if len(inputs) > 1:
            yield (f"aliases of {base} valueReference {vr} are several inputs "
                   f"({', '.join(inputs)})", first.name)


@rule("fmi2.declared-type", ERROR, "FMI 2.0 §2.2.3",
      "a declaredType names a SimpleType of the same type")
def declared_type(md: Model):
    """§2.2.3 and §2.2.7, attribute ``declaredType``: "the name of a type defined with
    TypeDefinitions / SimpleType"; the SimpleType must be of the variable's type."""
    for v in md.variables:
        if v.declared_type is None:
            continue
        st = md.simple_types.get(v.declared_type)
        if st is None:
            yield f"{_var(v)}: declaredType=\"{v.declared_type}\" is not in TypeDefinitions", v.name
        elif st.type is not None and v.type is not None and st.type != v.type:
            yield (f"{_var(v)}: declaredType=\"{v.declared_type}\" is a {st.type} type, "
                   f"the variable a {v.type}", v.name)


@rule("fmi2.unit-declared", ERROR, "FMI 2.0 §2.2.2",
      "units and display units used are declared in UnitDefinitions")
def unit_declared(md: Model):
    """§2.2.2 and §2.2.7, attribute ``unit``: "Unit of the variable defined with
    UnitDefinitions.Unit.name"; ``displayUnit`` is one of that unit's DisplayUnit names."""
    for st in md.simple_types.values():
        if st.unit is not None and st.unit not in md.units:
            yield f"SimpleType '{st.name}': unit \"{st.unit}\" is not in UnitDefinitions", None
    for v in md.variables:
        if v.unit is not None and v.unit not in md.units:
            yield f"{_var(v)}: unit \"{v.unit}\" is not in UnitDefinitions", v.name
        if v.display_unit is not None:
            unit = effective(md, v, "unit")
            if unit is None:
                yield f"{_var(v)}: displayUnit \"{v.display_unit}\" without a unit", v.name
            elif unit in md.units and v.display_unit not in md.units[unit]:
                yield (f"{_var(v)}: displayUnit \"{v.display_unit}\" is not a DisplayUnit of "
                       f"unit \"{unit}\"", v.name)


# --- ModelStructure (§2.2.8) --------------------------------------------------------------
def _lists(md: Model):
    return (("Outputs", md.outputs), ("Derivatives", md.derivatives),
            ("InitialUnknowns", md.initial_unknowns))


@rule("fmi2.structure-index", ERROR, "FMI 2.0 §2.2.8",
      "every index and dependency in ModelStructure is a valid ScalarVariable index")
def structure_index(md: Model):
    """§2.2.8: ``index`` and ``dependencies`` are ScalarVariable indices, "the first
    ScalarVariable has index = 1"."""
    n = len(md.variables)
    for name, unknowns in _lists(md):
        for u in unknowns or ():
            if md.variable_at(u.index) is None:
                yield f"{name}/Unknown (line {u.line}): index=\"{u.index}\" is not in 1..{n}", None
            bad = [d for d in u.dependencies or () if md.variable_at(d) is None]
            if bad:
                yield (f"{name}/Unknown (line {u.line}): dependencies {' '.join(bad)} "
                       f"are not in 1..{n}", None)


@rule("fmi2.outputs", ERROR, "FMI 2.0 §2.2.8",
      'ModelStructure/Outputs lists each variable with causality="output" once, and no other')
def outputs(md: Model):
    """§2.2.8, ``Outputs``: "Ordered list of all outputs ... every corresponding
    ScalarVariable must have causality = "output" (and every variable with causality =
    "output" must be listed here)"."""
    listed = [md.variable_at(u.index) for u in md.outputs or ()]
    listed = [v for v in listed if v is not None]
    for v in listed:
        if v.causality != "output":
            yield f"Outputs lists {_var(v)}, whose causality is \"{v.causality}\"", v.name
    counts = defaultdict(int)
    for v in listed:
        counts[v.index] += 1
    for v in md.variables:
        if v.causality == "output" and counts[v.index] == 0:
            yield f"{_var(v)} is an output but not listed in ModelStructure/Outputs", v.name
        elif counts[v.index] > 1:
            yield f"{_var(v)} is listed {counts[v.index]} times in ModelStructure/Outputs", v.name


def _states(md: Model) -> set[int]:
    """Indices of the continuous-time states: the variables the Derivatives' ``derivative``
    attributes point to."""
    out = set()
    for u in md.derivatives or ():
        d = md.variable_at(u.index)
        s = md.variable_at(d.derivative) if d is not None and d.derivative else None
        if s is not None:
            out.add(s.index)
    return out


@rule("fmi2.derivatives", ERROR, "FMI 2.0 §2.2.8",
      "Derivatives lists Real variables with a derivative attribute naming a Real variable")
def derivatives(md: Model):
    """§2.2.8, ``Derivatives``: "Ordered list of all state derivatives ... the corresponding
    ScalarVariable must be defined with attribute derivative"; §2.2.7, ``derivative``: the
    index of the ScalarVariable (a Real) this variable is the derivative of."""
    for v in md.variables:
        if v.derivative is None:
            continue
        target = md.variable_at(v.derivative)
        if v.type != "Real":
            yield f"{_var(v)}: has a derivative attribute but is a {v.type}", v.name
        elif target is None:
            yield f"{_var(v)}: derivative=\"{v.derivative}\" is not a ScalarVariable index", v.name
        elif target.type != "Real":
            yield (f"{_var(v)}: derivative=\"{v.derivative}\" names '{target.name}', "
                   f"a {target.type}", v.name)
    seen = set()
    for u in md.derivatives or ():
        v = md.variable_at(u.index)
        if v is None:
            continue  # reported by fmi2.structure-index
        if v.derivative is None:
            yield f"Derivatives lists {_var(v)}, which has no derivative attribute", v.name
        if v.index in seen:
            yield f"{_var(v)} is listed twice in ModelStructure/Derivatives", v.name
        seen.add(v.index)


def expected_initial_unknowns(md: Model) -> set[int]:
    """The indices ModelStructure/InitialUnknowns must list (FMI 2.0 §2.2.8)."""
    expected = set()
    for v in md.variables:
        if v.causality == "output" and initial_of(v) in ("approx", "calculated"):
            expected.add(v.index)
        if v.causality == "calculatedParameter":
            expected.add(v.index)
    for u in md.derivatives or ():
        d = md.variable_at(u.index)
        s = md.variable_at(d.derivative) if d is not None and d.derivative else None
        for v in (s, d):
            if v is not None and initial_of(v) in ("approx", "calculated"):
                expected.add(v.index)
    return expected


@rule("fmi2.initial-unknowns", ERROR, "FMI 2.0 §2.2.8",
      "InitialUnknowns lists exactly the outputs, calculated parameters, states and "
      "derivatives with initial approx/calculated, in index order")
def initial_unknowns(md: Model):
    """§2.2.8, ``InitialUnknowns``: "(a) all ScalarVariables with causality = "output" and
    (initial = "approx" or "calculated"), (b) all ScalarVariables with causality =
    "calculatedParameter" and (c) all continuous-time states and all state derivatives
    (defined with element Derivatives) with initial = "approx" or "calculated" ... ordered
    according to their ScalarVariable index"."""
    listed = [md.variable_at(u.index) for u in md.initial_unknowns or ()]
    listed = [v for v in listed if v is not None]
    expected = expected_initial_unknowns(md)
    got = {v.index for v in listed}
    for i in sorted(expected - got):
        v = md.variables[i - 1]
        yield f"{_var(v)} must be listed in ModelStructure/InitialUnknowns", v.name
    for i in sorted(got - expected):
        v = md.variables[i - 1]
        yield (f"{_var(v)} is listed in ModelStructure/InitialUnknowns but is not an initial "
               f"unknown (causality=\"{v.causality}\", initial=\"{initial_of(v)}\")", v.name)
    indices = [v.index for v in listed]
    if indices != sorted(set(indices)):
        yield "ModelStructure/InitialUnknowns is not in ascending index order without repeats", None


#: dependenciesKind values allowed per list (FMI 2.0 §2.2.8).
_KINDS = {"Outputs": {"dependent", "constant", "fixed", "tunable", "discrete"},
          "Derivatives": {"dependent", "constant", "fixed", "tunable", "discrete"},
          "InitialUnknowns": {"dependent", "constant"}}


def _not_a_known(listed: str, d, states: set[int] | None) -> str | None:
    """Why ``d`` cannot be a dependency in the list ``listed``, or None if it can (or, for
    Outputs and Derivatives, when the states are not known: ``states`` is None)."""
    if d.causality in ("input", "independent"):
        return None
    if listed == "InitialUnknowns":
        return (None if initial_of(d) == "exact" else
                'neither an input, a variable with initial="exact" nor the independent variable')
    if states is None or d.index in states:
        return None
    return "neither an input, a continuous-time state nor the independent variable"


@rule("fmi2.dependencies", ERROR, "FMI 2.0 §2.2.8",
      "dependencies are ordered knowns; dependenciesKind matches them in number and values")
def dependencies(md: Model):
    """§2.2.8, ``Unknown``: ``dependenciesKind`` "is only allowed if dependencies is present"
    and has one entry per dependency; for InitialUnknowns only "dependent" and "constant" are
    allowed; dependencies are "ordered according to magnitude"; for Outputs and Derivatives
    the knowns are the inputs, the continuous-time states and the independent variable, for
    InitialUnknowns "inputs, variables with initial=exact, and the independent variable"
    (fmi2ModelDescription.xsd). A parameter among the knowns of an output or a derivative is
    the warning ``interop.parameter-dependency``; a local (not a state), an output or a
    calculated parameter there is an error of this rule. Whether the FMU computes what it
    declares is for ``--exercise`` (``exercise.dependencies``)."""
    states = _states(md)
    # a derivative attribute that names no variable leaves the states unknown (its own rule)
    states_known = all(md.variable_at(v.derivative) is not None
                       for v in md.variables if v.derivative is not None)
    for name, unknowns in _lists(md):
        for u in unknowns or ():
            where = _where(name, u)
            if u.kinds is not None and u.dependencies is None:
                yield f"{where}: dependenciesKind without dependencies", None
            elif u.kinds is not None and len(u.kinds) != len(u.dependencies):
                yield (f"{where}: {len(u.kinds)} dependenciesKind entries for "
                       f"{len(u.dependencies)} dependencies", None)
            bad = sorted(set(u.kinds or ()) - _KINDS[name])
            if bad:
                yield f"{where}: dependenciesKind {', '.join(bad)} not allowed in {name}", None
            deps = [md.variable_at(d) for d in u.dependencies or ()]
            if any(d is None for d in deps):
                continue  # reported by fmi2.structure-index
            idx = [d.index for d in deps]
            if idx != sorted(set(idx)):
                yield f"{where}: dependencies are not in ascending order without repeats", None
            for d in deps:
                if name != "InitialUnknowns" and d.causality == "parameter":
                    continue  # the warning interop.parameter-dependency
                why = _not_a_known(name, d, states if states_known else None)
                if why:
                    yield (f"{where}: depends on '{d.name}' (causality=\"{d.causality}\"), "
                           f"which is {why}", None)


@rule("interop.parameter-dependency", WARNING, "FMI 2.0 §2.2.8; FMI 3.0 §2.4.8",
      "Outputs and Derivatives depend on no parameter: FMI 2.0 does not list parameters among "
      "their knowns, FMI 3.0 does")
def parameter_dependency(md: Model):
    """§2.2.8, ``Unknown``: for Outputs and Derivatives the knowns are "inputs", "continuous
    states" and the "independent variable"; a parameter is none of them. Read strictly that
    is an error, but the Modelica Reference FMUs list parameters there (BouncingBall's
    ``der(v)`` lists ``g``), so do other exporters, and FMI 3.0 (§2.4.8) adds "parameters
    (variables with causality = parameter)" to these knowns. An importer that follows FMI 2.0
    to the letter may still reject the dependency, or ignore it."""
    for where, d in _unknown_dependencies(md):
        if d.causality == "parameter":
            yield (f"{where}: depends on the {d.variability} parameter '{d.name}': FMI 2.0 "
                   f"lists only inputs, continuous-time states and the independent variable as "
                   f"knowns here; FMI 3.0 allows parameters", d.name)


def _where(name: str, u) -> str:
    return f"{name}/Unknown index=\"{u.index}\" (line {u.line})"


def _unknown_dependencies(md: Model):
    """``(where, variable)`` for each dependency of an output or a derivative that is not an
    FMI 2.0 known (an input, a continuous-time state, the independent variable). Nothing when
    an index is out of range or a ``derivative`` attribute names no variable: their own rules
    report that, and the states are not known."""
    if any(md.variable_at(v.derivative) is None
           for v in md.variables if v.derivative is not None):
        return
    states = _states(md)
    for name, unknowns in (("Outputs", md.outputs), ("Derivatives", md.derivatives)):
        for u in unknowns or ():
            deps = [md.variable_at(d) for d in u.dependencies or ()]
            if any(d is None for d in deps):
                continue
            for d in deps:
                if d.causality not in ("input", "independent") and d.index not in states:
                    yield _where(name, u), d


# --- interfaces and binaries (§2.2.1, §2.3, §4.3.1) ---------------------------------------
_C_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@rule("fmi2.capability-flags", ERROR, "FMI 2.0 §3.3.1, §4.3.1",
      "canSerializeFMUstate is true only with canGetAndSetFMUstate")
def capability_flags(md: Model):
    """§4.3.1 (and §3.3.1), ``canSerializeFMUstate``: "If true, the environment can serialize
    the internal FMU state ... If this is the case, then flag canGetAndSetFMUstate must be
    true as well"."""
    for tag, attrs in md.interfaces.items():
        if attrs.get("canSerializeFMUstate") == "true" and attrs.get("canGetAndSetFMUstate") != "true":
            yield f"{tag}: canSerializeFMUstate is true but canGetAndSetFMUstate is not", None


@rule("fmi2.model-identifier", ERROR, "FMI 2.0 §3.3.1, §4.3.1",
      "modelIdentifier is a valid C name", archive=True)
def model_identifier(md: Model):
    """§4.3.1 (and §3.3.1), ``modelIdentifier``: "Short class name according to C syntax,
    for example A_B_C ... also used as name of the static library or DLL"."""
    for tag, attrs in md.interfaces.items():
        mi = attrs.get("modelIdentifier")
        if mi is None or not _C_NAME.match(mi):
            yield f"{tag}: modelIdentifier=\"{mi}\" is not a valid C name", None


def _binaries(md: Model):
    """(interface, modelIdentifier, platform, member name or None, platform folder files)."""
    folders = defaultdict(list)
    for m in md.members:
        parts = m.split("/")
        if len(parts) == 3 and parts[0] == "binaries" and parts[2]:
            folders[parts[1]].append(parts[2])
    for tag, attrs in md.interfaces.items():
        mi = attrs.get("modelIdentifier")
        if not mi or not _C_NAME.match(mi):
            continue
        for platform, (ext, _fmt, _bits) in binary.PLATFORMS.items():
            if platform in folders:
                name = f"binaries/{platform}/{mi}{ext}"
                yield tag, mi, platform, name if name in md.members else None, folders[platform]


def _current_platform() -> str:
    import fmpy
    return fmpy.platform


@rule("fmi2.binary-present", ERROR, "FMI 2.0 §2.3",
      "each platform folder in binaries/ holds <modelIdentifier>.so/.dll/.dylib; "
      "an FMU has binaries or sources", archive=True)
def binary_present(md: Model):
    """§2.3 FMU distribution: ``binaries/<platform>/<modelIdentifier>.<ext>`` ("the DLL or
    shared library ... name is modelIdentifier"), and an FMU carries binaries or sources."""
    found = list(_binaries(md))
    for tag, mi, platform, member, files in found:
        if member is None:
            ext = binary.PLATFORMS[platform][0]
            yield (f"{tag}: binaries/{platform}/ has no {mi}{ext} (it has "
                   f"{', '.join(sorted(files))})", None)
    if md.interfaces and not _has_binaries_or_sources(md):
        yield "the FMU has neither a binary for any FMI 2.0 platform nor sources/", None


def _has_binaries_or_sources(md: Model) -> bool:
    """True when the archive has a file under binaries/<an FMI 2.0 platform>/ or sources/."""
    for m in md.members:
        parts = m.split("/")
        if m.startswith("sources/") and not m.endswith("/"):
            return True
        if len(parts) == 3 and parts[0] == "binaries" and parts[1] in binary.PLATFORMS and parts[2]:
            return True
    return False


@rule("interop.platform-binary", WARNING, "FMI 2.0 §2.3",
      "a binary for the platform running the check is present (else it cannot run here)",
      archive=True)
def platform_binary(md: Model):
    """§2.3 lists the platform folders; an FMU without one for this platform cannot be
    simulated here, and its binary's exported functions are not checked."""
    here = _current_platform()
    folders = {m.split("/")[1] for m in md.members if m.startswith("binaries/") and m.count("/") >= 2}
    if md.interfaces and here not in folders and _has_binaries_or_sources(md):
        has = ", ".join(sorted(f for f in folders if f)) or "none"
        yield (f"no binary for {here}, the platform of this check (platforms present: {has}); "
               f"its exported functions were not checked", None)


def _elf_symbols(md: Model):
    """(interface, platform, member, LibraryInfo or error message) of each binary of a format
    read here (ELF for linux32/64, PE for win32/64)."""
    for tag, _mi, platform, member, _files in _binaries(md):
        fmt = binary.PLATFORMS[platform][1]
        if member is None or fmt is None or member in {d.entry for d in md.damaged}:
            continue  # a damaged member is reported by fmi2.archive-integrity
        try:
            info = binary.read_library(md.read(member), fmt)
        except ValueError as exc:
            yield tag, platform, member, str(exc)
            continue
        yield tag, platform, member, info


@rule("fmi2.binary-platform", ERROR, "FMI 2.0 §2.3",
      "a binaries/linux* library is an ELF, a binaries/win* one a PE shared library of that "
      "word size", archive=True)
def binary_platform(md: Model):
    """§2.3: ``binaries/linux64`` holds a 64-bit, ``linux32`` a 32-bit Linux shared
    object; ``win64`` and ``win32`` a 64-bit or 32-bit Windows DLL."""
    for _tag, platform, member, info in _elf_symbols(md):
        _ext, fmt, bits = binary.PLATFORMS[platform]
        if isinstance(info, str):
            yield f"{member}: {info}", None
        elif info.bits != bits or not info.shared:
            kind = "shared library" if info.shared else "not a shared library"
            yield f"{member}: a {info.bits}-bit {fmt} file ({kind}) in the {platform} folder", None


def _flag_on(attrs, flag) -> bool:
    value = attrs.get(flag)
    if flag == "maxOutputDerivativeOrder":
        return value not in (None, "0")
    return value == "true"


@rule("fmi2.binary-symbols", ERROR, "FMI 2.0 §2.1, §3.2, §4.2",
      "the shared library exports the fmi2 functions of its interfaces", archive=True)
def binary_symbols(md: Model):
    """§2.1 (fmi2Functions.h: the common functions), §4.2 (co-simulation: fmi2DoStep and
    the status functions), §3.2 (model exchange): functions every FMU of that interface
    exports, whatever its capability flags."""
    for tag, _platform, member, info in _elf_symbols(md):
        if isinstance(info, str):
            continue  # reported by fmi2.binary-platform
        needed = binary.COMMON_FUNCTIONS + (binary.COSIMULATION_FUNCTIONS if tag == "CoSimulation"
                                            else binary.MODEL_EXCHANGE_FUNCTIONS)
        missing = [f for f in needed if f not in info.symbols]
        if missing:
            yield f"{member} ({tag}) does not export {', '.join(missing)}", None


@rule("fmi2.capability-symbols", ERROR, "FMI 2.0 §3.3.1, §4.3.1",
      "the functions a true capability flag promises are exported", archive=True)
def capability_symbols(md: Model):
    """§4.3.1 (and §3.3.1): a capability flag set to true promises that the environment can
    call its functions, e.g. canGetAndSetFMUstate: fmi2GetFMUstate, fmi2SetFMUstate,
    fmi2FreeFMUstate; canSerializeFMUstate: the three serialization functions;
    providesDirectionalDerivative: fmi2GetDirectionalDerivative."""
    for tag, _platform, member, info in _elf_symbols(md):
        if isinstance(info, str):
            continue
        attrs = md.interfaces[tag]
        for flag, functions in binary.CAPABILITY_FUNCTIONS[tag].items():
            missing = [f for f in functions if f not in info.symbols]
            if _flag_on(attrs, flag) and missing:
                yield (f"{member}: {tag} {flag}=\"{attrs.get(flag)}\" but the library does "
                       f"not export {', '.join(missing)}", None)


@rule("interop.stub-symbols", WARNING, "FMI 2.0 §2.1",
      "functions of capabilities declared false are still exported (as stubs)", archive=True)
def stub_symbols(md: Model):
    """fmi2Functions.h declares every function; importers such as fmpy resolve them all when
    loading the library, so a missing stub breaks loading even when its capability is off."""
    for tag, _platform, member, info in _elf_symbols(md):
        if isinstance(info, str):
            continue
        attrs = md.interfaces[tag]
        for flag, functions in binary.CAPABILITY_FUNCTIONS[tag].items():
            missing = [f for f in functions if f not in info.symbols]
            if not _flag_on(attrs, flag) and missing:
                yield f"{member}: does not export {', '.join(missing)} ({flag} is off)", None


# --- warnings: allowed, but likely to break importers -------------------------------------
@rule("interop.cosimulation", WARNING, "FMI 2.0 §4.3.1",
      "the FMU has a CoSimulation interface (a co-simulation master needs one)")
def cosimulation(md: Model):
    """§2.2.1: an FMU has a ModelExchange or a CoSimulation element, or both; a
    co-simulation master can only use the latter."""
    if "CoSimulation" not in md.interfaces:
        yield "no CoSimulation element: a co-simulation master cannot run this FMU", None


@rule("interop.default-experiment", WARNING, "FMI 2.0 §2.2.5",
      "a DefaultExperiment gives the start, stop time and step size")
def default_experiment(md: Model):
    """§2.2.5: DefaultExperiment is optional; without it an importer has to guess the stop
    time and communication step size."""
    if md.root.find("DefaultExperiment") is None:
        yield "no DefaultExperiment (importers have to guess stop time and step size)", None


@rule("interop.start-bounds", WARNING, "FMI 2.0 §2.2.7",
      "start values lie within [min, max]")
def start_bounds(md: Model):
    """§2.2.7, attributes ``min``/``max`` bound the variable's value; a start value outside
    them makes importers that enforce bounds reject the FMU's own defaults."""
    for v in md.variables:
        if v.type not in ("Real", "Integer") or v.start is None:
            continue
        try:
            start = float(v.start)
            lo, hi = effective(md, v, "min"), effective(md, v, "max")
            if lo is not None and start < float(lo):
                yield f"{_var(v)}: start {v.start} is below min {lo}", v.name
            if hi is not None and start > float(hi):
                yield f"{_var(v)}: start {v.start} is above max {hi}", v.name
        except ValueError:
            continue  # not a number: the schema check reports it


# --- house rules (recommendations) --------------------------------------------------------
@rule("house.unit", RECOMMENDATION, "house rule",
      "every Real variable has a unit (own or from its declared type)")
def house_unit(md: Model):
    """House rule of this project: units are optional in FMI 2.0 (§2.2.7) but a connection
    between variables without units cannot be checked."""
    for v in md.variables:
        if v.type == "Real" and effective(md, v, "unit") is None:
            yield f"Real {_var(v)} has no unit", v.name


@rule("house.description", RECOMMENDATION, "house rule", "every variable has a description")
def house_description(md: Model):
    """House rule of this project: descriptions are optional in FMI 2.0 (§2.2.7)."""
    for v in md.variables:
        if not v.description:
            yield f"{_var(v)} has no description", v.name
