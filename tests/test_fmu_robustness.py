"""The built FMUs against illegal and careless call sequences, judged by the FMI 2.0 standard.

Every case runs in its own Python process, so that a crash shows as a signal instead of
taking the test session down, and a hang as a time-out: a function of
:mod:`fmu_robustness_cases`, run with ``python -m``, drives the FMU through fmpy's FMU2Slave
and prints its findings as JSON on the last line.

What FMI 2.0 prescribes, and what each case checks:
- a value reference must be one of the FMU's variables of the function's type (§2.1.7): any
  other is refused with fmi2Error, and nothing of that call is applied;
- the co-simulation state machine (§4.2.4): a call not allowed in the current state is
  refused with fmi2Error; the error state is left with fmi2Reset or fmi2SetFMUstate;
- fmi2DeSerializeFMUstate of bytes that are not a state of this FMU is refused (fmi2Error);
- the logger's message is a format string (§2.1.5): an instance name or value with '%' in it
  must not become a format directive;
- with debug logging on and the category logAll, every message passes; errors always do;
- an FMI call returns: no step may take unbounded time.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmu_robustness_cases import ILLEGAL
from orchestrator.fmi_status import DISCARD, ERROR

NAMES = ("CdprReference", "CdprPid", "CdprPlant", "CdprCablePlant")
HERE = Path(__file__).resolve().parent


def case_command(paths, case: str, *args) -> list[str]:
    """The command that runs ``case`` of :mod:`fmu_robustness_cases` in a fresh interpreter."""
    return [sys.executable, "-m", "fmu_robustness_cases", case,
            json.dumps({k: str(v) for k, v in paths.items()}), *args]


def run_case(paths, case: str, *args, timeout: float = 120.0):
    """Run ``case`` in a fresh interpreter; return (result, stdout)."""
    proc = subprocess.run(case_command(paths, case, *args), capture_output=True, text=True,
                          timeout=timeout, cwd=HERE)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, proc.stdout[-3000:]
    return json.loads(lines[-1][len("RESULT "):]), proc.stdout


@pytest.fixture(scope="module")
def paths(fmu_dir):
    return {n: fmu_dir / f"{n}.fmu" for n in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_wrong_value_references_are_errors_and_the_host_survives(paths, name):
    result, out = run_case(paths, "wrong_value_references", name)
    assert set(result["statuses"].values()) == {ERROR}, result["statuses"]
    assert result["fine"] == 0  # fmi2Reset left the error state: the instance works again
    assert "is not a Integer variable of this FMU" in out or "is not a Boolean variable" in out


def test_an_error_names_the_call_the_variable_and_the_state(paths):
    result, out = run_case(paths, "error_names_the_call")
    assert result == [ERROR, ERROR]
    assert "fmi2GetInteger refused in state 'step complete': value reference" in out
    assert "is the Real variable 'zeta_m[1]', not a Integer" in out
    assert "fmi2SetReal refused in state 'instantiated': 'zeta_m[1]'" in out
    assert "an output cannot be set" in out


@pytest.mark.parametrize("name", NAMES)
def test_corrupt_or_foreign_state_bytes_are_errors(paths, name):
    result, _ = run_case(paths, "corrupt_or_foreign_state", name)
    assert result["statuses"] == {k: ERROR for k in result["statuses"]}, result
    assert len(result["statuses"]) == 6 and result["ok"] == 0


@pytest.mark.parametrize("name", NAMES)
def test_a_rechecksummed_frame_around_foreign_bytes_is_refused(paths, name):
    """Bytes that pass every check of the frame (magic, GUID, length, checksum rebuilt) around a
    payload the slave cannot decode (b"garbage!", zeros, half a payload): fmi2DeSerializeFMUstate
    decodes them at once and returns fmi2Error, into a new state and over one made before, whose
    content stays (restoring it is fmi2OK); the instance's values are as they were."""
    result, out = run_case(paths, "rechecksummed_foreign_state", name)
    assert result["frame_rebuilt_right"], result
    assert result["new"] == {k: ERROR for k in ("garbage!", "zeros", "truncated")}, result
    assert result["over"] == result["new"], result
    assert set(result["restore_kept"].values()) == {0} and result["step"] == 0, result
    assert result["values_kept"] == [True] * 3, result
    assert "the slave cannot decode them" in out
    assert "fmi2SetFMUstate refused" not in out  # never reaches fmi2SetFMUstate


@pytest.mark.parametrize("name", NAMES)
def test_a_state_that_decodes_but_does_not_fit_is_refused_and_changes_nothing(paths, name):
    """A re-framed payload with a variable short of a value, unknown or missing, or an internal
    entry missing: fmi2DeSerializeFMUstate is fmi2Error (the decoder judges it, naming what is
    wrong). Internal entries only the slave's restore can judge: fmi2SetFMUstate is fmi2Error,
    the outputs, the slave's state and the time are as before, and with a good state set the
    next fmi2DoStep is taken."""
    result, out = run_case(paths, "a_state_that_does_not_fit", name)
    assert result["deserialize"] == {k: ERROR for k in (
        "a variable short of a value", "an unknown variable", "a variable missing",
        "an internal entry missing")}, result
    first, n = result["first"], out.count("but not to a state of this FMU")
    assert n == 4 and f"variable '{first}' has " in out and "unknown variable 'no_such'" in out
    assert f"variable '{first}' is missing" in out
    assert f"internal entry '{result['internal'][0]}' is missing" in out
    assert result["deserialize unrestorable"] == 0 and result["set"] == ERROR, result
    assert "fmi2SetFMUstate refused: the slave cannot restore the state" in out
    assert result["outputs kept"] and result["payload kept"], result
    assert result["time kept"] == [3e-3, 3e-3], result
    assert result["set good"] == 0 and result["step"] == 0, result


