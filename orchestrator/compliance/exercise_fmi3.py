"""The dynamic checks of an FMI 3.0 co-simulation FMU, run in the worker's process
(:mod:`.exercise_worker` hands a config with ``"fmi": 3`` to :func:`run`).

Every FMI call goes through :mod:`orchestrator.core.fmi3_binding` and is written to the trace
before it is made, its status after it returns (the trace format of :mod:`.exercise_worker`).
Checks: the life cycle (twice), reset, FMU state get/set and serialize (where the FMU declares
them). The other checks are reported as not exercised for FMI 3.0, as are Clocks and Scheduled
Execution (no CoSimulation interface).
"""
from __future__ import annotations

import struct
from ctypes import byref, c_size_t, create_string_buffer

from ..core import fmi3_binding
from ..fmi_status import SUCCEEDED, status_name
from .exercise_rules import RULES


class Defect(Exception):
    """A finding that ends the current scenario; ``rule`` is the id of the rule it rests on."""

    def __init__(self, rule, message):
        super().__init__(message)
        if rule not in RULES:
            raise KeyError(f"{rule}: not a rule of orchestrator.compliance.exercise_rules")
        self.rule, self.message = rule, message


class Skip(Exception):
    """The check does not apply to this FMU."""


def _name(status) -> str:
    return status_name(status, 3)


class Session:
    """The FMU's binary loaded once; the trace and the findings of one check."""

    def __init__(self, cfg):
        from fmpy import read_model_description
        self.cfg = cfg
        self.trace = open(cfg["trace"], "w", encoding="utf-8")
        self.lines, self.findings, self.label = [], [], ""
        self.md = md = read_model_description(cfg["fmu"], validate=False)
        self.cs = md.coSimulation
        self.lib = fmi3_binding.load(cfg["unzipped"], md.guid, self.cs.modelIdentifier, "c1")
        self.f = fmi3_binding.functions(self.lib)
        de = md.defaultExperiment
        self.h = float(de.stepSize) if de is not None and de.stepSize else 1e-3
        self.t0 = float(de.startTime) if de is not None and de.startTime else 0.0
        self.steps = int(cfg.get("steps", 5))
        self.observed = [v for v in md.modelVariables if v.causality == "output"
                         and v.type == "Float64" and not getattr(v, "dimensions", None)]
        self.pending = []
        self.log = fmi3_binding.log_callback(self._log)
        self.n = 0

    def _log(self, env, status, category, message):
        try:
            text = message.decode(errors="replace") if message else ""
            self.pending.append(f"    # log {_name(status)}: {text[:300]}")
        except Exception:  # never let a logger exception into the FMU
            pass

    def _emit(self, text):
        self.trace.write(text)
        self.trace.flush()

    def scenario(self, label):
        self.lines, self.label = [], label
        self._emit(f"## {label}\n")

    def call(self, fname, text, *args, expect=SUCCEEDED, show=None):
        """Trace and make one FMI call; a status outside ``expect`` is a Defect."""
        line = f"{fname}({text})"
        self._emit(line)
        self.pending = []
        result = self.f[fname](*args)
        if fname in ("fmi3InstantiateCoSimulation", "fmi3FreeInstance"):
            tail = " " + (show(result) if show else "-> (void)")
        else:
            tail = f" -> {_name(result)}" + (f" {show()}" if show else "")
        self._emit(tail + "\n" + "".join(p + "\n" for p in self.pending))
        self.lines += [line + tail, *self.pending]
        if fname not in ("fmi3InstantiateCoSimulation", "fmi3FreeInstance") and \
                expect is not None and result not in expect:
            raise Defect("exercise.fmi3-legal-call", f"{fname} returned {_name(result)}, "
                         f"expected {' or '.join(_name(e) for e in expect)}")
        return result

    def finding(self, rule, message):
        self.findings.append({"rule": rule, "message": message, "scenario": self.label,
                              "reproducer": "\n".join(self.lines)})

    def attempt(self, label, fn, *args):
        self.scenario(label)
        try:
            fn(*args)
        except Defect as d:
            self.finding(d.rule, f"{label}: {d.message}")

    def instance(self):
        self.n += 1
        return Instance(self, f"c{self.n}")


