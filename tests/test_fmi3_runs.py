"""``[simulation] fmi = 3``: a scenario runs our FMI 3.0 builds, and its results equal the FMI 2.0
run's bit for bit; our FMI 3.0 FMUs driven by hand through fmpy's FMU3Slave equal the FMI 2.0
ones driven through FMU2Slave; the export of such a scenario (issue 29, item 4)."""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from orchestrator.cdpr.export import export
from orchestrator.cdpr.runner import find_fmus, run_scenario
from orchestrator.cdpr.schema import (Problems, ScenarioError, load_study, parse_scenario)

REPO = Path(__file__).resolve().parents[1]
PAPER = sorted((REPO / "scenarios" / "paper").glob("*.toml"))
ESTIMATOR = REPO / "scenarios" / "estimator" / "elasto_dynamic_estimator.toml"
STOP = 1.0  # s: a short run keeps the comparison cheap


def scenario(path: Path, fmi: int | None = None, **simulation):
    """The scenario of ``path`` with ``[simulation] stop_time = STOP`` (and ``fmi`` when given)
    written into its table, as a file of the user would have them."""
    data = tomllib.loads(path.read_text())
    table = data.setdefault("simulation", {})
    table.update(stop_time=STOP, **simulation)
    if fmi is not None:
        table["fmi"] = fmi
    return parse_scenario(data, str(path), path.parent)


# --- the key -------------------------------------------------------------------------------
def test_fmi_defaults_to_2_and_takes_3():
    assert scenario(PAPER[0]).simulation.fmi == 2
    assert scenario(PAPER[0], 3).simulation.fmi == 3


@pytest.mark.parametrize("value", [4, "3", 3.0, True])
def test_fmi_refuses_anything_but_2_or_3(value):
    with pytest.raises(ScenarioError) as err:
        scenario(PAPER[0], value)
    assert len(err.value.problems) == 1
    line = err.value.problems[0]
    assert "[simulation] fmi" in line and repr(value) in line and "2, 3" in line, line


