"""``cdpr-cosim check --exercise``: dynamic checks of any FMI 2.0 co-simulation FMU.

A small C FMU (a first-order lag, a second exporter) is compiled here with gcc against fmpy's
FMI 2.0 headers: well behaved, it passes every check; compiled with one planted defect, exactly
the checks that defect violates fail (an error) or warn (robustness only), each finding by the
rule it rests on, and the checker survives crashes and hangs. Compiled to behave as the
Modelica Reference FMUs do (a feed-through that passes NaN on, a deserializer that checks the
length only), it passes with warnings.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import NamedTuple

import fmpy
import pytest

from orchestrator.compliance import check_fmu
from orchestrator.compliance.exercise import CHECKS, RULES, exercise_fmu
from orchestrator.compliance.checks import EVERY_CHECK, LOAD, rules_of
from orchestrator.compliance.rule_tables import check_row
from c_fmu_stubs import C_STATUS_STUBS

REPO = Path(__file__).resolve().parents[1]
HEADERS = Path(fmpy.__file__).parent / "c-code"
OURS = ("CdprReference", "CdprPid", "CdprPlant", "CdprEstimator", "CdprCablePlant")

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or fmpy.platform != "linux64",
                                reason="needs gcc on linux64")


def cli(*args, timeout=600, cwd=REPO):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "check", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


C_SOURCE = r"""
/* A first-order lag y' = (u - y)/T with a step counter n, as an FMI 2.0 co-simulation FMU.
 * Real VRs: 0 u (input), 1 y (output), 2 T (fixed parameter); Integer VR 3: n (output).
 * Well behaved unless one of these is defined, each one planted defect:
 *   CRASH_STEP     fmi2DoStep writes through NULL
 *   HANG_STEP      fmi2DoStep never returns
 *   LAX_VR         unknown value references and wrong types give fmi2OK
 *   FREE_CRASH     a bad value reference frees a buffer that fmi2FreeInstance frees again
 *   LAX_ORDER      the state machine is not enforced
 *   LEAKY_STATE    fmi2SetFMUstate returns fmi2OK and restores nothing
 *   NAN_SILENT     a non-finite input is taken with fmi2OK and comes out as the output
 *   GLOBAL_STATE   every instance shares one static model
 *   BAD_RESET      fmi2Reset keeps the output and the counter
 *   LAX_DESERIALIZE fmi2DeSerializeFMUstate takes any bytes
 *   STEP_SIZE_ERROR fmi2DoStep returns fmi2Error for a step size other than the default 0.1
 *   LEAK_STATE     every FMU state holds a 256 KiB buffer that fmi2FreeFMUstate does not free
 *   SET_FEEDTHROUGH fmi2SetReal of u sets y at once, though Outputs lists no dependency of y
 *   DISCARD_FOREIGN fmi2DeSerializeFMUstate answers foreign bytes with fmi2Discard
 *   SILENT_SET_REFUSAL fmi2DeSerializeFMUstate checks the frame only; fmi2SetFMUstate of a
 *                  state it cannot use logs an error and returns fmi2OK
 *   NAN_SETUP      fmi2SetupExperiment takes a NaN tolerance, startTime or stopTime
 * and, to behave as the Modelica Reference FMUs do (none of it a defect by FMI 2.0):
 *   FEEDTHROUGH    fmi2DoStep sets y = u (a feed-through, as Feedthrough.fmu)
 *   SIZE_ONLY_DESERIALIZE fmi2DeSerializeFMUstate checks the length only (as all six)
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"

enum { INSTANTIATED, INIT, STEP, TERMINATED };
typedef struct { double t, u, y, T; int n, mode; } Vars;
typedef struct {
    Vars v;
    const fmi2CallbackFunctions* cb;
    char name[64];
    char* buffer;
} Inst;

#define SIZE (8 + sizeof(Vars) + 4)
static const Vars DEFAULTS = {0.0, 0.0, 1.0, 1.0, 0, INSTANTIATED};

static void say(Inst* m, fmi2Status s, const char* msg) {
    if (m->cb && m->cb->logger) m->cb->logger(m->cb->componentEnvironment, m->name, s, "log", "%s", msg);
}

#ifdef LAX_ORDER
#define ALLOWED(m, cond, what) ((void) 0)
#else
#define ALLOWED(m, cond, what) do { if (!(cond)) { say(m, fmi2Error, what " not allowed now"); return fmi2Error; } } while (0)
#endif

#ifdef LAX_VR
#define BAD_VR(m) do { v_unused(m); continue; } while (0)
#else
#define BAD_VR(m) do { bad_vr(m); return fmi2Error; } while (0)
#endif
static void v_unused(Inst* m) { (void) m; }
static void bad_vr(Inst* m) {
    say(m, fmi2Error, "unknown value reference");
#ifdef FREE_CRASH
    free(m->buffer);
#endif
}

#ifdef GLOBAL_STATE
static Inst global;
#endif

FMI2_Export const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char* fmi2GetVersion(void) { return fmi2Version; }
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cats[]) { return fmi2OK; }
FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
        fmi2String resources, const fmi2CallbackFunctions* cb, fmi2Boolean visible,
        fmi2Boolean logging) {
    Inst* m;
    if (type != fmi2CoSimulation) return NULL;
#ifdef GLOBAL_STATE
    m = &global; memset(m, 0, sizeof(Inst));
#else
    m = (Inst*) calloc(1, sizeof(Inst));
    if (!m) return NULL;
#endif
    m->v = DEFAULTS; m->cb = cb;
    strncpy(m->name, name ? name : "", sizeof(m->name) - 1);
    m->buffer = (char*) malloc(64);
    return m;
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Inst* m = (Inst*) c;
    if (!m) return;
    free(m->buffer);
#ifndef GLOBAL_STATE
    free(m);
#endif
}
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined,
        fmi2Real tol, fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == INSTANTIATED, "fmi2SetupExperiment");
#ifndef NAN_SETUP
    if (isnan(start) || (tolDefined && isnan(tol)) || (stopDefined && isnan(stop))) {
        say(m, fmi2Error, "a NaN time or tolerance"); return fmi2Error;
    }
#endif
    m->v.t = start; return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == INSTANTIATED, "fmi2EnterInitializationMode");
    m->v.mode = INIT; return fmi2OK;
}
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == INIT, "fmi2ExitInitializationMode");
    m->v.mode = STEP; return fmi2OK;
}
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == STEP, "fmi2Terminate");
    m->v.mode = TERMINATED; return fmi2OK;
}
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    Inst* m = (Inst*) c;
#ifdef BAD_RESET
    m->v.mode = INSTANTIATED; m->v.t = 0;
#else
    m->v = DEFAULTS;
#endif
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
            case 0: v[i] = m->v.u; break;
            case 1: v[i] = m->v.y; break;
            case 2: v[i] = m->v.T; break;
            default: v[i] = 0; BAD_VR(m);
        }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real v[]) {
    Inst* m = (Inst*) c; size_t i;
    ALLOWED(m, m->v.mode != TERMINATED, "fmi2SetReal");
    for (i = 0; i < n; i++) {
#ifndef NAN_SILENT
        if (!isfinite(v[i])) { say(m, fmi2Error, "not a finite value"); return fmi2Error; }
#endif
        if (vr[i] == 0) {
            m->v.u = v[i];
#ifdef SET_FEEDTHROUGH
            m->v.y = v[i];
#endif
        }
        else if (vr[i] == 2) { ALLOWED(m, m->v.mode != STEP, "setting T"); m->v.T = v[i]; }
        else BAD_VR(m);
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == 3) v[i] = m->v.n; else { v[i] = 0; BAD_VR(m); }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) BAD_VR(m);  /* n is an output */
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Boolean v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) { v[i] = 0; BAD_VR(m); }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) BAD_VR(m);
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) { v[i] = ""; BAD_VR(m); }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[]) {
    Inst* m = (Inst*) c; size_t i;
    for (i = 0; i < n; i++) BAD_VR(m);
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) {
    Inst* m = (Inst*) c;
#ifdef LEAK_STATE
    if (!*s) { *s = malloc(256 * 1024); if (*s) memset(*s, 1, 256 * 1024); }
#else
    if (!*s) *s = malloc(sizeof(Vars));
#endif
    if (!*s) return fmi2Error;
    memcpy(*s, &m->v, sizeof(Vars)); return fmi2OK;
}
/* A state's content as this FMU makes it: a known mode and a time constant > 0. */
static int usable(const Vars* v) {
    return v->T > 0 && v->mode >= INSTANTIATED && v->mode <= TERMINATED;
}
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Inst* m = (Inst*) c;
    if (!s) return fmi2Error;
