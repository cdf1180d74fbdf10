"""The FMUs in Windows hosts (issue 30), under wine: the tests' C hosts cross-compiled with
mingw-w64 load ``binaries/win64/<id>.dll`` in a fresh wine prefix (a Windows "machine" with no
Python), with the Windows CPython embedded in the FMU, or with one installed as a user has it
(a folder with a non-ASCII name, registered per PEP 514). Their results are compared with the
same host's Linux build on the same FMUs. Skipped, in one line, without mingw-w64 or wine.
"""
from __future__ import annotations

import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from c_hosts import (BARE_ENV, c_master_system, compile_c_host, compile_windows_c_host,
                     make_wine, state_host_args, threaded_instances, wine_missing, wine_path)
from components import build
from orchestrator.cdpr.export import resolve
from orchestrator.cdpr.reproduce import paper_scenario_dir
from other_tools import jacobi_variant

H = 1e-3
STOP = 0.5  # s: 500 steps
TOL = 1e-12  # m: the two builds compute the same floating-point operations

pytestmark = pytest.mark.skipif(wine_missing() is not None, reason=str(wine_missing()))


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    return make_wine(tmp_path_factory.mktemp("wine"))


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """The Windows builds of tests/c_host/master.c, threaded_host.c and state_host.c, and the
    Linux builds of the master and the state host."""
    out = tmp_path_factory.mktemp("windows_hosts")
    linux = compile_c_host("master", out)
    if linux is None:
        pytest.skip("no C compiler on this machine")
    return {"master": compile_windows_c_host("master", out),
            "threaded_host": compile_windows_c_host("threaded_host", out), "linux": linux,
            "state_host": compile_windows_c_host("state_host", out),
            "linux_state_host": compile_c_host("state_host", out)}


@pytest.fixture(scope="module")
def windows_embedded(tmp_path_factory):
    """The FMUs built with ``--embed-python`` (both runtimes: Linux's and Windows')."""
    out = tmp_path_factory.mktemp("embedded_win")
    proc = subprocess.run([sys.executable, "-m", "components.build", "--embed-python", "--out",
                           str(out)], capture_output=True, text=True, cwd=build.HERE.parent)
    assert proc.returncode == 0, proc.stderr
    return out


def elasto_static(stop):
    return jacobi_variant(paper_scenario_dir() / "elasto_static.toml", stop)


def linux_run(hosts, fmu_dir, workdir):
    workdir.mkdir()
    system = c_master_system(resolve(elasto_static(STOP), fmu_dir), workdir, STOP, H)
    proc = subprocess.run([str(hosts["linux"]), str(system), str(workdir / "x.csv")],
                          env=BARE_ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.loadtxt(workdir / "x.csv", delimiter=",", skiprows=1)


def windows_run(wine, hosts, fmu_dir, workdir, **env):
    """The Windows master under wine; its results, its log and its wall time."""
    workdir.mkdir()
    system = c_master_system(resolve(elasto_static(STOP), fmu_dir), workdir, STOP, H,
                             logging=True, windows=True)
    started = time.perf_counter()
    proc = wine.run([str(hosts["master"]), wine_path(system), wine_path(workdir / "x.csv")],
                    workdir, **env)
    elapsed = time.perf_counter() - started
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    return np.loadtxt(workdir / "x.csv", delimiter=",", skiprows=1), proc.stderr, elapsed


def runtime_lines(log: str) -> list[str]:
    return [line for line in log.splitlines() if "logRuntime" in line]


def test_every_fmu_has_a_windows_binary_of_system_dlls_only(fmu_dir, tmp_path):
    """binaries/win64/<id>.dll beside the Linux binary; it imports only Windows' own DLLs."""
    for name in build.FMUS:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            names = set(z.namelist())
            assert {f"binaries/linux64/{name}.so", f"binaries/win64/{name}.dll"} <= names
            dll = tmp_path / f"{name}.dll"
            dll.write_bytes(z.read(f"binaries/win64/{name}.dll"))
        dump = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(dll)], capture_output=True,
                              text=True).stdout
        imported = {line.split()[-1].lower() for line in dump.splitlines() if "DLL Name" in line}
        assert imported == {"kernel32.dll", "advapi32.dll", "msvcrt.dll"}, imported
        assert "fmi2Instantiate" in dump and "fmi2DoStep" in dump


