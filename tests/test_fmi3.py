"""The FMI 3.0 FMUs: their model descriptions, the front end's FMI 3.0 face, and equality with the
FMI 2.0 builds (issue 29, items 1-3)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

NAMES = ("CdprReference", "CdprPid", "CdprPlant", "CdprEstimator", "CdprCablePlant")
REPO = Path(__file__).resolve().parents[1]


def _fmi3(fmu_dir, name):
    return fmu_dir / "fmi3" / f"{name}.fmu"


def _xml(fmu):
    with zipfile.ZipFile(fmu) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_fmus_pass_fmpys_validation(fmu_dir, name):
    fmu = _fmi3(fmu_dir, name)
    assert fmu.is_file(), f"no {fmu}"
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        assert f"binaries/x86_64-linux/{name}.so" in z.namelist()
        assert not any(n.startswith("binaries/linux64/") for n in z.namelist())


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_description_tells_what_the_fmi2_one_does(fmu_dir, name):
    """Compared with the FMI 2.0 description: the same variables (name, value reference,
    causality, variability, start, unit), one independent `time` more, and the same
    dependencies, FMI 2.0's indices read as value references."""
    root2, root3 = _xml(fmu_dir / f"{name}.fmu"), _xml(_fmi3(fmu_dir, name))
    assert root3.get("fmiVersion") == "3.0"
    assert root3.get("instantiationToken") == root2.get("guid")
    cs = root3.find("CoSimulation")
    assert cs.get("modelIdentifier") == name and cs.get("hasEventMode") == "false"
    variables = list(root3.find("ModelVariables"))
    independent = [v for v in variables if v.get("causality") == "independent"]
    assert [(v.tag, v.get("name")) for v in independent] == [("Float64", "time")]
    vrs = [v.get("valueReference") for v in variables]
    assert len(vrs) == len(set(vrs))
    tags = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration"}
    by_name = {v.get("name"): v for v in variables}
    fmi2 = list(root2.find("ModelVariables"))
    for sv in fmi2:
        v, typed = by_name[sv.get("name")], sv[0]
        assert v.tag == tags[typed.tag]
        for key in ("valueReference", "causality", "description"):
            assert v.get(key) == sv.get(key), (sv.get("name"), key)
        for key in ("start", "unit", "min", "max", "declaredType"):
            assert v.get(key) == typed.get(key), (sv.get("name"), key)
    vr_of_index = {str(i): sv.get("valueReference") for i, sv in enumerate(fmi2, start=1)}
    for where, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        expected = [(vr_of_index[u.get("index")],
                     [vr_of_index[d] for d in u.get("dependencies", "").split()])
                    for u in root2.find(f"ModelStructure/{where}")]
        got = [(u.get("valueReference"), u.get("dependencies", "").split())
               for u in root3.find("ModelStructure").iter(tag)]
        assert got == expected and got, where
    units = {u.get("name") for u in root3.find("UnitDefinitions")}
    assert {v.get("unit") for v in variables if v.get("unit")} <= units
    assert root3.find("DefaultExperiment").attrib == root2.find("DefaultExperiment").attrib


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_fmus_run_as_the_fmi2_ones_bit_for_bit(fmu_dir, name):
    """fmpy's own master, alone, for 1 s: every recorded output equals the FMI 2.0 build's."""
    result2 = simulate_fmu(str(fmu_dir / f"{name}.fmu"), stop_time=1.0)
    result3 = simulate_fmu(str(_fmi3(fmu_dir, name)), stop_time=1.0)
    assert result3.dtype.names == result2.dtype.names and len(result3) == len(result2) > 100
    for column in result2.dtype.names:
        assert np.array_equal(result3[column], result2[column]), column