#ifdef SILENT_SET_REFUSAL
    if (!usable((const Vars*) s)) { say(m, fmi2Error, "not a state of this FMU"); return fmi2OK; }
#endif
#ifndef LEAKY_STATE
    memcpy(&m->v, s, sizeof(Vars));
#endif
    (void) m; return fmi2OK;
}
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) {
#ifndef LEAK_STATE
    free(*s);
#endif
    *s = NULL; return fmi2OK;
}
#ifdef DISCARD_FOREIGN
#define FOREIGN fmi2Discard
#else
#define FOREIGN fmi2Error
#endif
static uint32_t fnv(const unsigned char* p, size_t n) {
    uint32_t h = 2166136261u; size_t i;
    for (i = 0; i < n; i++) { h ^= p[i]; h *= 16777619u; }
    return h;
}
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s,
                                                  size_t* size) { *size = SIZE; return fmi2OK; }
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                             size_t size) {
    uint32_t n = (uint32_t) sizeof(Vars), h;
    if (!s || size < SIZE) return fmi2Error;
    memcpy(b, "LAG1", 4); memcpy(b + 4, &n, 4); memcpy(b + 8, s, sizeof(Vars));
    h = fnv((const unsigned char*) b, 8 + sizeof(Vars)); memcpy(b + 8 + sizeof(Vars), &h, 4);
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[],
                                               size_t size, fmi2FMUstate* s) {
    Inst* m = (Inst*) c;
#ifdef LAX_DESERIALIZE
    (void) m;
    if (!*s) *s = calloc(1, sizeof(Vars));
    memcpy(*s, b, size < sizeof(Vars) ? size : sizeof(Vars));
    return fmi2OK;
#else
    uint32_t n, h;
    if (size != SIZE) { say(m, fmi2Error, "not the size of a state"); return FOREIGN; }
#ifndef SIZE_ONLY_DESERIALIZE
    if (memcmp(b, "LAG1", 4) != 0) {
        say(m, fmi2Error, "not a serialized state of this FMU"); return FOREIGN;
    }
    memcpy(&n, b + 4, 4); memcpy(&h, b + 8 + sizeof(Vars), 4);
    if (n != sizeof(Vars) || h != fnv((const unsigned char*) b, 8 + sizeof(Vars))) {
        say(m, fmi2Error, "serialized state corrupt"); return FOREIGN;
    }
#if !defined(SIZE_ONLY_DESERIALIZE) && !defined(SILENT_SET_REFUSAL)
    if (!usable((const Vars*) (b + 8))) {  /* decoded at once */
        say(m, fmi2Error, "not a state of this FMU"); return FOREIGN;
    }
#endif
#endif
    (void) n; (void) h;
    if (!*s) *s = malloc(sizeof(Vars));
    if (!*s) return fmi2Error;
    memcpy(*s, b + 8, sizeof(Vars)); return fmi2OK;
#endif
}
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
        const fmi2ValueReference u[], size_t nu, const fmi2ValueReference k[], size_t nk,
        const fmi2Real dk[], fmi2Real du[]) { return fmi2Error; }
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
        const fmi2Real v[]) { return fmi2Error; }
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
        fmi2Real v[]) { return fmi2Error; }
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst* m = (Inst*) c;
#ifdef CRASH_STEP
    *(volatile int*) 0 = 1;
