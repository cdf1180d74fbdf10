"""``cdpr-cosim check --exercise`` on an FMI 3.0 FMU of the tests' own: a first-order lag in C
(:mod:`c_fmu3_lag`), compiled with gcc against fmpy's FMI 3.0 headers. Well behaved, it passes
every check strictly; compiled with one planted defect, exactly the checks that defect violates
fail (an error) or warn (robustness only), each finding by the FMI 3.0 rule it rests on, as
tests/test_exercise.py shows for FMI 2.0.
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import fmpy
import pytest

from orchestrator.compliance import check_fmu
from orchestrator.compliance.exercise import CHECKS, RULES, exercise_fmu
from orchestrator.compliance.checks import rules_of
from c_fmu3_lag import C_SOURCE, HEADERS, _TYPEDEF, build_lag3

REPO = Path(__file__).resolve().parents[1]
#: The checks the FMI 3.0 exercise runs, by short name.
FMI3_CHECKS = {c.removeprefix("exercise.") for c, versions in CHECKS.items() if 3 in versions}
#: Random sequences per run: enough for CRASH_RESET_STATE's sequence (get a state, reset, set
#: it), which seed 0 first draws in sequence 5.
SEQUENCES = 6

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or fmpy.platform != "linux64",
                                reason="needs gcc on linux64")


def cli(*args, timeout=600, cwd=REPO):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "check", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def lag3_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lag3")


@pytest.fixture(scope="module")
def good_lag3(lag3_dir):
    return build_lag3(lag3_dir)


def failing(results):
    return {r.check.removeprefix("exercise.") for r in results if r.outcome == "fail"}


def warned(results):
    """The checks that passed with findings: warnings only."""
    return {r.check.removeprefix("exercise.") for r in results
            if r.outcome == "pass" and r.findings}


# --- the well-behaved C FMU -----------------------------------------------------------------
def test_the_lag_exports_every_function_of_the_header(good_lag3, lag3_dir):
    # FMI 3.0 §2.5: every function of fmi3Functions.h, supported or not
    declared = {name for _ret, name, _params in
                _TYPEDEF.findall((HEADERS / "fmi3FunctionTypes.h").read_text())}
    assert len(declared) > 70
    lib = ctypes.CDLL(str(lag3_dir / "Lag3_good.so"))
    assert [n for n in sorted(declared) if not hasattr(lib, n)] == []


def test_good_fmi3_lag_passes_every_check_strictly(good_lag3):
    assert check_fmu(good_lag3) == []  # clean by the static FMI 3.0 rules
    proc = cli("--exercise", "--strict", "--json", "--sequences", SEQUENCES, good_lag3)
    assert proc.returncode == 0, proc.stdout[-3000:]
    [ex] = json.loads(proc.stdout)["exercise"]
    assert [c["check"] for c in ex["checks"]] == list(CHECKS)
    assert {c["check"]: c["outcome"] for c in ex["checks"]} == {c: "pass" for c in CHECKS}
    assert all(c["findings"] == [] for c in ex["checks"])
    proc = cli("--exercise", "--strict", "--sequences", SEQUENCES, good_lag3)
    assert proc.stdout.rstrip().endswith(f"exercise passed: 1 FMU(s), checks {len(CHECKS)} "
                                         "passed, 0 failed, 0 skipped; 0 errors, 0 warnings "
                                         "(strict: warnings fail too)"), proc.stdout[-2000:]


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
    # the second instance is the first: entering initialization finds it initialized and
    # refuses, a legal call failing (an error); the serialize check also runs a second instance
    # (deserialized into while the first lives: the first's fmi3Terminate is then refused)
    Planted("GLOBAL_STATE", {"interleaved", "serialize"}, set(), "interleaved",
            "exercise.fmi3-legal-call", "error",
            "two interleaved instances: fmi3EnterInitializationMode returned fmi3Error"),
    # a new instance starts where the last one freed ended: the second life cycle in the
    # process, and the instance run alone after two interleaved, differ (an error)
    Planted("REMEMBER_LAST", {"life-cycle", "interleaved"}, set(), "life-cycle",
            "exercise.fmi3-independent-instances", "error",
            "life cycle twice: the second life cycle differs: after step 1 output y is 0.1 then"),
    # a reset that keeps the output: an error
    Planted("BAD_RESET", {"reset"}, set(), "reset", "exercise.fmi3-reset-restores", "error",
            "after fmi3Reset the outputs differ: after step 1 output y is 0.1 then"),
    # a restored state that does not restore: an error; the deserialized state is set through
    # the same leaky fmi3SetFMUState
    Planted("LEAKY_STATE", {"state", "serialize"}, set(), "state",
            "exercise.fmi3-state-restores", "error",
            "after fmi3SetFMUState the outputs differ: after step 1 output y is"),
    # the bytes lose the output's precision: what is deserialized, in the same instance or a
    # fresh one, is not the state (an error); fmi3GetFMUState/fmi3SetFMUState are exact
    Planted("LOSSY_SERIALIZE", {"serialize"}, set(), "serialize",
            "exercise.fmi3-state-restores", "error",
            "after fmi3DeserializeFMUState the outputs differ: after step 1 output y is 0.271 "
            "then 0.2709999978542328"),
    # taking any bytes is robustness only (FMI 3.0 prescribes no check of foreign bytes): a
    # warning; its own bytes it reads right, so the serialize check passes
    Planted("LAX_DESERIALIZE", set(), {"corrupt-state"}, "corrupt-state",
            "exercise.fmi3-state-bytes-length", "warning",
            "fmi3DeserializeFMUState with the first 26 of 52 bytes: returned fmi3OK, expected "
            "fmi3Error"),
    # checking the length only (as the Reference FMUs do): random bytes of that length are
    # taken, a warning
    Planted("SIZE_ONLY_DESERIALIZE", set(), {"corrupt-state"}, "corrupt-state",
            "exercise.fmi3-state-bytes-content", "warning",
            "fmi3DeserializeFMUState with 52 random bytes (seed 0): returned fmi3OK, expected "
            "fmi3Error"),
    # refusing foreign bytes is right, but with fmi3Discard, a status FMI 3.0 §2.2.3 does not
    # allow fmi3DeserializeFMUState: an error
    Planted("DISCARD_FOREIGN", {"corrupt-state"}, set(), "corrupt-state",
            "exercise.fmi3-allowed-status", "error",
            "fmi3DeserializeFMUState with the first 26 of 52 bytes: fmi3DeserializeFMUState "
            "returned fmi3Discard, which only fmi3Set<type>, fmi3DoStep and the initialization "
            "mode functions may return"),
    # fmi3OK where FMI 3.0 §2.3.7 demands fmi3Error: an error
    Planted("LAX_VR", {"value-references"}, set(), "value-references",
            "exercise.fmi3-invalid-vr", "error",
            "fmi3GetFloat64 with unknown value reference 99999: fmi3GetFloat64 returned fmi3OK, "
            "expected fmi3Error"),
    # a NaN stop time taken with fmi3OK: robustness only, a warning
    Planted("NAN_STOP", set(), {"setup-arguments"}, "setup-arguments",
            "exercise.fmi3-setup-finite", "warning",
            "fmi3EnterInitializationMode with a NaN stopTime (stopTimeDefined): returned fmi3OK, "
            "expected fmi3Error"),
    # fmi3OK for a step the state machine forbids: an error
    Planted("STEP_BEFORE_INIT", {"call-order"}, set(), "call-order",
            "exercise.fmi3-illegal-call", "error",
            "fmi3DoStep before initialization: returned fmi3OK, expected fmi3Error"),
    # FMI 3.0 does not oblige an FMU to refuse a non-finite input: a warning only
    Planted("NAN_SILENT", set(), {"non-finite"}, "non-finite",
            "exercise.fmi3-non-finite-output", "warning",
            "nan into u: output y is not finite and every call returned fmi3OK"),
    # fmi3Fatal ends every instance where fmi3Error would do: a warning
    Planted("NAN_FATAL", set(), {"non-finite"}, "non-finite",
            "exercise.fmi3-non-finite-fatal", "warning",
            "nan into u: returned fmi3Fatal, which ends every instance of the FMU"),
    # an output that follows an input at once, with no dependency on it in either list
    # (InitialUnknown, in initialization mode, is checked first): an error
    Planted("SET_FEEDTHROUGH", {"dependencies"}, set(), "dependencies",
            "exercise.fmi3-undeclared-dependency", "error",
            "InitialUnknowns: u set alone: 1.001 instead of 1.0 in initialization mode changed y "
            "from 0.0 to 1.001, but InitialUnknowns does not list u among the dependencies of y"),
    # fmi3Error for a step size the FMU declares it handles (canHandleVariableCommunication-
    # StepSize): a legal call failing, an error, which only the random sequences vary
    Planted("STEP_SIZE_ERROR", {"random"}, set(), "random", "exercise.fmi3-legal-call", "error",
            "random sequence 1 of 6 (seed 0): fmi3DoStep returned fmi3Error"),
    # a crash after one call sequence only (get a state, reset, set the state), which no other
    # check makes: a crash is an error whatever the check
    Planted("CRASH_RESET_STATE", {"random"}, set(), "random", "exercise.crash", "error",
            "random sequence 5 of 6 (seed 0): crashed with signal 11 (SIGSEGV) in "
            "fmi3SetFMUState(c5, state)"),
]


def test_every_fmi3_check_has_a_planted_defect_and_every_macro_is_documented():
    assert {d.planted for d in DEFECTS} == FMI3_CHECKS
    assert len(FMI3_CHECKS) == 12
    for d in DEFECTS:
        assert f" *   {d.macro} " in C_SOURCE, d.macro


@pytest.mark.parametrize("d", DEFECTS, ids=[d.macro for d in DEFECTS])
def test_planted_defect_fails_or_warns_exactly_its_checks(lag3_dir, d):
    results = exercise_fmu(build_lag3(lag3_dir, d.macro), timeout=20, sequences=SEQUENCES)
    assert failing(results) == d.fails
    assert warned(results) == d.warns
    assert not [r for r in results if r.outcome == "skip"]
    first = next(r for r in results if r.check == f"exercise.{d.planted}")
    finding = first.findings[0]
    assert d.fragment in finding.message
    assert (finding.rule, finding.severity) == (d.rule, d.severity)
    # every finding rests on a rule its check declares for FMI 3.0, with that rule's severity
    # and source
    for r in results:
        for f in r.findings:
            assert f.rule in rules_of(r.check, 3), (r.check, f.rule)
            assert (f.severity, f.section) == (RULES[f.rule].severity, RULES[f.rule].section)
    # the reproducer is the call sequence from a fresh instance
    assert finding.reproducer.startswith('fmi3InstantiateCoSimulation("c')
