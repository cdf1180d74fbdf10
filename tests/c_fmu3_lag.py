"""A stand-in FMI 3.0 co-simulation FMU written in C, for the tests of ``check --exercise``.

A first-order lag compiled with gcc against fmpy's FMI 3.0 headers (:func:`build_lag3`),
well behaved unless macros plant defects, one each (listed in :data:`C_SOURCE`). The functions
of fmi3Functions.h it does not support (model exchange, scheduled execution, clocks, events,
derivatives, the types it has no variable of) are generated from fmpy's fmi3FunctionTypes.h, so
that every function the header declares is exported (FMI 3.0 §2.5): each returns fmi3Error (an
instantiation NULL).
"""
from __future__ import annotations

import re
import subprocess
import zipfile
from pathlib import Path

import fmpy

HEADERS = Path(fmpy.__file__).parent / "c-code"
TOKEN = "{3b9e6c1a-7f42-4d0e-a8c5-2e61f0d9b417}"

C_SOURCE = r"""
/* A first-order lag y' = (u - y)/T as an FMI 3.0 co-simulation FMU.
 * Float64 VRs: 0 time (independent), 1 u (input, start 1), 2 y (output, calculated: 0 at
 * rest), 3 T (fixed parameter, start 1).
 * Well behaved unless one of these is defined, each one planted defect:
 *   GLOBAL_STATE      every instance shares one static model
 *   REMEMBER_LAST     a new instance starts from the output of the last one freed
 *   BAD_RESET         fmi3Reset keeps the output
 *   LEAKY_STATE       fmi3SetFMUState returns fmi3OK and restores nothing
 *   LOSSY_SERIALIZE   fmi3SerializeFMUState stores y rounded to a float
 *   LAX_DESERIALIZE   fmi3DeserializeFMUState takes any bytes (its own ones it reads right)
 *   SIZE_ONLY_DESERIALIZE fmi3DeserializeFMUState checks the length only
 *   DISCARD_FOREIGN   fmi3DeserializeFMUState answers foreign bytes with fmi3Discard
 *   LAX_VR            unknown value references and wrong types give fmi3OK
 *   NAN_STOP          fmi3EnterInitializationMode takes a NaN stop time
 *   STEP_BEFORE_INIT  fmi3DoStep before initialization returns fmi3OK
 *   NAN_SILENT        a non-finite input is taken with fmi3OK and comes out as the output
 *   NAN_FATAL         a non-finite input is answered with fmi3Fatal
 *   SET_FEEDTHROUGH   fmi3SetFloat64 of u sets y at once, though no list names u for y
 *   STEP_SIZE_ERROR   fmi3DoStep returns fmi3Error for a step size other than the default 0.1
 *   CRASH_RESET_STATE fmi3SetFMUState after an fmi3Reset of the instance writes through NULL
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

enum { INSTANTIATED, INIT, STEP, TERMINATED };
typedef struct { double t, u, y, T; int mode; } Vars;
typedef struct {
    Vars v;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    int was_reset;
} Inst;

#define SIZE (8 + sizeof(Vars) + 4)
static const Vars DEFAULTS = {0.0, 1.0, 0.0, 1.0, INSTANTIATED};

static void say(Inst* m, fmi3Status s, const char* msg) {
    if (m->log) m->log(m->env, s, "log", msg);
}
#define ALLOWED(m, cond, what) do { if (!(cond)) { say(m, fmi3Error, what " not allowed now"); return fmi3Error; } } while (0)
#ifdef LAX_VR
#define BAD_VR(m) do { (void) (m); continue; } while (0)
#else
#define BAD_VR(m) do { say(m, fmi3Error, "unknown value reference"); return fmi3Error; } while (0)
#endif

#ifdef GLOBAL_STATE
static Inst global;
#endif
#ifdef REMEMBER_LAST
static double last_y = 0.0;
#endif

FMI3_Export const char* fmi3GetVersion(void) { return fmi3Version; }
FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                                           const fmi3String cats[]) { return fmi3OK; }
FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token,
        fmi3String resources, fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventMode,
        fmi3Boolean earlyReturn, const fmi3ValueReference required[], size_t nRequired,
        fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
        fmi3IntermediateUpdateCallback update) {
    Inst* m;
    if (!token || strcmp(token, "TOKEN") != 0 || eventMode || earlyReturn) return NULL;
#ifdef GLOBAL_STATE
    m = &global; memset(m, 0, sizeof(Inst));
#else
    m = (Inst*) calloc(1, sizeof(Inst));
    if (!m) return NULL;
#endif
    m->v = DEFAULTS; m->env = env; m->log = log;
#ifdef REMEMBER_LAST
    m->v.y = last_y;
#endif
    return m;
}
FMI3_Export void fmi3FreeInstance(fmi3Instance c) {
    Inst* m = (Inst*) c;
    if (!m) return;
#ifdef REMEMBER_LAST
    last_y = m->v.y;
#endif
#ifndef GLOBAL_STATE
    free(m);
#endif
}
FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined,
        fmi3Float64 tol, fmi3Float64 start, fmi3Boolean stopDefined, fmi3Float64 stop) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == INSTANTIATED, "fmi3EnterInitializationMode");
    if (!isfinite(start) || (tolDefined && !(tol > 0))) {
        say(m, fmi3Error, "not a start time or a tolerance"); return fmi3Error;
    }
#ifndef NAN_STOP
    if (stopDefined && !(stop >= start)) { say(m, fmi3Error, "not a stop time"); return fmi3Error; }
#endif
    m->v.t = start; m->v.mode = INIT; return fmi3OK;
}
FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == INIT, "fmi3ExitInitializationMode");
    m->v.mode = STEP; return fmi3OK;
}
FMI3_Export fmi3Status fmi3Terminate(fmi3Instance c) {
    Inst* m = (Inst*) c;
    ALLOWED(m, m->v.mode == STEP, "fmi3Terminate");
    m->v.mode = TERMINATED; return fmi3OK;
}
FMI3_Export fmi3Status fmi3Reset(fmi3Instance c) {
    Inst* m = (Inst*) c;
#ifdef BAD_RESET
    m->v.mode = INSTANTIATED; m->v.t = 0.0;
#else
    m->v = DEFAULTS;
#endif
    m->was_reset = 1;
    return fmi3OK;
}
FMI3_Export fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[],
        size_t n, fmi3Float64 v[], size_t nv) {
    Inst* m = (Inst*) c; size_t i;
    if (nv != n) { say(m, fmi3Error, "nValues is not nValueReferences"); return fmi3Error; }
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
            case 0: v[i] = m->v.t; break;
            case 1: v[i] = m->v.u; break;
            case 2: v[i] = m->v.y; break;
            case 3: v[i] = m->v.T; break;
            default: v[i] = 0; BAD_VR(m);
        }
    }
    return fmi3OK;
}
FMI3_Export fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[],
        size_t n, const fmi3Float64 v[], size_t nv) {
    Inst* m = (Inst*) c; size_t i;
    if (nv != n) { say(m, fmi3Error, "nValues is not nValueReferences"); return fmi3Error; }
    ALLOWED(m, m->v.mode != TERMINATED, "fmi3SetFloat64");
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
#if defined(NAN_FATAL)
            say(m, fmi3Fatal, "not a finite value"); return fmi3Fatal;
#elif !defined(NAN_SILENT)
            say(m, fmi3Error, "not a finite value"); return fmi3Error;
#endif
        }
        if (vr[i] == 1) {
            m->v.u = v[i];
#ifdef SET_FEEDTHROUGH
            m->v.y = v[i];
#endif
        }
        else if (vr[i] == 3) {
            ALLOWED(m, m->v.mode == INSTANTIATED || m->v.mode == INIT, "setting T");
            if (!(v[i] > 0)) { say(m, fmi3Error, "T must be > 0"); return fmi3Error; }
            m->v.T = v[i];
        }
        else BAD_VR(m);  /* time and y cannot be set, nor unknown references */
    }
    return fmi3OK;
}
/* no variable of these types: every reference is unknown */
#define NO_VARIABLES(type, ctype, zero) \
FMI3_Export fmi3Status fmi3Get##type(fmi3Instance c, const fmi3ValueReference vr[], size_t n, \
                                     ctype v[], size_t nv) { \
    Inst* m = (Inst*) c; size_t i; \
    for (i = 0; i < n; i++) { if (i < nv) v[i] = zero; BAD_VR(m); } \
    return fmi3OK; } \
FMI3_Export fmi3Status fmi3Set##type(fmi3Instance c, const fmi3ValueReference vr[], size_t n, \
                                     const ctype v[], size_t nv) { \
    Inst* m = (Inst*) c; size_t i; \
    for (i = 0; i < n; i++) BAD_VR(m); \
    return fmi3OK; }
NO_VARIABLES(Float32, fmi3Float32, 0)
NO_VARIABLES(Int8, fmi3Int8, 0)
NO_VARIABLES(UInt8, fmi3UInt8, 0)
NO_VARIABLES(Int16, fmi3Int16, 0)
NO_VARIABLES(UInt16, fmi3UInt16, 0)
NO_VARIABLES(Int32, fmi3Int32, 0)
NO_VARIABLES(UInt32, fmi3UInt32, 0)
NO_VARIABLES(Int64, fmi3Int64, 0)
NO_VARIABLES(UInt64, fmi3UInt64, 0)
NO_VARIABLES(Boolean, fmi3Boolean, false)
NO_VARIABLES(String, fmi3String, "")

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState* s) {
    Inst* m = (Inst*) c;
    if (!*s) *s = malloc(sizeof(Vars));
    if (!*s) return fmi3Error;
    memcpy(*s, &m->v, sizeof(Vars)); return fmi3OK;
}
/* A state's content as this FMU makes it: a known mode and a time constant > 0. */
static int usable(const Vars* v) {
    return v->T > 0 && v->mode >= INSTANTIATED && v->mode <= TERMINATED;
}
FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    Inst* m = (Inst*) c;
    if (!s) return fmi3Error;
#ifdef CRASH_RESET_STATE
    if (m->was_reset) *(volatile int*) 0 = 1;
#endif
#ifndef LEAKY_STATE
    memcpy(&m->v, s, sizeof(Vars));
#endif
    (void) m; return fmi3OK;
}
FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState* s) {
    free(*s); *s = NULL; return fmi3OK;
}
#ifdef DISCARD_FOREIGN
#define FOREIGN fmi3Discard
#else
#define FOREIGN fmi3Error
#endif
static uint32_t fnv(const unsigned char* p, size_t n) {
    uint32_t h = 2166136261u; size_t i;
    for (i = 0; i < n; i++) { h ^= p[i]; h *= 16777619u; }
    return h;
}
FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s,
                                                  size_t* size) { *size = SIZE; return fmi3OK; }
FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[],
                                             size_t size) {
    uint32_t n = (uint32_t) sizeof(Vars), h;
    Vars v;
    if (!s || size < SIZE) return fmi3Error;
    memcpy(&v, s, sizeof(Vars));
#ifdef LOSSY_SERIALIZE
    v.y = (float) v.y;
#endif
    memcpy(b, "LAG3", 4); memcpy(b + 4, &n, 4); memcpy(b + 8, &v, sizeof(Vars));
    h = fnv((const unsigned char*) b, 8 + sizeof(Vars)); memcpy(b + 8 + sizeof(Vars), &h, 4);
    return fmi3OK;
}
FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[],
                                               size_t size, fmi3FMUState* s) {
    Inst* m = (Inst*) c;
#ifdef LAX_DESERIALIZE
    (void) m;
    if (!*s) *s = calloc(1, sizeof(Vars));
    if (!*s) return fmi3Error;
    if (size >= 8 + sizeof(Vars)) memcpy(*s, b + 8, sizeof(Vars));
    return fmi3OK;
#else
    uint32_t n, h;
    if (size != SIZE) { say(m, fmi3Error, "not the size of a state"); return FOREIGN; }
#ifndef SIZE_ONLY_DESERIALIZE
    if (memcmp(b, "LAG3", 4) != 0) {
        say(m, fmi3Error, "not a serialized state of this FMU"); return FOREIGN;
    }
    memcpy(&n, b + 4, 4); memcpy(&h, b + 8 + sizeof(Vars), 4);
    if (n != sizeof(Vars) || h != fnv((const unsigned char*) b, 8 + sizeof(Vars))
        || !usable((const Vars*) (b + 8))) {
        say(m, fmi3Error, "serialized state corrupt"); return FOREIGN;
    }
#endif
    (void) n; (void) h;
    if (!*s) *s = malloc(sizeof(Vars));
    if (!*s) return fmi3Error;
    memcpy(*s, b + 8, sizeof(Vars)); return fmi3OK;
#endif
}
FMI3_Export fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h,
        fmi3Boolean noSetPrior, fmi3Boolean* event, fmi3Boolean* terminate,
        fmi3Boolean* early, fmi3Float64* last) {
    Inst* m = (Inst*) c;
#ifdef STEP_BEFORE_INIT
    ALLOWED(m, m->v.mode == STEP || m->v.mode == INSTANTIATED, "fmi3DoStep");
#else
    ALLOWED(m, m->v.mode == STEP, "fmi3DoStep");
#endif
    *event = fmi3False; *terminate = fmi3False; *early = fmi3False; *last = t;
    if (!(h > 0)) { say(m, fmi3Error, "step size not positive"); return fmi3Error; }
#ifdef STEP_SIZE_ERROR
    if (fabs(h - 0.1) > 1e-12) return fmi3Error;
#endif
    m->v.y += h * (m->v.u - m->v.y) / m->v.T;
    m->v.t = t + h; *last = m->v.t;
    return fmi3OK;
}
""".replace('"TOKEN"', '"' + TOKEN + '"')

