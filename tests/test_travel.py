"""FMUs that travel: run by a host with another CPython, with no Python at all, or with several
threads, the FMUs compute what our own master computes (issue 15).

The other machine is this one with Pythons hidden in a private mount namespace (see
``c_hosts.py``): every CPython of the building minor version, or every CPython there is. The host
is the C master of ``tests/c_host/master.c`` under ``env -i``; its result is compared with our
orchestrator's Jacobi run of the same scenario. A case that the machine cannot stage (no second
CPython, no mount namespace) is skipped with the reason.
"""
from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from c_hosts import (BARE_ENV, c_master_system, hiding_works, machine_pythons,
                     run_hidden, threaded_instances)
from components import build
from orchestrator.cdpr.export import resolve
from orchestrator.cdpr.reproduce import paper_scenario_dir
from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import run_scenario
from other_tools import jacobi_variant

H = 1e-3
TOL = 1e-9  # m
BUILDING_MINOR = sys.version_info.minor
MAX_EMBEDDED_FMU = 12 * 2**20  # bytes


@pytest.fixture(scope="module")
def hiding():
    why = hiding_works()
    if why:
        pytest.skip(f"cannot hide Pythons here: {why}")
    return machine_pythons()


@pytest.fixture(scope="module")
def embedded_dir(tmp_path_factory):
    """The three FMUs built with ``--embed-python``."""
    out = tmp_path_factory.mktemp("embedded")
    proc = subprocess.run([sys.executable, "-m", "components.build", "--embed-python", "--out",
                           str(out)], capture_output=True, text=True, cwd=build.HERE.parent)
    assert proc.returncode == 0, proc.stderr
    return out


def elasto_static(stop):
    return jacobi_variant(paper_scenario_dir() / "elasto_static.toml", stop)


def ours(tmp_path, fmu_dir, stop):
    summary = run_scenario(elasto_static(stop), tmp_path / "ours", fmu_dir, progress=False)
    assert summary["status"] == "completed", summary["error"]
    return Results.from_csv(summary["results_csv"]).vector("plant", "x")


def run_c_master(c_master, hidden, env, fmu_dir, workdir, stop):
    """The C master on the elasto-static scenario, the ``hidden`` Pythons absent."""
    workdir.mkdir()
    system = c_master_system(resolve(elasto_static(stop), fmu_dir), workdir, stop, H, logging=True)
    csv = workdir / "x.csv"
    proc = run_hidden(hidden, [str(c_master), str(system), str(csv)], env, workdir)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    return np.loadtxt(csv, delimiter=",", skiprows=1), proc.stderr


def assert_matches_ours(theirs, tmp_path, fmu_dir, stop):
    n = int(round(stop / H))
    mine = ours(tmp_path, fmu_dir, stop)
    assert theirs.shape == (n, 4) and mine.shape == (n + 1, 3)
    np.testing.assert_allclose(theirs[:, 0], (np.arange(n) + 1) * H, rtol=0, atol=1e-12)
    assert np.max(np.abs(theirs[:, 1:] - mine[1:])) < TOL


def other_pythons(pythons):
    """CPythons 3.10+ with a shared libpython, of another minor version than the building one."""
    return [p for p in pythons if p.minor != BUILDING_MINOR and p.minor >= 10 and p.libpython]


def runtime_lines(log: str) -> list[str]:
    return [line for line in log.splitlines() if "logRuntime" in line]