#: Run by a child (so that a function that aborted would not take pytest with it): the FMI 3.0
#: functions of argv[1] through ctypes, on an instance of the FMU unzipped in argv[2]; prints
#: JSON of what each returned and logged.
_CHILD = r"""
import ctypes, json, math, sys
lib = ctypes.CDLL(sys.argv[1])
resources, token = sys.argv[2], sys.argv[3]
time_vr, enum_vr, int_vr = int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
out, log = {}, []
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
logger = LOG(lambda env, status, category, message: log.append(message.decode()))
lib.fmi3InstantiateCoSimulation.restype = ctypes.c_void_p
lib.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p] * 3 + [ctypes.c_bool] * 4 + [
    ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p, LOG, ctypes.c_void_p]
def instantiate(token=token, event=False, early=False):
    return lib.fmi3InstantiateCoSimulation(b"i", token.encode(), resources.encode(), False, False,
                                           event, early, None, 0, None, logger, None)
def refusal(**kw):
    del log[:]
    return [instantiate(**kw), list(log)]
out["event"] = refusal(event=True)
out["early"] = refusal(early=True)
out["token"] = refusal(token="not-the-token")
V = ctypes.c_void_p
def instance():
    c = V(instantiate())
    assert lib.fmi3EnterInitializationMode(c, False, ctypes.c_double(0), ctypes.c_double(0.0),
                                           False, ctypes.c_double(0)) == 0
    assert lib.fmi3ExitInitializationMode(c) == 0
    return c
c = instance()
flags = [ctypes.c_bool(True) for _ in range(3)]
last = ctypes.c_double(math.nan)
out["step"] = [lib.fmi3DoStep(c, ctypes.c_double(0.0), ctypes.c_double(1e-3), False,
                              *map(ctypes.byref, flags), ctypes.byref(last)),
               [f.value for f in flags], last.value]
vr = (ctypes.c_uint32 * 1)(time_vr)
t = (ctypes.c_double * 1)()
out["time"] = [lib.fmi3GetFloat64(c, vr, 1, t, 1), t[0]]
if enum_vr >= 0:
    e = (ctypes.c_int64 * 1)(-1)
    out["enum64"] = [lib.fmi3GetInt64(c, (ctypes.c_uint32 * 1)(enum_vr), 1, e, 1), e[0]]
    i = (ctypes.c_int32 * 1)()
    del log[:]
    out["enum32"] = [lib.fmi3GetInt32(c, (ctypes.c_uint32 * 1)(enum_vr), 1, i, 1), list(log)]
    lib.fmi3FreeInstance(c)
    c = instance()
# an FMU state survives serialize/deserialize into a fresh instance
state, size = V(), ctypes.c_size_t()
assert lib.fmi3GetFMUState(c, ctypes.byref(state)) == 0
assert lib.fmi3SerializedFMUStateSize(c, state, ctypes.byref(size)) == 0
data = (ctypes.c_uint8 * size.value)()
assert lib.fmi3SerializeFMUState(c, state, data, size) == 0
fresh = instance()
copied = V()
out["deserialize"] = lib.fmi3DeserializeFMUState(fresh, data, size, ctypes.byref(copied))
out["set"] = lib.fmi3SetFMUState(fresh, copied)
n = int(sys.argv[7])
outs = (ctypes.c_uint32 * n)(*map(int, sys.argv[8:8 + n]))
values = []
for inst in (c, fresh):
    for k in range(5):
        lib.fmi3DoStep(inst, ctypes.c_double(1e-3 * (k + 1)), ctypes.c_double(1e-3), False,
                       *map(ctypes.byref, flags), ctypes.byref(last))
    got = (ctypes.c_double * n)()
    assert lib.fmi3GetFloat64(inst, outs, n, got, n) == 0
    values.append(list(got))
out["after_restore"] = values
lib.fmi3FreeFMUState(c, ctypes.byref(state))
lib.fmi3FreeInstance(fresh)
unsupported = {}
for name in sys.argv[8 + n:]:
    lib.fmi3FreeInstance(c)
    c = instance()
    del log[:]
    status = getattr(lib, name)(c, *([None] * 9))
    unsupported[name] = [status, list(log)]
out["unsupported"] = unsupported
lib.fmi3FreeInstance(c)
print(json.dumps(out))
"""

