"""Our FMI 3.0 FMUs in a C host of the tests' own (issue 29): tests/c_host/fmi3_host.c, with no
Python in it, run under ``env -i``, couples the reference, the PID and the plant as the FMI 2.0
master tests/c_host/master.c does, runs one instance per thread as threaded_host.c does, and
round-trips the FMU state as state_host.c does. Each run is compared, as text printed with
%.17g (which gives every double back exactly), with the FMI 2.0 host's run of the FMI 2.0
builds: bit for bit. The embedded runtime (``--embed-python``) is run with every CPython of the
machine hidden, as tests/test_travel.py does for FMI 2.0.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from c_hosts import (BARE_ENV, c_master_system, compile_c_host, hiding_works, machine_pythons,
                     run_hidden, state_host_args, threaded_instances)
from components import build
from orchestrator.cdpr.export import resolve
from orchestrator.cdpr.reproduce import paper_scenario_dir
from other_tools import jacobi_variant

H = 1e-3
STOP = 1.0  # s: 1000 Jacobi steps
#: ``env -i``: the hosts see PATH=/usr/bin:/bin and nothing else of the test's environment.
ENV_I = ["env", "-i", *(f"{k}={v}" for k, v in BARE_ENV.items())]


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """The FMI 3.0 host and the three FMI 2.0 hosts it is compared with, compiled."""
    out = tmp_path_factory.mktemp("fmi3_hosts")
    compiled = {name: compile_c_host(name, out)
                for name in ("fmi3_host", "master", "threaded_host", "state_host")}
    if None in compiled.values():
        pytest.skip("no C compiler on this machine")
    return compiled


def elasto_static(stop):
    return jacobi_variant(paper_scenario_dir() / "elasto_static.toml", stop)


def env_i(argv, cwd, timeout=300):
    proc = subprocess.run([*ENV_I, *map(str, argv)], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def coupled_run(host_argv, fmu_dir, workdir, fmi, **system):
    """The elasto-static scenario (Jacobi) of STOP s in a C master; its CSV as text."""
    workdir.mkdir()
    path = c_master_system(resolve(elasto_static(STOP), fmu_dir), workdir, STOP, H, fmi=fmi,
                           **system)
    env_i([*host_argv, path, workdir / "x.csv"], workdir)
    return (workdir / "x.csv").read_text()


def assert_moving_run(csv_text):
    """A CSV of STOP / H steps whose end effector moved (no run of constants)."""
    x = np.loadtxt(csv_text.splitlines(), delimiter=",", skiprows=1)
    assert x.shape == (int(round(STOP / H)), 4)
    assert np.ptp(x[:, 1:], axis=0).max() > 1e-3, x[[0, -1]]


def test_fmi3_host_couples_the_three_fmus_as_the_fmi2_master_bit_for_bit(hosts, fmu_dir,
                                                                         tmp_path):
    """Reference, PID and plant in fmi3_host's Jacobi master under env -i, 1000 steps: the
    recorded x equals master.c's run of the FMI 2.0 builds, every digit."""
    fmi3 = coupled_run([hosts["fmi3_host"], "master"], fmu_dir, tmp_path / "fmi3", 3)
    fmi2 = coupled_run([hosts["master"]], fmu_dir, tmp_path / "fmi2", 2)
    assert_moving_run(fmi3)
    assert fmi3 == fmi2


def test_fmi3_host_on_threads_equals_sequential_and_fmi2(hosts, fmu_dir, tmp_path):
    """The three FMUs and a second plant, one instance per thread, instantiated behind a
    barrier: 10 runs, each a fresh process under env -i, each the sequential run's values,
    which are threaded_host.c's of the FMI 2.0 builds, bit for bit."""
    names = {"reference": "CdprReference", "pid": "CdprPid", "plant": "CdprPlant",
             "plant2": "CdprPlant"}
    fmi3 = threaded_instances({i: fmu_dir / "fmi3" / f"{n}.fmu" for i, n in names.items()},
                              tmp_path / "fmi3")
    fmi2 = threaded_instances({i: fmu_dir / f"{n}.fmu" for i, n in names.items()},
                              tmp_path / "fmi2")
    sequential = env_i([hosts["fmi3_host"], "sequential", 200, repr(H), *fmi3], tmp_path).stdout
    assert len(sequential.splitlines()) == 4
    assert sequential == env_i([hosts["threaded_host"], "sequential", 200, repr(H), *fmi2],
                               tmp_path).stdout
    for run in range(10):
        threaded = env_i([hosts["fmi3_host"], "threads", 200, repr(H), *fmi3], tmp_path).stdout
        assert threaded == sequential, f"run {run}"


