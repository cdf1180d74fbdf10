"""One dynamic check of ``cdpr-cosim check --exercise``, run in a process of its own.

``python -I -m orchestrator.compliance.exercise_worker CONFIG.json`` (isolated: the installed
project only, whatever the current folder holds) loads the FMU's binary
through fmpy's ctypes bindings, runs one check of :mod:`.exercise` and writes its outcome as
JSON to the config's ``result`` file. Every FMI call is written to the ``trace`` file (and
flushed) *before* it is made, its status after it returns, so that when the FMU kills the
process (a signal) or hangs, the parent knows the call it died in and the calls before it.

Trace format: ``## label`` starts a scenario (a fresh call sequence, the reproducer of what
fails in it); a call is ``fmi2Name(args)`` followed, once it returns, by `` -> status`` and any
values it returned; ``    # log ...`` lines are the FMU's log messages of that call.

Each finding names the rule of :mod:`.exercise_rules` it rests on; its severity and source
are the registry's, never decided here.
"""
from __future__ import annotations

import json
import math
import os
import random
import struct
import sys
import zlib
from ctypes import byref, c_size_t, create_string_buffer
from typing import NamedTuple

from ..fmi_status import DISCARD, ERROR, FATAL, OK, PENDING, STATUS_NAMES, WARNING
from ..fmi_status import status_name as sname
from .dependency_check import check_dependencies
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


# --- the checks ------------------------------------------------------------------------
def _life_cycle(s: Session) -> list:
    """Outputs of one normal life cycle of a fresh instance: initialize, run, terminate, free."""
    c = s.instance()
    c.init()
    outputs = c.run(s.steps)
    c.terminate()
    c.free()
    return outputs


def check_life_cycle(s: Session):
    runs = []

    for k in (1, 2):
        s.attempt(f"life cycle {k} of 2", lambda: runs.append(_life_cycle(s)))
    if len(runs) == 2:
        s.attempt("life cycle twice", lambda: s.compare(runs[0], runs[1],
                                                        "exercise.independent-instances",
                                                        "the second life cycle differs"))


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


def _need(flag, name):
    if not flag:
        raise Skip(f"{name} is false")


def check_state(s: Session):
    _need(s.cs.canGetAndSetFMUstate, "canGetAndSetFMUstate")

    def scenario():
        c = s.instance()
        c.init()
        c.run(s.steps)
        t = c.t
        state = c.get_state()
        first = c.run(s.steps)
        c.set_state(state)
        c.t = t
        again = c.run(s.steps)
        s.compare(first, again, "exercise.state-restores",
                  "after fmi2SetFMUstate the outputs differ")
        c.free_state(state)
        c.terminate()
        c.free()

    s.attempt("get, set and free the FMU state", scenario)
    s.attempt(f"{MEMORY_CYCLES} fmi2GetFMUstate/fmi2FreeFMUstate cycles", _memory, s)


#: Cycles of the memory probe, and the growth of the resident set that makes it a warning.
MEMORY_CYCLES = 200
MEMORY_LIMIT = 16 * 2**20