#: The fmi3 functions of capabilities our FMUs do not declare (all but instantiation).
UNSUPPORTED = ("fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3UpdateDiscreteStates",
               "fmi3EvaluateDiscreteStates", "fmi3EnterConfigurationMode",
               "fmi3ExitConfigurationMode", "fmi3GetNumberOfVariableDependencies",
               "fmi3GetVariableDependencies", "fmi3GetDirectionalDerivative",
               "fmi3GetAdjointDerivative", "fmi3GetOutputDerivatives", "fmi3GetIntervalDecimal",
               "fmi3GetIntervalFraction", "fmi3GetShiftDecimal", "fmi3GetShiftFraction",
               "fmi3SetIntervalDecimal", "fmi3SetIntervalFraction", "fmi3SetShiftDecimal",
               "fmi3SetShiftFraction", "fmi3ActivateModelPartition",
               "fmi3EnterContinuousTimeMode", "fmi3CompletedIntegratorStep", "fmi3SetTime",
               "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
               "fmi3GetEventIndicators", "fmi3GetContinuousStates",
               "fmi3GetNominalsOfContinuousStates", "fmi3GetNumberOfEventIndicators",
               "fmi3GetNumberOfContinuousStates", "fmi3GetClock", "fmi3SetClock",
               "fmi3GetFloat32", "fmi3SetUInt64", "fmi3GetBinary", "fmi3SetBinary")


def _exercise(fmu_dir, tmp_path, name):
    fmu = _fmi3(fmu_dir, name)
    folder = tmp_path / name
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    root = _xml(fmu)
    variables = list(root.find("ModelVariables"))
    vr = {v.get("name"): v.get("valueReference") for v in variables}
    enum = next((v.get("valueReference") for v in variables if v.tag == "Enumeration"), "-1")
    integer = next((v.get("valueReference") for v in variables if v.tag == "Int32"), "-1")
    outputs = [v.get("valueReference") for v in variables
               if v.get("causality") == "output" and v.tag == "Float64"]
    proc = subprocess.run([sys.executable, "-c", _CHILD,
                           str(folder / "binaries" / "x86_64-linux" / f"{name}.so"),
                           str(folder / "resources"), root.get("instantiationToken"), vr["time"],
                           enum, integer, str(len(outputs)), *outputs, *UNSUPPORTED],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_fmi3_face_through_ctypes(fmu_dir, tmp_path):
    """Instantiation refuses event mode, early return and a wrong token; fmi3DoStep sets its
    four outputs; `time` is the communication point; an Enumeration is an Int64 (and not an
    Int32); an FMU state, serialized, restores a fresh instance to the same outputs; every
    function of an undeclared capability returns fmi3Error, naming itself, and none aborts."""
    out = _exercise(fmu_dir, tmp_path, "CdprReference")
    for key, words in (("event", "eventModeUsed"), ("early", "earlyReturnAllowed"),
                       ("token", "not this FMU's")):
        instance, log = out[key]
        assert instance is None and len(log) == 1, (key, log)
        assert log[0].startswith("fmi3InstantiateCoSimulation refused") and words in log[0], log
    assert out["step"] == [0, [False, False, False], 1e-3]
    assert out["time"] == [0, 1e-3]
    assert out["enum64"] == [0, 0]  # the start item of `model`
    status, log = out["enum32"]
    assert status == 3 and "fmi3GetInt32" in log[0] and "Enumeration" in log[0], log
    assert out["deserialize"] == 0 and out["set"] == 0
    original, restored = out["after_restore"]
    assert original == restored and original
    assert set(out["unsupported"]) == set(UNSUPPORTED)
    for name, (status, log) in out["unsupported"].items():
        assert status == 3 and len(log) == 1 and log[0].startswith(f"{name} refused"), (name, log)


def test_every_function_of_fmi3functions_h_is_exported(fmu_dir, tmp_path):
    import fmpy
    header = (Path(fmpy.__file__).parent / "c-code" / "fmi3Functions.h").read_text()
    declared = set(re.findall(r"^FMI3_Export\s+\w+TYPE\s+(fmi3\w+);", header, flags=re.M))
    assert len(declared) > 70
    with zipfile.ZipFile(_fmi3(fmu_dir, "CdprPid")) as z:
        so = tmp_path / "CdprPid.so"
        so.write_bytes(z.read("binaries/x86_64-linux/CdprPid.so"))
    proc = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True)
    exported = set(re.findall(r" T (fmi3\w+)$", proc.stdout, flags=re.M))
    assert declared - exported == set()


def test_build_fmi_3_builds_fmi3_only(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "components.build", "--out", str(tmp_path),
                           "--fmi", "3"], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == []
    assert sorted(p.stem for p in (tmp_path / "fmi3").glob("*.fmu")) == sorted(NAMES)


def test_build_refuses_an_unknown_fmi_version():
    from components.build import BuildError, build_fmus
    with pytest.raises(BuildError, match=r"--fmi '4': allowed are 2, 3, both"):
        build_fmus("unused", fmi="4")