def test_another_cpython_on_path_runs_the_fmus(c_master, hiding, tmp_path, fmu_dir):
    """Every CPython 3.X of the building version hidden; the host's python3 on PATH is another
    CPython 3.10+. The FMUs built here run the 15 s elasto-static scenario on it."""
    others = other_pythons(hiding)
    if not others:
        pytest.skip(f"no CPython 3.10+ other than 3.{BUILDING_MINOR} with a shared libpython here")
    other = max(others, key=lambda p: p.minor)
    hidden = [p for p in hiding if p.minor == BUILDING_MINOR]
    env = {"PATH": f"{other.prefix / 'bin'}:/usr/bin:/bin"}
    theirs, log = run_c_master(c_master, hidden, env, fmu_dir, tmp_path / "host", 15.0)
    lines = runtime_lines(log)
    assert len(lines) == 3 and all(f"Python 3.{other.minor}." in l and "python3 on PATH" in l
                                   for l in lines), log[-2000:]
    assert sum("started by another FMU" in l for l in lines) == 2, log[-2000:]
    assert_matches_ours(theirs, tmp_path, fmu_dir, 15.0)


def test_the_python_named_by_pyfmu_python_runs_the_fmus(c_master, hiding, tmp_path, fmu_dir):
    """PYFMU_PYTHON names another CPython's libpython (the oldest other one): it is the one used."""
    others = other_pythons(hiding)
    if not others:
        pytest.skip(f"no CPython 3.10+ other than 3.{BUILDING_MINOR} with a shared libpython here")
    other = min(others, key=lambda p: p.minor)
    hidden = [p for p in hiding if p.minor == BUILDING_MINOR]
    env = {**BARE_ENV, "PYFMU_PYTHON": str(other.libpython)}
    theirs, log = run_c_master(c_master, hidden, env, fmu_dir, tmp_path / "host", 1.0)
    lines = runtime_lines(log)
    assert len(lines) == 3 and all(f"Python 3.{other.minor}." in l and "PYFMU_PYTHON" in l
                                   for l in lines), log[-2000:]
    assert_matches_ours(theirs, tmp_path, fmu_dir, 1.0)


def test_embedded_python_runs_with_no_python_on_the_machine(c_master, hiding, tmp_path, fmu_dir,
                                                            embedded_dir):
    """FMUs built with --embed-python, every CPython of the machine hidden: the same 15 s."""
    for fmu in embedded_dir.glob("*.fmu"):
        assert fmu.stat().st_size <= MAX_EMBEDDED_FMU, (fmu.name, fmu.stat().st_size)
    theirs, log = run_c_master(c_master, hiding, BARE_ENV, embedded_dir, tmp_path / "host", 15.0)
    lines = runtime_lines(log)
    assert len(lines) == 3 and all("embedded in the FMU" in l for l in lines), log[-2000:]
    assert_matches_ours(theirs, tmp_path, fmu_dir, 15.0)


def pid_alone(tmp_path, fmu_dir):
    """A system file of the C master with the PID alone, one step: (its folder, the file)."""
    workdir = tmp_path / "host"
    workdir.mkdir()
    pid = c_master_system(resolve(elasto_static(1.0), fmu_dir), workdir, 1.0, H).read_text()
    system = workdir / "pid.txt"
    system.write_text("".join(l + "\n" for l in pid.splitlines() if l.startswith("fmu pid"))
                      + "run 0 0.001 1\n")
    return workdir, system


def test_no_python_found_is_one_clear_message(c_master, hiding, tmp_path, fmu_dir):
    """Every CPython hidden and none embedded: fmi2Instantiate returns NULL after one message
    that lists what was tried and what to do; the host exits cleanly."""
    workdir, system = pid_alone(tmp_path, fmu_dir)
    proc = run_hidden(hiding, [str(c_master), str(system), str(workdir / "x.csv")], BARE_ENV, workdir)
    assert proc.returncode == 3, proc.stderr  # an FMI call failed: no crash
    assert proc.stderr.count("no usable Python runtime") == 1, proc.stderr
    for tried in ("embedded:", "the Python that built the FMU:", "PATH:", "dynamic linker:",
                  "What to do:", "--embed-python", "PYFMU_PYTHON"):
        assert tried in proc.stderr, proc.stderr
    assert "pid: fmi2Instantiate failed" in proc.stderr


