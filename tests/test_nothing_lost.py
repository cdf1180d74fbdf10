"""Nothing is lost (issue 27, items 6, 7 and 8): a recorder that fails fails the run; Ctrl-C is
an interrupt, with the rows reached kept; an output folder of another command is refused."""
from __future__ import annotations

import json
import os
import shutil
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


def tiny_study(tmp_path: Path, scenario: Path, name: str = "tiny_study.toml", seed: int = 0) -> Path:
    path = tmp_path / name
    path.write_text(f'[study]\nscenarios = ["{scenario}"]\nsamples = 1\nseed = {seed}\n[[vary]]\n'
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
    missing = tmp_path / "missing-fmu.toml"
    missing.write_text(f"[fmus]\nplant = '{tmp_path / 'nowhere.fmu'}'\n[simulation]\nstop_time = 0.05\n")
    proc = cosim("run", missing, "--out", tmp_path / "no-run", "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2 and "nowhere.fmu" in proc.stderr  # bad input: nothing ran
    proc = cosim("study", tiny_study(tmp_path, missing), "--out", tmp_path / "no-study",
                 "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2 and "nowhere.fmu" in proc.stderr
    proc = cosim("study", tiny_study(tmp_path, scen), "--out", tmp_path / "no-cluster",
                 "--fmus", fmu_dir, "--quiet", "--scheduler", "tcp://127.0.0.1:9", timeout=120)
    assert proc.returncode == 2 and "cannot connect to the Dask scheduler" in proc.stderr
    assert not any((tmp_path / n).exists() for n in ("no-run", "no-study", "no-cluster"))


def entries(folder: Path) -> list:
    return sorted(p.name for p in folder.iterdir())


FOREIGN = ("notes.txt", "old-results.csv", "plots", "z.txt")  # what a user put beside results


def add_foreign_files(folder: Path) -> str:
    """Put FOREIGN into ``folder``; the list a refusal names (the first three)."""
    for name in FOREIGN:
        (folder / name).mkdir() if name == "plots" else (folder / name).write_text("mine")
    return "notes.txt, old-results.csv, plots, ..."


def test_run_into_its_own_folder_holding_other_files_is_refused(tmp_path, fmu_dir, run_folder):
    """The complaint of item 8: run into a used folder left unrelated old files beside the new
    results. Its own folder is used again only when it holds nothing but run's files."""
    before = {n: (run_folder / n).read_bytes() for n in entries(run_folder)}
    named = add_foreign_files(run_folder)
    scen = tmp_path / "scenario.toml"
    proc = cosim("run", scen, "--out", run_folder, "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 2
    assert proc.stderr == (f"error: --out {run_folder}: holds files that 'cdpr-cosim run' did "
                           f"not write ({named}); use another --out folder, or add --overwrite "
                           "to empty it first\n")
    assert {n: (run_folder / n).read_bytes() for n in before} == before
    proc = cosim("run", scen, "--out", run_folder, "--fmus", fmu_dir, "--quiet", "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert entries(run_folder) == [".cdpr-cosim.json", "results.csv", "summary.json"]


def test_export_into_its_own_folder_holding_other_files_is_refused(tmp_path, fmu_dir):
    out = tmp_path / "export"
    scen = scenario_file(tmp_path, 0.05)
    assert cosim("export", scen, "--out", out, "--fmus", fmu_dir).returncode == 0
    written = entries(out)
    assert written == [".cdpr-cosim.json", "osp", "scenario.ssp"]
    again = cosim("export", scen, "--out", out, "--fmus", fmu_dir)  # its own files: replaced
    assert again.returncode == 0, again.stderr
    other = cosim("export", scenario_file(tmp_path, 0.05, "other.toml"), "--out", out, "--fmus", fmu_dir)
    assert other.returncode == 2 and "did not write (scenario.ssp)" in other.stderr, other.stderr
    named = add_foreign_files(out)
    proc = cosim("export", scen, "--out", out, "--fmus", fmu_dir)
    assert proc.returncode == 2 and f"did not write ({named})" in proc.stderr
    assert proc.stderr.count("\n") == 1
    proc = cosim("export", scen, "--out", out, "--fmus", fmu_dir, "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert entries(out) == written


def test_workspace_into_its_own_folder_holding_other_files_is_refused(tmp_path):
    out = tmp_path / "ws"
    args = ("workspace", "paper4", "--grid", "-1:1:2,-1:1:2,0:1:2", "--out", out, "--quiet")
    assert cosim(*args).returncode == 0
    written = entries(out)
    assert written == [".cdpr-cosim.json", "points.csv", "workspace.json", "workspace.png"]
    assert cosim(*args).returncode == 0  # its own files: replaced
    named = add_foreign_files(out)
    proc = cosim(*args)
    assert proc.returncode == 2 and f"'cdpr-cosim workspace' did not write ({named})" in proc.stderr
    assert proc.stderr.count("\n") == 1
    assert cosim(*args, "--overwrite").returncode == 0
    assert entries(out) == written


def test_reproduce_refuses_its_folder_before_building_the_fmus(tmp_path):
    """A refused folder is refused at once, not after the FMU build (about 10 s)."""
    out = tmp_path / "used"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = cosim("reproduce", "--out", out, "--fmus", tmp_path / "fmus", "--quiet")
    assert proc.returncode == 2 and "did not write (notes.txt)" in proc.stderr, proc.stderr
    assert not (tmp_path / "fmus").exists()  # nothing was built
    assert entries(out) == ["notes.txt"]


def test_reproduce_into_its_own_folder_holding_other_files_is_refused(tmp_path):
    out = tmp_path / "reproduced"
    out.mkdir()
    (out / ".cdpr-cosim.json").write_text('{"command": "reproduce"}\n')
    (out / "rigid").mkdir()
    (out / "table.md").write_text("an earlier table")
    named = add_foreign_files(out)
    proc = cosim("reproduce", "--out", out, "--fmus", tmp_path / "fmus", "--quiet", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f"'cdpr-cosim reproduce' did not write ({named})" in proc.stderr
    assert not (tmp_path / "fmus").exists()
    assert entries(out) == sorted([".cdpr-cosim.json", "rigid", "table.md", *FOREIGN])
    # a strategy's run folder holding another file is refused as well, before the build
    for name in FOREIGN:
        (out / name).rmdir() if name == "plots" else (out / name).unlink()
    (out / "rigid" / ".cdpr-cosim.json").write_text('{"command": "run"}\n')
    (out / "rigid" / "notes.txt").write_text("mine")
    proc = cosim("reproduce", "--out", out, "--fmus", tmp_path / "fmus", "--quiet", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f"--out {out / 'rigid'}: holds files that 'cdpr-cosim run' did not write (notes.txt)" in proc.stderr
    assert not (tmp_path / "fmus").exists()


def test_tune_overwrite_never_deletes_the_fmus_it_reads(tmp_path, fmu_dir):
    """`tune --fmus OUT/fmus --out OUT --overwrite` must not empty OUT: the FMUs are inputs."""
    out = tmp_path / "out"
    shutil.copytree(fmu_dir, out / "fmus")
    (out / "notes.txt").write_text("mine")
    proc = cosim("tune", scenario_file(tmp_path, 0.05), "--out", out, "--fmus", out / "fmus",
                 "--budget", "2", "--workers", "1", "--quiet", "--overwrite")
    assert proc.returncode == 2, proc.stderr
    assert "--overwrite would delete" in proc.stderr and str(out / "fmus") in proc.stderr
    assert proc.stderr.count("\n") == 1
    assert entries(out / "fmus") == entries(fmu_dir) and entries(out) == ["fmus", "notes.txt"]


def test_study_overwrite_into_another_studys_folder_starts_over(tmp_path, fmu_dir):
    out = tmp_path / "study"
    scen = scenario_file(tmp_path, 0.05, "s.toml")
    first = cosim("study", tiny_study(tmp_path, scen), "--out", out, "--fmus", fmu_dir,
                  "--workers", "1", "--quiet", "--keep-results")
    assert first.returncode == 0, first.stderr
    assert (out / "results").is_dir()
    second = tiny_study(tmp_path, scen, "second.toml", seed=7)
    args = ("study", second, "--out", out, "--fmus", fmu_dir, "--workers", "1", "--quiet")
    refused = cosim(*args)
    assert refused.returncode == 2 and "belongs to another study" in refused.stderr
    assert "--overwrite to start over" in refused.stderr
    again = cosim(*args, "--overwrite")
    assert again.returncode == 0, again.stderr
    assert json.loads((out / "study.json").read_text())["study_file"] == str(second)
    assert data_rows(out / "samples.csv") == 1
    assert not (out / "results").exists()  # the first study's files went with it
    assert json.loads((out / ".cdpr-cosim.json").read_text()) == {"command": "study"}


def test_study_overwrite_never_starts_over_in_a_folder_holding_its_inputs(tmp_path, fmu_dir):
    """The study's scenario kept in its output folder: used (it is not a foreign file), and
    never deleted to start over."""
    out = tmp_path / "study"
    out.mkdir()
    scen = scenario_file(out, 0.05, "s.toml")
    first = cosim("study", tiny_study(tmp_path, scen), "--out", out, "--fmus", fmu_dir,
                  "--workers", "1", "--quiet")
    assert first.returncode == 0, first.stderr
    before = (out / "samples.csv").read_text()
    proc = cosim("study", tiny_study(tmp_path, scen, "second.toml", seed=7), "--out", out,
                 "--fmus", fmu_dir, "--workers", "1", "--quiet", "--overwrite")
    assert proc.returncode == 2 and f"--overwrite would delete '{scen}'" in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1
    assert scen.is_file() and (out / "samples.csv").read_text() == before
