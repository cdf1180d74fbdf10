"""FMU archives that must not be extracted: absolute paths, ``..`` entries, symbolic links,
Windows drive letters and backslashes, and archives that cannot be read at all.

Each planted archive is a copy of our CdprPid.fmu with one entry added (or its bytes damaged).
``cdpr-cosim check`` must report it as exactly one error of its rule, for that FMU only, while a
good FMU of the same command is still checked; ``cdpr-cosim run`` must refuse it in one line
that names the FMU and the entry, before anything is extracted.
"""
from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from orchestrator.compliance import RULES, check_fmu
from orchestrator.core.archive import ArchiveRefused, unsafe_entries, verify
from orchestrator.core.errors import CosimError
from orchestrator.core.slave import FmuFile

REPO = Path(__file__).resolve().parents[1]

#: name -> (entry added to the archive, is it a symbolic link)
PLANTED = {
    "absolute": ("/etc/evil", False),
    "dotdot": ("../evil", False),
    "nested-dotdot": ("resources/../../evil", False),
    "symlink": ("resources/evil", True),
    "drive": ("C:/evil", False),
    "backslash": ("..\\evil", False),
}


def planted(src: Path, dest: Path, entry: str, link: bool = False) -> Path:
    """Copy of the FMU ``src`` with one more entry ``entry`` (a symbolic link to /etc/passwd
    when ``link``, as Info-ZIP stores one: the Unix mode S_IFLNK in the external attributes)."""
    shutil.copy(src, dest)
    with zipfile.ZipFile(dest, "a") as z:
        info = zipfile.ZipInfo(entry)
        data = b"evil"
        if link:
            info.create_system = 3  # Unix
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            data = b"/etc/passwd"
        z.writestr(info, data)
    with zipfile.ZipFile(dest) as z:
        assert entry in z.namelist()  # zipfile kept the name as written
    return dest


def damaged(src: Path, dest: Path, member: str) -> Path:
    """Copy of ``src`` whose ``member``'s compressed bytes are inverted (the central directory
    is intact, so the archive opens, but the member does not decompress)."""
    data = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = z.getinfo(member)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for k in range(start + 10, start + min(info.compress_size, 600) - 10):
        data[k] ^= 0xFF
    dest.write_bytes(bytes(data))
    return dest


@pytest.fixture(scope="module")
def good(fmu_dir):
    return fmu_dir / "CdprPid.fmu"


@pytest.fixture(scope="module")
def good_findings(good):
    return check_fmu(good)


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=300, env=env)


# --- the rule itself --------------------------------------------------------------------
@pytest.mark.parametrize("case", PLANTED)
def test_the_rule_names_each_planted_entry(good, tmp_path, case):
    entry, link = PLANTED[case]
    fmu = planted(good, tmp_path / f"{case}.fmu", entry, link)
    with zipfile.ZipFile(fmu) as z:
        problems = unsafe_entries(z.infolist())
    assert [p.entry for p in problems] == [entry]


def test_the_rule_passes_our_fmus(fmu_dir):
    for fmu in sorted(fmu_dir.glob("*.fmu")):
        with zipfile.ZipFile(fmu) as z:
            assert unsafe_entries(z.infolist()) == [], fmu.name
        verify(fmu)  # does not raise


# --- cdpr-cosim check ------------------------------------------------------------------
@pytest.mark.parametrize("case", PLANTED)
def test_each_planted_entry_is_exactly_one_error(good, good_findings, tmp_path, case):
    entry, link = PLANTED[case]
    fmu = planted(good, tmp_path / f"{case}.fmu", entry, link)
    findings = check_fmu(fmu)
    new = [f for f in findings if f not in [g._replace(fmu=fmu.name) for g in good_findings]]
    assert [(f.rule, f.severity) for f in new] == [("fmi2.zip-paths", "error")], findings
    assert f"'{entry}'" in new[0].message and new[0].section == "FMI 2.0 §2.3"
    if link:
        assert "symbolic link" in new[0].message


