"""Dynamic checks (``cdpr-cosim check --exercise``): run any FMI 2.0 or 3.0 co-simulation FMU
through the checks of the registry (:mod:`.exercise_rules`, filled by :mod:`.checks`) for its
version; a check not registered for that version is reported as not exercised.

Each check runs in a subprocess of its own (:mod:`.exercise_worker`) with a timeout, so that an
FMU that crashes (a signal) or hangs gives a finding naming the call it died in, and the checker
goes on with the next check. Each finding rests on a rule of the registry, which
gives it its severity and source: a check fails when one of its findings is an error. A
finding carries a reproducer: the exact sequence of FMI calls, with the statuses and values
they returned.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
from pathlib import Path
from typing import NamedTuple

from ..core.child import python_module
from .checks import CHECKS, LOAD, NAMES, RULES
from .findings import ERROR, SEVERITIES, Finding

PASS, FAIL, SKIP = "pass", "fail", "skip"
#: Why an FMI 3.0 FMU without a CoSimulation interface is skipped rather than failed: the
#: checks run co-simulation; Scheduled Execution and Model Exchange are not exercised.
NOT_EXERCISED = ("not exercised: no CoSimulation interface (FMI 3.0 Scheduled Execution and "
                 "Model Exchange are not exercised)")


class CheckResult(NamedTuple):
    """The outcome of one check on one FMU."""

    check: str          # check id, e.g. exercise.life-cycle
    outcome: str        # "fail" when a finding is an error, else "pass"; or "skip"
    findings: list      # of Finding (with reproducer), errors first
    note: str = ""      # why skipped

    def to_dict(self) -> dict:
        return {"check": self.check, "outcome": self.outcome, "note": self.note,
                "findings": [f.to_dict() for f in self.findings]}


def finding(fmu: str, rule: str, message: str, reproducer: str | None = None) -> Finding:
    """A finding of the rule with id ``rule``, its severity and section from the registry."""
    r = RULES[rule]
    return Finding(fmu, r.severity, r.id, r.section, message, reproducer=reproducer)


def check_result(check: str, findings: list) -> CheckResult:
    """The outcome of ``check`` from its findings: failed when one of them is an error."""
    order = {s: k for k, s in enumerate(SEVERITIES)}
    findings = sorted(findings, key=lambda f: order[f.severity])
    failed = any(f.severity == ERROR for f in findings)
    return CheckResult(check, FAIL if failed else PASS, findings)


def _last_scenario(trace: str) -> tuple[str, list[str]]:
    label, lines = "", []
    for line in trace.splitlines():
        if line.startswith("## "):
            label, lines = line[3:], []
        else:
            lines.append(line)
    return label, lines


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return "unknown"


class WorkerRun(NamedTuple):
    """What the process of one check left behind."""

    hung: bool
    returncode: int
    stderr: str
    trace: str          # the trace file (every FMI call, see :mod:`.exercise_worker`)
    reply: dict | None  # the result file, when the process ended normally


def _run_worker(cfg: dict, folder: str, timeout: float) -> WorkerRun:
    """Run the worker on ``cfg`` in a process group of its own, killed after ``timeout``."""
    Path(folder, "config.json").write_text(json.dumps(cfg))
    cmd = python_module("orchestrator.compliance.exercise_worker", Path(folder, "config.json"))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, cwd=folder,
                            start_new_session=True)
    hung = False
    try:
        _out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        hung = True
        os.killpg(proc.pid, signal.SIGKILL)
        _out, err = proc.communicate()
    trace_path, reply_path = Path(cfg["trace"]), Path(cfg["result"])
    trace = trace_path.read_text(errors="replace") if trace_path.exists() else ""
    reply = (json.loads(reply_path.read_text())
             if reply_path.exists() and not hung and proc.returncode == 0 else None)
    return WorkerRun(hung, proc.returncode, err.decode(errors="replace").strip(), trace, reply)


def _death(label: str, run: WorkerRun, timeout: float) -> Finding:
    """The finding of a process that did not end normally: the call it hung or died in."""
    scenario, lines = _last_scenario(run.trace)
    last = lines[-1] if lines else ""
    unfinished = last if last and " -> " not in last and not last.startswith("    #") else ""
    where = f" in {unfinished}" if unfinished else (f" after {last}" if last else "")
    rule = "exercise.hang" if run.hung else "exercise.crash"
    if run.hung:
        msg = f"hung{where}: killed after {timeout:g} s"
    elif run.returncode < 0:
        sig = -run.returncode
        msg = f"crashed with signal {sig} ({_signal_name(sig)}){where}"
    else:
        tail = run.stderr.splitlines()[-1] if run.stderr else "no output"
        msg = f"the check's process exited with status {run.returncode}{where}: {tail}"
    if scenario:
        msg = f"{scenario}: {msg}"
    return finding(label, rule, msg, "\n".join(lines) or None)


def run_check(fmu: Path, unzipped: str, check: str, *, timeout: float, seed: int,
              sequences: int, steps: int, fmi: int = 2) -> CheckResult:
    """Run one check in a subprocess; a crash, a hang or a worker failure is a finding."""
    label = Path(fmu).name
    with tempfile.TemporaryDirectory(prefix="exercise-") as tmp:
        cfg = {"fmu": str(Path(fmu).resolve()), "unzipped": str(Path(unzipped).resolve()),
               "check": check.split(".", 1)[1],
               "trace": str(Path(tmp, "trace.txt")), "result": str(Path(tmp, "result.json")),
               "seed": seed, "sequences": sequences, "steps": steps, "fmi": fmi}
        run = _run_worker(cfg, tmp, timeout)
    if run.reply is None:
        return check_result(check, [_death(label, run, timeout)])
    if run.reply["skipped"]:
        return CheckResult(check, SKIP, [], run.reply["skipped"])
    return check_result(check, [finding(label, f["rule"], f["message"], f["reproducer"])
                                for f in run.reply["findings"]])


def _loadable(fmu: Path):
    """(model description, None) when the FMU can be run here, else (None, reason)."""
    import fmpy
    from fmpy import read_model_description
    from ..core.archive import ArchiveRefused, verify
    try:
        verify(fmu)  # nothing is extracted from an archive that holds an unsafe entry
    except ArchiveRefused as exc:
        return None, f"not extracted: {exc.detail}"
    try:
        md = read_model_description(str(fmu), validate=False)
    except Exception as exc:
        return None, f"cannot read the model description: {exc}"
    if md.fmiVersion != "2.0" and not md.fmiVersion.startswith("3."):
        return None, f"fmiVersion {md.fmiVersion!r}: not an FMI 2.0 or 3.0 FMU"
    if md.coSimulation is None:
        if md.fmiVersion.startswith("3."):  # Scheduled Execution or Model Exchange only
            return None, NOT_EXERCISED
        return None, "no CoSimulation interface"
    import zipfile
    ident = md.coSimulation.modelIdentifier
    platform = fmpy.platform if md.fmiVersion == "2.0" else fmpy.platform_tuple
    name = f"binaries/{platform}/{ident}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(fmu) as z:
        if name not in z.namelist():
            return None, f"no {name}: the FMU cannot run on this platform"
    return md, None


def check_ids(checks=None) -> list[str]:
    """The ids of the checks named in ``checks`` (all when None), ``exercise.`` prefixed."""
    return [f"exercise.{c}" if not c.startswith("exercise.") else c for c in (checks or NAMES)]


def exercise_fmu(fmu, *, timeout: float = 30.0, seed: int = 0, sequences: int = 20,
                 steps: int = 5, checks=None, progress=None) -> list[CheckResult]:
    """Every check (or those named in ``checks``) on one FMU, each in its own process;
    ``progress`` (a :class:`~orchestrator.core.progress.TaskProgress`, or None) counts each
    check done."""
    from fmpy import extract
    fmu = Path(fmu)
    label = fmu.name
    ids = check_ids(checks)
    fmi = 2
    try:
        md, why = _loadable(fmu)
        fmi = 3 if md is not None and md.fmiVersion.startswith("3.") else 2
    except Exception as exc:
        why = f"cannot open: {exc}"
    if why == NOT_EXERCISED:
        if progress is not None:
            for i in ids:
                progress.advance(f"{label} {i} not exercised")
        return [CheckResult(i, SKIP, [], why) for i in ids]
    if why:
        if progress is not None:
            for i in ids:
                progress.advance(f"{label} {i} not run")
        return [check_result(LOAD, [finding(label, LOAD, f"{label}: {why}")])] + \
               [CheckResult(i, SKIP, [], "not run: see exercise.load") for i in ids]
    unzipped = str(extract(str(fmu)))
    try:
        out = []
        for i in ids:
            out.append(run_check(fmu, unzipped, i, timeout=timeout, seed=seed,
                                 sequences=sequences, steps=steps, fmi=fmi))
            if progress is not None:
                progress.advance(f"{label} {i} {out[-1].outcome}")
    finally:
        import shutil
        shutil.rmtree(unzipped, ignore_errors=True)
    return out


def exercise_fmus(paths, progress: bool = False, **kw) -> dict[str, list[CheckResult]]:
    """:func:`exercise_fmu` of each path, keyed by the path as given; ``progress``: show each
    check done on standard error (a bar on a terminal, a line otherwise)."""
    from ..core.progress import TaskProgress
    paths = list(paths)
    total = len(paths) * len(check_ids(kw.get("checks")))
    with TaskProgress(total, "check --exercise", "check", enabled=progress) as bar:
        return {str(p): exercise_fmu(p, progress=bar, **kw) for p in paths}


def failed(results) -> bool:
    return any(r.outcome == FAIL for checks in results.values() for r in checks)


__all__ = ["CHECKS", "RULES", "LOAD", "NAMES", "CheckResult", "check_result", "finding",
           "exercise_fmu", "exercise_fmus", "failed", "PASS", "FAIL", "SKIP"]
