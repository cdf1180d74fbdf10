"""The classes every dynamic check works with: :class:`Defect`, :class:`Skip`, and for each
FMI version a :class:`Session` (the FMU's binary loaded once, the trace and the findings of one
check) and its :class:`Instance` (one instance, each call traced).

Every FMI call is written to the trace file (and flushed) *before* it is made, its status after
it returns, so that when the FMU kills the process (a signal) or hangs, the parent knows the
call it died in and the calls before it. Trace format: ``## label`` starts a scenario (a fresh
call sequence, the reproducer of what fails in it); a call is ``fmi2Name(args)`` followed, once
it returns, by `` -> status`` and any values it returned; ``    # log ...`` lines are the FMU's
log messages of that call.

FMI 2.0: :class:`Session`, :class:`Instance` (fmpy's FMI 2.0 ctypes functions); FMI 3.0:
:class:`Session3`, :class:`Instance3` (:mod:`orchestrator.core.fmi3_binding`). Each finding
names a rule of :mod:`.exercise_rules`; its severity and source are the registry's.
"""
from __future__ import annotations

import struct
from ctypes import byref, c_size_t, create_string_buffer

from ..fmi_status import DISCARD, OK, PENDING, STATUS_NAMES, WARNING
from ..fmi_status import status_name as sname
from .exercise_rules import RULES
from .model import BASE_TYPE
#: What a legal call must return; ``fmi2DoStep`` may also discard the step.
LEGAL = (OK, WARNING)
LEGAL_STEP = (OK, WARNING, DISCARD)
BAD_VRS = (99999, 2**32 - 1)
#: The functions that may return fmi2Discard and fmi2Pending (FMI 2.0 §2.1.3; the status
#: inquiries fmi2Get*Status, which may too, are not called).
MAY_DISCARD = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2DoStep"}
MAY_PEND = {"fmi2DoStep"}
#: Functions that return no fmi2Status.
NO_STATUS = {"fmi2Instantiate", "fmi2FreeInstance"}


def fmt(values, limit=8) -> str:
    shown = ", ".join(repr(v) for v in values[:limit])
    return f"[{shown}{', ...' if len(values) > limit else ''}]"


def _real(bits: str) -> float:
    """A Real output as compared: the hex of its IEEE 754 bytes, back to a float."""
    return struct.unpack("<d", bytes.fromhex(bits))[0]


class Defect(Exception):
    """A finding that ends the current scenario; ``rule`` is the id of the rule it rests on."""

    def __init__(self, rule, message):
        super().__init__(message)
        if rule not in RULES:
            raise KeyError(f"{rule}: not a rule of orchestrator.compliance.exercise_rules")
        self.rule, self.message = rule, message


def disallowed(fname, status) -> str | None:
    """Why ``status`` is one ``fname`` may never return (FMI 2.0 §2.1.3), or None."""
    if not isinstance(status, int) or not 0 <= status < len(STATUS_NAMES):
        return f"{sname(status)}, which is no fmi2Status"
    if status == DISCARD and fname not in MAY_DISCARD:
        return "fmi2Discard, which only fmi2Set<type> and fmi2DoStep may return"
    if status == PENDING and fname not in MAY_PEND:
        return "fmi2Pending, which only fmi2DoStep may return"
    return None


class Skip(Exception):
    """The check does not apply to this FMU (e.g. a capability it does not claim)."""


def need(flag, name):
    """Skip the check unless the capability flag ``name`` is true."""
    if not flag:
        raise Skip(f"{name} is false")


