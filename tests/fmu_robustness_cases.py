"""The programs of tests/test_fmu_robustness.py: each case drives the built FMUs through fmpy's
FMU2Slave in a process of its own, and prints its findings as JSON on its last line.

Run as ``python -m fmu_robustness_cases CASE PATHS [ARG]`` from the tests folder: ``PATHS``
is a JSON object, FMU name -> path of the .fmu; ``ARG`` the case's argument (an FMU name, or
an illegal call order of :data:`ILLEGAL`). fmpy raises FMICallException with the status of a
failed call.
"""
from __future__ import annotations

import copy
import gc
import json
import os
import random
import struct
import sys
from ctypes import byref, c_char

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

PATHS: dict = {}
_DIRS: dict = {}


def open_fmu(kind: str, name: str | None = None, logging: bool = False) -> FMU2Slave:
    """An instantiated FMU ``kind`` (CdprReference, CdprPid, CdprPlant); ``fmu.vr`` maps
    variable names to value references."""
    if kind not in _DIRS:
        _DIRS[kind] = (read_model_description(PATHS[kind]), extract(PATHS[kind]))
    md, unzipped = _DIRS[kind]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=kind,
                    instanceName=name or kind)
    fmu.instantiate(loggingOn=logging)
    fmu.vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu


def st(call, *args) -> int:
    """Status of one FMI call: 0 when it returned fmi2OK or fmi2Warning."""
    try:
        call(*args)
        return 0
    except FMICallException as exc:
        return exc.status