def test_a_studys_simulation_table_takes_fmi(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(f'[study]\nscenarios = ["{PAPER[0]}"]\n[simulation]\nfmi = 3\n')
    assert load_study(study).simulation == {"fmi": 3}
    study.write_text(f'[study]\nscenarios = ["{PAPER[0]}"]\n[simulation]\nfmi = 1\n')
    with pytest.raises(ScenarioError, match=r"\[simulation\] fmi.*1 is not allowed"):
        load_study(study)


def test_fmi_3_takes_our_fmus_from_the_fmi3_folder(fmu_dir):
    problems = Problems("test")
    fmus = find_fmus(scenario(PAPER[0], 3), fmu_dir, problems)
    assert problems.lines == []
    assert set(fmus) == {"reference", "pid", "plant"}
    for path in fmus.values():
        assert Path(path).parent == fmu_dir / "fmi3"
        assert read_model_description(path).fmiVersion == "3.0"


def test_an_fmu_folder_without_our_fmus_is_built_and_a_stale_one_only_warned_about(
        tmp_path, fmu_dir, caplog):
    """The paper robot's FMU folder is the user's: with none of our FMUs in it, run builds them
    there (FMI 2.0: only those); one whose FMUs were built from other source is used as it is,
    with a warning (it may hold FMUs made or changed on purpose)."""
    import logging
    import shutil
    folder = tmp_path / "fmus"
    problems = Problems("test")
    found = find_fmus(scenario(PAPER[0]), folder, problems)
    assert not problems.lines and set(found) == {"reference", "pid", "plant"}
    assert all(Path(p).parent == folder for p in found.values())
    assert not (folder / "fmi3").exists()
    from components.build import fmus_up_to_date
    assert fmus_up_to_date(folder)
    stale = tmp_path / "stale"
    stale.mkdir()
    shutil.copy(fmu_dir / "CdprPid.fmu", stale / "CdprPid.fmu")  # the others missing: stale
    with caplog.at_level(logging.WARNING):
        find_fmus(scenario(PAPER[0]), stale, Problems("test"))
    assert not (stale / "CdprPlant.fmu").exists()
    assert any("built from other source" in r.getMessage() and str(stale) in r.getMessage()
               for r in caplog.records)


def test_a_scenario_may_mix_fmi_versions(fmu_dir, tmp_path):
    """The plant named in [fmus] as an FMI 3.0 FMU, the others our FMI 2.0 ones."""
    mixed = parse_scenario({**tomllib.loads(PAPER[0].read_text()),
                            "simulation": {"stop_time": STOP},
                            "fmus": {"plant": str(fmu_dir / "fmi3" / "CdprPlant.fmu")}},
                           str(PAPER[0]), PAPER[0].parent)
    a = run_scenario(scenario(PAPER[0]), tmp_path / "fmi2", fmu_dir, progress=False)
    b = run_scenario(mixed, tmp_path / "mixed", fmu_dir, progress=False)
    assert b["status"] == "completed"
    assert b["fmus"]["plant"]["path"] == str((fmu_dir / "fmi3" / "CdprPlant.fmu").resolve())
    assert Path(b["results_csv"]).read_bytes() == Path(a["results_csv"]).read_bytes()


# --- bit for bit -----------------------------------------------------------------------------
@pytest.mark.parametrize("path", PAPER + [ESTIMATOR], ids=lambda p: p.stem)
def test_fmi_3_gives_the_fmi_2_results_bit_for_bit(fmu_dir, tmp_path, path):
    two = run_scenario(scenario(path), tmp_path / "fmi2", fmu_dir, progress=False)
    three = run_scenario(scenario(path, 3), tmp_path / "fmi3", fmu_dir, progress=False)
    assert two["status"] == three["status"] == "completed"
    assert two["rows_recorded"] == three["rows_recorded"] == round(STOP / 1e-3) + 1
    assert {Path(f["path"]).parent for f in three["fmus"].values()} == {(fmu_dir / "fmi3").resolve()}
    assert {Path(f["path"]).parent for f in two["fmus"].values()} == {fmu_dir.resolve()}
    assert Path(three["results_csv"]).read_bytes() == Path(two["results_csv"]).read_bytes()
    assert three["metrics"] == two["metrics"]


# --- fmpy's FMU2Slave and FMU3Slave by hand ---------------------------------------------------------
class Hand:
    """One of our FMUs driven by hand through fmpy's FMU2Slave (FMI 2.0) or FMU3Slave (FMI 3.0)."""

    def __init__(self, path: Path, name: str):
        self.md = read_model_description(str(path))
        self.fmi3 = self.md.fmiVersion == "3.0"
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = extract(str(path))
        kind = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = kind(guid=self.md.guid, unzipDirectory=self.dir, instanceName=name,
                        modelIdentifier=self.md.coSimulation.modelIdentifier)
        self.fmu.instantiate()

    def init(self, model=None, **reals):
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        if model is not None:  # an Enumeration: fmi3SetInt64, fmi2SetInteger
            (self.fmu.setInt64 if self.fmi3 else self.fmu.setInteger)([self.vr["model"]], [model])
        self.set(reals)
        self.fmu.exitInitializationMode()

    def set(self, values: dict):
        if values:
            (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(
                [self.vr[n] for n in values], list(values.values()))

    def get(self, *names):
        return list((self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(
            [self.vr[n] for n in names]))

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def vec(name):
    return [f"{name}[{i}]" for i in (1, 2, 3)]


def hand_loop(folder: Path, tag: str, n: int = 500, h: float = 1e-3) -> np.ndarray:
    """The CDPR loop over raw FMU calls (Gauss-Seidel at each point, as tests/test_built_fmus.py's
    for FMI 2.0): the elasto-static reference model, its plant's x and q after every step."""
    ref, pid, plant = (Hand(folder / f"{n_}.fmu", f"{n_}_{tag}")
                       for n_ in ("CdprReference", "CdprPid", "CdprPlant"))
    ref.init(model=1)
    pid.init()
    plant.init(**dict(zip(vec("q_init"), ref.get(*vec("q_ref")))),
               **dict(zip(vec("l0"), ref.get(*vec("l0")))))
    rows = []
    for k in range(n):
        pid.set(dict(zip(vec("q_ref") + vec("qd_ref") + vec("zeta_ff"),
                         ref.get(*vec("q_ref"), *vec("qd_ref"), *vec("zeta_rg")))))
        pid.set(dict(zip(vec("q_m") + vec("qd_m"), plant.get(*vec("q"), *vec("qd")))))
        plant.set(dict(zip(vec("zeta"), pid.get(*vec("zeta_m")))))
        for f in (ref, pid, plant):
            f.step(k * h, h)
        rows.append(plant.get(*vec("x"), *vec("q")))
    for f in (ref, pid, plant):
        f.close()
    return np.array(rows)


def test_fmu3slave_by_hand_equals_fmu2slave_by_hand(fmu_dir):
    two = hand_loop(fmu_dir, "two")
    three = hand_loop(fmu_dir / "fmi3", "three")
    assert np.ptp(two[:, 2]) > 0.0  # the loop moved
    np.testing.assert_array_equal(three, two)


# --- export ----------------------------------------------------------------------------------
def _ssp_fmus(ssp: Path) -> dict:
    """FMU file name in the SSP -> its model description's fmiVersion."""
    out = {}
    with zipfile.ZipFile(ssp) as z:
        for name in z.namelist():
            if name.startswith("resources/") and name.endswith(".fmu"):
                with zipfile.ZipFile(z.open(name)) as fmu:
                    out[Path(name).name] = ElementTree.fromstring(
                        fmu.read("modelDescription.xml")).get("fmiVersion")
    return out


def test_export_of_an_fmi_3_scenario_packs_the_fmi3_fmus_and_no_osp(fmu_dir, tmp_path):
    written = export(scenario(PAPER[0], 3), tmp_path / "export", fmu_dir)
    assert written["osp"] is None and "libcosim" in written["note"]
    assert not (tmp_path / "export" / "osp").exists()
    ssp = Path(written["ssp"])
    assert _ssp_fmus(ssp) == {f"{n}.fmu": "3.0" for n in ("CdprReference", "CdprPid", "CdprPlant")}
    with zipfile.ZipFile(ssp) as z:
        for name in _ssp_fmus(ssp):  # the FMUs as built, byte for byte
            assert z.read(f"resources/{name}") == (fmu_dir / "fmi3" / name).read_bytes()
        ssd = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    two = export(scenario(PAPER[0]), tmp_path / "export2", fmu_dir)
    assert _ssp_fmus(Path(two["ssp"])) == {f"{n}.fmu": "2.0"
                                           for n in ("CdprReference", "CdprPid", "CdprPlant")}
    with zipfile.ZipFile(two["ssp"]) as z:  # the same system, in SSP 1.0 types
        assert ElementTree.tostring(ElementTree.fromstring(z.read("SystemStructure.ssd"))) == \
            ElementTree.tostring(ssd)
    assert written["parameters"] == two["parameters"]


def test_fmpys_ssp_runner_cannot_run_fmi_3_fmus(fmu_dir, tmp_path):
    """fmpy 0.3.32's SSP runner instantiates every FMU that is not FMI 1.0 as an FMU2Slave (and
    reads and writes only the FMI 2.0 types): it looks for an FMI 2.0 binary
    (``binaries/linux64``), which an FMI 3.0 FMU does not have, so it cannot run the FMI 3.0
    SSP (what docs/other-tools.md says); the archive's content is tested above."""
    sys.path.insert(0, str(Path(__file__).parent))
    from other_tools import run_fmpy_ssp

    three = export(scenario(PAPER[0], 3), tmp_path / "export", fmu_dir)
    with pytest.raises(Exception) as err:
        run_fmpy_ssp(three["ssp"], 0.01, 1e-3)
    assert "Cannot find shared library" in str(err.value), err.value
    assert "binaries/linux64/CdprReference.so" in str(err.value), err.value


def test_export_cli_says_no_osp_for_fmi_3(fmu_dir, tmp_path):
    path = tmp_path / "rigid3.toml"
    path.write_text(PAPER[-1].read_text().replace("[simulation]", "[simulation]\nfmi = 3"))
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "export", str(path),
                           "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir)],
                          capture_output=True, text=True, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "libcosim" in proc.stdout + proc.stderr and "OSP" in proc.stdout + proc.stderr
    assert (tmp_path / "out" / "rigid.ssp").is_file() and not (tmp_path / "out" / "osp").exists()


# --- one FMI 2.0 binding layer for the master and the compliance worker ---------------------------
def test_the_exercise_workers_session_takes_the_masters_fmi2_binding(fmu_dir, tmp_path, monkeypatch):
    """The worker's FMI 2.0 session gets its callback structure, its loaded binary and its C
    types from orchestrator.core.fmi2_binding, as the master's slaves do."""
    from orchestrator.compliance import exercise_session as exercise_worker
    from orchestrator.core import fmi2_binding

    made = []
    real_load = fmi2_binding.load
    # Not the real callbacks: fmpy's logger proxy keeps one Python logger per process, which
    # the master's slaves share; a session's, collected after the test, would be called dead.
    callbacks = object()
    monkeypatch.setattr(fmi2_binding, "callbacks", lambda log: made.append(log) or callbacks)
    monkeypatch.setattr(fmi2_binding, "load", lambda *a: made.append(real_load(*a)) or made[-1])
    fmu = fmu_dir / "CdprPid.fmu"
    session = exercise_worker.Session({"fmu": str(fmu), "unzipped": extract(str(fmu)),
                                       "trace": str(tmp_path / "trace.txt")})
    try:
        assert len(made) == 2 and type(made[0]).__name__ == "FMU2Slave"
        assert session.fmu is made[0] and session.f is made[0]._functions
        assert session.callbacks is callbacks and made[1] == session._log
        assert session.types is fmi2_binding.TYPES
        assert (session.VR, session.State) == (fmi2_binding.ValueReference, fmi2_binding.FMUState)
    finally:
        session.trace.close()


def test_fmi_3_for_another_robot_builds_only_its_fmi3_fmus_on_demand(tmp_path):
    from components.build import fmus_up_to_date

    data = {"robot": {"file": str(REPO / "robots" / "paper4.toml")}, "simulation": {"fmi": 3}}
    paper4 = parse_scenario(data, str(tmp_path / "s.toml"), tmp_path)
    problems = Problems("test")
    fmus = find_fmus(paper4, tmp_path / "fmus", problems)
    folder = tmp_path / "fmus" / "paper4" / "fmi3"
    assert problems.lines == [] and set(fmus) == {"reference", "pid", "plant"}
    for path in fmus.values():
        assert Path(path).parent == folder and read_model_description(path).fmiVersion == "3.0"
    assert fmus_up_to_date(folder, paper4.robot_data)
    assert not list((tmp_path / "fmus" / "paper4").glob("*.fmu"))  # no FMI 2.0 build
    mtimes = {p: Path(p).stat().st_mtime_ns for p in fmus.values()}
    assert find_fmus(paper4, tmp_path / "fmus", problems) == fmus  # current: not rebuilt
    assert {p: Path(p).stat().st_mtime_ns for p in fmus.values()} == mtimes