def test_relative_and_writable_path_folders_are_skipped_and_named(c_master, hiding, tmp_path,
                                                                  fmu_dir):
    """PATH holds a relative folder and a world-writable one, each with a python3 in it, before
    the system folders; every CPython hidden. Neither python3 is tried: the message that lists
    the candidates names both folders as skipped, and why."""
    workdir, system = pid_alone(tmp_path, fmu_dir)
    fake = "#!/bin/sh\nexit 0\n"
    (workdir / "bin").mkdir()
    shared = tmp_path / "shared"
    shared.mkdir()
    for folder in (workdir / "bin", shared):
        (folder / "python3").write_text(fake)
        (folder / "python3").chmod(0o755)
    shared.chmod(0o777)
    env = {"PATH": f"bin:{shared}:/usr/bin:/bin"}
    proc = run_hidden(hiding, [str(c_master), str(system), str(workdir / "x.csv")], env, workdir)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.count("no usable Python runtime") == 1, proc.stderr
    assert "PATH: skipped 'bin': a relative folder" in proc.stderr, proc.stderr
    assert f"PATH: skipped {shared}: writable by its group or by others" in proc.stderr, proc.stderr
    assert f"{shared}/python3" not in proc.stderr and "bin/python3" not in proc.stderr, proc.stderr


