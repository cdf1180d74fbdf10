"""``exercise.dependencies``: an unknown changes only with the knowns its ModelStructure lists.

FMI 2.0 §2.2.8 (FMI 3.0 §2.4.8: ``<Output>`` and ``<InitialUnknown>``; the same check, with
fmi3EnterInitializationMode for fmi2SetupExperiment and fmi2EnterInitializationMode) lets an FMU list, for each output and each initial unknown, the knowns it
depends on. Masters order FMUs and find algebraic loops with these lists (OMSimulator does, at
initialization and at every step), so a known left out of a list makes them use a stale value
without a word, and a list that is absent ("depends on every known") makes them solve a loop
that is not there. This check runs the binary and, for every list that is given, sets each
known the list leaves out to another value, alone, in a fresh instance:

- initial unknowns, in initialization mode (``fmi2SetupExperiment``,
  ``fmi2EnterInitializationMode``, set the known, get the unknowns): the knowns are the inputs
  and the parameters (variables with initial = "exact" that may be set);
- outputs, at the first communication point (after ``fmi2ExitInitializationMode``, set an
  input, get the outputs, no step): the knowns perturbed are the inputs.

An unknown that differs, bit for bit, from a fresh instance's without the change depends on
that known although its list says it does not: an error. A perturbed value is the start value
moved by 0.1 % (by 1e-3 from 0, the other way at a bound; an Integer by 1, a Boolean flipped);
if the FMU refuses both directions (the call or the initialization fails) the known is not
checked, a warning.

What it cannot see: a dependency that shows only at other values (another reference model, a
saturated output, a region the 0.1 % does not reach), or that a 0.1 % change leaves unchanged
to the last bit; String unknowns; dependencies on knowns it cannot set (the independent variable, whose value
comes through ``fmi2SetupExperiment``, and outputs or locals with initial = "exact"); an FMU
that computes its initial unknowns only at ``fmi2ExitInitializationMode`` (its values in
initialization mode change with nothing, so the check passes without evidence); outputs that
change only in ``fmi2DoStep``. It never reports a listed known that has no effect: the
standard allows a list to say more than the FMU computes.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

from ..exercise_rules import check, rule
from ..exercise_session import LEGAL, Defect, Skip
from ..findings import ERROR, WARNING
from .life_cycle import INDEPENDENT, INDEPENDENT3

UNDECLARED = rule(
    "exercise.undeclared-dependency", ERROR, "FMI 2.0 §2.2.8",
    "a known that ModelStructure does not list for an initial unknown (in initialization "
    "mode) or an output (at a communication point), set to another value alone, leaves "
    "that unknown unchanged, bit for bit")
UNCHECKED = rule(
    "exercise.dependency-unchecked", WARNING, "interoperability, beyond FMI 2.0 §2.2.8",
    "every known left out of a dependency list can be set to another value (0.1 % off "
    "its start value, either way), so that the list can be checked")
UNDECLARED3 = rule(
    "exercise.fmi3-undeclared-dependency", ERROR, "FMI 3.0 §2.4.8",
    "FMI 3.0: a known that ModelStructure does not list for an InitialUnknown (in "
    "initialization mode) or an Output (at a communication point), set to another value "
    "alone, leaves that unknown unchanged, bit for bit")
UNCHECKED3 = rule(
    "exercise.fmi3-dependency-unchecked", WARNING, "interoperability, beyond FMI 3.0 §2.4.8",
    "FMI 3.0: every known left out of a dependency list can be set to another value (0.1 % "
    "off its start value, either way), so that the list can be checked")

#: Relative change of a Real known (absolute from 0).
RELATIVE = 1e-3
#: The types a known may have to be perturbed.
SETTABLE = ("Real", "Integer", "Enumeration", "Boolean")
#: FMI 3.0: the same, and the types read as Real (compared bit for bit) and as Integer.
FLOATS3 = ("Float64", "Float32")
INTEGERS3 = ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
SETTABLE3 = FLOATS3 + INTEGERS3 + ("Enumeration", "Boolean")


class Listed(NamedTuple):
    """One ModelStructure list to check: its unknowns and, per unknown, the knowns it lists."""

    name: str            # "InitialUnknowns" or "Outputs"
    unknowns: list       # fmpy ModelVariables with a dependencies attribute
    listed: dict         # unknown name -> set of the names of the knowns it lists
    knowns: list         # fmpy ModelVariables to perturb


def _lists(md, fmi: int = 2) -> list[Listed]:
    """The lists with at least one unknown that gives its dependencies."""
    settable = [v for v in md.modelVariables if v.type in (SETTABLE if fmi == 2 else SETTABLE3)
                and not getattr(v, "dimensions", None)]
    knowns = {"InitialUnknowns": [v for v in settable if v.causality in ("input", "parameter")],
              "Outputs": [v for v in settable if v.causality == "input"]}
    out = []
    for name, unknowns in (("InitialUnknowns", md.initialUnknowns), ("Outputs", md.outputs)):
        # String unknowns are not compared (their values are pointers into the FMU)
        given = [u for u in unknowns or () if u.dependencies is not None
                 and u.variable.type in (SETTABLE if fmi == 2 else SETTABLE3)
                 and not getattr(u.variable, "dimensions", None)]
        if given and knowns[name]:
            out.append(Listed(name, [u.variable for u in given],
                              {u.variable.name: {d.name for d in u.dependencies} for u in given},
                              knowns[name]))
    return out


def _start(v):
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    if v.type in ("Real",) + FLOATS3:
        return float(v.start) if v.start not in (None, "") else 0.0
    return int(v.start) if v.start not in (None, "") else 0


def _candidates(v) -> list:
    """Values to set ``v`` to instead of its start value, the preferred first."""
    start = _start(v)
    if v.type == "Boolean":
        return [not start]
    step = (abs(start) * RELATIVE or RELATIVE) if v.type in ("Real",) + FLOATS3 else 1
    low = float(v.min) if v.min not in (None, "") else None
    high = float(v.max) if v.max not in (None, "") else None
    return [x for x in (start + step, start - step)
            if x != start and (low is None or x >= low) and (high is None or x <= high)]


def _kind(v, fmi: int) -> str:
    """The accessor of ``v``'s values: fmi2Get<kind>, fmi3Get<kind>."""
    if v.type == "Enumeration":
        return "Integer" if fmi == 2 else "Int64"
    return v.type