@pytest.mark.parametrize("name", NAMES)
def test_a_nan_tolerance_is_refused(paths, name):
    """fmi2SetupExperiment(toleranceDefined = true, tolerance = NaN) is fmi2Error, as NaN start
    and stop times are; a finite positive tolerance is fine."""
    result, out = run_case(paths, "nan_tolerance", name)
    assert result == {"nan": ERROR, "fine": 0}, result
    assert "tolerance nan is not a finite number > 0" in out


def test_huge_steps_return_at_once(paths):
    """The RK4 substeps of one step are bounded (plant.MAX_SUBSTEPS): a step that would need
    more is refused with fmi2Discard, at once, and its message names h and h_max."""
    started = time.perf_counter()
    result, out = run_case(paths, "huge_steps", timeout=60)
    assert result == {k: DISCARD for k in result}, result
    assert time.perf_counter() - started < 30
    assert "would take 1e+09 RK4 substeps; at most 100000 are allowed" in out


def test_a_refused_input_does_not_break_state_restore(paths):
    """A NaN input is refused (fmi2Error); a state saved before it restores, a state saved in
    the error state restores the error state, and fmi2Reset always leads back."""
    result, _ = run_case(paths, "refused_input_and_state_restore")
    assert result == {"nan": ERROR, "step in the restored error state": ERROR, "valid input": 0,
                      "step": 0, "after reset": 0}


def test_an_input_that_makes_an_output_infinite_is_not_silent(paths):
    result, out = run_case(paths, "input_makes_an_output_infinite")
    assert result == [0, DISCARD]  # the step is refused
    assert "non-finite outputs (zeta_m[1] = inf)" in out


def test_log_messages_are_printf_safe(paths):
    """An instance name full of printf directives: fmpy's logger formats the message with its
    arguments, so a directive in the message text would read arguments that are not there."""
    result, out = run_case(paths, "printf_directives_in_the_instance_name")
    assert result == [0, ERROR]
    assert "pid%s%s%s%n%n: the inputs set give non-finite outputs" in out
    assert "'q_m[2]' (value reference" in out


def test_debug_logging_categories(paths):
    """logAll enables every category; errors pass whatever is enabled; an undeclared
    category is refused."""
    result, out = run_case(paths, "debug_logging_categories")
    assert result == {"logAll": 0, "nan": ERROR, "only warnings": 0, "inf": ERROR,
                      "unknown": ERROR}
    assert "'q_m[1]'" in out and "= nan" in out  # with logAll
    assert "'q_m[3]'" in out and "= -inf" in out  # an error passes any category filter
    assert "log category 'noSuchCategory' is not declared" in out


@pytest.mark.parametrize("case", sorted(ILLEGAL))
def test_illegal_call_orders_are_errors_and_reset_recovers(paths, case):
    result, out = run_case(paths, "illegal_call_order", case)
    assert result == {"status": ERROR, "after": [0, 0, 0]}, (case, out[-2000:])
    assert "refused in state" in out or "initialization failed: m = -1.0" in out


def test_reused_states_and_instances_do_not_grow(paths):
    """FMI 2.0 lets fmi2GetFMUstate and fmi2DeSerializeFMUstate overwrite a state made
    before: its old content is freed (pythonfmu alone kept it, about 5 KiB a call). And
    sys.path does not gain an entry per instantiation."""
    result, _ = run_case(paths, "reused_states_and_instances")
    assert result["ok"] == 0
    assert result["grown"] < 1_000_000, result  # 3000 x 2 overwrites; pythonfmu alone: ~30 MB
    assert result["path"][0] == result["path"][1], result


def test_no_use_after_free_at_process_exit(paths):
    """A process that ran all three FMUs, freed them, and exits with the interpreter still
    running (as a Python host does) makes no invalid memory access: valgrind reports every
    invalid read, write or free. pythonfmu's binary, which the front end replaced, released its
    Python state twice at exit ("corrupted double-linked list" aborts in some runs)."""
    import os
    import shutil
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    proc = subprocess.run(["valgrind", "--num-callers=40", *case_command(paths, "one_step_of_each")],
                          capture_output=True, text=True, timeout=600, cwd=HERE,
                          env={**os.environ, "PYTHONMALLOC": "malloc"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "RESULT \"ok\"" in proc.stdout
    assert "ERROR SUMMARY" in proc.stderr, proc.stderr[-3000:]  # valgrind did run
    # CPython itself, run under valgrind without suppressions, reads freed memory at its exit
    # whatever it ran (seen with a bare ``import fmpy, numpy``): what counts is an error with a
    # frame in an FMU's binary.
    blocks = re.split(r"==\d+== \n", proc.stderr)
    ours = [b for b in blocks if re.search(r"(Invalid (read|write|free)|Mismatched free)", b)
            and re.search(r"Cdpr(Reference|Pid|Plant)\.so", b)]
    assert ours == [], "\n".join(ours)[-3000:]


def test_a_stepped_state_restored_in_initialization_mode_keeps_its_values(paths):
    """FMI 2.0 allows fmi2SetFMUstate in initialization mode: a state saved after some steps
    then restores a stepping instance, whose outputs are not recomputed from rest."""
    result, _ = run_case(paths, "stepped_state_restored_in_initialization")
    assert result["restored"] == result["q"] == result["after_set"] and result["q"][0] != 0.0
    assert result["step"] == 0
