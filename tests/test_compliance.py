"""``cdpr-cosim check``: FMI 2.0 rules with severities, on our FMUs and on FMUs of other exporters.

Every planted violation edits one thing in a copy of a good FMU and must come out as exactly
one error finding of its rule, and nothing else that the good FMU did not already have.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import pythonfmu
import pytest

from orchestrator.compliance import RULES, check_fmu
from orchestrator.compliance.binary import read_elf, read_pe
from c_fmu_stubs import C_STATUS_STUBS

REPO = Path(__file__).resolve().parents[1]
HEADERS = Path(fmpy.__file__).parent / "c-code"
NAMES = ("CdprReference", "CdprPid", "CdprPlant", "CdprEstimator", "CdprCablePlant")

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None or fmpy.platform != "linux64",
                               reason="needs gcc on linux64")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "check", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def rules(findings, severity=None):
    """Sorted rule ids of the findings (of one severity if given)."""
    return sorted(f.rule for f in findings if severity is None or f.severity == severity)


def edited(src: Path, dest: Path, edit=None, drop=(), add=None) -> Path:
    """Copy of the FMU ``src`` with its modelDescription.xml passed through ``edit`` (a
    str -> str function that must change it), members ``drop`` left out and ``add``
    (name -> bytes) added, in place of a member of the same name."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename in drop or item.filename in (add or {}):
                continue
            data = zin.read(item)
            if item.filename == "modelDescription.xml" and edit is not None:
                text = data.decode()
                new = edit(text)
                assert new != text, "the edit did not change the model description"
                data = new.encode()
            zout.writestr(item, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dest


def sub(old: str, new: str, count: int = 1):
    """An edit replacing the first ``count`` occurrences of ``old`` (which must occur)."""
    def edit(text):
        assert old in text, old
        return text.replace(old, new, count)
    return edit


# --- a second exporter: a C FMU compiled here against fmpy's FMI 2.0 headers --------------
C_SOURCE = r"""
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

/* dx/dt = -k x, explicit Euler in fmi2DoStep. VRs: 0 time, 1 x, 2 der(x), 3 k. */
typedef struct { double t, x, k; } Model;

FMI2_Export const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char* fmi2GetVersion(void) { return fmi2Version; }
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String cats[]) { return fmi2OK; }
FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
        fmi2String resources, const fmi2CallbackFunctions* cb, fmi2Boolean visible,
        fmi2Boolean logging) {
    Model* m;
    if (type != fmi2CoSimulation) return NULL;
    m = (Model*) calloc(1, sizeof(Model));
    if (m) { m->x = 1.0; m->k = 1.0; }
    return m;
}
FMI2_Export void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined,
        fmi2Real tol, fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop) {
    ((Model*) c)->t = start; return fmi2OK;
}
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    Model* m = (Model*) c; m->t = 0; m->x = 1; m->k = 1; return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   fmi2Real v[]) {
    Model* m = (Model*) c; size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
            case 0: v[i] = m->t; break;
            case 1: v[i] = m->x; break;
            case 2: v[i] = -m->k * m->x; break;
            case 3: v[i] = m->k; break;
            default: return fmi2Error;
        }
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real v[]) {
    Model* m = (Model*) c; size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == 1) m->x = v[i]; else if (vr[i] == 3) m->k = v[i]; else return fmi2Error;
    }
    return fmi2OK;
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
#ifndef NO_STATE_FUNCTIONS
FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { return fmi2Error; }
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return fmi2Error; }
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { return fmi2Error; }
#endif
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s,
                                                  size_t* size) { return fmi2Error; }
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                             size_t size) { return fmi2Error; }
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[],
                                               size_t size, fmi2FMUstate* s) { return fmi2Error; }
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
        const fmi2ValueReference u[], size_t nu, const fmi2ValueReference k[], size_t nk,
        const fmi2Real dk[], fmi2Real du[]) { return fmi2Error; }
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
        const fmi2Real v[]) { return fmi2Error; }
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c,
        const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
        fmi2Real v[]) { return fmi2Error; }
#ifndef NO_DO_STEP
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Model* m = (Model*) c;
    if (h <= 0) return fmi2Discard;
    m->x += h * (-m->k * m->x); m->t = t + h; return fmi2OK;
}
#endif
"""

#: Standard-clean, like the Reference FMUs: no units, not every variable described.
C_MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Dahlquist" guid="{{8c4e810f-3df3-4a00-8276-176fa3c9f000}}"
  generationTool="a C exporter" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Dahlquist" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="{state}" canSerializeFMUstate="false"/>
  <DefaultExperiment startTime="0" stopTime="5" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous">
      <Real/>
    </ScalarVariable>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact" description="the state">
      <Real start="1"/>
    </ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" initial="calculated">
      <Real derivative="2"/>
    </ScalarVariable>
    <ScalarVariable name="k" valueReference="3" causality="parameter" variability="fixed" initial="exact">
      <Real start="1"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="2"/>
    </Outputs>
    <Derivatives>
      <Unknown index="3" dependencies="2"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="3" dependencies="2 4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_c_fmu(folder: Path, name: str, defines=(), state="false") -> Path:
    """Compile the C model with gcc and zip it with its model description as ``name``."""
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / "dahlquist.c"
    src.write_text(C_SOURCE + C_STATUS_STUBS)
    lib = folder / f"{name}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-Wno-unused-parameter",
                    f"-I{HEADERS}", *[f"-D{d}" for d in defines], "-o", str(lib), str(src)],
                   check=True, capture_output=True, text=True)
    fmu = folder / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", C_MODEL_DESCRIPTION.format(state=state))
        z.write(lib, "binaries/linux64/Dahlquist.so")
    return fmu


