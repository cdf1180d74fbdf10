"""Checks of values: non-finite inputs, invalid value references, setup arguments."""
from __future__ import annotations

import math

from ...fmi_status import DISCARD, ERROR, FATAL, OK, WARNING
from ...fmi_status import status_name as sname
from ..exercise_rules import check, rule
from ..exercise_session import BAD_VRS, Defect, Session, Session3, Skip, _real
from ..findings import ERROR as E, WARNING as W

_NON_FINITE = "robustness, beyond FMI 2.0 §2.1.3"
_NON_FINITE3 = "robustness, beyond FMI 3.0 §2.2.4, §2.2.7.2"

NON_FINITE_OUTPUT = rule(
    "exercise.non-finite-output", W, _NON_FINITE,
    "a NaN or infinite Real input that makes an output non-finite is flagged: fmi2Warning, "
    "fmi2Discard or fmi2Error from the set or the step, not fmi2OK from both")
NON_FINITE_FATAL = rule(
    "exercise.non-finite-fatal", W, _NON_FINITE,
    "a NaN or infinite Real input gives no fmi2Fatal, which ends every instance of the "
    "FMU (fmi2Error or fmi2Discard suffices)")
INVALID_VR = rule(
    "exercise.invalid-vr", E, "FMI 2.0 §2.1.7",
    "fmi2Get/fmi2Set with an unknown value reference, or one of another base type, "
    "returns fmi2Error; the instance can still be freed")
SETUP_FINITE = rule(
    "exercise.setup-finite", W, "robustness, beyond FMI 2.0 §2.1.6",
    "fmi2SetupExperiment with a NaN tolerance (toleranceDefined), a NaN startTime or a "
    "NaN stopTime (stopTimeDefined) returns fmi2Error: fmi2OK would let the run go on "
    "with no tolerance or no time")
NON_FINITE_OUTPUT3 = rule(
    "exercise.fmi3-non-finite-output", W, _NON_FINITE3,
    "FMI 3.0: a NaN or infinite Float64 input that makes an output non-finite is flagged: "
    "fmi3Warning, fmi3Discard or fmi3Error from the set or the step, not fmi3OK from both")
NON_FINITE_FATAL3 = rule(
    "exercise.fmi3-non-finite-fatal", W, _NON_FINITE3,
    "FMI 3.0: a NaN or infinite Float64 input gives no fmi3Fatal, which ends every instance "
    "of the FMU (fmi3Error or fmi3Discard suffices)")
INVALID_VR3 = rule(
    "exercise.fmi3-invalid-vr", E, "FMI 3.0 §2.2.7.2",
    "FMI 3.0: fmi3Get/fmi3Set<type> with an unknown value reference, or one of another type, "
    "returns fmi3Error; the instance can still be freed")
SETUP_FINITE3 = rule(
    "exercise.fmi3-setup-finite", W, "robustness, beyond FMI 3.0 §2.3.2",
    "FMI 3.0: fmi3EnterInitializationMode with a NaN tolerance (toleranceDefined), a NaN "
    "startTime or a NaN stopTime (stopTimeDefined) returns fmi3Error: fmi3OK would let the "
    "run go on with no tolerance or no time")


@check("non-finite", "NaN, +inf, -inf into each Real input, one at a time in a fresh instance, "
       "then a step", fmi=(2,), rules=(NON_FINITE_OUTPUT, NON_FINITE_FATAL))
def check_non_finite(s: Session):
    if not s.inputs:
        raise Skip("no Real input")
    for var in s.inputs:
        for value in (math.nan, math.inf, -math.inf):
            s.attempt(f"{value!r} into {var.name}", _non_finite, s, var, value)


