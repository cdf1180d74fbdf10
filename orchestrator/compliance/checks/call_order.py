"""The call-order check: a call the co-simulation state machine forbids is refused."""
from __future__ import annotations

from ...fmi_status import ERROR
from ...fmi_status import status_name as sname
from ..exercise_rules import check, rule
from ..exercise_session import Defect, Session, Session3
from ..findings import ERROR as E
from .life_cycle import RESET_RESTORES, RESET_RESTORES3, life_cycle

ILLEGAL_CALL = rule(
    "exercise.illegal-call", E, "FMI 2.0 §4.2.4",
    "a call the co-simulation state machine forbids returns fmi2Error (not fmi2OK, not "
    "fmi2Fatal)")
ILLEGAL_CALL3 = rule(
    "exercise.fmi3-illegal-call", E, "FMI 3.0 §2.2.4, §2.3, §4.2",
    "FMI 3.0: a call the co-simulation state machine forbids returns fmi3Error (not fmi3OK, "
    "not fmi3Fatal, and the process goes on)")


ILLEGAL = (
    ("fmi2DoStep before initialization", lambda c: (None, lambda: c.step(expect=None))),
    ("fmi2DoStep after fmi2Terminate", lambda c: (lambda: (c.init(), c.terminate()),
                                                 lambda: c.step(expect=None))),
    ("fmi2SetReal of an input after fmi2Terminate", "input"),
    ("fmi2SetupExperiment after initialization", lambda c: (c.init, lambda: c.setup(expect=None))),
    ("fmi2EnterInitializationMode twice", lambda c: (lambda: (c.setup(), c.enter()),
                                                     lambda: c.enter(expect=None))),
    ("fmi2ExitInitializationMode without fmi2EnterInitializationMode",
     lambda c: (c.setup, lambda: c.exit(expect=None))),
    ("fmi2Terminate twice", lambda c: (lambda: (c.init(), c.terminate()),
                                       lambda: c.terminate(expect=None))),
)


@check("call-order", "fmi2DoStep before initialization, fmi2DoStep and fmi2SetReal of an input "
       "after fmi2Terminate, fmi2SetupExperiment after initialization, "
       "fmi2EnterInitializationMode twice, fmi2ExitInitializationMode without enter, "
       "fmi2Terminate twice; each followed by fmi2Reset and a normal life cycle", fmi=(2,),
       rules=(ILLEGAL_CALL, RESET_RESTORES))
def check_call_order(s: Session):
    ref = []
    s.attempt("a normal life cycle (reference)", lambda: ref.extend(life_cycle(s)))
    for label, make in ILLEGAL:
        if make == "input":
            if not s.inputs:
                continue
            vr = s.inputs[0].valueReference
            name = s.inputs[0].name
            label = f"fmi2SetReal of input {name} after fmi2Terminate"
            make = (lambda vr: lambda c: (lambda: (c.init(), c.terminate()),
                                          lambda: c.set_real([vr], [0.0], expect=None)))(vr)
        s.attempt(label, _illegal, s, make, ref)


def _illegal(s: Session, make, ref):
    c = s.instance()
    before, call = make(c)
    if before:
        before()
    status = call()
    if status != ERROR:
        raise Defect(ILLEGAL_CALL if s.fmi == 2 else ILLEGAL_CALL3,
                     f"returned {sname(status, s.fmi)}, expected {sname(ERROR, s.fmi)}")
    c.reset(what=f"fmi{s.fmi}Reset after the illegal call")
    c.init()
    rows = c.run(s.steps)
    c.terminate()
    c.free()
    if ref:
        s.compare(ref, rows, RESET_RESTORES if s.fmi == 2 else RESET_RESTORES3,
                  f"after the illegal call and fmi{s.fmi}Reset the life cycle differs from a "
                  "fresh instance's")




ILLEGAL3 = (
    ("fmi3DoStep before initialization", lambda c: (None, lambda: c.step(expect=None))),
    ("fmi3DoStep after fmi3Terminate", lambda c: (lambda: (c.init(), c.terminate()),
                                                 lambda: c.step(expect=None))),
    ("fmi3EnterInitializationMode after initialization",
     lambda c: (c.init, lambda: c.enter(expect=None))),
    ("fmi3EnterInitializationMode twice", lambda c: (c.enter, lambda: c.enter(expect=None))),
    ("fmi3ExitInitializationMode without fmi3EnterInitializationMode",
     lambda c: (None, lambda: c.exit(expect=None))),
    ("fmi3Terminate before initialization", lambda c: (None, lambda: c.terminate(expect=None))),
)


@check("call-order", "fmi3DoStep before initialization and after fmi3Terminate, "
       "fmi3EnterInitializationMode after initialization and twice, "
       "fmi3ExitInitializationMode without enter, fmi3Terminate before initialization; each "
       "followed by fmi3Reset and a normal life cycle", fmi=(3,),
       rules=(ILLEGAL_CALL3, RESET_RESTORES3))
def check_call_order3(s: Session3):
    ref = []
    s.attempt("a normal life cycle (reference)", lambda: ref.extend(life_cycle(s)))
    for label, make in ILLEGAL3:
        s.attempt(label, _illegal, s, make, ref)