@pytest.mark.parametrize("what", ["not-zip", "truncated", "empty", "model-description"])
def test_an_archive_that_cannot_be_read_is_one_finding(good, tmp_path, what):
    fmu = tmp_path / f"{what}.fmu"
    if what == "not-zip":
        fmu.write_bytes(b"hello, I am no zip file\n")
    elif what == "truncated":
        fmu.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif what == "empty":
        fmu.write_bytes(b"")
    else:
        damaged(good, fmu, "modelDescription.xml")
    findings = check_fmu(fmu)
    assert [(f.rule, f.severity) for f in findings] == [("fmi2.archive", "error")], findings


def test_a_damaged_member_is_one_finding_naming_it(good, good_findings, tmp_path):
    member = "binaries/linux64/CdprPid.so"
    fmu = damaged(good, tmp_path / "damaged.fmu", member)
    findings = check_fmu(fmu)
    new = [f for f in findings if f not in [g._replace(fmu=fmu.name) for g in good_findings]]
    assert [(f.rule, f.severity) for f in new] == [("fmi2.archive-integrity", "error")], findings
    assert f"'{member}'" in new[0].message


@pytest.fixture(scope="module")
def planted_set(good, tmp_path_factory):
    """One FMU of each kind of bad archive, and the good one, in one command."""
    d = tmp_path_factory.mktemp("planted")
    out = [planted(good, d / "Absolute.fmu", "/etc/evil"),
           planted(good, d / "Link.fmu", "resources/evil", link=True),
           damaged(good, d / "Unreadable.fmu", "modelDescription.xml")]
    (d / "NotZip.fmu").write_bytes(b"not a zip")
    return [*out, d / "NotZip.fmu", good]


def test_check_reports_every_fmu_of_the_command_in_text(planted_set):
    proc = cli("check", *planted_set)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == ""
    lines = proc.stdout.splitlines()
    heads = [line for line in lines if not line.startswith(" ")][:-1]
    assert heads == [f"{p}: {'0 errors' if p.name == 'CdprPid.fmu' else '1 error'}, "
                     f"0 warnings, 0 recommendations" for p in planted_set]
    assert any("[fmi2.zip-paths]" in line and "'/etc/evil'" in line for line in lines)
    assert any("[fmi2.zip-paths]" in line and "'resources/evil'" in line for line in lines)
    assert lines[-1] == "failed: 5 FMU(s), 4 errors, 0 warnings, 0 recommendations"


def test_check_reports_every_fmu_of_the_command_in_json_and_junit(planted_set, tmp_path):
    junit = tmp_path / "report.xml"
    proc = cli("check", "--json", "--junit", junit, *planted_set)
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(proc.stdout)
    assert [f["fmu"] for f in doc["fmus"]] == [str(p) for p in planted_set]
    assert [f["passed"] for f in doc["fmus"]] == [False, False, False, False, True]
    assert [[x["rule"] for x in f["findings"]] for f in doc["fmus"]] == [
        ["fmi2.zip-paths"], ["fmi2.zip-paths"], ["fmi2.archive"], ["fmi2.archive"], []]
    assert "fmi2.archive-integrity" in doc["rules"]
    suites = ET.parse(junit).getroot().findall("testsuite")
    assert [s.get("name") for s in suites] == [p.name for p in planted_set]
    failed = [[c.get("name") for c in s.findall("testcase") if c.find("failure") is not None]
              for s in suites]
    assert failed == [["fmi2.zip-paths"], ["fmi2.zip-paths"], ["fmi2.archive"],
                      ["fmi2.archive"], []]
    # the planted entries did not stop the other rules: they ran and passed
    absolute = suites[0]
    assert absolute.get("skipped") == "0" and int(absolute.get("tests")) == len(RULES)


