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


def test_tune_interrupted_keeps_tuned_json_and_a_rerun_resumes_from_it(tmp_path, fmu_dir):
    out = tmp_path / "tune"
    args = ("tune", REPO / "scenarios" / "paper" / "elasto_static.toml", "--out", out, "--fmus",
            fmu_dir, "--budget", "6", "--stop-time", "0.2", "--workers", "1", "--quiet")
    proc = start(*args)
    try:
        wait_for(lambda: (out / "tuned.json").is_file(), proc, timeout=180)
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    first = json.loads((out / "tuned.json").read_text())
    n = len(first["evaluations"])
    assert proc.returncode == 130, err
    assert first["complete"] is False and 2 <= n < 6
    assert f"{n} of 6 evaluations kept in {out / 'tuned.json'} (complete = false)" in err
    again = cosim(*args, timeout=300)
    assert again.returncode == 0, again.stderr
    final = json.loads((out / "tuned.json").read_text())
    assert final["complete"] is True and len(final["evaluations"]) == 6
    resumed = [e for e in final["evaluations"] if e.get("resumed")]
    assert len(resumed) == n  # the kept ones, not run again: their wall times are the first run's
    assert sorted(e["wall_time_s"] for e in resumed) == sorted(e["wall_time_s"] for e in first["evaluations"])
    # another tuning into the same folder is refused, with one line
    other = cosim(*args[:-7], "--budget", "4", "--stop-time", "0.2", "--quiet")
    assert other.returncode == 2 and "belongs to another tuning" in other.stderr
    assert other.stderr.count("\n") == 1


# --- item 8: output folders ---------------------------------------------------------------------
@pytest.fixture
def run_folder(tmp_path, fmu_dir):
    """A folder holding the results of `cdpr-cosim run` (0.05 s)."""
    out = tmp_path / "run-out"
    proc = cosim("run", scenario_file(tmp_path, 0.05), "--out", out, "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def tiny_study(tmp_path: Path, scenario: Path) -> Path:
    path = tmp_path / "tiny_study.toml"
    path.write_text(f'[study]\nscenarios = ["{scenario}"]\nsamples = 1\n[[vary]]\n'
                    'parameter = "plant.m"\ndraw = "uniform"\nrelative = 0.05\n')
    return path


def test_study_into_a_run_folder_is_refused_in_one_line(tmp_path, fmu_dir, run_folder):
    before = (run_folder / "summary.json").read_text()
    proc = cosim("study", tiny_study(tmp_path, scenario_file(tmp_path, 0.05, "s.toml")), "--out",
                 run_folder, "--fmus", fmu_dir, "--workers", "1", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (f"error: --out {run_folder}: holds the results of 'cdpr-cosim run'; "
                           "use another --out folder, or add --overwrite to empty it first\n")
    assert (run_folder / "summary.json").read_text() == before


def test_run_into_a_used_folder_is_refused_and_overwrite_empties_it(tmp_path, fmu_dir):
    out = tmp_path / "used"
    out.mkdir()
    (out / "old-notes.txt").write_text("not a result of run")
    scen = scenario_file(tmp_path, 0.05)
    proc = cosim("run", scen, "--out", out, "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2 and "holds files that 'cdpr-cosim run' did not write (old-notes.txt)" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["old-notes.txt"]
    proc = cosim("run", scen, "--out", out, "--fmus", fmu_dir, "--quiet", "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [".cdpr-cosim.json", "results.csv", "summary.json"]
    again = cosim("run", scen, "--out", out, "--fmus", fmu_dir, "--quiet")  # its own folder
    assert again.returncode == 0, again.stderr
    assert json.loads((out / "summary.json").read_text())["command"] == "run"


def test_overwrite_never_empties_a_folder_holding_the_inputs(tmp_path, fmu_dir):
    (tmp_path / "other").write_text("x")
    proc = cosim("run", scenario_file(tmp_path, 0.05), "--out", tmp_path, "--fmus", fmu_dir,
                 "--quiet", "--overwrite")
    assert proc.returncode == 2 and "--overwrite would delete" in proc.stderr
    assert (tmp_path / "other").exists()


def test_bad_input_found_after_the_schema_check_leaves_no_folder(tmp_path, fmu_dir):
    scen = scenario_file(tmp_path, 0.05)
    proc = cosim("run", scen, "--out", tmp_path / "no-run", "--fmus", tmp_path / "no-fmus", "--quiet")
    assert proc.returncode == 2 and "no such folder" in proc.stderr  # bad input: nothing ran
    missing = tmp_path / "missing-fmu.toml"
    missing.write_text(f"[fmus]\nplant = '{tmp_path / 'nowhere.fmu'}'\n[simulation]\nstop_time = 0.05\n")
    proc = cosim("study", tiny_study(tmp_path, missing), "--out", tmp_path / "no-study",
                 "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2 and "nowhere.fmu" in proc.stderr
    proc = cosim("study", tiny_study(tmp_path, scen), "--out", tmp_path / "no-cluster",
                 "--fmus", fmu_dir, "--quiet", "--scheduler", "tcp://127.0.0.1:9", timeout=120)
    assert proc.returncode == 2 and "cannot connect to the Dask scheduler" in proc.stderr
    assert not any((tmp_path / n).exists() for n in ("no-run", "no-study", "no-cluster"))
