"""What `pip install .` (not editable) ships: every package of the source tree and every scenario
folder, as pyproject.toml lists them (a package left out installs fine and fails on import)."""
from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _setuptools():
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_of_the_tree_is_listed():
    listed = set(_setuptools()["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts)
             for top in ("components", "orchestrator") for p in (REPO / top).rglob("__init__.py")}
    assert found - listed == set(), "packages missing from pyproject.toml"


def test_every_scenario_folder_is_package_data():
    patterns = set(_setuptools()["package-data"]["orchestrator.scenarios"])
    folders = {p.parent.name for p in (REPO / "scenarios").rglob("*.toml")}
    assert {f"{f}/*.toml" for f in folders} - patterns == set(), "scenario folders not shipped"


def test_the_robot_files_are_package_data():
    setuptools = _setuptools()
    assert setuptools["package-dir"]["orchestrator.robots"] == "robots"
    assert "orchestrator.robots" in setuptools["packages"]
    assert any((REPO / "robots").glob("*.toml"))
    assert setuptools["package-data"]["orchestrator.robots"] == ["*.toml"]