def test_a_bad_pyfmu_python_is_one_clear_message(c_master, tmp_path, fmu_dir):
    """PYFMU_PYTHON naming nothing usable is said once, with the value, and not searched past."""
    workdir, system = pid_alone(tmp_path, fmu_dir)
    for value, why in (("/nowhere/python3", "does not exist"),
                       (str(system), "has no shared libpython")):
        proc = subprocess.run([str(c_master), str(system), str(workdir / "x.csv")],
                              env={**BARE_ENV, "PYFMU_PYTHON": value}, capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 3, proc.stderr
        assert proc.stderr.count("the Python that PYFMU_PYTHON names is not usable") == 1, proc.stderr
        assert value in proc.stderr and why in proc.stderr and "unset it" in proc.stderr


def test_threaded_host_instantiates_and_steps_the_fmus_concurrently(threaded_host, tmp_path,
                                                                    fmu_dir):
    """The three FMUs and a second plant, instantiated behind a barrier on four threads,
    initialized and stepped concurrently: 20 runs, each a fresh process, none fails, and each
    gives the values of the same instances run one after the other."""
    fmus = {"reference": fmu_dir / "CdprReference.fmu", "pid": fmu_dir / "CdprPid.fmu",
            "plant": fmu_dir / "CdprPlant.fmu", "plant2": fmu_dir / "CdprPlant.fmu"}
    instances = threaded_instances(fmus, tmp_path)
    sequential = subprocess.run([str(threaded_host), "sequential", "200", repr(H), *instances],
                                env=BARE_ENV, capture_output=True, text=True, timeout=120)
    assert sequential.returncode == 0, sequential.stderr
    for run in range(20):
        proc = subprocess.run([str(threaded_host), "threads", "200", repr(H), *instances],
                              env=BARE_ENV, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"run {run}: {proc.returncode}: {proc.stderr[-2000:]}"
        assert proc.stdout == sequential.stdout, f"run {run}"
    assert len(sequential.stdout.splitlines()) == 4


def test_embedded_fmus_in_a_threaded_host_with_no_python(threaded_host, hiding, tmp_path,
                                                         embedded_dir):
    """The embedded runtime started by whichever of four threads comes first, no Python
    installed: 5 runs, each as the sequential one."""
    fmus = {"reference": embedded_dir / "CdprReference.fmu", "pid": embedded_dir / "CdprPid.fmu",
            "plant": embedded_dir / "CdprPlant.fmu", "plant2": embedded_dir / "CdprPlant.fmu"}
    instances = threaded_instances(fmus, tmp_path)
    runs = [run_hidden(hiding, [str(threaded_host), mode, "100", repr(H), *instances], BARE_ENV,
                       tmp_path, timeout=120) for mode in ["sequential"] + ["threads"] * 5]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout == runs[0].stdout
    assert len(runs[0].stdout.splitlines()) == 4


def test_a_python_host_uses_its_own_interpreter_for_an_embedded_fmu(tmp_path, embedded_dir):
    """In fmpy the host's interpreter runs the embedded FMU: no second libpython is mapped."""
    script = textwrap.dedent(f"""
        import json
        from fmpy import simulate_fmu
        result = simulate_fmu({str(embedded_dir / 'CdprPid.fmu')!r}, stop_time=0.01,
                              step_size=1e-3, debug_logging=True)
        maps = open('/proc/self/maps').read()
        print(json.dumps([len(result), 'resources/python/libpython' in maps]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows, mapped = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rows == 11 and mapped is False
    assert "of the host process" in proc.stdout  # the runtime's debug message


def _reachable(modules: dict[str, str], packages: set[str], start: str) -> set[str]:
    """Modules of ``modules`` (name -> source) that import statements, at any depth, reach from
    ``start``, relative imports resolved as Python resolves them (a package's own name is the
    base of its ``__init__``'s relative imports; importing a submodule imports its parents)."""
    seen, todo = set(), [start]
    while todo:
        name = todo.pop()
        if name in seen or name not in modules:
            continue
        seen.add(name)
        here = (name if name in packages else name.rsplit(".", 1)[0]).split(".")
        for node in ast.walk(ast.parse(modules[name])):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = ".".join(here[:len(here) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
                todo += [target, *(f"{target}.{alias.name}" for alias in node.names)]
            elif isinstance(node, ast.Import):
                todo += [alias.name for alias in node.names]
        if "." in name:
            todo.append(name.rsplit(".", 1)[0])
    return seen


def test_each_fmu_ships_what_it_runs_and_nothing_else(tmp_path, fmu_dir):
    """An FMU's package holds exactly the modules its slave module reaches by import
    statements (a resolver written here), all of which a Python host that runs the FMU can
    import; the PID carries none of the plant's or the reference's physics, and no FMU
    pythonfmu's build tools."""
    script = textwrap.dedent(f"""
        import json, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        loaded = set()  # while an instance lives: its last free takes its package out
        for name in {tuple(build.FMUS)!r}:
            path = {str(fmu_dir)!r} + f"/{{name}}.fmu"
            md = read_model_description(path)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=name,
                            instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmu.doStep(0.0, 1e-3)
            loaded |= {{m for m in sys.modules if m.startswith("_cdpr_")}}
            fmu.terminate()
            fmu.freeInstance()
        print(json.dumps(sorted(loaded)))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    loaded = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    for name, module in build.FMUS.items():
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            sources = {m[len("resources/"):-3].replace("/", "."): z.read(m).decode()
                       for m in z.namelist() if m.startswith("resources/_") and m.endswith(".py")}
        modules = {m.removesuffix(".__init__"): text for m, text in sources.items()}
        packages = {m.removesuffix(".__init__") for m in sources if m.endswith(".__init__")}
        root = next(iter(modules)).split(".")[0]
        reachable = _reachable(modules, packages, f"{root}.{module}")
        assert set(modules) == reachable, (name, set(modules) ^ reachable)
        assert {m for m in loaded if m.startswith(root)} <= set(modules)
        assert f"{root}.{module}" in loaded
        if name in ("CdprPid", "CdprEstimator"):
            physics = {m.rsplit(".", 1)[1] for m in modules if ".physics." in m}
            assert not physics & {"plant", "reference", "trajectory", "closed_loop"}, physics
        assert not {m.rsplit(".", 1)[-1] for m in modules} & {"builder", "csvbuilder", "deploy",
                                                               "__main__"}


def test_the_front_end_compiles_without_warnings(tmp_path):
    """-Wall -Wextra, as the build compiles it: no message at all."""
    settings, why = build.compiler_settings()
    if settings is None:
        pytest.skip(why)
    assert build.compile_loader(tmp_path / "front_end.so", settings) == ""
    assert set(build.C_FLAGS) >= {"-Wall", "-Wextra"}