_SUMMARY = ("for each dependency list of ModelStructure ({lists}), each known it leaves out "
            "set alone to its start value ±0.1 % in a fresh instance: the initial unknowns "
            "read in initialization mode, the outputs after it, before any step")


@check("dependencies", _SUMMARY.format(lists="InitialUnknowns, Outputs"), fmi=(2,),
       rules=(UNDECLARED, UNCHECKED, INDEPENDENT))
@check("dependencies", _SUMMARY.format(lists="InitialUnknown, Output"), fmi=(3,),
       rules=(UNDECLARED3, UNCHECKED3, INDEPENDENT3))
def check_dependencies(s):
    """The check, on a session of either version (:mod:`..exercise_session`)."""
    lists = _lists(s.md, s.fmi)
    if not lists:
        raise Skip("no ModelStructure list gives dependencies (or there is no known to set)")
    for listed in lists:
        _check_list(s, listed)


def _read(c, variables) -> dict:
    """Name -> value of ``variables``, a Real as the hex of its bytes (compared bit for bit)."""
    out = {}
    for kind in sorted({_kind(v, c.s.fmi) for v in variables}):
        chosen = [v for v in variables if _kind(v, c.s.fmi) == kind]
        if chosen:
            _status, values = c.get(kind, [v.valueReference for v in chosen])
            out.update((v.name, struct.pack("<d", x).hex() if kind in ("Real",) + FLOATS3 else x)
                       for v, x in zip(chosen, values))
    return out


def _probe(s, listed: Listed, known=None, value=None):
    """The unknowns of a fresh instance with ``known`` set to ``value`` (None: nothing set).

    Returns None when the FMU refused the value (the set or the initialization failed).
    """
    initial = listed.name == "InitialUnknowns"
    c = s.instance()
    c.setup()
    c.enter()
    if not initial:
        c.exit()
    accepted = known is None or c.set(_kind(known, s.fmi), [known.valueReference], [value],
                                      expect=None) in LEGAL
    values = _read(c, listed.unknowns) if accepted else None
    initialized = not initial or (accepted and c.exit(expect=None) in LEGAL)
    if initialized:
        c.terminate(expect=None)
    c.free()
    return values if initialized else None


def _check_list(s, listed: Listed):
    base = []

    def baseline():
        for _ in range(2):
            values = _probe(s, listed)
            if values is None:
                raise Defect("exercise.legal-call" if s.fmi == 2 else "exercise.fmi3-legal-call",
                             "initialization with the default start values failed")
            base.append(values)
        if base[0] != base[1]:
            raise Defect(INDEPENDENT if s.fmi == 2 else INDEPENDENT3,
                         "two fresh instances with the default start values differ: the "
                         "dependencies cannot be checked")

    s.attempt(f"{listed.name}: two fresh instances with the default start values", baseline)
    if len(base) != 2 or base[0] != base[1]:
        return
    for known in listed.knowns:
        unlisted = [u for u in listed.unknowns if known.name not in listed.listed[u.name]]
        if unlisted:
            s.attempt(f"{listed.name}: {known.name} set alone", _perturb, s, listed, known,
                      unlisted, base[0])


def _perturb(s, listed: Listed, known, unlisted, base):
    where = ("in initialization mode" if listed.name == "InitialUnknowns"
             else "after initialization, before any step")
    for value in _candidates(known):
        values = _probe(s, listed, known, value)
        if values is None:
            continue
        changed = [u.name for u in unlisted if values[u.name] != base[u.name]]
        if changed:
            first, others = changed[0], changed[1:]
            more = (f" (and {len(others)} more: {', '.join(others[:3])}"
                    f"{', ...' if len(others) > 3 else ''})" if others else "")
            raise Defect(UNDECLARED if s.fmi == 2 else UNDECLARED3,
                         f"{value!r} instead of {_start(known)!r} {where} changed {first} "
                         f"from {s.show_value(base[first])} to {s.show_value(values[first])}"
                         f"{more}, but {listed.name} does not list {known.name} among the "
                         f"dependencies of {first}")
        return
    raise Defect(UNCHECKED if s.fmi == 2 else UNCHECKED3,
                 f"{known.name} could not be checked: the FMU refused every value tried "
                 f"({', '.join(repr(v) for v in _candidates(known)) or 'none within its bounds'})")
