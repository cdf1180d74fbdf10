"""The compliance checker on the FMI 2.0 Reference FMUs that the FMI project maintains
(the folder shared/reference-fmus beside the clone; the tests skip where it is absent): what the
README and docs/compliance.md say of them."""
from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference-fmus"
NAMES = ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol")
pytestmark = pytest.mark.skipif(not all((REFERENCE / f"{n}.fmu").is_file() for n in NAMES),
                                reason=f"the FMI 2.0 Reference FMUs are not in {REFERENCE}")


@pytest.fixture(scope="module")
def checked():
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "check", "--exercise",
                           "--quiet", "--json", *(str(REFERENCE / f"{n}.fmu") for n in NAMES)],
                          capture_output=True, text=True, timeout=600)
    return proc.returncode, json.loads(proc.stdout)


def test_check_exercise_passes_them_with_the_documented_warnings(checked):
    code, doc = checked
    assert code == 0 and doc["passed"]
    static = [f for fmu in doc["fmus"] for f in fmu["findings"] if f["severity"] != "recommendation"]
    assert [(f["fmu"], f["severity"], f["rule"]) for f in static] == [
        ("BouncingBall.fmu", "warning", "interop.parameter-dependency")]
    dynamic = [f for fmu in doc["exercise"] for c in fmu["checks"] for f in c["findings"]]
    assert not [f for f in dynamic if f["severity"] == "error"]
    by_rule = Counter(f["rule"] for f in dynamic if f["severity"] == "warning")
    # each FMU: random state bytes taken, NaN start, stop and tolerance taken (3); Feedthrough
    # passes NaN and +-inf on from its two Real inputs
    assert by_rule["exercise.state-bytes-content"] == 6
    assert by_rule["exercise.setup-finite"] == 18
    assert sum(by_rule.values()) == 30, by_rule