@pytest.fixture(scope="module")
def c_fmu(tmp_path_factory):
    return build_c_fmu(tmp_path_factory.mktemp("c_fmu"), "Dahlquist")


PLAIN_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Plain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.k, self.y = 0.0, 2.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, dt):
        self.y = self.k * self.u
        return True
'''


@pytest.fixture(scope="module")
def plain_fmu(tmp_path_factory):
    """A pythonfmu FMU built the plain way, without this project's post-processing."""
    folder = tmp_path_factory.mktemp("plain")
    (folder / "Plain.py").write_text(PLAIN_SLAVE)
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "Plain.py",
                           "-d", str(folder)], capture_output=True, text=True, cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return folder / "Plain.fmu"


# --- our FMUs -----------------------------------------------------------------------------
def test_our_fmus_have_no_finding_and_pass_strict(fmu_dir):
    paths = [fmu_dir / f"{n}.fmu" for n in NAMES]
    for p in paths:
        assert check_fmu(p) == [], p.name
    proc = cli("--strict", *paths)
    assert proc.returncode == 0, proc.stdout
    assert f"no problem found in {len(NAMES)} FMU(s)" in proc.stdout


def test_elf_reader_finds_the_fmi2_functions_of_our_binary(fmu_dir, tmp_path):
    with zipfile.ZipFile(fmu_dir / "CdprPid.fmu") as z:
        info = read_elf(z.read("binaries/linux64/CdprPid.so"))
    assert info.bits == 64 and info.shared
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetFMUstate"} <= info.symbols
    if shutil.which("nm"):  # cross-check with binutils when present
        lib = tmp_path / "CdprPid.so"
        with zipfile.ZipFile(fmu_dir / "CdprPid.fmu") as z:
            lib.write_bytes(z.read("binaries/linux64/CdprPid.so"))
        nm = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True,
                            text=True, check=True).stdout
        exported = {line.split()[-1] for line in nm.splitlines() if " T " in line}
        assert {s for s in exported if s.startswith("fmi2")} == \
               {s for s in info.symbols if s.startswith("fmi2")}
    with pytest.raises(ValueError):
        read_elf(b"MZ not an ELF file" * 4)


#: pythonfmu's own binaries, a Windows DLL and a Linux library of the same exports.
PYTHONFMU_BINARIES = Path(pythonfmu.__file__).parent / "resources" / "binaries"


def test_pe_reader_finds_the_same_fmi2_functions_in_the_windows_dll():
    dll = read_pe((PYTHONFMU_BINARIES / "win64" / "pythonfmu-export.dll").read_bytes())
    so = read_elf((PYTHONFMU_BINARIES / "linux64" / "libpythonfmu-export.so").read_bytes())
    assert dll.bits == 64 and dll.shared
    fmi2 = {s for s in so.symbols if s.startswith("fmi2")}
    assert len(fmi2) == 34 and {s for s in dll.symbols if s.startswith("fmi2")} == fmi2
    with pytest.raises(ValueError):
        read_pe(b"\x7fELF" + b"\0" * 100)


def test_windows_binary_that_is_not_a_dll(fmu_dir, tmp_path):
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "garbage.fmu",
                 add={"binaries/win64/CdprPid.dll": b"MZ" + b"\0" * 10})
    findings = check_fmu(bad)
    assert [(f.severity, f.rule) for f in findings] == [("error", "fmi2.binary-platform")]
    assert findings[0].message.startswith("binaries/win64/CdprPid.dll: ")


# --- a standard-clean FMU without units: recommendations only, exit 0 ---------------------
@needs_gcc
def test_c_fmu_runs_and_is_standard_clean_with_recommendations_only(c_fmu, tmp_path):
    res = fmpy.simulate_fmu(str(c_fmu), stop_time=1.0, output_interval=0.1)
    assert res["x"][-1] == pytest.approx(0.9 ** 10, rel=1e-9)  # explicit Euler, h = 0.1
    findings = check_fmu(c_fmu)
    assert rules(findings) == ["house.description"] * 3 + ["house.unit"] * 4
    assert {f.severity for f in findings} == {"recommendation"}
    assert sorted(f.variable for f in findings if f.rule == "house.unit") == \
           ["der(x)", "k", "time", "x"]
    proc = cli(c_fmu)
    assert proc.returncode == 0, proc.stdout
    assert "Dahlquist.fmu: 0 errors, 0 warnings, 7 recommendations" in proc.stdout
    assert cli("--strict", c_fmu).returncode == 1


# --- the plain pythonfmu FMU --------------------------------------------------------------
def test_plain_pythonfmu_fmu_errors_apart_from_recommendations(plain_fmu):
    findings = check_fmu(plain_fmu)
    # k: pythonfmu writes no variability, so it is "continuous", which a parameter cannot
    # be; y: an output with initial "calculated" (the default) must be an InitialUnknown.
    assert [(f.rule, f.variable) for f in findings if f.severity == "error"] == [
        ("fmi2.causality-variability", "k"), ("fmi2.initial-unknowns", "y")]
    assert rules(findings, "warning") == ["interop.default-experiment"]
    assert rules(findings, "recommendation") == ["house.description"] * 3 + ["house.unit"] * 3
    proc = cli(plain_fmu)
    assert proc.returncode == 1
    assert "Plain.fmu: 2 errors, 1 warning, 6 recommendations" in proc.stdout


# --- planted violations: one error each, of the rule planted ------------------------------
PID_INPUT = ('<ScalarVariable name="q_ref[1]" valueReference="0" description="reference angle '
             'q_ref of winch 1" causality="input" variability="continuous">\n\t\t\t<Real start="0" '
             'unit="rad"/>')
PLANTED = {
    "fmi2.causality-variability": sub('causality="input" variability="continuous"',
                                      'causality="input" variability="fixed"'),
    "fmi2.variability-type": sub('causality="parameter" variability="fixed">\n\t\t\t<Boolean',
                                 'causality="local" variability="continuous" initial="exact">'
                                 '\n\t\t\t<Boolean'),
    "fmi2.initial": sub('causality="input" variability="continuous"',
                        'causality="input" variability="continuous" initial="exact"'),
    "fmi2.start-required": sub('<Real start="0" unit="rad"/>', '<Real unit="rad"/>'),
    "fmi2.start-forbidden": sub('<Real unit="N.m"/>', '<Real start="1" unit="N.m"/>'),
    "fmi2.name-unique": sub('name="q_ref[2]"', 'name="q_ref[1]"'),
    "fmi2.vr-unique": sub('valueReference="21"', 'valueReference="0"'),
    "fmi2.alias": sub('name="q_ref[2]" valueReference="1"', 'name="q_ref[2]" valueReference="0"'),
    "fmi2.unit-declared": sub('<Real start="0" unit="rad"/>', '<Real start="0" unit="deg"/>'),
    "fmi2.declared-type": sub('<Real start="0" unit="rad"/>',
                              '<Real start="0" unit="rad" declaredType="Angle"/>'),
    "fmi2.outputs": sub('<Unknown index="21" dependencies="3 6 9 12 15 18" dependenciesKind='
                        '"dependent dependent dependent dependent dependent dependent"/>\n', ''),
    "fmi2.initial-unknowns": sub('<Unknown index="21" dependencies="3 6 9 12 15 18 24 30 32 35"/>\n',
                                 ''),
    "fmi2.structure-index": sub('dependencies="3 6 9 12 15 18"', 'dependencies="3 6 9 12 15 99"'),
    "fmi2.dependencies": sub('dependencies="3 6 9 12 15 18" dependenciesKind="dependent dependent '
                             'dependent dependent dependent dependent"',
                             'dependencies="3 6 9 12 15 18" dependenciesKind="dependent"'),
    "fmi2.capability-flags": sub('canGetAndSetFMUstate="true"', 'canGetAndSetFMUstate="false"'),
    "fmi2.model-identifier": sub('modelIdentifier="CdprPid"', 'modelIdentifier="Cdpr-Pid"'),
    "fmi2.version": sub('fmiVersion="2.0"', 'fmiVersion="1.0"'),
    "fmi2.schema": sub('causality="input" variability="continuous"',
                       'causality="inlet" variability="continuous"'),
}


@pytest.mark.parametrize("rule_id", sorted(PLANTED))
def test_planted_violation_is_one_error_of_its_rule(fmu_dir, tmp_path, rule_id):
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "CdprPid.fmu", PLANTED[rule_id])
    findings = check_fmu(bad)
    assert [(f.severity, f.rule) for f in findings] == [("error", rule_id)], findings
    assert findings[0].section == RULES[rule_id].section
    proc = cli(bad)
    assert proc.returncode == 1 and f"[{rule_id}]" in proc.stdout


def test_planted_violations_cover_every_model_description_error_rule():
    """Each error rule on the model description has a planted violation above (the binary
    and archive rules have their own tests below)."""
    from orchestrator.compliance.static import MODEL_RULES
    mine = {r for r, _fn in MODEL_RULES if RULES[r].severity == "error"}
    assert mine - set(PLANTED) == {"fmi2.derivatives", "fmi2.independent"}


def test_initial_unknown_that_depends_on_an_unknown_is_an_error(fmu_dir, tmp_path):
    """The knowns of InitialUnknowns are the inputs, the variables with initial="exact" and the
    independent variable: zeta_m[1] (index 19, an output) is none of them."""
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "CdprPid.fmu",
                 sub('<Unknown index="21" dependencies="3 6 9 12 15 18 24',
                     '<Unknown index="21" dependencies="3 6 9 12 15 18 19 24'))
    findings = check_fmu(bad)
    assert [(f.severity, f.rule) for f in findings] == [("error", "fmi2.dependencies")]
    assert ("depends on 'zeta_m[1]' (causality=\"output\"), which is neither an input, a "
            "variable with initial") in findings[0].message


@needs_gcc
def test_an_undeclared_initial_dependency_fails_the_exercise(fmu_dir, tmp_path):
    """The plant's EE starts at the static equilibrium under f_ext: x[1] (index 13) with f_ext
    (indices 4 5 6) left out of its InitialUnknowns dependencies is caught by running it;
    the static rules cannot see it."""
    from orchestrator.compliance.exercise import exercise_fmu
    bad = edited(fmu_dir / "CdprPlant.fmu", tmp_path / "CdprPlant.fmu",
                 sub('<Unknown index="13" dependencies="4 5 6 ', '<Unknown index="13" dependencies="'))
    assert check_fmu(bad) == []
    [result] = exercise_fmu(bad, checks=["dependencies"])
    assert result.outcome == "fail"
    assert [f.message.split(":")[1].strip() for f in result.findings] == [
        "f_ext[1] set alone", "f_ext[2] set alone", "f_ext[3] set alone"]
    assert "in initialization mode changed x[1] from 0.99557349664547" in result.findings[0].message
    assert result.findings[0].reproducer.startswith('fmi2Instantiate("c')


@needs_gcc
@pytest.mark.parametrize("rule_id, edit", [
    ("fmi2.derivatives", sub('<Real derivative="2"/>', '<Real derivative="7"/>')),
    ("fmi2.independent", sub('  </ModelVariables>',
                             '    <ScalarVariable name="time2" valueReference="4" '
                             'causality="independent" variability="continuous">\n'
                             '      <Real/>\n    </ScalarVariable>\n  </ModelVariables>')),
])
def test_planted_violation_in_the_c_fmu(c_fmu, tmp_path, rule_id, edit):
    bad = edited(c_fmu, tmp_path / "Dahlquist.fmu", edit)
    errors = [(f.severity, f.rule) for f in check_fmu(bad) if f.severity != "recommendation"]
    assert errors == [("error", rule_id)]


def test_binary_missing_for_the_named_model_identifier(fmu_dir, tmp_path):
    src = fmu_dir / "CdprPid.fmu"
    with zipfile.ZipFile(src) as z:
        lib = z.read("binaries/linux64/CdprPid.so")
    bad = edited(src, tmp_path / "renamed.fmu", drop={"binaries/linux64/CdprPid.so"},
                 add={"binaries/linux64/Other.so": lib})
    assert [(f.severity, f.rule) for f in check_fmu(bad)] == [("error", "fmi2.binary-present")]
    with zipfile.ZipFile(src) as z:  # linux64, and win64 where mingw-w64 built one
        binaries = {n for n in z.namelist() if n.startswith("binaries/")}
    none = edited(src, tmp_path / "nobinary.fmu", drop=binaries)
    assert [(f.severity, f.rule) for f in check_fmu(none)] == [("error", "fmi2.binary-present")]


def test_no_binary_for_this_platform_is_a_warning(fmu_dir, tmp_path):
    dll = (PYTHONFMU_BINARIES / "win64" / "pythonfmu-export.dll").read_bytes()
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "winonly.fmu",
                 drop={"binaries/linux64/CdprPid.so"}, add={"binaries/win64/CdprPid.dll": dll})
    findings = check_fmu(bad)
    assert [(f.severity, f.rule) for f in findings] == [("warning", "interop.platform-binary")]
    assert "no binary for linux64" in findings[0].message and "win64" in findings[0].message
    assert cli(bad).returncode == 0 and cli("--strict", bad).returncode == 1


def test_binary_of_the_wrong_kind_in_linux64(fmu_dir, tmp_path):
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "garbage.fmu",
                 drop={"binaries/linux64/CdprPid.so"},
                 add={"binaries/linux64/CdprPid.so": b"#!/bin/sh\necho not a library\n"})
    assert [(f.severity, f.rule) for f in check_fmu(bad)] == [("error", "fmi2.binary-platform")]


@needs_gcc
def test_binary_symbols_against_capability_flags(tmp_path):
    # canGetAndSetFMUstate="true" but the library lacks the three state functions
    promised = build_c_fmu(tmp_path / "a", "NoState", ["NO_STATE_FUNCTIONS"], state="true")
    findings = [f for f in check_fmu(promised) if f.severity != "recommendation"]
    assert [(f.severity, f.rule) for f in findings] == [("error", "fmi2.capability-symbols")]
    assert "fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate" in findings[0].message
    # the same library with the flag false: allowed, but importers resolving every function fail
    stubless = build_c_fmu(tmp_path / "b", "NoState", ["NO_STATE_FUNCTIONS"], state="false")
    assert [(f.severity, f.rule) for f in check_fmu(stubless) if f.severity != "recommendation"] \
        == [("warning", "interop.stub-symbols")]
    # no fmi2DoStep: not a co-simulation FMU whatever the flags say
    nostep = build_c_fmu(tmp_path / "c", "NoStep", ["NO_DO_STEP"])
    findings = [f for f in check_fmu(nostep) if f.severity != "recommendation"]
    assert [(f.severity, f.rule) for f in findings] == [("error", "fmi2.binary-symbols")]
    assert findings[0].message.endswith("does not export fmi2DoStep")


# --- warnings -----------------------------------------------------------------------------
def test_warnings_are_not_errors(fmu_dir, tmp_path):
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "w.fmu", lambda t: sub(
        '<Real start="3" unit="N.m/rad" min="0.0"/>', '<Real start="-3" unit="N.m/rad" min="0.0"/>'
    )(sub('\t<DefaultExperiment startTime="0.0" stopTime="15.0" stepSize="0.001"/>\n', '')(t)))
    assert rules(check_fmu(bad)) == ["interop.default-experiment", "interop.start-bounds"]
    assert {f.severity for f in check_fmu(bad)} == {"warning"}
    assert cli(bad).returncode == 0
    assert cli("--strict", bad).returncode == 1


# --- a parameter among the dependencies: a warning (FMI 3.0 allows it); others are errors --
def source_fmu(path: Path, edit=None) -> Path:
    """The C model's description, passed through ``edit``, with its source instead of a
    binary (an FMI 2.0 source FMU: no compiler needed to check it)."""
    text = C_MODEL_DESCRIPTION.format(state="false")
    if edit is not None:
        new = edit(text)
        assert new != text, "the edit did not change the model description"
        text = new
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", text)
        z.writestr("sources/dahlquist.c", C_SOURCE)
    return path


DER_X = '<Derivatives>\n      <Unknown index="3" dependencies="2"/>'
Y_OUTPUT = ('    <ScalarVariable name="y" valueReference="4" causality="output" '
            'variability="continuous" initial="calculated">\n      <Real/>\n    </ScalarVariable>\n'
            '  </ModelVariables>')
K_CALCULATED = ('<ScalarVariable name="k" valueReference="3" causality="calculatedParameter" '
                'variability="fixed" initial="calculated">\n      <Real/>')


def with_edits(*edits):
    def edit(text):
        for e in edits:
            text = e(text)
        return text
    return edit


def beyond_the_source_fmu(fmu: Path) -> list:
    """The findings of ``fmu`` other than those of the unedited source FMU: its
    recommendations (no units, few descriptions) and, having no binary, the
    ``interop.platform-binary`` warning."""
    return [f for f in check_fmu(fmu)
            if f.severity != "recommendation" and f.rule != "interop.platform-binary"]


def test_the_source_fmu_has_only_the_findings_set_apart(tmp_path):
    fmu = source_fmu(tmp_path / "Dahlquist.fmu")
    assert rules(check_fmu(fmu), "warning") == ["interop.platform-binary"]
    assert beyond_the_source_fmu(fmu) == []


@pytest.mark.parametrize("variability", ["fixed", "tunable"])
def test_a_parameter_among_the_dependencies_is_a_warning(tmp_path, variability):
    # der(x) = -k x lists the parameter k, as BouncingBall's der(v) lists g
    edit = with_edits(sub(DER_X, DER_X.replace('"2"', '"2 4"')),
                      sub('causality="parameter" variability="fixed"',
                          f'causality="parameter" variability="{variability}"'))
    fmu = source_fmu(tmp_path / "Dahlquist.fmu", edit)
    findings = beyond_the_source_fmu(fmu)
    assert [(f.severity, f.rule, f.variable) for f in findings] == \
        [("warning", "interop.parameter-dependency", "k")]
    where, _, says = findings[0].message.partition("): ")
    assert where.startswith('Derivatives/Unknown index="3" (line ')
    assert says.startswith(f"depends on the {variability} parameter 'k'")
    assert "FMI 3.0 allows parameters" in findings[0].message
    assert findings[0].section == RULES["interop.parameter-dependency"].section
    assert cli(fmu).returncode == 0


def test_an_output_depending_on_a_parameter_is_a_warning(tmp_path):
    edit = sub('<Outputs>\n      <Unknown index="2" dependencies="2"/>',
               '<Outputs>\n      <Unknown index="2" dependencies="2 4"/>')
    findings = beyond_the_source_fmu(source_fmu(tmp_path / "D.fmu", edit))
    assert [f.rule for f in findings] == ["interop.parameter-dependency"]
    assert findings[0].message.startswith('Outputs/Unknown index="2" (line ')


def test_strict_fails_on_the_parameter_dependency_alone(fmu_dir, tmp_path):
    # zeta_m[3] of our PID (no finding at all) made to list its gain Kp[3] (index 24)
    bad = edited(fmu_dir / "CdprPid.fmu", tmp_path / "CdprPid.fmu",
                 sub('dependencies="3 6 9 12 15 18" dependenciesKind="dependent dependent '
                     'dependent dependent dependent dependent"',
                     'dependencies="3 6 9 12 15 18 24" dependenciesKind="dependent dependent '
                     'dependent dependent dependent dependent dependent"'))
    findings = check_fmu(bad)
    assert [(f.severity, f.rule, f.variable) for f in findings] == \
        [("warning", "interop.parameter-dependency", "Kp[3]")]
    assert cli(bad).returncode == 0
    proc = cli("--strict", bad)
    assert proc.returncode == 1 and "[interop.parameter-dependency]" in proc.stdout


@pytest.mark.parametrize("case, edit, named", [
    # der(x) itself is a local that is no state
    ("local", sub(DER_X, DER_X.replace('"2"', '"2 3"')), "'der(x)' (causality=\"local\")"),
    # y is an output that is no state
    ("output", with_edits(sub("  </ModelVariables>", Y_OUTPUT),
                          sub("</Outputs>", '  <Unknown index="5"/>\n    </Outputs>'),
                          sub("</InitialUnknowns>", '  <Unknown index="5"/>\n    </InitialUnknowns>'),
                          sub(DER_X, DER_X.replace('"2"', '"2 5"'))),
     "'y' (causality=\"output\")"),
    ("calculated parameter", with_edits(
        sub('<ScalarVariable name="k" valueReference="3" causality="parameter" variability='
            '"fixed" initial="exact">\n      <Real start="1"/>', K_CALCULATED),
        sub('<Unknown index="3" dependencies="2 4"/>\n    </InitialUnknowns>',
            '<Unknown index="3" dependencies="2 4"/>\n      <Unknown index="4"/>\n'
            '    </InitialUnknowns>'),
        sub(DER_X, DER_X.replace('"2"', '"2 4"'))),
     "'k' (causality=\"calculatedParameter\")"),
])
def test_other_non_knowns_among_the_dependencies_stay_errors(tmp_path, case, edit, named):
    fmu = source_fmu(tmp_path / "D.fmu", edit)
    findings = beyond_the_source_fmu(fmu)
    # (a calculated parameter is no known of an initial unknown either: the source FMU's x
    # lists k among its initial dependencies, a second error of the same rule)
    assert {(f.severity, f.rule) for f in findings} == {("error", "fmi2.dependencies")}, case
    assert any(f.message.startswith("Derivatives") and f"depends on {named}" in f.message
               for f in findings), [f.message for f in findings]
    assert cli(fmu).returncode == 1


def test_an_unknown_index_among_the_dependencies_stays_an_error(tmp_path):
    fmu = source_fmu(tmp_path / "D.fmu", sub(DER_X, DER_X.replace('"2"', '"2 9"')))
    assert [(f.severity, f.rule) for f in beyond_the_source_fmu(fmu)] == \
        [("error", "fmi2.structure-index")]


# --- files that are not FMUs ---------------------------------------------------------------
def test_bad_files_are_one_error_naming_the_file(tmp_path, fmu_dir):
    (tmp_path / "text.fmu").write_text("not a zip")
    with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
        z.writestr("readme.txt", "no model description")
    edited(fmu_dir / "CdprPid.fmu", tmp_path / "broken.fmu",
                    sub("</fmiModelDescription>", "</fmiModel"))
    (tmp_path / "folder.fmu").mkdir()
    for name, says in [("missing.fmu", "file does not exist"), ("text.fmu", "not a ZIP archive"),
                       ("empty.fmu", "no modelDescription.xml"), ("broken.fmu", "not well-formed"),
                       ("folder.fmu", "is a folder")]:
        findings = check_fmu(tmp_path / name)
        assert [(f.severity, f.rule) for f in findings] == [("error", "fmi2.archive")], name
        assert findings[0].message.startswith(f"{name}: ") and says in findings[0].message
    proc = cli(tmp_path / "missing.fmu", tmp_path / "text.fmu", fmu_dir / "CdprPid.fmu")
    assert proc.returncode == 1 and "Traceback" not in proc.stdout + proc.stderr
    assert proc.stderr == ""


# --- reports ------------------------------------------------------------------------------
def test_text_report_groups_by_fmu_and_severity(fmu_dir, plain_fmu):
    out = cli(fmu_dir / "CdprPid.fmu", plain_fmu).stdout.splitlines()
    start = out.index(f"{plain_fmu}: 2 errors, 1 warning, 6 recommendations")
    assert out[0] == f"{fmu_dir / 'CdprPid.fmu'}: 0 errors, 0 warnings, 0 recommendations"
    assert out[start + 1] == "  errors:" and out[start + 4] == "  warnings:"
    assert out[start + 6] == "  recommendations:"
    assert out[-1] == "failed: 2 FMU(s), 2 errors, 1 warning, 6 recommendations"


def test_json_report(fmu_dir, plain_fmu):
    proc = cli("--json", fmu_dir / "CdprPid.fmu", plain_fmu)
    doc = json.loads(proc.stdout)
    assert proc.returncode == 1 and doc["passed"] is False and doc["strict"] is False
    assert [f["passed"] for f in doc["fmus"]] == [True, False]
    assert doc["fmus"][1]["counts"] == {"error": 2, "warning": 1, "recommendation": 6}
    first = doc["fmus"][1]["findings"][0]
    assert set(first) == {"fmu", "severity", "rule", "section", "message", "variable"}
    assert first["rule"] == "fmi2.causality-variability" and first["variable"] == "k"
    assert set(doc["rules"]) == set(RULES)


def test_junit_report_is_valid_junit_xml(fmu_dir, plain_fmu, tmp_path):
    junit = tmp_path / "report.xml"
    missing = tmp_path / "missing.fmu"
    proc = cli("--junit", junit, fmu_dir / "CdprPid.fmu", plain_fmu, missing)
    assert proc.returncode == 1
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == ["CdprPid.fmu", "Plain.fmu", "missing.fmu"]
    for s in suites:
        cases = s.findall("testcase")
        assert [c.get("name") for c in cases] == list(RULES)  # one test case per rule
        assert int(s.get("tests")) == len(cases)
        assert int(s.get("failures")) == sum(c.find("failure") is not None for c in cases)
        assert int(s.get("skipped")) == sum(c.find("skipped") is not None for c in cases)
        assert all(set(c.attrib) == {"classname", "name"} for c in cases)
        assert all(child.tag in ("failure", "skipped", "system-out") for c in cases for child in c)
    assert int(root.get("tests")) == 3 * len(RULES)
    assert int(root.get("failures")) == sum(int(s.get("failures")) for s in suites)
    pid, plain, gone = suites
    assert pid.get("failures") == "0" and pid.find("testcase/failure") is None
    failed = {c.get("name"): c.find("failure") for c in plain.findall("testcase")
              if c.find("failure") is not None}
    assert set(failed) == {"fmi2.causality-variability", "fmi2.initial-unknowns"}
    assert failed["fmi2.initial-unknowns"].get("type") == "error"
    assert "'y'" in failed["fmi2.initial-unknowns"].get("message")
    # recommendations do not fail without --strict: they are the test case's output
    unit = next(c for c in plain.findall("testcase") if c.get("name") == "house.unit")
    assert unit.find("failure") is None and "has no unit" in unit.find("system-out").text
    assert [c.get("name") for c in gone.findall("testcase") if c.find("failure") is not None] \
        == ["fmi2.archive"]
    assert int(gone.get("skipped")) == len(RULES) - 1
    cli("--strict", "--junit", junit, plain_fmu)
    strict = ET.parse(junit).getroot().find("testsuite")
    assert {c.get("name") for c in strict.findall("testcase") if c.find("failure") is not None} \
        == {"fmi2.causality-variability", "fmi2.initial-unknowns", "interop.default-experiment",
            "house.unit", "house.description"}


def test_cli_error_for_an_unwritable_junit_file_is_one_line(fmu_dir, tmp_path):
    proc = cli("--junit", tmp_path / "no" / "such" / "dir" / "r.xml", fmu_dir / "CdprPid.fmu")
    assert proc.returncode == 1 and proc.stderr.startswith("error: ")
    assert proc.stderr.count("\n") == 1


def test_help_lists_the_options():
    out = cli("--help").stdout
    for option in ("--strict", "--json", "--junit FILE"):
        assert option in out


# --- the rule tables: written from the registry into docs/compliance.md, and --list-rules ------
DOCS_PAGE = REPO / "docs" / "compliance.md"


def test_docs_page_lists_every_rule_with_its_severity_and_section():
    page = DOCS_PAGE.read_text()
    for r in RULES.values():
        assert f"| `{r.id}` | {r.severity} | {r.section} | {r.summary} |" in page, r.id


def test_docs_page_rule_tables_are_current():
    from orchestrator.compliance import rule_tables
    assert rule_tables.stale_blocks(DOCS_PAGE.read_text()) == [], \
        "run: python -m orchestrator.compliance.rule_tables docs/compliance.md"


def test_list_rules_prints_the_tables_of_the_docs_page():
    proc = cli("--list-rules")
    assert proc.returncode == 0 and proc.stderr == ""
    page = DOCS_PAGE.read_text()
    tables = [line for line in proc.stdout.splitlines() if line.startswith("|")]
    from orchestrator.compliance.checks import CHECKS, RULES as EXERCISE_RULES
    rows = sum(len(versions) for versions in CHECKS.values())  # a row per check and FMI version
    assert len(tables) == 3 * 2 + len(RULES) + rows + len(EXERCISE_RULES)
    assert all(line in page for line in tables)
    for r in RULES.values():
        assert f"| `{r.id}` | {r.severity} | {r.section} | {r.summary} |" in proc.stdout


def test_the_docs_build_step_rewrites_a_stale_table(tmp_path):
    from orchestrator.compliance import rule_tables
    page = tmp_path / "page.md"
    stale = DOCS_PAGE.read_text().replace("| `fmi2.version` | error |", "| `fmi2.version` | warning |")
    page.write_text(stale)
    assert rule_tables.stale_blocks(stale) == ["static-rules"]
    assert rule_tables.main([str(page)]) == 0
    assert page.read_text() == DOCS_PAGE.read_text()
    bare = tmp_path / "bare.md"
    bare.write_text("# no marked block\n")
    assert rule_tables.main([str(bare)]) == 1 and bare.read_text() == "# no marked block\n"


def test_check_without_fmus_is_a_usage_error():
    proc = cli()
    assert proc.returncode == 2 and "required: fmu (or --list-rules)" in proc.stderr