#endif
#ifdef HANG_STEP
    for (;;) sleep(1);
#endif
    ALLOWED(m, m->v.mode == STEP, "fmi2DoStep");
    if (!(h > 0)) { say(m, fmi2Warning, "step size not positive"); return fmi2Discard; }
#ifdef STEP_SIZE_ERROR
    if (fabs(h - 0.1) > 1e-12) return fmi2Error;
#endif
#ifdef FEEDTHROUGH
    m->v.y = m->v.u;
#else
    m->v.y += h * (m->v.u - m->v.y) / m->v.T;
#endif
    m->v.n += 1; m->v.t = t + h;
    return fmi2OK;
}
"""

LAG_MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Lag" guid="{5a0c3f4e-2d7b-4c1a-9e3f-7b1d2c4e6f80}"
  generationTool="a C exporter" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Lag" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>
  <UnitDefinitions>
    <Unit name="1"/>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="input">
      <Real unit="1" start="0"/>
    </ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="exact" description="output, lagging the input">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <ScalarVariable name="T" valueReference="2" causality="parameter" variability="fixed" initial="exact" description="time constant">
      <Real unit="s" start="1"/>
    </ScalarVariable>
    <ScalarVariable name="n" valueReference="3" causality="output" variability="discrete" initial="exact" description="steps taken">
      <Integer start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="4" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build_lag(folder: Path, *defects: str) -> Path:
    """Compile the lag, with the macros ``defects`` defined, into ``folder/Lag_<defects>.fmu``."""
    name = f"Lag_{'_'.join(defects) or 'good'}"
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / f"{name}.c"
    src.write_text(C_SOURCE + C_STATUS_STUBS)
    lib = folder / f"{name}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-Wno-unused-parameter",
                    "-Wno-unused-function", f"-I{HEADERS}", *[f"-D{d}" for d in defects],
                    "-o", str(lib), str(src), "-lm"], check=True, capture_output=True, text=True)
    fmu = folder / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", LAG_MODEL_DESCRIPTION)
        z.write(lib, "binaries/linux64/Lag.so")
    return fmu


@pytest.fixture(scope="module")
def lag_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lag")


@pytest.fixture(scope="module")
def good_lag(lag_dir):
    return build_lag(lag_dir)


def outcomes(results):
    return {r.check: r.outcome for r in results}


def failing(results):
    return {r.check.removeprefix("exercise.") for r in results if r.outcome == "fail"}


def warned(results):
    """The checks that passed with findings: warnings only."""
    return {r.check.removeprefix("exercise.") for r in results
            if r.outcome == "pass" and r.findings}


# --- the well-behaved C FMU -----------------------------------------------------------------
def test_good_c_fmu_passes_every_check(good_lag):
    # a path relative to the current folder, as a user types it
    proc = cli("--exercise", "--json", "--sequences", 5, good_lag.name, cwd=good_lag.parent)
    doc = json.loads(proc.stdout)
    assert proc.returncode == 0, proc.stdout
    assert doc["passed"] is True
    [ex] = doc["exercise"]
    assert [c["check"] for c in ex["checks"]] == list(CHECKS)
    assert {c["check"]: c["outcome"] for c in ex["checks"]} == {c: "pass" for c in CHECKS}
    assert all(c["findings"] == [] for c in ex["checks"])
    assert ex["counts"] == {"error": 0, "warning": 0, "recommendation": 0}
    assert list(doc["exercise_checks"]) == list(CHECKS)
    assert doc["exercise_checks"]["exercise.state"]["fmi2"]["rules"] == \
        list(rules_of("exercise.state", 2))
    assert doc["exercise_checks"]["exercise.state"]["fmi3"]["rules"] == \
        list(rules_of("exercise.state", 3))
    assert doc["exercise_rules"] == {r.id: {"severity": r.severity, "section": r.section,
                                            "summary": r.summary} for r in RULES.values()}


# --- one planted defect each: exactly the checks it violates fail or warn ------------------
class Planted(NamedTuple):
    macro: str
    fails: set       # the checks with an error finding
    warns: set       # the checks that pass with warnings
    planted: str     # the check the defect is planted for
    rule: str        # the rule of that check's first finding, and its severity
    severity: str
    fragment: str    # a fragment of that finding's message


DEFECTS = [
    # fmi2OK where FMI 2.0 §2.1.7 demands fmi2Error: an error
    Planted("LAX_VR", {"value-references"}, set(), "value-references", "exercise.invalid-vr",
           "error", "fmi2GetReal with unknown value reference 99999: fmi2GetReal returned "
                    "fmi2OK, expected fmi2Error"),
    # a crash is an error whatever the check
    Planted("FREE_CRASH", {"value-references"}, set(), "value-references", "exercise.crash",
           "error", "fmi2GetReal with unknown value reference 99999: crashed with signal 6 "
                    "(SIGABRT) in fmi2FreeInstance(c1)"),
    # fmi2OK for a call the state machine forbids: an error
    Planted("LAX_ORDER", {"call-order"}, set(), "call-order", "exercise.illegal-call", "error",
           "fmi2DoStep before initialization: returned fmi2OK, expected fmi2Error"),
    # a restored state that does not restore: an error; the deserialized state is set through
    # the same leaky fmi2SetFMUstate
    Planted("LEAKY_STATE", {"state", "serialize"}, set(), "state", "exercise.state-restores",
           "error", "after fmi2SetFMUstate the outputs differ: after step 1 output y is"),
    # FMI 2.0 does not oblige an FMU to refuse a non-finite input (Feedthrough.fmu passes it
    # on): a warning only
    Planted("NAN_SILENT", set(), {"non-finite"}, "non-finite", "exercise.non-finite-output",
           "warning", "nan into u: output y is nan and every call returned fmi2OK"),
    # the second instance is the first: its fmi2SetupExperiment finds it initialized and
    # refuses, a legal call failing (an error); the serialize check also runs a second instance
    Planted("GLOBAL_STATE", {"interleaved", "serialize"}, set(), "interleaved",
           "exercise.legal-call", "error",
           "two interleaved instances: fmi2SetupExperiment returned fmi2Error"),
    # a reset that keeps the state: an error
    Planted("BAD_RESET", {"reset"}, set(), "reset", "exercise.reset-restores", "error",
           "after fmi2Reset the outputs differ"),
    # taking any bytes is robustness only (FMI 2.0 prescribes no check of foreign bytes): a
    # warning; but it also misreads its own bytes, so the restored state is garbage and
    # fmi2DoStep refuses it: the serialize check fails with an error
    Planted("LAX_DESERIALIZE", {"serialize"}, {"corrupt-state"}, "corrupt-state",
           "exercise.state-bytes-length", "warning",
           "fmi2DeSerializeFMUstate with the first 26 of 52 bytes: returned fmi2OK, expected "
           "fmi2Error"),
    # fmi2Error for a step size the FMU declares it handles (canHandleVariableCommunication-
    # StepSize): a legal call failing, an error
    Planted("STEP_SIZE_ERROR", {"random"}, set(), "random", "exercise.legal-call", "error",
           "random sequence 1 of 4 (seed 0): fmi2DoStep returned fmi2Error"),
    # refusing foreign bytes is right, but with fmi2Discard, a status FMI 2.0 §2.1.3 does not
    # allow fmi2DeSerializeFMUstate: an error, in the check whose other findings are warnings
    Planted("DISCARD_FOREIGN", {"corrupt-state"}, set(), "corrupt-state",
           "exercise.allowed-status", "error",
           "fmi2DeSerializeFMUstate with the first 26 of 52 bytes: fmi2DeSerializeFMUstate "
           "returned fmi2Discard, which only fmi2Set<type> and fmi2DoStep may return"),
    # bytes in the FMU's own frame around zeros: fmi2DeSerializeFMUstate takes them, and
    # fmi2SetFMUstate logs that it refuses them but returns fmi2OK: an error (and the
    # deserializer that let them through a warning)
    Planted("SILENT_SET_REFUSAL", {"corrupt-state"}, set(), "corrupt-state",
            "exercise.set-state-truthful", "error",
            "fmi2DeSerializeFMUstate with the FMU's frame (FNV-1a 32 rebuilt) around 40 zero "
            "bytes: fmi2SetFMUstate of it returned fmi2OK while it logged an error"),
    # a NaN tolerance taken with fmi2OK: robustness only, a warning
    Planted("NAN_SETUP", set(), {"setup-arguments"}, "setup-arguments",
            "exercise.setup-finite", "warning",
            "fmi2SetupExperiment with a NaN tolerance (toleranceDefined): returned fmi2OK, "
            "expected fmi2Error"),
    # an output that follows an input at once, with no dependency on it in ModelStructure:
    # masters that order FMUs by the lists (OMSimulator) would use a stale value: an error
    Planted("SET_FEEDTHROUGH", {"dependencies"}, set(), "dependencies",
            "exercise.undeclared-dependency", "error",
            "Outputs: u set alone: 0.001 instead of 0.0 after initialization, before any step "
            "changed y from 1.0 to 0.001, but Outputs does not list u among the dependencies of y"),
]


@pytest.mark.parametrize("d", DEFECTS, ids=[d.macro for d in DEFECTS])
def test_planted_defect_fails_or_warns_exactly_its_checks(lag_dir, d):
    results = exercise_fmu(build_lag(lag_dir, d.macro), timeout=20, sequences=4)
    assert failing(results) == d.fails
    assert warned(results) == d.warns
    assert not [r for r in results if r.outcome == "skip"]
    first = next(r for r in results if r.check == f"exercise.{d.planted}")
    finding = first.findings[0]
    assert d.fragment in finding.message
    assert (finding.rule, finding.severity) == (d.rule, d.severity)
    # every finding rests on a rule its check declares, with that rule's severity and source
    for r in results:
        for f in r.findings:
            assert f.rule in rules_of(r.check), (r.check, f.rule)
            assert (f.severity, f.section) == (RULES[f.rule].severity, RULES[f.rule].section)
    # the reproducer is the call sequence from a fresh instance
    assert finding.reproducer.startswith('fmi2Instantiate("c')


def test_registry_every_rule_used_and_every_reference_a_rule():
    used = set().union(*EVERY_CHECK.values(), *(c.rules for versions in CHECKS.values()
                                                for c in versions.values()))
    assert used <= set(RULES)
    assert set(RULES) - used == {LOAD}  # the pseudo-check of an FMU that cannot run
    assert set(RULES).isdisjoint(CHECKS)  # a rule id is never a check id
    # every check is registered for both versions, each version's rules citing its standard
    assert all(set(versions) == {2, 3} for versions in CHECKS.values())
    for versions in CHECKS.values():
        assert all("FMI 3.0" in RULES[r].section for r in versions[3].rules), versions[3]
        assert not any(r.startswith("exercise.fmi3-") for r in versions[2].rules), versions[2]


def test_as_the_reference_fmus_passes_with_warnings(lag_dir, tmp_path):
    # a feed-through that passes NaN on (as Feedthrough.fmu) and a deserializer that checks the
    # length only (as all six Reference FMUs): nothing FMI 2.0 forbids, so exit 0, warnings
    # shown; --strict fails on them
    fmu = build_lag(lag_dir, "FEEDTHROUGH", "NAN_SILENT", "SIZE_ONLY_DESERIALIZE")
    junit = tmp_path / "warnings.xml"
    proc = cli("--exercise", "--sequences", 3, "--junit", junit, fmu)
    out = proc.stdout
    assert proc.returncode == 0, out
    assert f"{fmu}: exercise: 12 passed, 0 failed, 0 skipped; 0 errors, 5 warnings" in out
    assert ("       warning [exercise.non-finite-output]: nan into u: output y is nan and every "
            "call returned fmi2OK: the non-finite value came out silently (robustness, beyond "
            "FMI 2.0 §2.1.3)") in out
    assert ("       warning [exercise.state-bytes-content]: fmi2DeSerializeFMUstate with 52 "
            "random bytes (seed 0): returned fmi2OK, expected fmi2Error (robustness, beyond "
            "FMI 2.0 §2.1.8)") in out
    assert "exercise.state-bytes-length" not in out  # other lengths it refuses
    assert out.rstrip().endswith("exercise passed: 1 FMU(s), checks 12 passed, 0 failed, "
                                 "0 skipped; 0 errors, 5 warnings")
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    assert not [n for n, c in cases.items() if c.find("failure") is not None]
    assert "warning [exercise.non-finite-output]" in cases["exercise.non-finite"].find(
        "system-out").text
    proc = cli("--exercise", "--strict", "--sequences", 3, "--json", "--junit", junit, fmu)
    assert proc.returncode == 1
    [ex] = json.loads(proc.stdout)["exercise"]
    assert ex["passed"] is False and ex["counts"]["warning"] == 5
    severities = {c["check"]: {f["severity"] for f in c["findings"]} for c in ex["checks"]}
    assert severities["exercise.non-finite"] == severities["exercise.corrupt-state"] == {"warning"}
    failed = {c.get("name"): c.find("failure") for c in ET.parse(junit).getroot().iter("testcase")
              if c.find("failure") is not None}
    assert set(failed) == {"exercise.non-finite", "exercise.corrupt-state"}
    assert {f.get("type") for f in failed.values()} == {"warning"}


def test_reproducer_is_the_exact_call_sequence(lag_dir):
    [r] = exercise_fmu(build_lag(lag_dir, "LAX_VR"), checks=["value-references"])
    lines = r.findings[0].reproducer.splitlines()
    assert [line.split("(")[0] for line in lines] == [
        "fmi2Instantiate", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
        "fmi2ExitInitializationMode", "fmi2GetReal", "fmi2FreeInstance"]
    assert lines[4] == "fmi2GetReal(c1, [99999], 1) -> fmi2OK [0.0]"
    # every bad reference of every type is probed, each with its own finding
    probes = {f.message.split(":")[0] for f in r.findings}
    for kind in ("Real", "Integer", "Boolean", "String"):
        for op in ("Get", "Set"):
            assert f"fmi2{op}{kind} with unknown value reference 4294967295" in probes
    assert "fmi2GetReal with value reference 3 of a Integer" in probes
    assert "fmi2GetInteger with value reference 0 of a Real" in probes


def test_random_sequences_are_reproducible_from_the_seed(lag_dir):
    fmu = build_lag(lag_dir, "STEP_SIZE_ERROR")
    runs = [exercise_fmu(fmu, checks=["random"], seed=s, sequences=3) for s in (7, 7, 8)]
    repro = [[f.reproducer for f in r[0].findings] for r in runs]
    assert repro[0] == repro[1] and repro[0] != repro[2]
    assert all(len(r) == 3 for r in repro)
    assert repro[0][0].splitlines()[-1].startswith("fmi2DoStep(")
    assert repro[0][0].splitlines()[-1].endswith("-> fmi2Error")


def test_leaking_fmu_states_are_a_warning(lag_dir):
    [r] = exercise_fmu(build_lag(lag_dir, "LEAK_STATE"), checks=["state"])
    assert r.outcome == "pass"  # the standard says nothing of memory: a warning only
    [w] = r.findings
    assert w.severity == "warning" and w.rule == "exercise.state-memory"
    assert w.message.startswith("200 fmi2GetFMUstate/fmi2FreeFMUstate cycles: resident memory "
                                "grew by ")
    leak = int(re.search(r"each FMU state leaks about (\d+) KiB$", w.message).group(1))
    assert 256 <= leak < 300  # 256 KiB and the allocator's overhead
    assert "... 200 times: fmi2GetFMUstate(c2, &state)" in w.reproducer
    [clean] = exercise_fmu(build_lag(lag_dir), checks=["state"])
    assert clean.outcome == "pass" and clean.findings == []
    # the warning fails the command only with --strict
    leaky = lag_dir / "Lag_LEAK_STATE.fmu"
    assert cli("--exercise", "--checks", "state", leaky).returncode == 0
    proc = cli("--exercise", "--checks", "state", "--strict", leaky)
    assert proc.returncode == 1 and "  PASS exercise.state" in proc.stdout
    assert "no problem found in 1 FMU(s)" in proc.stdout  # the static part passes strict
    assert proc.stdout.rstrip().endswith("exercise failed: 1 FMU(s), checks 1 passed, 0 failed, "
                                         "0 skipped; 0 errors, 1 warning (strict: warnings fail "
                                         "too)")


# --- crashes and hangs are reported, not suffered ---------------------------------------------
def test_crash_is_a_finding_and_the_checker_goes_on(lag_dir, good_lag, tmp_path):
    crash = build_lag(lag_dir, "CRASH_STEP")
    junit = tmp_path / "exercise.xml"
    proc = cli("--exercise", "--sequences", 2, "--junit", junit, crash, good_lag)
    assert proc.returncode == 1
    out = proc.stdout
    assert f"{crash}: exercise: 3 passed, 9 failed, 0 skipped" in out  # setup-arguments: no step
    assert f"{good_lag}: exercise: 12 passed, 0 failed, 0 skipped" in out
    assert ("error [exercise.crash]: life cycle 1 of 2: crashed with signal 11 (SIGSEGV) in "
            "fmi2DoStep(c1, 0.0, 0.1, fmi2True) (FMI 2.0 §2.1.3)") in out
    assert "  PASS exercise.value-references" in out  # no step there: no crash
    assert "  PASS exercise.dependencies" in out  # nor there
    assert out.rstrip().endswith("exercise failed: 2 FMU(s), checks 15 passed, 9 failed, "
                                 "0 skipped; 9 errors, 0 warnings")
    # JUnit: one suite per FMU, one testcase per static rule and per check
    from orchestrator.compliance import RULES
    root = ET.parse(junit).getroot()
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == [crash.name, good_lag.name]
    for s in suites:
        cases = s.findall("testcase")
        assert [c.get("name") for c in cases] == list(RULES) + list(CHECKS)
        assert int(s.get("tests")) == len(cases)
        assert int(s.get("failures")) == sum(c.find("failure") is not None for c in cases)
        assert int(s.get("skipped")) == sum(c.find("skipped") is not None for c in cases)
    assert int(root.get("tests")) == 2 * (len(RULES) + len(CHECKS))
    assert int(root.get("failures")) == 9
    bad = {c.get("name"): c.find("failure") for c in suites[0].findall("testcase")
           if c.find("failure") is not None}
    assert set(bad) == set(CHECKS) - {"exercise.value-references", "exercise.dependencies",
                                      "exercise.setup-arguments"}
    life = bad["exercise.life-cycle"]
    assert life.get("type") == "error" and "signal 11" in life.get("message")
    assert "reproducer:\nfmi2Instantiate(" in life.text
    assert life.text.rstrip().endswith("fmi2DoStep(c1, 0.0, 0.1, fmi2True)")
    assert suites[1].get("failures") == "0"


def test_hang_is_killed_after_the_timeout(lag_dir):
    hang = build_lag(lag_dir, "HANG_STEP")
    proc = cli("--exercise", "--timeout", 4, "--checks", "life-cycle,value-references", "--json",
               hang, timeout=60)
    assert proc.returncode == 1
    [ex] = json.loads(proc.stdout)["exercise"]
    life, vrs = ex["checks"]
    assert life["outcome"] == "fail" and vrs["outcome"] == "pass"
    [hung] = life["findings"]
    assert hung["message"] == (
        "life cycle 1 of 2: hung in fmi2DoStep(c1, 0.0, 0.1, fmi2True): killed after 4 s")
    assert (hung["rule"], hung["severity"]) == ("exercise.hang", "error")


# --- the command line ---------------------------------------------------------------------------
def test_without_exercise_the_static_check_is_unchanged(good_lag):
    text = cli(good_lag).stdout
    assert "exercise" not in text
    doc = json.loads(cli("--json", good_lag).stdout)
    assert "exercise" not in doc and "exercise_checks" not in doc
    assert all("reproducer" not in f for f in doc["fmus"][0]["findings"])
    assert check_fmu(good_lag) == []  # the lag is clean by the static rules


def test_an_fmu_that_cannot_run_is_one_load_error(tmp_path, good_lag):
    no_binary = tmp_path / "NoBinary.fmu"
    with zipfile.ZipFile(good_lag) as zin, zipfile.ZipFile(no_binary, "w") as zout:
        zout.writestr("modelDescription.xml", zin.read("modelDescription.xml"))
    results = exercise_fmu(no_binary)
    assert outcomes(results) == {"exercise.load": "fail", **{c: "skip" for c in CHECKS}}
    [why] = results[0].findings
    assert "cannot run on this platform" in why.message
    assert (why.rule, why.severity) == ("exercise.load", "error")


def test_help_and_bad_options():
    out = cli("--help").stdout
    for option in ("--exercise", "--timeout SECONDS", "--seed SEED", "--sequences N",
                   "--checks LIST"):
        assert option in out
    proc = cli("--exercise", "--checks", "life-cycle,nonsense", "x.fmu")
    assert proc.returncode == 2 and "unknown check nonsense" in proc.stderr


def test_docs_tables_are_the_registry():
    # the docs page's tables of dynamic checks and of their rules are the registry's entries
    page = (REPO / "docs" / "compliance.md").read_text()
    for versions in CHECKS.values():
        for c in versions.values():
            assert check_row(c) in page, (c.id, c.fmi)
            assert f"| `{c.id}` | {c.fmi}.0 | {c.summary} |" in page
    for r in RULES.values():
        assert f"| `{r.id}` | {r.severity} | {r.section} | {r.summary} |" in page, r.id
    every = [", ".join(f"`{r}`" for r in EVERY_CHECK[v]) for v in (2, 3)]
    assert (f"every check applies {every[0]} to an FMI 2.0 FMU, {every[1]} to an FMI 3.0 FMU;"
            in " ".join(page.split()))  # across line breaks
    for option in ("--timeout", "--seed", "--sequences"):
        assert option in page


# --- our FMUs ----------------------------------------------------------------------------------
def test_our_fmus_pass_every_exercise_check_strictly(fmu_dir):
    # not a warning either: they refuse non-finite inputs and foreign state bytes
    proc = cli("--strict", "--exercise", "--sequences", 3, *[fmu_dir / f"{n}.fmu" for n in OURS])
    assert proc.returncode == 0, proc.stdout[-3000:]
    # every check on each: every one has a Real input (the reference: the estimates), none skipped
    assert proc.stdout.rstrip().endswith(f"exercise passed: {len(OURS)} FMU(s), checks "
                                         f"{len(CHECKS) * len(OURS)} passed, 0 failed, 0 skipped; "
                                         "0 errors, 0 warnings (strict: warnings fail too)")