MODEL_DESCRIPTION = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Lag3" instantiationToken="{TOKEN}"
  generationTool="a C exporter" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="1" description="input"/>
    <Float64 name="y" valueReference="2" causality="output" variability="continuous" initial="calculated" description="output, lagging the input from rest"/>
    <Float64 name="T" valueReference="3" causality="parameter" variability="fixed" initial="exact" start="1" unit="s" min="1e-6" description="time constant"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
"""

#: The functions the C source defines; every other one of the header is a generated stub.
_DEFINED = set(re.findall(r"FMI3_Export [^(]*?\b(fmi3\w+)\(", C_SOURCE)) | {
    f"fmi3{op}{t}" for op in ("Get", "Set")
    for t in re.findall(r"^NO_VARIABLES\((\w+),", C_SOURCE, re.M)}
_TYPEDEF = re.compile(r"typedef\s+(fmi3Status|fmi3Instance|void|const char\*)\s+(fmi3\w+)TYPE"
                      r"\s*\((.*?)\);", re.S)


def unsupported_stubs() -> str:
    """C definitions, from fmpy's fmi3FunctionTypes.h, of every function the lag does not
    define: fmi3Error (an instantiation NULL)."""
    out = []
    text = (HEADERS / "fmi3FunctionTypes.h").read_text()
    for ret, name, params in _TYPEDEF.findall(text):
        if name in _DEFINED:
            continue
        body = {"fmi3Status": "return fmi3Error;", "fmi3Instance": "return NULL;"}.get(ret, "")
        out.append(f"FMI3_Export {ret} {name}({params}) {{ {body} }}")
    return "\n".join(out) + "\n"


def build_lag3(folder: Path, *defects: str) -> Path:
    """Compile the lag, with the macros ``defects`` defined, into ``folder/Lag3_<defects>.fmu``."""
    name = f"Lag3_{'_'.join(defects) or 'good'}"
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / f"{name}.c"
    src.write_text(C_SOURCE + unsupported_stubs())
    lib = folder / f"{name}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-Wno-unused-parameter",
                    "-Wno-unused-function", "-Wno-unused-variable", f"-I{HEADERS}",
                    *[f"-D{d}" for d in defects], "-o", str(lib), str(src), "-lm"],
                   check=True, capture_output=True, text=True)
    fmu = folder / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", MODEL_DESCRIPTION)
        z.write(lib, "binaries/x86_64-linux/Lag3.so")
    return fmu