def init(fmu, **reals) -> None:
    fmu.setupExperiment(startTime=0.0)
    for name, value in reals.items():
        fmu.setReal([fmu.vr[name]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def wrong_value_references(name: str) -> dict:
    fmu = open_fmu(name)
    init(fmu)
    real = fmu.vr[sorted(fmu.vr)[0]]
    statuses = {}
    for vr in (99999, 2**32 - 1, real):
        for label, call, args in (
                ("GetInteger", fmu.getInteger, ([vr],)), ("GetBoolean", fmu.getBoolean, ([vr],)),
                ("GetString", fmu.getString, ([vr],)), ("SetInteger", fmu.setInteger, ([vr], [1])),
                ("SetBoolean", fmu.setBoolean, ([vr], [True])),
                ("SetString", fmu.setString, ([vr], ["x"]))):
            statuses[f"{label} {vr}"] = st(call, *args)
            fmu.reset()
            init(fmu)
        if vr != real:
            statuses[f"GetReal {vr}"] = st(fmu.getReal, [vr])
            fmu.reset()
            init(fmu)
            statuses[f"SetReal {vr}"] = st(fmu.setReal, [vr], [1.0])
            fmu.reset()
            init(fmu)
    fine = st(fmu.doStep, 0.0, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    return {"statuses": statuses, "fine": fine}


def error_names_the_call() -> list:
    fmu = open_fmu("CdprPid")
    init(fmu)
    s = st(fmu.getInteger, [fmu.vr["zeta_m[1]"]])
    fmu.reset()
    t = st(fmu.setReal, [fmu.vr["zeta_m[1]"]], [1.0])
    fmu.freeInstance()
    return [s, t]


def corrupt_or_foreign_state(name: str) -> dict:
    other = "CdprPid" if name != "CdprPid" else "CdprPlant"
    fmu = open_fmu(name)
    init(fmu)
    for k in range(3):
        fmu.doStep(k * 1e-3, 1e-3)
    state = fmu.getFMUstate()
    blob = bytes(fmu.serializeFMUstate(state))
    foreign = open_fmu(other, "foreign")
    init(foreign)
    foreign_blob = bytes(foreign.serializeFMUstate(foreign.getFMUstate()))
    rng = random.Random(7)
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0x01
    bad = {"zero byte": b"\0", "truncated": blob[:-1], "head only": blob[:10],
           "garbage": bytes(rng.randrange(256) for _ in blob), "one bit flipped": bytes(flipped),
           "another FMU's state": foreign_blob}
    statuses = {}
    for label, data in bad.items():
        statuses[label] = st(fmu.deSerializeFMUstate, data)
        fmu.setFMUstate(state)  # leaves the error state
    restored = fmu.deSerializeFMUstate(blob)
    fmu.setFMUstate(restored)
    ok = st(fmu.doStep, 3e-3, 1e-3)
    fmu.freeFMUstate(restored)
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()
    foreign.freeInstance()
    return {"statuses": statuses, "ok": ok}


#: The front end's serialized frame (components/native/fmi2_api.c, Frame): magic, GUID hash,
#: phase, time, payload length (8 bytes each), the slave's bytes, then an FNV-1a checksum.
FRAME_HEAD = 40


def fnv1a(data: bytes) -> int:
    h = 14695981039346656037
    for byte in data:
        h = ((h ^ byte) * 1099511628211) % 2**64
    return h


def reframed(blob: bytes, payload: bytes) -> bytes:
    """The serialized state ``blob`` with ``payload`` in place of the slave's bytes, its length
    and checksum rebuilt: bytes that pass every check of the frame."""
    body = blob[:32] + len(payload).to_bytes(8, "little") + payload
    return body + fnv1a(body).to_bytes(8, "little")


def rechecksummed_foreign_state(name: str) -> dict:
    """A re-checksummed frame around bytes the slave cannot decode, deserialized into a new
    state and over a state made before; then that state restored, and the instance stepped."""
    fmu = open_fmu(name)
    init(fmu)
    for k in range(3):
        fmu.doStep(k * 1e-3, 1e-3)
    md = _DIRS[name][0]
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    state = fmu.getFMUstate()
    blob = bytes(fmu.serializeFMUstate(state))
    payload = blob[FRAME_HEAD:-8]
    before = list(fmu.getReal(outputs))
    kept = fmu.getFMUstate()
    result = {"frame_rebuilt_right": reframed(blob, payload) == blob, "new": {}, "over": {},
              "values_kept": [], "restore_kept": {}}
    for label, foreign in (("garbage!", b"garbage!"), ("zeros", bytes(len(payload))),
                           ("truncated", payload[:len(payload) // 2])):
        data = reframed(blob, foreign)
        result["new"][label] = st(fmu.deSerializeFMUstate, data)
        result["values_kept"].append(list(fmu.getReal(outputs)) == before)
        fmu.setFMUstate(state)  # leaves the error state
        buf = (c_char * len(data)).from_buffer_copy(data)
        result["over"][label] = st(fmu.fmi2DeSerializeFMUstate, fmu.component, buf, len(data),
                                   byref(kept))
        result["restore_kept"][label] = st(fmu.setFMUstate, kept)  # its content is kept
    result["step"] = st(fmu.doStep, 3e-3, 1e-3)
    fmu.freeFMUstate(kept)
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()
    return result


def a_state_that_does_not_fit(name: str) -> dict:
    """Re-framed payloads that decode but do not fit this FMU. Those the bytes and the variable
    table tell (a variable short of a value, unknown or missing, an internal entry missing) are
    refused by fmi2DeSerializeFMUstate. One that only the slave's restore can judge (every
    internal entry a number where the slave keeps lists) reaches fmi2SetFMUstate, which is
    refused; the instance is then as it was (its outputs, and a state taken of it, whose payload
    and time are those taken before), and after a good state is set it steps on."""
    fmu = open_fmu(name)
    init(fmu)
    for k in range(3):
        fmu.doStep(k * 1e-3, 1e-3)
    md = _DIRS[name][0]
    outputs = [v.valueReference for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    state = fmu.getFMUstate()
    blob = bytes(fmu.serializeFMUstate(state))
    saved = json.loads(blob[FRAME_HEAD:-8])
    first = sorted(saved["__vars__"])[0]
    internal = sorted(set(saved) - {"__vars__", "time", "failure", "ready", "initializing"})

    def misfit(change) -> bytes:
        payload = copy.deepcopy(saved)
        change(payload)
        return reframed(blob, json.dumps(payload).encode())

    result = {"first": first, "internal": internal, "deserialize": {}}
    for label, change in (
            ("a variable short of a value", lambda s: s["__vars__"][first].pop()),
            ("an unknown variable", lambda s: s["__vars__"].update(no_such=[0.0])),
            ("a variable missing", lambda s: s["__vars__"].pop(first)),
            ("an internal entry missing", lambda s: s.pop(internal[0]))):
        result["deserialize"][label] = st(fmu.deSerializeFMUstate, misfit(change))
        fmu.setFMUstate(state)  # leaves the error state
    before = list(fmu.getReal(outputs))
    taken = fmu.getFMUstate()
    taken_blob = bytes(fmu.serializeFMUstate(taken))
    try:
        unrestorable = fmu.deSerializeFMUstate(misfit(lambda s: s.update(dict.fromkeys(internal, 5))))
    except FMICallException as exc:
        result["deserialize unrestorable"] = exc.status
        return result
    result["deserialize unrestorable"] = 0
    result["set"] = st(fmu.setFMUstate, unrestorable)
    result["outputs kept"] = list(fmu.getReal(outputs)) == before
    after = bytes(fmu.serializeFMUstate(fmu.getFMUstate()))
    result["payload kept"] = after[FRAME_HEAD:-8] == taken_blob[FRAME_HEAD:-8]
    result["time kept"] = [struct.unpack("<d", b[24:32])[0] for b in (after, taken_blob)]
    result["set good"] = st(fmu.setFMUstate, state)
    result["step"] = st(fmu.doStep, 3e-3, 1e-3)
    fmu.terminate()
    fmu.freeInstance()
    return result


def nan_tolerance(name: str) -> dict:
    """fmi2SetupExperiment with a NaN tolerance (toleranceDefined), then with none."""
    fmu = open_fmu(name)
    nan = st(fmu.fmi2SetupExperiment, fmu.component, 1, float("nan"), 0.0, 0, 0.0)
    fmu.reset()
    fine = st(fmu.fmi2SetupExperiment, fmu.component, 1, 1e-6, 0.0, 0, 0.0)
    fmu.freeInstance()
    return {"nan": nan, "fine": fine}


def huge_steps() -> dict:
    out = {}
    plant = open_fmu("CdprPlant")
    init(plant)
    out["plant 1e300 s"] = st(plant.doStep, 0.0, 1e300)
    plant.freeInstance()
    fine = open_fmu("CdprPlant", "fine")
    init(fine, h_max=1e-9)
    out["plant 1 s at h_max 1e-9 s"] = st(fine.doStep, 0.0, 1.0)
    fine.freeInstance()
    ref = open_fmu("CdprReference")
    ref.setupExperiment(startTime=0.0)
    ref.setInteger([ref.vr["model"]], [2])
    ref.enterInitializationMode()
    ref.exitInitializationMode()
    out["predictor 1e5 s"] = st(ref.doStep, 0.0, 1e5)
    ref.freeInstance()
    return out


def refused_input_and_state_restore() -> dict:
    plant = open_fmu("CdprPlant")
    init(plant)
    good = plant.getFMUstate()
    out = {"nan": st(plant.setReal, [plant.vr["zeta[1]"]], [float("nan")])}
    bad = plant.getFMUstate()
    plant.setFMUstate(bad)
    out["step in the restored error state"] = st(plant.doStep, 0.0, 1e-3)
    plant.setFMUstate(good)
    out["valid input"] = st(plant.setReal, [plant.vr["zeta[1]"]], [6.0])
    out["step"] = st(plant.doStep, 0.0, 1e-3)
    plant.freeFMUstate(bad)
    plant.freeFMUstate(good)
    plant.reset()
    init(plant)
    out["after reset"] = st(plant.doStep, 0.0, 1e-3)
    plant.terminate()
    plant.freeInstance()
    return out


def input_makes_an_output_infinite() -> list:
    pid = open_fmu("CdprPid")
    init(pid)
    set_status = st(pid.setReal, [pid.vr["q_ref[1]"]], [1.797e308])
    step = st(pid.doStep, 0.0, 1e-3)
    pid.freeInstance()
    return [set_status, step]


def printf_directives_in_the_instance_name() -> list:
    pid = open_fmu("CdprPid", name="pid%s%s%s%n%n")
    init(pid)
    huge = st(pid.setReal, [pid.vr["q_ref[1]"]], [1.797e308])
    pid.getReal([pid.vr["zeta_m[1]"]])  # the output follows: the slave logs this one
    pid.reset()
    init(pid)
    status = st(pid.setReal, [pid.vr["q_m[2]"]], [float("inf")])  # the C layer this one
    pid.freeInstance()
    return [huge, status]


def debug_logging_categories() -> dict:
    pid = open_fmu("CdprPid", logging=True)
    out = {"logAll": st(pid.setDebugLogging, True, ["logAll"])}
    init(pid)
    out["nan"] = st(pid.setReal, [pid.vr["q_m[1]"]], [float("nan")])
    pid.reset()
    out["only warnings"] = st(pid.setDebugLogging, True, ["logStatusWarning"])
    init(pid)
    out["inf"] = st(pid.setReal, [pid.vr["q_m[3]"]], [float("-inf")])
    pid.reset()
    out["unknown"] = st(pid.setDebugLogging, True, ["noSuchCategory"])
    pid.freeInstance()
    return out


def _first_then(first, then):
    """A case that calls ``first(fmu)``, then returns ``then(fmu)``."""
    def call(fmu, _input):
        first(fmu)
        return then(fmu)
    return call


def _discarded_then_step(fmu, _input):
    init(fmu)
    fmu.setReal([fmu.vr["f_ext[3]"]], [5e3])
    for k in range(2000):
        st(fmu.doStep, k * 1e-3, 1e-3)
    return st(fmu.doStep, 2.0, 1e-3)


def _failed_initialization(fmu, _input):
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([fmu.vr["m"]], [-1.0])
    fmu.enterInitializationMode()
    return st(fmu.exitInitializationMode)


def _setup(fmu):
    fmu.setupExperiment(startTime=0.0)


def _setup_enter(fmu):
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()


def _init_terminate(fmu):
    init(fmu)
    fmu.terminate()


#: Illegal call orders on the plant: name -> call(fmu, input value reference) -> status.
ILLEGAL = {
    "doStep before initialization": _first_then(_setup, lambda f: st(f.doStep, 0.0, 1e-3)),
    "getReal before initialization": lambda f, _i: st(f.getReal, [0]),
    "exitInitializationMode without enter": _first_then(_setup, lambda f: st(f.exitInitializationMode)),
    "enterInitializationMode twice": _first_then(_setup_enter, lambda f: st(f.enterInitializationMode)),
    "setupExperiment after initialization": _first_then(init, lambda f: st(f.setupExperiment, False, 0.0, 5.0)),
    "doStep after terminate": _first_then(_init_terminate, lambda f: st(f.doStep, 0.0, 1e-3)),
    "setReal after terminate": lambda f, i: (_init_terminate(f), st(f.setReal, [i], [1.0]))[1],
    "terminate twice": _first_then(_init_terminate, lambda f: st(f.terminate)),
    "a fixed parameter after initialization": _first_then(init, lambda f: st(f.setReal, [f.vr["m"]], [20.0])),
    "a failed initialization (mass -1 kg)": _failed_initialization,
    "doStep after a discarded step": _discarded_then_step,
}


def illegal_call_order(case: str) -> dict:
    fmu = open_fmu("CdprPlant")
    r = ILLEGAL[case](fmu, fmu.vr["zeta[1]"])
    fmu.reset()
    init(fmu)
    after = [st(fmu.doStep, k * 1e-3, 1e-3) for k in range(3)]
    fmu.terminate()
    fmu.freeInstance()
    return {"status": r, "after": after}


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def reused_states_and_instances() -> dict:
    plant = open_fmu("CdprPlant")
    init(plant)
    state = plant.getFMUstate()
    blob = bytes(plant.serializeFMUstate(state))

    def get_into(s):
        plant.fmi2GetFMUstate(plant.component, byref(s))

    def deser_into(s):
        buf = (c_char * len(blob)).from_buffer_copy(blob)
        plant.fmi2DeSerializeFMUstate(plant.component, buf, len(blob), byref(s))
    for _ in range(500):
        get_into(state)
        deser_into(state)
    before = _rss()
    for _ in range(3000):
        get_into(state)
        deser_into(state)
    grown = _rss() - before
    plant.setFMUstate(state)
    ok = st(plant.doStep, 0.0, 1e-3)
    plant.freeFMUstate(state)
    plant.freeInstance()
    lengths = []
    for k in range(30):
        f = open_fmu("CdprPid", f"pid{k}")
        f.freeInstance()
        lengths.append(len(sys.path))
    return {"grown": grown, "ok": ok, "path": [lengths[0], lengths[-1]]}


def one_step_of_each() -> str:
    for kind in ("CdprReference", "CdprPid", "CdprPlant"):
        fmu = open_fmu(kind)
        init(fmu)
        fmu.doStep(0.0, 1e-3)
        fmu.terminate()
        fmu.freeInstance()
    return "ok"


def stepped_state_restored_in_initialization() -> dict:
    a = open_fmu("CdprPlant", "a")
    init(a)
    a.setReal([a.vr["zeta[1]"]], [6.0])
    for k in range(20):
        a.doStep(k * 1e-3, 1e-3)
    blob = bytes(a.serializeFMUstate(a.getFMUstate()))
    q = a.getReal([a.vr["q[1]"]])
    b = open_fmu("CdprPlant", "b")
    b.setupExperiment(startTime=0.0)
    b.enterInitializationMode()
    state = b.deSerializeFMUstate(blob)
    b.setFMUstate(state)
    restored = b.getReal([b.vr["q[1]"]])
    b.setReal([b.vr["zeta[1]"]], [6.0])
    after_set = b.getReal([b.vr["q[1]"]])
    step = st(b.doStep, 0.02, 1e-3)
    b.freeInstance()  # with a live state: the loader frees it too
    a.freeInstance()
    return {"q": q, "restored": restored, "after_set": after_set, "step": step}


CASES = {f.__name__: f for f in (
    wrong_value_references, error_names_the_call, corrupt_or_foreign_state, huge_steps,
    refused_input_and_state_restore, input_makes_an_output_infinite,
    printf_directives_in_the_instance_name, debug_logging_categories, illegal_call_order,
    reused_states_and_instances, one_step_of_each, stepped_state_restored_in_initialization,
    rechecksummed_foreign_state, nan_tolerance, a_state_that_does_not_fit)}


def main(argv: list[str]) -> int:
    case, paths, *args = argv
    PATHS.update(json.loads(paths))
    result = CASES[case](*args)
    gc.collect()
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