def _non_finite(s: Session, var, value):
    c = s.instance()
    c.init()
    c.run(1)
    statuses = [c.set_real([var.valueReference], [value], expect=None)]
    if statuses[-1] in (OK, WARNING):
        statuses.append(c.step(expect=None))
    if statuses[-1] in (OK, WARNING):
        outs = c.outputs()
        names = s.observed_names()
        bad = [n for n, o in zip(names, outs)
               if isinstance(o, str) and not math.isfinite(_real(o))]
        if bad and all(st == OK for st in statuses):
            raise Defect(NON_FINITE_OUTPUT,
                         f"output {bad[0]} is {s.show_value(outs[names.index(bad[0])])} and "
                         "every call returned fmi2OK: the non-finite value came out silently")
    if FATAL in statuses:
        raise Defect(NON_FINITE_FATAL, "returned fmi2Fatal, which ends every "
                     "instance of the FMU; fmi2Error or fmi2Discard would do")
    if statuses[-1] in (OK, WARNING, DISCARD):
        c.terminate(expect=None)
    c.free()




def _other_type_vr(s, kind, kinds=("Real", "Integer", "Boolean", "String")):
    """A value reference of another base type that this type does not use."""
    for other in kinds:
        if other != kind:
            for vr in sorted(s.by_type.get(other, set()) - s.by_type.get(kind, set())):
                return vr, other
    return None, None


@check("value-references", "fmi2Get/Set of Real, Integer, Boolean and String with value "
       "references 99999, 2^32-1 and one of another type, each in a fresh instance, then "
       "fmi2FreeInstance", fmi=(2,), rules=(INVALID_VR,))
def check_value_references(s: Session):
    for kind in ("Real", "Integer", "Boolean", "String"):
        vr_other, other = _other_type_vr(s, kind)
        probes = [(vr, f"unknown value reference {vr}") for vr in BAD_VRS]
        if vr_other is not None:
            probes.append((vr_other, f"value reference {vr_other} of a {other}"))
        for op in ("Get", "Set"):
            for vr, why in probes:
                s.attempt(f"fmi2{op}{kind} with {why}", _bad_vr, s, op, kind, vr)


def _bad_vr(s: Session, op, kind, vr):
    c = s.instance()
    c.init()
    value = {"Real": 0.0, "Integer": 0, "Boolean": 0, "String": b"x"}[kind]
    if op == "Get":
        status, _v = c.get(kind, [vr], expect=None)
    else:
        status = c.set(kind, [vr], [value], expect=None)
    c.free()  # in the same process: a crash here is the typical defect
    if status != ERROR:
        raise Defect(INVALID_VR,
                     f"fmi2{op}{kind} returned {sname(status)}, expected fmi2Error")




NAN = float("nan")
#: fmi2SetupExperiment arguments that are no time or tolerance: (what, toleranceDefined,
#: tolerance, startTime, stopTimeDefined, stopTime).
BAD_SETUPS = (("a NaN tolerance (toleranceDefined)", 1, NAN, None, 0, 0.0),
              ("a NaN startTime", 0, 0.0, NAN, 0, 0.0),
              ("a NaN stopTime (stopTimeDefined)", 0, 0.0, None, 1, NAN))


@check("setup-arguments", "fmi2SetupExperiment with a NaN tolerance (toleranceDefined), a NaN "
       "startTime and a NaN stopTime (stopTimeDefined), each in a fresh instance, then "
       "fmi2FreeInstance", fmi=(2,), rules=(SETUP_FINITE,))
def check_setup_arguments(s: Session):
    for what, has_tolerance, tolerance, start, has_stop, stop in BAD_SETUPS:
        s.attempt(f"fmi2SetupExperiment with {what}", _bad_setup, s, what, has_tolerance,
                  tolerance, s.t0 if start is None else start, has_stop, stop)


def _bad_setup(s: Session, what, has_tolerance, tolerance, start, has_stop, stop):
    c = s.instance()
    status = c("fmi2SetupExperiment", f"{has_tolerance}, {tolerance!r}, {start!r}, {has_stop}, "
               f"{stop!r}", has_tolerance, tolerance, start, has_stop, stop, expect=None)
    c.free()
    if status != ERROR:
        raise Defect(SETUP_FINITE, f"returned {sname(status)}, expected fmi2Error")