class Instance:
    """One fmi2Component, each call traced; ``t`` is the communication time it is at."""

    def __init__(self, session, name):
        self.s, self.name, self.t = session, name, session.t0
        s = session
        s.logs[name] = []
        self.c = s.call("fmi2Instantiate",
                        f'"{name}", fmi2CoSimulation, "{s.md.guid}", "<resources URI>", '
                        f"<callbacks>, visible=fmi2False, loggingOn=fmi2True",
                        name.encode(), 1, s.md.guid.encode(), s.resources.encode(),
                        byref(s.callbacks), 0, 1, inst=name,
                        show=lambda r: "-> NULL" if not r else f"-> {name}")
        if not self.c:
            raise Defect("exercise.legal-call", f"fmi2Instantiate returned NULL for {name}")

    def __call__(self, fname, text, *args, expect=LEGAL, what=None, show=None):
        """Call ``fname`` on this instance; raise :class:`Defect` unless its status is in
        ``expect`` (None: return the status whatever it is)."""
        text = f"{self.name}, {text}" if text else self.name
        status = self.s.call(fname, text, self.c, *args, inst=self.name, show=show)
        if expect is not None and status not in expect:
            want = " or ".join(sname(e) for e in expect)
            raise Defect("exercise.legal-call",
                         f"{what or fname} returned {sname(status)}, expected {want}")
        return status

    # the life cycle
    def setup(self, **kw):
        return self("fmi2SetupExperiment", f"fmi2False, 0.0, {self.s.t0!r}, fmi2False, 0.0",
                    0, 0.0, self.s.t0, 0, 0.0, **kw)

    def enter(self, **kw):
        return self("fmi2EnterInitializationMode", "", **kw)

    def exit(self, **kw):
        return self("fmi2ExitInitializationMode", "", **kw)

    def init(self, values=None):
        self.t = self.s.t0
        self.setup()
        if values:
            self.set_real(*zip(*values.items()))
        self.enter()
        self.exit()

    def step(self, h=None, expect=LEGAL, **kw):
        h = self.s.h if h is None else h
        status = self("fmi2DoStep", f"{self.t!r}, {h!r}, fmi2True", self.t, h, 1, expect=expect,
                      **kw)
        if status in (OK, WARNING):
            self.t += h
        return status

    def terminate(self, **kw):
        return self("fmi2Terminate", "", **kw)

    def reset(self, **kw):
        self.t = self.s.t0
        return self("fmi2Reset", "", **kw)

    def free(self):
        self.s.call("fmi2FreeInstance", self.name, self.c, inst=self.name,
                    show=lambda r: "-> (void)")
        self.c = None

    # values
    def get(self, kind, vrs, **kw):
        ctype, py = self.s.types[kind]
        vr = (self.s.VR * len(vrs))(*vrs)
        out = (ctype * len(vrs))()
        status = self(f"fmi2Get{kind}", f"{list(vrs)}, {len(vrs)}", vr, len(vrs), out,
                      show=lambda r: fmt([py(v) for v in out]), **kw)
        return status, [py(v) for v in out]

    def set(self, kind, vrs, values, **kw):
        ctype, _py = self.s.types[kind]
        vr = (self.s.VR * len(vrs))(*vrs)
        arr = (ctype * len(vrs))(*values)
        return self(f"fmi2Set{kind}", f"{list(vrs)}, {len(vrs)}, {fmt(list(values))}", vr,
                    len(vrs), arr, **kw)

    def set_real(self, vrs, values, **kw):
        return self.set("Real", list(vrs), list(values), **kw)

    def outputs(self):
        """The outputs (Real, Integer, Boolean) as one tuple of bit-exact values."""
        out = []
        for kind, vrs in self.s.observed:
            if vrs:
                _st, values = self.get(kind, vrs)
                out += [struct.pack("<d", v).hex() if kind == "Real" else v for v in values]
        return tuple(out)

    def run(self, n, h=None):
        """``n`` steps, the outputs after each."""
        rows = []
        for _ in range(n):
            if self.step(h, expect=LEGAL_STEP) == DISCARD:
                raise Defect("exercise.default-step", "fmi2DoStep discarded a step with default "
                             "start values; the check cannot go on")
            rows.append(self.outputs())
        return rows

    # FMU state
    def get_state(self, **kw):
        state = self.s.State()
        self("fmi2GetFMUstate", "&state", byref(state), **kw)
        return state

    def set_state(self, state, **kw):
        return self("fmi2SetFMUstate", "state", state, **kw)

    def free_state(self, state, **kw):
        return self("fmi2FreeFMUstate", "&state", byref(state), **kw)

    def serialize(self, state):
        size = c_size_t()
        self("fmi2SerializedFMUstateSize", "state, &size", state, byref(size),
             show=lambda r: f"size={size.value}")
        buf = create_string_buffer(size.value)
        self("fmi2SerializeFMUstate", f"state, buffer, {size.value}", state, buf, size.value)
        return buf.raw

    def deserialize(self, data, label=None, **kw):
        state = self.s.State()
        buf = create_string_buffer(data, len(data))
        status = self("fmi2DeSerializeFMUstate", f"{label or 'bytes'}, {len(data)}, &state",
                      buf, len(data), byref(state), **kw)
        return status, state


