"""cdpr-cosim check on FMI 3.0 FMUs: the eight FMI 3.0 Reference FMUs pass, static and with
--exercise (the folder shared/reference-fmus/3.0 beside the clone, or CDPR_REFERENCE_FMUS; the
tests skip where it is absent), and planted defects in a copy of one fail exactly their rules."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from orchestrator.compliance import RULES, check_fmu

REFERENCE3 = Path(os.environ.get("CDPR_REFERENCE_FMUS", Path(__file__).resolve().parents[2] /
                                 "shared" / "reference-fmus")) / "3.0"
NAMES = ("BouncingBall", "Clocks", "Dahlquist", "Feedthrough", "Resource", "Stair",
         "StateSpace", "VanDerPol")
pytestmark = pytest.mark.skipif(not all((REFERENCE3 / f"{n}.fmu").is_file() for n in NAMES),
                                reason=f"the FMI 3.0 Reference FMUs are not in {REFERENCE3}")


def test_every_fmi3_rule_cites_fmi_3():
    fmi3 = [r for r in RULES.values() if r.id.startswith("fmi3.")]
    assert len(fmi3) >= 10
    assert all(r.section.startswith("FMI 3.0 §") for r in fmi3), fmi3


def test_the_reference_fmus_pass_the_static_rules():
    for name in NAMES:
        findings = [f for f in check_fmu(REFERENCE3 / f"{name}.fmu") if f.severity != "recommendation"]
        expected = [("warning", "interop.fmi3-cosimulation")] if name == "Clocks" else []
        assert [(f.severity, f.rule) for f in findings] == expected, (name, findings)


def test_check_exercise_passes_them():
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "check", "--exercise",
                           "--quiet", "--json", *(str(REFERENCE3 / f"{n}.fmu") for n in NAMES)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout)
    outcomes = {(fmu["fmu"].rsplit("/", 1)[-1], c["check"]): c["outcome"]
                for fmu in doc["exercise"] for c in fmu["checks"]}
    notes = {(fmu["fmu"].rsplit("/", 1)[-1], c["check"]): c["note"]
             for fmu in doc["exercise"] for c in fmu["checks"]}
    for name in NAMES:
        for check in ("exercise.life-cycle", "exercise.reset", "exercise.state",
                      "exercise.serialize", "exercise.interleaved", "exercise.corrupt-state",
                      "exercise.value-references", "exercise.setup-arguments",
                      "exercise.call-order", "exercise.random"):
            assert outcomes[(f"{name}.fmu", check)] == ("skip" if name == "Clocks" else "pass")
    # every check of the registry runs on an FMI 3.0 co-simulation FMU: none is left out
    assert not [k for k, note in notes.items() if "not exercised for FMI 3.0" in note]
    # Feedthrough's inputs reach its outputs: non-finite and dependencies are exercised there
    for check in ("exercise.non-finite", "exercise.dependencies"):
        assert outcomes[("Feedthrough.fmu", check)] == "pass"


def _planted(tmp_path, name, edit) -> Path:
    """A copy of a Reference FMU whose modelDescription.xml ``edit`` rewrote."""
    src, out = REFERENCE3 / f"{name}.fmu", tmp_path / f"{name}.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return out


@pytest.mark.parametrize("rule, edit", [
    ("fmi3.instantiation-token",
     lambda x: x.replace('instantiationToken="{221063D2-EF4A-45FE-B954-B5BFEEA9A59B}"',
                         'instantiationToken=" "')),
    ("fmi3.independent", lambda x: x.replace('causality="independent"', 'causality="local"')),
    ("fmi3.vr-unique", lambda x: x.replace(
        '</ModelVariables>', '<Float64 name="k2" valueReference="3" causality="local" '
        'variability="continuous" initial="calculated"/></ModelVariables>')),
    ("fmi3.causality-variability",
     lambda x: x.replace('name="k" valueReference="3" causality="parameter" variability="fixed"',
                         'name="k" valueReference="3" causality="parameter" variability="continuous"')),
    ("fmi3.unit-declared", lambda x: x.replace('name="k" valueReference="3"',
                                               'name="k" unit="furlong" valueReference="3"')),
    ("fmi3.outputs", lambda x: x.replace('<Output valueReference="1" dependencies=""/>', '')),
    ("fmi3.structure-references",
     lambda x: x.replace('<InitialUnknown valueReference="2"', '<InitialUnknown valueReference="77"')),
    ("fmi3.model-identifier", lambda x: x.replace('<CoSimulation\n    modelIdentifier="Dahlquist"',
                                                  '<CoSimulation\n    modelIdentifier="Other"')),
])
def test_a_planted_defect_fails_exactly_its_rule(tmp_path, rule, edit):
    fmu = _planted(tmp_path, "Dahlquist", edit)
    text = zipfile.ZipFile(fmu).read("modelDescription.xml").decode()
    original = zipfile.ZipFile(REFERENCE3 / "Dahlquist.fmu").read("modelDescription.xml").decode()
    assert text != original, "the edit did not apply"
    errors = {f.rule for f in check_fmu(fmu) if f.severity == "error"}
    assert rule in errors and errors <= {rule, "fmi3.schema", "fmpy.validation"}, errors


def test_a_planted_undeclared_dependency_fails_exactly_the_dependencies_check(tmp_path):
    # Float64_continuous_output (vr 8) follows Float64_continuous_input (vr 7); the planted
    # list says it depends on nothing
    fmu = _planted(tmp_path, "Feedthrough", lambda x: x.replace(
        '<Output valueReference="8" dependencies="7" dependenciesKind="constant"/>',
        '<Output valueReference="8" dependencies=""/>'))
    from orchestrator.compliance.exercise import exercise_fmu
    results = exercise_fmu(fmu, sequences=2)
    assert {r.check for r in results if r.outcome == "fail"} == {"exercise.dependencies"}
    [dep] = [r for r in results if r.check == "exercise.dependencies"]
    first = dep.findings[0]
    assert (first.rule, first.severity) == ("exercise.fmi3-undeclared-dependency", "error")
    assert first.section == "FMI 3.0 §2.4.8"
    assert "Float64_continuous_input set alone" in first.message
    assert "does not list Float64_continuous_input among the dependencies of " \
           "Float64_continuous_output" in first.message
