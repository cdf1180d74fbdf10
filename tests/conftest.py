"""Shared fixtures: default robot data, and the FMUs built once per test session."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from components.physics import geometry, params, trajectory

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def helix():
    return params.HelixParams()


@pytest.fixture(scope="session")
def robot(helix):
    """Default robot, homed at the trajectory start (q = 0 there)."""
    b = np.array(params.DEFAULT_EXIT_POINTS)
    l0 = geometry.cable_vectors(trajectory.start_point(helix), b)[0]
    return params.RobotParams(l0=l0)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Our FMUs, built by the project's own build command into a fresh folder."""
    out = tmp_path_factory.mktemp("fmus")
    proc = subprocess.run([sys.executable, "-m", "components.build", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    for name in ("CdprReference", "CdprPid", "CdprPlant", "CdprCablePlant"):
        assert (out / f"{name}.fmu").is_file()
    return out


@pytest.fixture(scope="session")
def pythonfmu_binary_dir(tmp_path_factory):
    """The FMUs as built where no C compiler is found (PATH empty): pythonfmu's own binary,
    which calls the slaves' pythonfmu methods one by one (the path before the C front end)."""
    out = tmp_path_factory.mktemp("pythonfmu_binary")
    proc = subprocess.run([sys.executable, "-m", "components.build", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO, env={"PATH": ""}, timeout=300)
    assert proc.returncode == 0 and "no C compiler" in proc.stderr, proc.stderr
    return out


def _c_host(tmp_path_factory, name):
    from c_hosts import compile_c_host
    out = compile_c_host(name, tmp_path_factory.mktemp(name))
    if out is None:
        pytest.skip("no C compiler on this machine")
    return out


@pytest.fixture(scope="session")
def c_master(tmp_path_factory):
    """tests/c_host/master.c, compiled: a Jacobi master with no Python in it."""
    return _c_host(tmp_path_factory, "master")


@pytest.fixture(scope="session")
def threaded_host(tmp_path_factory):
    """tests/c_host/threaded_host.c, compiled: every instance on a thread of its own."""
    return _c_host(tmp_path_factory, "threaded_host")