class Session:
    """The FMU's binary loaded once; instances, the trace and the findings of one check."""

    fmi = 2

    def __init__(self, cfg):
        from fmpy import read_model_description
        from pathlib import Path

        from ..core import fmi2_binding  # the master's binding: one layer for both

        self.cfg = cfg
        self.trace = open(cfg["trace"], "w", encoding="utf-8")
        self.lines: list[str] = []
        self.findings: list[dict] = []
        self.md = md = read_model_description(cfg["fmu"], validate=False)
        self.cs = md.coSimulation
        self.fmu = fmi2_binding.load(cfg["unzipped"], md.guid, self.cs.modelIdentifier, "c1")
        self.f = fmi2_binding.functions(self.fmu)  # the raw ctypes functions: they return the status
        self.resources = Path(cfg["unzipped"], "resources").as_uri()
        self.VR, self.State = fmi2_binding.ValueReference, fmi2_binding.FMUState
        self.types = fmi2_binding.TYPES
        self.logs: dict[str, list] = {}
        self.callbacks = fmi2_binding.callbacks(self._log)
        de = md.defaultExperiment
        self.h = float(de.stepSize) if de is not None and de.stepSize else 1e-3
        self.t0 = float(de.startTime) if de is not None and de.startTime else 0.0
        self.steps = int(cfg.get("steps", 5))
        variables = md.modelVariables
        self.inputs = [v for v in variables if v.causality == "input" and v.type == "Real"]
        outs = [v for v in variables if v.causality == "output"]
        if not outs:  # nothing declared as output: watch every Real that is not a parameter
            outs = [v for v in variables if v.type == "Real" and v.causality in ("local", None)]
        # by base type: an Enumeration is got and set as the Integer it is
        self.observed = [(k, [v.valueReference for v in outs if BASE_TYPE.get(v.type) == k])
                         for k in ("Real", "Integer", "Boolean")]
        self.by_type = {k: {v.valueReference for v in variables if BASE_TYPE.get(v.type) == k}
                        for k in ("Real", "Integer", "Boolean", "String")}
        self.n = 0

    def _log(self, env, inst, status, category, message):
        try:
            name = inst.decode(errors="replace") if inst else "?"
            text = message.decode(errors="replace") if message else ""
            self.pending.append(f"    # log {name} {sname(status)}: {text[:300]}")
            self.logged.append(status)
        except Exception:  # never let a logger exception into the FMU
            pass

    def _emit(self, text):
        self.trace.write(text)
        self.trace.flush()

    def scenario(self, label):
        """Start a new call sequence (the reproducer of a failure in it)."""
        self.lines = []
        self.label = label
        self._emit(f"## {label}\n")

    def call(self, fname, text, *args, inst=None, show=None):
        """Trace and make one FMI call; return what it returned."""
        line = f"{fname}({text})"
        self._emit(line)
        self.pending = []
        self.logged = []  # the statuses of the messages the FMU logs during the call
        result = self.f[fname](*args)
        if fname in ("fmi2Instantiate", "fmi2FreeInstance"):
            tail = " " + show(result)
        else:
            tail = f" -> {sname(result)}" + (f" {show(result)}" if show else "")
        self._emit(tail + "\n" + "".join(p + "\n" for p in self.pending))
        self.lines.append(line + tail)
        self.lines += self.pending
        why = None if fname in NO_STATUS else disallowed(fname, result)
        if why:
            raise Defect("exercise.allowed-status", f"{fname} returned {why}")
        return result

    def instance(self):
        self.n += 1
        return Instance(self, f"c{self.n}")

    def finding(self, rule, message):
        self.findings.append({"rule": rule, "message": message,
                              "scenario": self.label, "reproducer": "\n".join(self.lines)})

    def attempt(self, label, fn, *args):
        """Run ``fn`` as the scenario ``label``; a :class:`Defect` becomes a finding."""
        self.scenario(label)
        try:
            fn(*args)
        except Defect as d:
            self.finding(d.rule, f"{label}: {d.message}")

    def compare(self, a, b, rule, what):
        """Raise a :class:`Defect` of ``rule`` at the first output that differs."""
        for k, (ra, rb) in enumerate(zip(a, b)):
            if ra != rb:
                names = self.observed_names()
                j = next(i for i, (x, y) in enumerate(zip(ra, rb)) if x != y)
                raise Defect(rule, f"{what}: after step {k + 1} output {names[j]} is "
                                   f"{self.show_value(ra[j])} then {self.show_value(rb[j])}")

    def observed_names(self):
        by_vr = {}
        for v in self.md.modelVariables:
            by_vr.setdefault((BASE_TYPE.get(v.type), v.valueReference), v.name)
        return [by_vr[(k, vr)] for k, vrs in self.observed for vr in vrs]

    @staticmethod
    def show_value(v):
        return repr(_real(v)) if isinstance(v, str) else repr(v)