def _rss():
    """This process's resident set size in bytes (Linux), or None."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _memory(s: Session):
    """A leak of FMU states shows as resident memory growing over get/free cycles (a warning:
    the standard says nothing of memory, but a master that saves states every step dies)."""
    c = s.instance()
    c.init()
    c.run(1)
    c.free_state(c.get_state())  # warm-up: first-time allocations are no leak
    before = _rss()
    if before is None:
        return
    head = len(s.lines)
    for _ in range(MEMORY_CYCLES):
        c.free_state(c.get_state())
    grown = _rss() - before
    s.lines[head:] = [f"... {MEMORY_CYCLES} times: fmi2GetFMUstate({c.name}, &state) -> fmi2OK; "
                      f"fmi2FreeFMUstate({c.name}, &state) -> fmi2OK"]
    c.terminate()
    c.free()
    if grown > MEMORY_LIMIT:
        raise Defect("exercise.state-memory",
                     f"resident memory grew by {grown / 2**20:.1f} MiB: each FMU state leaks "
                     f"about {grown / MEMORY_CYCLES / 1024:.0f} KiB")


def check_serialize(s: Session):
    _need(s.cs.canSerializeFMUstate, "canSerializeFMUstate")

    def scenario():
        c = s.instance()
        c.init()
        c.run(s.steps)
        t = c.t
        state = c.get_state()
        data = c.serialize(state)
        c.free_state(state)
        first = c.run(s.steps)
        _st, restored = c.deserialize(data, expect=LEGAL)
        c.set_state(restored)
        c.t = t
        again = c.run(s.steps)
        s.compare(first, again, "exercise.state-restores",
                  "after fmi2DeSerializeFMUstate and fmi2SetFMUstate the outputs differ")
        c.free_state(restored)
        other = s.instance()  # the bytes carry the whole state: into a fresh instance
        other.init()
        _st, state2 = other.deserialize(data, expect=LEGAL)
        other.set_state(state2)
        other.t = t
        s.compare(first, other.run(s.steps), "exercise.state-restores",
                  "a fresh instance set to the deserialized state differs")
        other.free_state(state2)
        for inst in (c, other):
            inst.terminate()
            inst.free()

    s.attempt("serialize and deserialize the FMU state", scenario)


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
            s.compare(rows, got, "exercise.independent-instances",
                      f"the {which} of two interleaved instances differs from one alone")

    s.attempt("two interleaved instances", scenario)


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
            raise Defect("exercise.non-finite-output",
                         f"output {bad[0]} is {s.show_value(outs[names.index(bad[0])])} and "
                         "every call returned fmi2OK: the non-finite value came out silently")
    if FATAL in statuses:
        raise Defect("exercise.non-finite-fatal", "returned fmi2Fatal, which ends every "
                     "instance of the FMU; fmi2Error or fmi2Discard would do")
    if statuses[-1] in (OK, WARNING, DISCARD):
        c.terminate(expect=None)
    c.free()


def _other_type_vr(s: Session, kind):
    """A value reference of another base type that this type does not use."""
    for other in ("Real", "Integer", "Boolean", "String"):
        if other != kind:
            for vr in sorted(s.by_type[other] - s.by_type[kind]):
                return vr, other
    return None, None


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
        raise Defect("exercise.invalid-vr",
                     f"fmi2{op}{kind} returned {sname(status)}, expected fmi2Error")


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


def check_call_order(s: Session):
    ref = []
    s.attempt("a normal life cycle (reference)", lambda: ref.extend(_life_cycle(s)))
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
        raise Defect("exercise.illegal-call", f"returned {sname(status)}, expected fmi2Error")
    c.reset(what="fmi2Reset after the illegal call")
    c.init()
    rows = c.run(s.steps)
    c.terminate()
    c.free()
    if ref:
        s.compare(ref, rows, "exercise.reset-restores",
                  "after the illegal call and fmi2Reset the life cycle differs from a fresh "
                  "instance's")


def check_corrupt_state(s: Session):
    _need(s.cs.canSerializeFMUstate, "canSerializeFMUstate")
    good = []

    def capture():
        c = s.instance()
        c.init()
        c.run(2)
        state = c.get_state()
        good.append(c.serialize(state))
        c.free_state(state)
        c.terminate()
        c.free()

    s.attempt("a valid serialized state", capture)
    if not good:
        return
    data = good[0]
    rng = random.Random(s.cfg["seed"])
    payloads = [(data[: len(data) // 2], f"the first {len(data) // 2} of {len(data)} bytes"),
                (data[:-1], f"the first {len(data) - 1} of {len(data)} bytes"),
                (b"\0", 'b"\\0"'),
                (bytes(rng.randrange(256) for _ in range(max(len(data), 16))),
                 f"{max(len(data), 16)} random bytes (seed {s.cfg['seed']})"),
                (bytes(rng.randrange(256) for _ in range(7)),
                 f"7 random bytes (seed {s.cfg['seed']})")]
    for payload, label in payloads:
        if payload:
            # FMI 2.0 gives no means to recognise bytes of the right length as foreign
            rule = ("exercise.state-bytes-content" if len(payload) == len(data)
                    else "exercise.state-bytes-length")
            s.attempt(f"fmi2DeSerializeFMUstate with {label}", _corrupt, s, payload, label, rule)
    frame = infer_frame(data)
    if frame is None:
        return
    inner = data[frame.head + frame.width:len(data) - frame.checksum_size]
    for foreign, what in ((b"garbage!", 'b"garbage!"'), (bytes(len(inner)), f"{len(inner)} zero bytes"),
                          (inner[:len(inner) // 2], f"the first {len(inner) // 2} of its {len(inner)} bytes")):
        label = f"the FMU's frame ({frame.checksum} rebuilt) around {what}"
        s.attempt(f"fmi2DeSerializeFMUstate with {label}", _reframed, s, frame.rebuilt(data, foreign),
                  label)


class Frame(NamedTuple):
    """How a serialized state is framed, as read from a valid one: ``head`` bytes, then the
    payload's length (``width`` bytes, little-endian), the payload, and a checksum of all
    before it (``checksum_size`` bytes, little-endian, made by ``function``)."""

    head: int
    width: int
    checksum: str
    checksum_size: int
    function: object

    def rebuilt(self, data: bytes, payload: bytes) -> bytes:
        """``data``'s frame around ``payload``, its length and checksum made right."""
        body = data[:self.head] + len(payload).to_bytes(self.width, "little") + payload
        return body + self.function(body).to_bytes(self.checksum_size, "little")