# --- FMI 3.0 ---------------------------------------------------------------------------------
@check("non-finite", "NaN, +inf, -inf into each Float64 input, one at a time in a fresh "
       "instance, then a step", fmi=(3,), rules=(NON_FINITE_OUTPUT3, NON_FINITE_FATAL3))
def check_non_finite3(s: Session3):
    if not s.inputs:
        raise Skip("no Float64 input")
    for var in s.inputs:
        for value in (math.nan, math.inf, -math.inf):
            s.attempt(f"{value!r} into {var.name}", _non_finite3, s, var, value)


def _non_finite3(s: Session3, var, value):
    c = s.instance()
    c.init()
    c.run(1)
    statuses = [c.set_float64([var.valueReference], [value], expect=None)]
    if statuses[-1] in (OK, WARNING):
        statuses.append(c.step(expect=None))
    if statuses[-1] in (OK, WARNING):
        outs = c.outputs()
        bad = [v.name for v, o in zip(s.observed, outs) if not math.isfinite(_real(o))]
        if bad and all(st == OK for st in statuses):
            raise Defect(NON_FINITE_OUTPUT3,
                         f"output {bad[0]} is not finite and every call returned fmi3OK: the "
                         "non-finite value came out silently")
    if FATAL in statuses:
        raise Defect(NON_FINITE_FATAL3, "returned fmi3Fatal, which ends every instance of the "
                     "FMU; fmi3Error or fmi3Discard would do")
    if statuses[-1] in (OK, WARNING, DISCARD):
        c.terminate(expect=None)
    c.free()


#: The types whose fmi3Get/fmi3Set the value-reference check calls.
KINDS3 = ("Float64", "Int32", "Boolean", "String")


@check("value-references", "fmi3Get/Set of Float64, Int32, Boolean and String with value "
       "references 99999, 2^32-1 and one of another type, each in a fresh instance, then "
       "fmi3FreeInstance", fmi=(3,), rules=(INVALID_VR3,))
def check_value_references3(s: Session3):
    for kind in KINDS3:
        vr_other, other = _other_type_vr(s, kind, KINDS3)
        probes = [(vr, f"unknown value reference {vr}") for vr in BAD_VRS]
        if vr_other is not None:
            probes.append((vr_other, f"value reference {vr_other} of a {other}"))
        for op in ("Get", "Set"):
            for vr, why in probes:
                s.attempt(f"fmi3{op}{kind} with {why}", _bad_vr3, s, op, kind, vr)


def _bad_vr3(s: Session3, op, kind, vr):
    c = s.instance()
    c.init()
    value = {"Float64": 0.0, "Int32": 0, "Boolean": False, "String": b"x"}[kind]
    if op == "Get":
        status, _v = c.get(kind, [vr], expect=None)
    else:
        status = c.set(kind, [vr], [value], expect=None)
    c.free()  # in the same process: a crash here is the typical defect
    if status != ERROR:
        raise Defect(INVALID_VR3,
                     f"fmi3{op}{kind} returned {sname(status, 3)}, expected fmi3Error")


@check("setup-arguments", "fmi3EnterInitializationMode with a NaN tolerance "
       "(toleranceDefined), a NaN startTime and a NaN stopTime (stopTimeDefined), each in a "
       "fresh instance, then fmi3FreeInstance", fmi=(3,), rules=(SETUP_FINITE3,))
def check_setup_arguments3(s: Session3):
    for what, tolerance, start, stop in (("a NaN tolerance (toleranceDefined)", NAN, None, None),
                                         ("a NaN startTime", None, NAN, None),
                                         ("a NaN stopTime (stopTimeDefined)", None, None, NAN)):
        s.attempt(f"fmi3EnterInitializationMode with {what}", _bad_setup3, s, tolerance,
                  start, stop)


def _bad_setup3(s: Session3, tolerance, start, stop):
    c = s.instance()
    status = c.enter(tolerance, start, stop, expect=None)
    c.free()
    if status != ERROR:
        raise Defect(SETUP_FINITE3, f"returned {sname(status, 3)}, expected fmi3Error")