# --- FMI 3.0 ---------------------------------------------------------------------------------
#: The functions that may return fmi3Discard (FMI 3.0 §2.2.4; the others may not).
MAY_DISCARD3 = {"fmi3DoStep", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode"}
NO_STATUS3 = {"fmi3InstantiateCoSimulation", "fmi3FreeInstance"}


def sname3(status) -> str:
    return sname(status, 3)


def disallowed3(fname, status) -> str | None:
    """Why ``status`` is one ``fname`` may never return (FMI 3.0 §2.2.4), or None."""
    if not isinstance(status, int) or not 0 <= status <= 4:
        return f"{sname3(status)}, which is no fmi3Status"
    if status == DISCARD and fname not in MAY_DISCARD3 and not fname.startswith("fmi3Set"):
        return "fmi3Discard, which only fmi3Set<type>, fmi3DoStep and the initialization " \
               "mode functions may return"
    return None


class Session3:
    """An FMI 3.0 FMU's binary loaded once; instances, the trace and the findings of one check."""

    fmi = 3

    def __init__(self, cfg):
        from fmpy import read_model_description
        from ..core import fmi3_binding
        self.b = fmi3_binding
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
        scalar = [v for v in md.modelVariables if not getattr(v, "dimensions", None)]
        self.scalars = scalar
        self.observed = [v for v in scalar if v.causality == "output" and v.type == "Float64"]
        self.inputs = [v for v in scalar if v.causality == "input" and v.type == "Float64"]
        self.by_type = {}
        for v in md.modelVariables:
            self.by_type.setdefault(fmi3_binding.ACCESSOR.get(v.type, v.type), set()).add(
                v.valueReference)
        self.pending, self.logged = [], []
        self.log = fmi3_binding.log_callback(self._log)
        self.n = 0

    def _log(self, env, status, category, message):
        try:
            text = message.decode(errors="replace") if message else ""
            self.pending.append(f"    # log {sname3(status)}: {text[:300]}")
            self.logged.append(status)
        except Exception:  # never let a logger exception into the FMU
            pass

    def _emit(self, text):
        self.trace.write(text)
        self.trace.flush()

    def scenario(self, label):
        self.lines, self.label = [], label
        self._emit(f"## {label}\n")

    def call(self, fname, text, *args, expect=LEGAL, what=None, show=None):
        """Trace and make one FMI call; a status outside ``expect`` (None: any) is a Defect."""
        line = f"{fname}({text})"
        self._emit(line)
        self.pending, self.logged = [], []
        result = self.f[fname](*args)
        if fname in NO_STATUS3:
            tail = " " + (show(result) if show else "-> (void)")
        else:
            tail = f" -> {sname3(result)}" + (f" {show()}" if show else "")
        self._emit(tail + "\n" + "".join(p + "\n" for p in self.pending))
        self.lines += [line + tail, *self.pending]
        if fname in NO_STATUS3:
            return result
        why = disallowed3(fname, result)
        if why:
            raise Defect("exercise.fmi3-allowed-status", f"{fname} returned {why}")
        if expect is not None and result not in expect:
            raise Defect("exercise.fmi3-legal-call", f"{what or fname} returned "
                         f"{sname3(result)}, expected {' or '.join(sname3(e) for e in expect)}")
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
        return Instance3(self, f"c{self.n}")

    def compare(self, a, b, rule, what):
        """Raise a :class:`Defect` of ``rule`` at the first output that differs."""
        for k, (ra, rb) in enumerate(zip(a, b)):
            if ra != rb:
                j = next(i for i, (x, y) in enumerate(zip(ra, rb)) if x != y)
                raise Defect(rule, f"{what}: after step {k + 1} output "
                                   f"{self.observed[j].name} is {self.show_value(ra[j])} then "
                                   f"{self.show_value(rb[j])}")

    @staticmethod
    def show_value(v):
        return repr(_real(v)) if isinstance(v, str) else repr(v)


class Instance3:
    """One fmi3Instance (co-simulation, no event mode, no early return), each call traced."""

    def __init__(self, s: Session3, name: str):
        self.s, self.name, self.t = s, name, s.t0
        b = s.b
        no_vrs = (b.ValueReference * 0)()
        self.c = s.call("fmi3InstantiateCoSimulation",
                        f'"{name}", "{s.md.guid}", "<resources>", visible=false, loggingOn=true, '
                        "eventModeUsed=false, earlyReturnAllowed=false",
                        name.encode(), s.md.guid.encode(),
                        b.resource_path(s.cfg["unzipped"]).encode(), False, True,
                        False, False, no_vrs, 0, None, s.log,
                        b.fmi3IntermediateUpdateCallback(),
                        show=lambda r: "-> NULL" if not r else f"-> {name}")
        if not self.c:
            raise Defect("exercise.fmi3-legal-call", f"fmi3InstantiateCoSimulation returned "
                         f"NULL for {name}")

    def __call__(self, fname, text, *args, **kw):
        return self.s.call(fname, f"{self.name}, {text}" if text else self.name, self.c, *args,
                           **kw)

    # the life cycle
    def setup(self, **kw):
        """Nothing: FMI 3.0 passes the experiment to fmi3EnterInitializationMode."""
        return OK

    def enter(self, tolerance=None, start=None, stop=None, **kw):
        """fmi3EnterInitializationMode; a tolerance or stop time given is defined."""
        start = self.s.t0 if start is None else start
        self.t = start
        tol_def, stop_def = tolerance is not None, stop is not None
        tol, stp = (tolerance if tol_def else 0.0), (stop if stop_def else 0.0)
        return self("fmi3EnterInitializationMode",
                    f"{str(tol_def).lower()}, {tol!r}, {start!r}, {str(stop_def).lower()}, "
                    f"{stp!r}", tol_def, tol, start, stop_def, stp, **kw)

    def exit(self, **kw):
        return self("fmi3ExitInitializationMode", "", **kw)

    def init(self, values=None):
        self.enter()
        if values:
            self.set_float64(*zip(*values.items()))
        self.exit()

    def step(self, h=None, expect=LEGAL, **kw):
        h = self.s.h if h is None else h
        result = self.s.b.StepResult()
        status = self("fmi3DoStep", f"{self.t!r}, {h!r}, true, ...", self.t, h, True,
                      *result.refs, expect=expect, **kw)
        if status in LEGAL:
            self.t += h
        return status

    def terminate(self, **kw):
        return self("fmi3Terminate", "", **kw)

    def reset(self, **kw):
        self.t = self.s.t0
        return self("fmi3Reset", "", **kw)

    def free(self):
        self.s.call("fmi3FreeInstance", self.name, self.c)
        self.c = None

    # values
    def get(self, kind, vrs, **kw):
        ctype, py = self.s.b.TYPES[kind]
        vr = (self.s.b.ValueReference * len(vrs))(*vrs)
        out = (ctype * len(vrs))()
        status = self(f"fmi3Get{kind}", f"{list(vrs)}, {len(vrs)}", vr, len(vrs), out, len(vrs),
                      show=lambda: fmt([py(v) for v in out]), **kw)
        return status, [py(v) for v in out]

    def set(self, kind, vrs, values, **kw):
        ctype, _py = self.s.b.TYPES[kind]
        vr = (self.s.b.ValueReference * len(vrs))(*vrs)
        arr = (ctype * len(vrs))(*values)
        return self(f"fmi3Set{kind}", f"{list(vrs)}, {len(vrs)}, {fmt(list(values))}", vr,
                    len(vrs), arr, len(vrs), **kw)

    def set_float64(self, vrs, values, **kw):
        return self.set("Float64", list(vrs), list(values), **kw)

    set_real = set_float64  # the name the checks of both versions call

    def outputs(self):
        """The Float64 outputs, each as the hex of its IEEE 754 bytes."""
        vrs = [v.valueReference for v in self.s.observed]
        if not vrs:
            return ()
        _st, values = self.get("Float64", vrs)
        return tuple(struct.pack("<d", v).hex() for v in values)

    def run(self, n, h=None):
        """``n`` steps, the outputs after each."""
        rows = []
        for _ in range(n):
            self.step(h)
            rows.append(self.outputs())
        return rows

    # FMU state
    def get_state(self, **kw):
        state = self.s.b.FMUState()
        self("fmi3GetFMUState", "&state", byref(state), **kw)
        return state

    def set_state(self, state, **kw):
        return self("fmi3SetFMUState", "state", state, **kw)

    def free_state(self, state, **kw):
        return self("fmi3FreeFMUState", "&state", byref(state), **kw)

    def serialize(self, state) -> bytes:
        size = c_size_t()
        self("fmi3SerializedFMUStateSize", "state, &size", state, byref(size),
             show=lambda: f"size={size.value}")
        buf = (self.s.b.fmi3Byte * size.value)()
        self("fmi3SerializeFMUState", f"state, buffer, {size.value}", state, buf, size.value)
        return bytes(buf)

    def deserialize(self, data: bytes, label=None, **kw):
        state = self.s.b.FMUState()
        buf = (self.s.b.fmi3Byte * len(data))(*data)
        status = self("fmi3DeserializeFMUState", f"{label or 'bytes'}, {len(data)}, &state",
                      buf, len(data), byref(state), **kw)
        return status, state