class Instance:
    """One fmi3Instance, each call traced."""

    def __init__(self, s: Session, name: str):
        self.s, self.name, self.t = s, name, s.t0
        no_vrs = (fmi3_binding.ValueReference * 0)()
        self.c = s.call("fmi3InstantiateCoSimulation",
                        f'"{name}", "{s.md.guid}", "<resources>", visible=false, loggingOn=true, '
                        "eventModeUsed=false, earlyReturnAllowed=false",
                        name.encode(), s.md.guid.encode(),
                        fmi3_binding.resource_path(s.cfg["unzipped"]).encode(), False, True,
                        False, False, no_vrs, 0, None, s.log,
                        fmi3_binding.fmi3IntermediateUpdateCallback(),
                        show=lambda r: "-> NULL" if not r else f"-> {name}")
        if not self.c:
            raise Defect("exercise.fmi3-legal-call", f"fmi3InstantiateCoSimulation returned "
                         f"NULL for {name}")

    def __call__(self, fname, text, *args, **kw):
        return self.s.call(fname, f"{self.name}, {text}" if text else self.name, self.c, *args,
                           **kw)

    def init(self):
        self.t = self.s.t0
        self("fmi3EnterInitializationMode", f"false, 0.0, {self.t!r}, false, 0.0", False, 0.0,
             self.t, False, 0.0)
        self("fmi3ExitInitializationMode", "")

    def outputs(self):
        vrs = [v.valueReference for v in self.s.observed]
        if not vrs:
            return ()
        vr = (fmi3_binding.ValueReference * len(vrs))(*vrs)
        out = (fmi3_binding.Float64 * len(vrs))()
        self("fmi3GetFloat64", f"{vrs}, {len(vrs)}", vr, len(vrs), out, len(vrs),
             show=lambda: repr(list(out)[:8]))
        return tuple(struct.pack("<d", v).hex() for v in out)

    def run(self, n):
        rows = []
        result = fmi3_binding.StepResult()
        for _ in range(n):
            self("fmi3DoStep", f"{self.t!r}, {self.s.h!r}, true, ...", self.t, self.s.h, True,
                 *result.refs)
            self.t += self.s.h
            rows.append(self.outputs())
        return rows

    def terminate(self):
        self("fmi3Terminate", "")

    def reset(self):
        self("fmi3Reset", "")

    def free(self):
        self.s.call("fmi3FreeInstance", self.name, self.c)
        self.c = None

    def get_state(self):
        state = fmi3_binding.FMUState()
        self("fmi3GetFMUState", "&state", byref(state))
        return state

    def set_state(self, state):
        self("fmi3SetFMUState", "state", state)

    def free_state(self, state):
        self("fmi3FreeFMUState", "&state", byref(state))

    def serialize(self, state) -> bytes:
        size = c_size_t()
        self("fmi3SerializedFMUStateSize", "state, &size", state, byref(size),
             show=lambda: f"size={size.value}")
        buf = (fmi3_binding.fmi3Byte * size.value)()
        self("fmi3SerializeFMUState", f"state, buffer, {size.value}", state, buf, size.value)
        return bytes(buf)

    def deserialize(self, data: bytes):
        state = fmi3_binding.FMUState()
        buf = (fmi3_binding.fmi3Byte * len(data))(*data)
        self("fmi3DeserializeFMUState", f"bytes, {len(data)}, &state", buf, len(data),
             byref(state))
        return state


def compare(a, b, rule, what):
    for k, (ra, rb) in enumerate(zip(a, b)):
        if ra != rb:
            raise Defect(rule, f"{what}: the outputs after step {k + 1} differ")


def _life_cycle(s: Session):
    c = s.instance()
    c.init()
    rows = c.run(s.steps)
    c.terminate()
    c.free()
    return rows


def check_life_cycle(s: Session):
    runs = []
    for k in (1, 2):
        s.attempt(f"life cycle {k} of 2", lambda: runs.append(_life_cycle(s)))
    if len(runs) == 2:
        s.attempt("life cycle twice", lambda: compare(
            runs[0], runs[1], "exercise.fmi3-independent-instances",
            "a second life cycle in the same process"))


def check_reset(s: Session):
    def scenario():
        c = s.instance()
        c.init()
        first = c.run(s.steps)
        c.reset()
        c.init()
        again = c.run(s.steps)
        c.terminate()
        c.free()
        compare(first, again, "exercise.fmi3-reset-restores", "after fmi3Reset")
    s.attempt("run, fmi3Reset, run again", scenario)


def check_state(s: Session):
    if not s.cs.canGetAndSetFMUstate:
        raise Skip("canGetAndSetFMUState is not true")

    def scenario():
        c = s.instance()
        c.init()
        c.run(2)
        state, t = c.get_state(), c.t
        first = c.run(s.steps)
        c.set_state(state)
        c.t = t
        again = c.run(s.steps)
        c.free_state(state)
        c.terminate()
        c.free()
        compare(first, again, "exercise.fmi3-state-restores", "after fmi3SetFMUState")
    s.attempt("fmi3GetFMUState, run, fmi3SetFMUState, run", scenario)


def check_serialize(s: Session):
    if not s.cs.canSerializeFMUstate:
        raise Skip("canSerializeFMUState is not true")

    def scenario(fresh):
        c = s.instance()
        c.init()
        c.run(2)
        state, t = c.get_state(), c.t
        data = c.serialize(state)
        first = c.run(s.steps)
        target = s.instance() if fresh else c
        if fresh:
            target.init()
        restored = target.deserialize(data)
        target.set_state(restored)
        target.t = t
        again = target.run(s.steps)
        target.free_state(restored)
        c.free_state(state)
        for inst in ({c, target}):
            inst.terminate()
            inst.free()
        compare(first, again, "exercise.fmi3-state-restores",
                "after fmi3DeserializeFMUState" + (" into a fresh instance" if fresh else ""))
    s.attempt("serialize, run, deserialize, run (same instance)", scenario, False)
    s.attempt("serialize, run, deserialize into a fresh instance, run", scenario, True)


CHECKS = {"life-cycle": check_life_cycle, "reset": check_reset, "state": check_state,
          "serialize": check_serialize}


def run(cfg) -> dict:
    """Run the check ``cfg["check"]``; the result the worker writes."""
    result = {"skipped": None, "findings": []}
    if cfg["check"] not in CHECKS:
        result["skipped"] = "not exercised for FMI 3.0"
        return result
    session = Session(cfg)
    try:
        CHECKS[cfg["check"]](session)
    except Skip as skip:
        result["skipped"] = str(skip)
    result["findings"] = session.findings
    session.trace.close()
    return result
