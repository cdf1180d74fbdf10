"""Seeded random sequences of legal calls (both FMI versions: the instances share the calls)."""
from __future__ import annotations

import random

from ...fmi_status import DISCARD
from ..exercise_rules import check
from ..exercise_session import LEGAL_STEP, Session


@check("random", "--sequences seeded random sequences of 30 legal calls: fmi2SetReal of inputs "
       "(start value ±10 %, within min/max), gets, fmi2DoStep of varying positive sizes (if "
       "canHandleVariableCommunicationStepSize), get/set/free FMU state, reset, terminate "
       "and reset", fmi=(2,))
@check("random", "--sequences seeded random sequences of 30 legal calls: fmi3SetFloat64 of "
       "inputs (start value ±10 %, within min/max), gets, fmi3DoStep of varying positive sizes "
       "(if canHandleVariableCommunicationStepSize), get/set/free FMU state, reset, terminate "
       "and reset", fmi=(3,))
def check_random(s):
    seed, n = s.cfg["seed"], s.cfg["sequences"]
    for k in range(n):
        s.attempt(f"random sequence {k + 1} of {n} (seed {seed})", _sequence, s,
                  random.Random(f"{seed}/{k}"), 30)


def _sane(rng, var):
    start = float(var.start) if var.start not in (None, "") else 0.0
    lo = float(var.min) if var.min not in (None, "") else None
    hi = float(var.max) if var.max not in (None, "") else None
    x = start + rng.uniform(-0.1, 0.1) * max(1.0, abs(start))
    if lo is not None:
        x = max(x, lo)
    if hi is not None:
        x = min(x, hi)
    return x


def _sequence(s: Session, rng, length):
    c = s.instance()
    states = []
    mode = "instantiated"
    variable = s.cs.canHandleVariableCommunicationStepSize
    for _ in range(length):
        if mode == "instantiated":
            c.t = s.t0
            c.setup()
            if s.inputs and rng.random() < 0.5:
                chosen = rng.sample(s.inputs, rng.randint(1, len(s.inputs)))
                c.set_real([v.valueReference for v in chosen], [_sane(rng, v) for v in chosen])
            c.enter()
            if s.inputs and rng.random() < 0.3:
                v = rng.choice(s.inputs)
                c.set_real([v.valueReference], [_sane(rng, v)])
            c.exit()
            mode = "step"
            continue
        if mode == "failed":  # after fmi2Discard only terminate, reset or free are allowed
            if rng.random() < 0.5:
                c.terminate()
            c.reset()
            mode = "instantiated"
            continue
        actions = ["set", "get", "step", "step", "step", "reset", "terminate"]
        if s.cs.canGetAndSetFMUstate:
            actions += ["getstate", "setstate", "freestate"]
        a = rng.choice(actions)
        if a == "set" and s.inputs:
            chosen = rng.sample(s.inputs, rng.randint(1, len(s.inputs)))
            c.set_real([v.valueReference for v in chosen], [_sane(rng, v) for v in chosen])
        elif a == "get":
            c.outputs()
        elif a == "step":
            h = s.h * (rng.choice((0.5, 1.0, 2.0, rng.uniform(0.1, 3.0))) if variable else 1.0)
            if c.step(h, expect=LEGAL_STEP) == DISCARD:
                mode = "failed"
        elif a == "getstate" and len(states) < 3:
            states.append((c.get_state(), c.t))
        elif a == "setstate" and states:
            state, t = rng.choice(states)
            c.set_state(state)
            c.t = t
        elif a == "freestate" and states:
            state, _t = states.pop(rng.randrange(len(states)))
            c.free_state(state)
        elif a == "reset":
            c.reset()
            mode = "instantiated"
        elif a == "terminate":
            c.terminate()
            c.reset()
            mode = "instantiated"
    for state, _t in states:
        c.free_state(state)
    if mode == "step":
        c.terminate()
    c.free()


