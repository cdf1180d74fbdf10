"""Nothing is lost (issue 27, items 6, 7 and 8): a recorder that fails fails the run; Ctrl-C is
an interrupt, with the rows reached kept; an output folder of another command is refused."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import execute, prepare
from orchestrator.cdpr.schema import parse_scenario

REPO = Path(__file__).resolve().parents[1]
CDPR_COSIM = Path(sys.executable).with_name("cdpr-cosim")


def scenario_file(folder: Path, stop: float, name: str = "scenario.toml") -> Path:
    path = folder / name
    path.write_text(f"[controller]\nreference_model = 'elasto_static'\n"
                    f"[simulation]\nstop_time = {stop}\n")
    return path


def cosim(*args, cwd=REPO, timeout=300):
    return subprocess.run([str(CDPR_COSIM), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def _sigint_default():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a test run in the background may ignore it


def start(*args) -> subprocess.Popen:
    """A command in a process group of its own, with SIGINT as a terminal delivers it."""
    return subprocess.Popen([str(CDPR_COSIM), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO,
                            start_new_session=True, preexec_fn=_sigint_default)


def wait_for(predicate, proc, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def data_rows(csv_path: Path) -> int:
    return max(0, csv_path.read_bytes().count(b"\n") - 1) if csv_path.exists() else 0


# --- item 6: a recorder that fails fails the run ----------------------------------------------
def test_a_csv_writer_that_cannot_write_fails_the_run(fmu_dir):
    scen = parse_scenario({"controller": {"reference_model": "elasto_static"},
                           "simulation": {"stop_time": 1.0}}, source="<short>")
    run = execute(prepare(scen, fmu_dir, "/dev/full", progress=False, in_memory=True))
    assert run.outcome.status == "failed"
    assert "the CSV recorder of '/dev/full' failed" in run.outcome.error["message"]
    assert "No space left on device" in run.outcome.error["message"]


def test_run_fails_with_exit_1_when_its_csv_writer_is_killed(tmp_path, fmu_dir):
    out = tmp_path / "out"
    proc = start("run", scenario_file(tmp_path, 10.0), "--out", out, "--fmus", fmu_dir, "--quiet")
    try:
        wait_for(lambda: data_rows(out / "results.csv") > 0, proc)
        writers = [c for c in psutil.Process(proc.pid).children(recursive=True)
                   if "orchestrator.core.csv_writer" in " ".join(c.cmdline())]
        assert len(writers) == 1
        writers[0].kill()
        stdout, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    summary = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 1, err
    assert summary["status"] == "failed" and summary["steps"] < 10_000
    assert "CSV writer stopped: killed by signal 9" in summary["error"]["message"]
    assert "CSV writer stopped: killed by signal 9" in err and err.startswith("error: ")
    assert summary["rows_recorded"] == data_rows(out / "results.csv")
    assert "wrote" not in stdout


# --- item 7: Ctrl-C -----------------------------------------------------------------------------
@pytest.mark.parametrize("delay", [0.0, 0.15, 0.4, 0.8])
def test_ctrl_c_during_a_run_is_an_interrupt_and_keeps_the_rows_reached(tmp_path, fmu_dir, delay):
    """SIGINT to the run's process group (what Ctrl-C on a terminal does), at several moments
    after the first rows are written: always exit 130, status interrupted, rows kept."""
    out = tmp_path / "out"
    proc = start("run", scenario_file(tmp_path, 10.0), "--out", out, "--fmus", fmu_dir, "--quiet")
    try:
        wait_for(lambda: data_rows(out / "results.csv") > 0, proc)
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary["error"]
    assert "fmi2DoStep" not in err and "interrupted at t = " in err
    rows = Results.from_csv(out / "results.csv")
    assert summary["rows_recorded"] == len(rows) == summary["steps"] + 1 > 1
    assert rows.time[-1] == pytest.approx(summary["time_reached_s"])
    assert f"{len(rows)} rows kept in" in err and err.count("\n") == 1