def test_the_windows_front_end_compiles_without_warnings(tmp_path):
    settings, why = build.compiler_settings()
    if settings is None:
        pytest.skip(why)
    assert build.compile_windows_loader(tmp_path / "front_end.dll", settings.fmi_include) == ""


def test_embedded_windows_python_on_a_machine_without_python_matches_linux(
        wine, hosts, windows_embedded, tmp_path):
    """The Windows master runs the three embedded FMUs in a wine prefix that has no Python: the
    FMUs' own python313.dll starts once, and x equals the Linux master's to 1e-12 m."""
    assert not list(wine.drive_c().glob("**/python3*.dll"))
    theirs, log, elapsed = windows_run(wine, hosts, windows_embedded, tmp_path / "win")
    lines = runtime_lines(log)
    assert len(lines) == 3 and "from embedded in the FMU" in lines[0], log[-2000:]
    assert all("started by another FMU in this process" in line for line in lines[1:])
    assert "python-win64\\python313.dll" in lines[0]
    mine = linux_run(hosts, windows_embedded, tmp_path / "linux")
    assert theirs.shape == mine.shape == (int(round(STOP / H)), 4)
    assert np.max(np.abs(theirs - mine)) <= TOL
    print(f"\nwine run of {STOP} s, first instantiation included: {elapsed:.2f} s")


