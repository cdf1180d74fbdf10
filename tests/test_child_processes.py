"""Every child process the project starts imports the installed project only (issue 27, item 2).

A folder holding packages named ``orchestrator`` and ``components`` (each writes a marker file
when imported) is the working directory of each command; none of them may run.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper"
CDPR_COSIM = Path(sys.executable).with_name("cdpr-cosim")  # the installed console script


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """A working directory with planted packages, a 0.05 s scenario and a one-sample study."""
    cwd = tmp_path_factory.mktemp("planted")
    marker = cwd / "PLANTED-CODE-RAN"
    for package in ("orchestrator", "components"):
        (cwd / package).mkdir()
        (cwd / package / "__init__.py").write_text(
            f"open({str(marker)!r}, 'a').write(__file__ + '\\n')\n")
    (cwd / "short.toml").write_text(f"[controller]\nreference_model = 'elasto_static'\n"
                                    f"[simulation]\nstop_time = 0.05\n")
    (cwd / "tiny_study.toml").write_text(f"""
[study]
scenarios = ["{cwd / 'short.toml'}"]
samples = 1
[[vary]]
parameter = "plant.m"
draw = "uniform"
relative = 0.05
""")
    return cwd, marker


def cosim(cwd, *args, timeout=600):
    (cwd / "PLANTED-CODE-RAN").unlink(missing_ok=True)  # each command on its own
    return subprocess.run([str(CDPR_COSIM), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def planted_ran(marker: Path) -> str:
    return marker.read_text() if marker.exists() else ""


def test_the_console_script_does_not_import_from_the_current_directory(planted):
    cwd, marker = planted
    proc = cosim(cwd, "--help")
    assert proc.returncode == 0 and "usage: cdpr-cosim" in proc.stdout
    assert planted_ran(marker) == ""


def test_run_and_its_csv_writer_import_the_installed_project(planted, fmu_dir):
    cwd, marker = planted
    proc = cosim(cwd, "run", "short.toml", "--out", "run-out", "--fmus", fmu_dir, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (cwd / "run-out" / "results.csv").read_text().count("\n") == 1 + 51  # header, t = 0 to 0.05 s
    assert planted_ran(marker) == ""


def test_study_workers_import_the_installed_project(planted, fmu_dir):
    cwd, marker = planted
    proc = cosim(cwd, "study", "tiny_study.toml", "--out", "study-out", "--fmus", fmu_dir,
                 "--workers", "1", "--quiet", "--keep-results")
    assert proc.returncode == 0, proc.stderr
    assert (cwd / "study-out" / "results").is_dir()  # a worker ran the CSV writer too
    assert planted_ran(marker) == ""


def test_calibrate_imports_the_installed_project(planted, fmu_dir):
    cwd, marker = planted
    poses = cwd / "poses.toml"
    poses.write_text("poses = [[0.0, 0.0, 0.3], [0.1, 0.0, 0.25], [0.0, 0.1, 0.35], "
                     "[-0.1, -0.1, 0.3], [0.05, -0.1, 0.25]]\n")
    proc = cosim(cwd, "calibrate", "short.toml", "--out", "cal-out", "--fmus", fmu_dir,
                 "--poses", poses, "--hold-time", "1")
    assert proc.returncode == 0 and (cwd / "cal-out" / "calibration.toml").is_file(), proc.stderr
    assert planted_ran(marker) == ""


def test_check_exercise_workers_import_the_installed_project(planted, fmu_dir):
    cwd, marker = planted
    proc = cosim(cwd, "check", fmu_dir / "CdprReference.fmu", "--exercise",
                 "--checks", "exercise.life-cycle", "--sequences", "1", "--steps", "1")
    assert "CdprReference.fmu" in proc.stdout, proc.stdout + proc.stderr
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert planted_ran(marker) == ""


def test_reproduce_and_its_fmu_build_import_the_installed_project(planted):
    """reproduce builds the FMUs (no --fmus folder yet) in a child, then runs the scenarios;
    it is stopped once the first rows are written, which is all the children it starts."""
    cwd, marker = planted
    marker.unlink(missing_ok=True)
    proc = subprocess.Popen([str(CDPR_COSIM), "reproduce", "--out", "repro", "--fmus", "built",
                             "--jobs", "1"], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline:
            if any(p.stat().st_size > 10_000 for p in (cwd / "repro").glob("*/results.csv")):
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert sorted(p.name for p in (cwd / "built").glob("*.fmu")) == [
        "CdprCablePlant.fmu", "CdprEstimator.fmu", "CdprPid.fmu", "CdprPlant.fmu",
        "CdprReference.fmu"]
    assert planted_ran(marker) == ""
