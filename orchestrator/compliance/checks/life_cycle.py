"""Checks of the life cycle: a normal one (twice in a process), reset, interleaved instances."""
from __future__ import annotations

from ..exercise_rules import check, rule
from ..findings import ERROR
from ..exercise_session import Session, Session3, Skip

INDEPENDENT = rule(
    "exercise.independent-instances", ERROR, "FMI 2.0 §2.1.5, §4.3.1",
    "instances are independent: a second life cycle in the same process, and each of two "
    "instances stepped alternately, give the outputs of one instance alone, bit for bit")
RESET_RESTORES = rule(
    "exercise.reset-restores", ERROR, "FMI 2.0 §2.1.6",
    "after fmi2Reset the instance is as after fmi2Instantiate: a life cycle gives the "
    "outputs of the first one, or of a fresh instance, bit for bit")
INDEPENDENT3 = rule(
    "exercise.fmi3-independent-instances", ERROR, "FMI 3.0 §2.3.1",
    "FMI 3.0: instances are independent: a second life cycle in the same process, and each of "
    "two instances stepped alternately, give the outputs of one instance alone, bit for bit")
RESET_RESTORES3 = rule(
    "exercise.fmi3-reset-restores", ERROR, "FMI 3.0 §2.3.1",
    "FMI 3.0: after fmi3Reset the instance is as after instantiation: a life cycle gives "
    "the outputs of the first one, or of a fresh instance, bit for bit")


def life_cycle(s) -> list:
    """Outputs of one normal life cycle of a fresh instance: initialize, run, terminate, free."""
    c = s.instance()
    c.init()
    outputs = c.run(s.steps)
    c.terminate()
    c.free()
    return outputs




@check("life-cycle", "instantiate, fmi2SetupExperiment, enter and exit initialization with the "
       "default start values, a few fmi2DoStep (DefaultExperiment step size, else 1 ms), "
       "terminate, free; twice in one process", fmi=(2,), rules=(INDEPENDENT,))
def check_life_cycle(s: Session):
    _twice(s, INDEPENDENT)




@check("life-cycle", "fmi3InstantiateCoSimulation, enter and exit initialization with the "
       "default start values, a few fmi3DoStep, terminate, free; twice in one process",
       fmi=(3,), rules=(INDEPENDENT3,))
def check_life_cycle3(s: Session3):
    _twice(s, INDEPENDENT3)


def _twice(s, rule_id):
    """Two life cycles, each a scenario of its own, then their comparison, whose reproducer
    is the calls of both."""
    runs, calls = [], []
    for k in (1, 2):
        s.attempt(f"life cycle {k} of 2", lambda: runs.append(life_cycle(s)))
        calls += s.lines
    if len(runs) == 2:
        def compare():
            s.lines = calls
            s.compare(runs[0], runs[1], rule_id, "the second life cycle differs")
        s.attempt("life cycle twice", compare)


@check("reset", "run N steps, fmi2Reset, initialize again, run N steps", fmi=(2,),
       rules=(RESET_RESTORES,))
def check_reset(s: Session):
    def scenario():
        c = s.instance()
        c.init()
        before = c.run(s.steps)
        c.reset()
        c.init()
        after = c.run(s.steps)
        s.compare(before, after, "exercise.reset-restores", "after fmi2Reset the outputs differ")
        c.terminate()
        c.free()

    s.attempt("reset and repeat", scenario)




@check("reset", "run N steps, fmi3Reset, initialize again, run N steps", fmi=(3,),
       rules=(RESET_RESTORES3,))
def check_reset3(s: Session3):
    def scenario():
        c = s.instance()
        c.init()
        first = c.run(s.steps)
        c.reset()
        c.init()
        again = c.run(s.steps)
        c.terminate()
        c.free()
        s.compare(first, again, RESET_RESTORES3, "after fmi3Reset the outputs differ")
    s.attempt("run, fmi3Reset, run again", scenario)


@check("interleaved", "two instances stepped alternately against one alone (skipped with "
       "canBeInstantiatedOnlyOncePerProcess)", fmi=(2,), rules=(INDEPENDENT,))
@check("interleaved", "two instances stepped alternately against one alone (skipped with "
       "canBeInstantiatedOnlyOncePerProcess)", fmi=(3,), rules=(INDEPENDENT3,))
def check_interleaved(s: Session):
    if s.cs.canBeInstantiatedOnlyOncePerProcess:
        raise Skip("canBeInstantiatedOnlyOncePerProcess is true")

    def scenario():
        a, b = s.instance(), s.instance()
        a.init()
        b.init()
        rows_a, rows_b = [], []
        for _ in range(s.steps):
            rows_a += a.run(1)
            rows_b += b.run(1)
        for inst in (a, b):
            inst.terminate()
            inst.free()
        alone = s.instance()
        alone.init()
        rows = alone.run(s.steps)
        alone.terminate()
        alone.free()
        for which, got in (("first", rows_a), ("second", rows_b)):
            s.compare(rows, got, INDEPENDENT if s.fmi == 2 else INDEPENDENT3,
                      f"the {which} of two interleaved instances differs from one alone")

    s.attempt("two interleaved instances", scenario)