def test_an_installed_windows_python_in_a_non_ascii_folder_runs_the_fmus(
        wine, hosts, fmu_dir, tmp_path):
    """No Python in the FMUs: the CPython a user installed (here python.org's embeddable one in
    C:\\Users\\Zoë Müller\\...\\Python313, registered under HKCU per PEP 514) is found through the
    registry and runs them, as on Linux to 1e-12 m."""
    home = wine.drive_c() / "users" / "Zoë Müller" / "AppData" / "Local" / "Programs" / "Python"
    folder = home / "Python313"
    folder.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(__import__("io").BytesIO(build.windows_python_distribution())) as dist:
        for member in dist.namelist():
            if member.startswith("cp313/") and not member.endswith("/"):
                (folder / member[len("cp313/"):]).write_bytes(dist.read(member))
    windows_folder = "C:\\users\\Zoë Müller\\AppData\\Local\\Programs\\Python\\Python313"
    key = "HKCU\\Software\\Python\\PythonCore\\3.13\\InstallPath"
    proc = wine.run(["reg", "add", key, "/ve", "/d", windows_folder, "/f"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    try:
        theirs, log, _ = windows_run(wine, hosts, fmu_dir, tmp_path / "win")
    finally:
        wine.run(["reg", "delete", "HKCU\\Software\\Python", "/f"], tmp_path)
    lines = runtime_lines(log)
    assert len(lines) == 3, log[-2000:]
    assert "from registry HKEY_CURRENT_USER Python 3.13" in lines[0]
    assert "Zoë Müller" in lines[0]
    mine = linux_run(hosts, fmu_dir, tmp_path / "linux")
    assert np.max(np.abs(theirs - mine)) <= TOL


def test_no_windows_python_is_one_message_listing_every_candidate(wine, hosts, fmu_dir, tmp_path):
    """Without a Python in the FMU or on the machine: fmi2Instantiate fails with one message
    that names each place looked at, in order."""
    workdir = tmp_path / "win"
    workdir.mkdir()
    system = c_master_system(resolve(elasto_static(STOP), fmu_dir), workdir, STOP, H,
                             windows=True)
    proc = wine.run([str(hosts["master"]), wine_path(system), wine_path(workdir / "x.csv")],
                    workdir)
    assert proc.returncode == 3, proc.stderr[-2000:]
    message = proc.stderr
    assert message.count("no usable Python runtime") == 1, message
    order = ["embedded: this FMU has none", "registry: no CPython registered",
             "PATH: no python.exe in", "What to do:"]
    positions = [message.find(text) for text in order]
    assert -1 not in positions and positions == sorted(positions), message


def test_embedded_fmus_in_the_threaded_windows_host(wine, hosts, windows_embedded, tmp_path):
    """Four instances on four threads, instantiated behind a barrier: the embedded Windows
    Python is started by whichever thread comes first; 3 runs, each as the sequential one."""
    fmus = {"reference": windows_embedded / "CdprReference.fmu",
            "pid": windows_embedded / "CdprPid.fmu", "plant": windows_embedded / "CdprPlant.fmu",
            "plant2": windows_embedded / "CdprPlant.fmu"}
    instances = threaded_instances(fmus, tmp_path, windows=True)
    runs = [wine.run([str(hosts["threaded_host"]), mode, "100", repr(H), *instances], tmp_path)
            for mode in ["sequential"] + ["threads"] * 3]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout == runs[0].stdout
    assert len(runs[0].stdout.splitlines()) == 4


#: The FMUs of the state round trip: start values (name -> value) and the outputs printed. The
#: reference runs its elasto-dynamic closed-loop predictor (model 2: an internal copy of the plant
#: and of the PID); the plant, pulled off its rest by zeta[1], has noisy sensors whose sample
#: counter is part of the state.
STATE_CASES = {
    "CdprReference": ({"model": 2}, ["x_model[1]", "x_model[2]", "x_model[3]", "tau_rg[1]",
                                     "tau_rg[2]", "tau_rg[3]"]),
    "CdprPlant": ({"zeta[1]": 7.5, "q_noise": 1e-4, "noise_seed": 7},
                  ["x[1]", "x[2]", "x[3]", "q[1]", "q[2]", "q[3]"]),
}
STATE_N, STATE_M = 200, 100  # steps of H before the state is saved, and after it is restored


def state_round_trip(run_host, fmu, workdir, windows, load=None):
    """tests/c_host/state_host.c on ``fmu``: the outputs of the restored run's M steps and of
    the uninterrupted run's N + M steps (arrays of t and the outputs), and the state file."""
    workdir.mkdir()
    starts, outputs = STATE_CASES[fmu.stem]
    state_file = workdir / "fmu.state"
    args = state_host_args(fmu, workdir, starts, outputs, windows)
    path = wine_path if windows else str
    argv = [*args[:3], repr(H), str(STATE_N), str(STATE_M), path(state_file), *args[3:]]
    if load is not None:
        argv.append(f"load:{path(load)}")
    proc = run_host(argv, workdir)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line.split() for line in proc.stdout.splitlines()]
    assert [line[0] for line in lines] == (["state_bytes"] + ["restored"] * STATE_M
                                           + ["uninterrupted"] * (STATE_N + STATE_M)), proc.stdout
    table = {kind: np.array([[float(v) for v in line[1:]] for line in lines if line[0] == kind])
             for kind in ("restored", "uninterrupted")}
    return table["restored"], table["uninterrupted"], state_file


def test_the_fmu_state_round_trip_in_a_windows_host(wine, hosts, windows_embedded, tmp_path):
    """Save the state after N steps, free the instance, restore the bytes into a fresh one
    (nothing else set) and step M more: bit for bit the uninterrupted N + M steps, in the
    Windows host under wine as in the Linux one, for the reference's predictor and the plant;
    the two platforms agree to 1e-12, and each restores the state the other wrote."""
    def linux_host(argv, cwd):
        return subprocess.run([str(hosts["linux_state_host"]), *argv], env=BARE_ENV, cwd=cwd,
                              capture_output=True, text=True, timeout=300)

    def windows_host(argv, cwd):
        return wine.run([str(hosts["state_host"]), *argv], cwd)

    for name in STATE_CASES:
        fmu = windows_embedded / f"{name}.fmu"
        runs = {}
        for platform, host in (("linux", linux_host), ("windows", windows_host)):
            restored, uninterrupted, state = state_round_trip(
                host, fmu, tmp_path / f"{name}_{platform}", platform == "windows")
            assert restored.shape == (STATE_M, 7) and uninterrupted.shape == (STATE_N + STATE_M, 7)
            assert np.array_equal(restored, uninterrupted[STATE_N:]), (name, platform)
            # the state moved: what was restored is no rerun of the start
            assert not np.allclose(uninterrupted[STATE_N, 1:], uninterrupted[0, 1:],
                                   rtol=0, atol=1e-9), (name, uninterrupted[[0, STATE_N]])
            runs[platform] = uninterrupted, state
        assert np.max(np.abs(runs["windows"][0] - runs["linux"][0])) <= TOL, name
        exact = np.array_equal(runs["windows"][0], runs["linux"][0])
        print(f"\n{name}: {runs['linux'][1].stat().st_size} bytes of state; Windows outputs "
              f"{'bit-identical to' if exact else 'within 1e-12 of'} Linux's (largest difference "
              f"{np.max(np.abs(runs['windows'][0] - runs['linux'][0])):.3g})")
        # the state one platform wrote, restored by the other
        for platform, host, other in (("linux", linux_host, "windows"),
                                      ("windows", windows_host, "linux")):
            restored, uninterrupted, _ = state_round_trip(
                host, fmu, tmp_path / f"{name}_{platform}_from_{other}", platform == "windows",
                load=runs[other][1])
            assert np.max(np.abs(restored - uninterrupted[STATE_N:])) <= TOL, (name, platform)


def test_fmi3_windows_dll_under_wine_with_its_embedded_python_matches_linux(
        wine, hosts, windows_embedded, tmp_path):
    """FMI 3.0: binaries/x86_64-windows/<id>.dll of the three embedded FMI 3.0 FMUs (imports:
    Windows' own DLLs; every function fmi3_host calls exported), loaded by tests/c_host/
    fmi3_host.c cross-compiled, in the module's wine prefix (where an earlier test may have
    installed a CPython as a user has it: the FMUs' own must still be the one started):
    instantiated, initialized, 100 Jacobi steps; the FMUs' python313.dll starts once, and x
    equals fmi3_host's Linux run of the same FMUs to 1e-12 m (printed: whether bit for bit)."""
    fmi3 = windows_embedded / "fmi3"
    for name in ("CdprReference", "CdprPid", "CdprPlant"):
        with zipfile.ZipFile(fmi3 / f"{name}.fmu") as z:
            dll = tmp_path / f"{name}.dll"
            dll.write_bytes(z.read(f"binaries/x86_64-windows/{name}.dll"))
        dump = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(dll)], capture_output=True,
                              text=True).stdout
        imported = {line.split()[-1].lower() for line in dump.splitlines() if "DLL Name" in line}
        assert imported == {"kernel32.dll", "advapi32.dll", "msvcrt.dll"}, imported
        assert "fmi3InstantiateCoSimulation" in dump and "fmi3DeserializeFMUState" in dump
    stop = 0.1  # s: 100 steps
    exe = compile_windows_c_host("fmi3_host", tmp_path)
    linux = compile_c_host("fmi3_host", tmp_path)
    runs = {}
    for platform in ("windows", "linux"):
        workdir = tmp_path / platform
        workdir.mkdir()
        system = c_master_system(resolve(elasto_static(stop), windows_embedded), workdir, stop,
                                 H, logging=True, windows=platform == "windows", fmi=3)
        if platform == "windows":
            started = time.perf_counter()
            proc = wine.run([str(exe), "master", wine_path(system), wine_path(workdir / "x.csv")],
                            workdir)
            elapsed = time.perf_counter() - started
            lines = runtime_lines(proc.stderr)
            assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
            assert len(lines) == 3 and "from embedded in the FMU" in lines[0], proc.stderr[-2000:]
            assert "python-win64\\python313.dll" in lines[0]
            assert all("started by another FMU in this process" in line for line in lines[1:])
        else:
            proc = subprocess.run([str(linux), "master", str(system), str(workdir / "x.csv")],
                                  env=BARE_ENV, capture_output=True, text=True, timeout=300)
            assert proc.returncode == 0, proc.stderr[-3000:]
        runs[platform] = np.loadtxt(workdir / "x.csv", delimiter=",", skiprows=1)
    assert runs["windows"].shape == runs["linux"].shape == (100, 4)
    difference = np.max(np.abs(runs["windows"] - runs["linux"]))
    assert difference <= TOL
    print(f"\nFMI 3.0 under wine, 100 steps in {elapsed:.2f} s: "
          f"{'bit-identical to' if difference == 0 else 'within 1e-12 of'} Linux "
          f"(largest difference {difference:.3g})")