#: The FMUs of the state round trip, as in tests/test_windows.py: start values and outputs.
STATE_CASES = {
    "CdprReference": ({"model": 2}, ["x_model[1]", "x_model[2]", "x_model[3]", "tau_rg[1]",
                                     "tau_rg[2]", "tau_rg[3]"]),
    "CdprPlant": ({"zeta[1]": 7.5, "q_noise": 1e-4, "noise_seed": 7},
                  ["x[1]", "x[2]", "x[3]", "q[1]", "q[2]", "q[3]"]),
}
STATE_N, STATE_M = 200, 100


def state_run(argv, fmu, workdir):
    """``argv`` (a state host) on ``fmu``: its standard output and the state file's bytes."""
    workdir.mkdir()
    starts, outputs = STATE_CASES[fmu.stem]
    args = state_host_args(fmu, workdir, starts, outputs)
    state = workdir / "fmu.state"
    proc = env_i([*argv, *args[:3], repr(H), STATE_N, STATE_M, state, *args[3:]], workdir)
    return proc.stdout, state.read_bytes()


@pytest.mark.parametrize("name", sorted(STATE_CASES))
def test_fmi3_state_survives_serialize_into_a_fresh_instance(hosts, fmu_dir, tmp_path, name):
    """fmi3GetFMUState and fmi3SerializeFMUState after N steps, the instance freed; a fresh
    instance, nothing set, fmi3DeserializeFMUState and fmi3SetFMUState, M steps: the outputs are
    the uninterrupted run's, bit for bit; and all of it is state_host.c's FMI 2.0 run."""
    out3, state3 = state_run([hosts["fmi3_host"], "state"], fmu_dir / "fmi3" / f"{name}.fmu",
                             tmp_path / "fmi3")
    out2, state2 = state_run([hosts["state_host"]], fmu_dir / f"{name}.fmu", tmp_path / "fmi2")
    lines = [line.split() for line in out3.splitlines()]
    assert [line[0] for line in lines] == (["state_bytes"] + ["restored"] * STATE_M
                                           + ["uninterrupted"] * (STATE_N + STATE_M)), out3
    restored = [line[1:] for line in lines if line[0] == "restored"]
    uninterrupted = [line[1:] for line in lines if line[0] == "uninterrupted"]
    assert restored == uninterrupted[STATE_N:]
    assert uninterrupted[STATE_N][1:] != uninterrupted[0][1:]  # the state had moved
    assert out3 == out2
    assert len(state3) == len(state2) > 0


@pytest.fixture(scope="module")
def hiding():
    why = hiding_works()
    if why:
        pytest.skip(f"cannot hide Pythons here: {why}")
    return machine_pythons()


def test_embedded_fmi3_fmus_run_with_no_python_on_the_machine(hosts, hiding, fmu_dir, tmp_path):
    """``--embed-python --fmi 3``; every CPython of the machine hidden (a private mount
    namespace), env -i: fmi3_host's master starts the FMUs' own runtime once, and x equals the
    FMI 2.0 master's on the FMUs built here (their Python found as the building one), every
    digit; so do four instances on threads."""
    out = tmp_path / "embedded"
    proc = subprocess.run([sys.executable, "-m", "components.build", "--embed-python", "--fmi",
                           "3", "--out", str(out)], capture_output=True, text=True,
                          cwd=build.HERE.parent, timeout=900)
    assert proc.returncode == 0, proc.stderr
    workdir = tmp_path / "host"
    workdir.mkdir()
    system = c_master_system(resolve(elasto_static(STOP), fmu_dir), workdir, STOP, H,
                             logging=True, fmi=3, fmi3_dir=out / "fmi3")
    run = run_hidden(hiding, [str(hosts["fmi3_host"]), "master", str(system),
                              str(workdir / "x.csv")], BARE_ENV, workdir)
    assert run.returncode == 0, run.stderr[-3000:]
    runtime = [line for line in run.stderr.splitlines() if "logRuntime" in line]
    assert len(runtime) == 3 and "embedded in the FMU" in runtime[0], run.stderr[-2000:]
    assert all("started by another FMU" in line for line in runtime[1:]), runtime
    fmi2 = coupled_run([hosts["master"]], fmu_dir, tmp_path / "fmi2", 2)
    assert (workdir / "x.csv").read_text() == fmi2

    names = {"reference": "CdprReference", "pid": "CdprPid", "plant": "CdprPlant",
             "plant2": "CdprPlant"}
    instances = threaded_instances({i: out / "fmi3" / f"{n}.fmu" for i, n in names.items()},
                                   tmp_path / "threads")
    runs = [run_hidden(hiding, [str(hosts["fmi3_host"]), mode, "100", repr(H), *instances],
                       BARE_ENV, tmp_path, timeout=120) for mode in ("sequential", "threads")]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert runs[1].stdout == runs[0].stdout and len(runs[0].stdout.splitlines()) == 4