def test_check_exercise_refuses_a_planted_fmu_and_runs_the_good_one(planted_set):
    proc = cli("check", "--exercise", "--quiet", "--checks", "life-cycle", planted_set[0],
               planted_set[-1])
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == ""
    out = proc.stdout
    assert "FAIL exercise.load" in out and "'/etc/evil'" in out
    good_part = out[out.index(f"{planted_set[-1]}: exercise"):]
    assert "PASS exercise.life-cycle" in good_part


# --- the master: cdpr-cosim run and FmuFile ---------------------------------------------
@pytest.mark.parametrize("case", PLANTED)
def test_fmu_file_refuses_before_extracting(good, tmp_path, monkeypatch, case):
    entry, link = PLANTED[case]
    fmu = planted(good, tmp_path / f"{case}.fmu", entry, link)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(scratch))
    with pytest.raises(ArchiveRefused) as caught:
        FmuFile(fmu)
    assert isinstance(caught.value, CosimError)
    assert [p.entry for p in caught.value.problems] == [entry]
    assert list(scratch.iterdir()) == []  # nothing was extracted


@pytest.mark.parametrize("case", ["dotdot", "symlink", "absolute"])
def test_run_refuses_a_planted_fmu_in_one_line(good, fmu_dir, tmp_path, case):
    entry, link = PLANTED[case]
    fmu = planted(good, tmp_path / f"{case}.fmu", entry, link)
    scen = tmp_path / "scenario.toml"
    scen.write_text(f'[simulation]\nstop_time = 0.01\n\n[fmus]\npid = "{fmu.name}"\n')
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    proc = cli("run", scen, "--out", tmp_path / "out", "--fmus", fmu_dir, "--quiet", env=env)
    assert proc.returncode == 2, proc.stderr  # bad input: the run did not start
    assert proc.stderr.count("\n") == 1, proc.stderr
    line = proc.stderr.strip()
    assert line.startswith(f"error: {scen}: [fmus] pid: ") and str(fmu) in line, line
    assert f"'{entry}'" in line and "internal error" not in line
    assert not (tmp_path / "out" / "summary.json").exists()
    assert not any(p.name.startswith("cosim_") for p in scratch.iterdir())


def test_run_names_a_planted_fmu_with_the_scenarios_other_mistakes(good, fmu_dir, tmp_path):
    """The archive is checked where the scenario's FMUs are read: one run tells both."""
    fmu = planted(good, tmp_path / "evil.fmu", "../evil")
    scen = tmp_path / "scenario.toml"
    scen.write_text(f'[simulation]\nstep_size = -1\n\n[fmus]\npid = "{fmu.name}"\n')
    proc = cli("run", scen, "--out", tmp_path / "out", "--fmus", fmu_dir, "--quiet")
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 2, proc.stderr
    assert lines[0].startswith(f"error: {scen}: [simulation] step_size: "), lines
    assert lines[1].startswith(f"error: {scen}: [fmus] pid: FMU '{fmu}' refused: "), lines
    assert "'../evil'" in lines[1]
    assert not (tmp_path / "out").exists()


def test_study_refuses_a_planted_fmu_before_it_starts_a_cluster(good, fmu_dir, tmp_path):
    fmu = planted(good, tmp_path / "evil.fmu", "../evil")
    scen = tmp_path / "scenario.toml"
    scen.write_text(f'[simulation]\nstop_time = 0.01\n\n[fmus]\npid = "{fmu.name}"\n')
    study = tmp_path / "study.toml"
    study.write_text(f'[study]\nscenarios = ["{scen}"]\n[[vary]]\nparameter = "plant.m"\n'
                     'draw = "grid"\nvalues = [20.0, 21.0]\n')
    proc = cli("study", study, "--out", tmp_path / "out", "--fmus", fmu_dir, "--quiet")
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: {study}: [study] scenarios: {scen}: "), lines
    assert f"FMU '{fmu}' refused" in lines[0] and "'../evil'" in lines[0]
    assert not (tmp_path / "out").exists()