def _fnv1a(bits: int):
    prime, offset = {32: (16777619, 2166136261), 64: (1099511628211, 14695981039346656037)}[bits]

    def fnv(data: bytes) -> int:
        h = offset
        for byte in data:
            h = ((h ^ byte) * prime) % 2**bits
        return h
    return fnv


#: The checksums a frame is recognised by: name, size in bytes, function.
CHECKSUMS = (("FNV-1a 64", 8, _fnv1a(64)), ("FNV-1a 32", 4, _fnv1a(32)),
             ("CRC-32", 4, zlib.crc32), ("Adler-32", 4, zlib.adler32))


def infer_frame(data: bytes) -> Frame | None:
    """The frame of a valid serialized state, if it ends in a checksum of :data:`CHECKSUMS`
    over the bytes before it and carries its payload's length (4 or 8 bytes, within the first
    64) just before the payload; else None (no frame to rebuild)."""
    for name, size, function in CHECKSUMS:
        if len(data) <= size or int.from_bytes(data[-size:], "little") != function(data[:-size]):
            continue
        for head in range(0, min(64, len(data) - size)):
            for width in (8, 4):
                end = head + width
                if end <= len(data) - size and \
                        int.from_bytes(data[head:end], "little") == len(data) - size - end:
                    return Frame(head, width, name, size, function)
    return None


def _reframed(s: Session, payload, label):
    """Foreign bytes in the FMU's own frame: refused by fmi2DeSerializeFMUstate, or a state
    that fmi2SetFMUstate truly restores (fmi2OK with no error logged, and the instance steps)."""
    c = s.instance()
    c.init()
    status, state = c.deserialize(payload, label, expect=None)
    if status == ERROR:
        c.free()
        return
    restored = c.set_state(state, expect=None)
    lied = restored in LEGAL and any(level >= ERROR for level in s.logged)
    stepped = c.step(expect=None) if restored in LEGAL and not lied else None
    c.free()
    if lied:
        s.finding("exercise.set-state-truthful",
                  f"fmi2DeSerializeFMUstate with {label}: fmi2SetFMUstate of it returned "
                  f"{sname(restored)} while it logged an error")
    if restored not in LEGAL or lied or stepped == ERROR:
        raise Defect("exercise.state-bytes-decoded",
                     f"fmi2DeSerializeFMUstate returned {sname(status)} for bytes that "
                     "fmi2SetFMUstate or fmi2DoStep then refuses; expected fmi2Error at once")


def _corrupt(s: Session, payload, label, rule):
    c = s.instance()
    c.init()
    status, _state = c.deserialize(payload, label, expect=None)
    c.free()
    if status != ERROR:
        raise Defect(rule, f"returned {sname(status)}, expected fmi2Error")


NAN = float("nan")
#: fmi2SetupExperiment arguments that are no time or tolerance: (what, toleranceDefined,
#: tolerance, startTime, stopTimeDefined, stopTime).
BAD_SETUPS = (("a NaN tolerance (toleranceDefined)", 1, NAN, None, 0, 0.0),
              ("a NaN startTime", 0, 0.0, NAN, 0, 0.0),
              ("a NaN stopTime (stopTimeDefined)", 0, 0.0, None, 1, NAN))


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
        raise Defect("exercise.setup-finite", f"returned {sname(status)}, expected fmi2Error")


def check_random(s: Session):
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


CHECKS = {
    "life-cycle": check_life_cycle,
    "reset": check_reset,
    "state": check_state,
    "serialize": check_serialize,
    "interleaved": check_interleaved,
    "non-finite": check_non_finite,
    "value-references": check_value_references,
    "call-order": check_call_order,
    "setup-arguments": check_setup_arguments,
    "corrupt-state": check_corrupt_state,
    "random": check_random,
    "dependencies": check_dependencies,
}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cfg = json.loads(open(argv[0], encoding="utf-8").read())
    if cfg.get("fmi") == 3:
        from .exercise_fmi3 import run
        result = run(cfg)
        with open(cfg["result"], "w", encoding="utf-8") as f:
            json.dump(result, f)
        return 0
    result = {"skipped": None, "findings": []}
    session = Session(cfg)
    try:
        CHECKS[cfg["check"]](session)
    except Skip as skip:
        result["skipped"] = str(skip)
    result["findings"] = session.findings
    session.trace.close()
    with open(cfg["result"], "w", encoding="utf-8") as f:
        json.dump(result, f)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    # The package's copy of this module runs, so that a check in another module (which imports
    # it) raises the Defect and Skip that main catches.
    from orchestrator.compliance.exercise_worker import main as package_main
    sys.exit(package_main())
