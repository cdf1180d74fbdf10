"""The staged sources of one FMU: the candidate modules, its robot module and pythonfmu's
runtime, cut down to the slave's import graph, in the package of the FMU's unique name.
"""
from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from . import pythonfmu_binary
from .fingerprint import package_name
from .imports import ImportGraph, import_graph, portable_graph
from .layout import _CANDIDATES, FMUS, HERE, ROBOT_MODULE, BuildError
from .robot import robot_module_text

#: pythonfmu's modules the slaves may use (its build tools are never copied).
PYTHONFMU_RUNTIME = ("_version.py", "default_experiment.py", "enums.py", "fmi2slave.py",
                     "logmsg.py", "variables.py")


def _write_candidates(pkg: Path, robot: dict | None = None) -> None:
    """This package's candidate modules, the robot module (the source tree's, or for ``robot``
    one written here) and pythonfmu's runtime modules, in ``pkg``."""
    import pythonfmu

    for name in (*_CANDIDATES, *[f"{m}.py" for m in FMUS.values()]):
        src = HERE / name
        if src.is_dir():
            shutil.copytree(src, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, pkg / name)
    if robot is None:
        shutil.copy2(HERE / ROBOT_MODULE, pkg / ROBOT_MODULE)
    else:
        (pkg / ROBOT_MODULE).write_text(robot_module_text(robot))
    api = pkg / "pythonfmu_api.py"
    relative = re.sub(r"^from pythonfmu\.", "from .pythonfmu.", api.read_text(), flags=re.M)
    absolute = re.findall(r"^\s*(?:from|import) pythonfmu\b.*$", relative, flags=re.M)
    if absolute:
        raise BuildError(f"{api.name}: {absolute[0].strip()!r}: every pythonfmu name must come "
                         "from 'from pythonfmu.<module> import ...' (the FMU imports its own copy)")
    api.write_text(relative)
    copy = pkg / "pythonfmu"
    copy.mkdir()
    (copy / "__init__.py").write_text('"""The pythonfmu runtime modules this FMU was built with."""\n')
    for name in PYTHONFMU_RUNTIME:
        shutil.copy2(Path(pythonfmu.__file__).parent / name, copy / name)


@dataclass
class Staged:
    """An FMU's staged sources: the shim and the package pythonfmu's builder runs (with the
    installed pythonfmu, whose Fmi2Slave it looks for), the slave's import graph, and what the
    FMU ships under ``resources/`` (the graph's files, with the FMU's own pythonfmu copy)."""

    shim: Path
    package: Path
    graph: ImportGraph
    shipped: dict[str, bytes]


def _stage(tmp: Path, module: str, fingerprint: str, embed_python: bool,
           robot: dict | None = None) -> Staged:
    """Find the slave's import graph, and write the package pythonfmu's builder runs into ``tmp``
    (for the robot data ``robot``; None: ``components/robot_data.py``'s)."""
    pkg_name = package_name(module, fingerprint)
    candidates = tmp / "candidates"
    (candidates / pkg_name).mkdir(parents=True)
    _write_candidates(candidates / pkg_name, robot)
    graph = (portable_graph if embed_python else import_graph)(
        candidates, f"{pkg_name}.{module}", _slave_class_name(module))
    shipped = {p.relative_to(candidates).as_posix(): p.read_bytes()
               for p in sorted(graph.package_files)}
    pkg = tmp / pkg_name
    for relative in shipped:
        if relative.startswith(f"{pkg_name}/pythonfmu/"):
            continue  # the builder imports the installed pythonfmu
        target = tmp / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        if relative == f"{pkg_name}/{ROBOT_MODULE}":  # the FMU's own robot
            target.write_bytes(shipped[relative])
        else:
            shutil.copy2(HERE / Path(relative).relative_to(pkg_name), target)
    shutil.rmtree(candidates)
    shim = tmp / f"{pkg_name.lstrip('_')}.py"
    shim.write_text(pythonfmu_binary.SHIM.format(package=pkg_name, module=module,
                                                 cls=_slave_class_name(module)))
    return Staged(shim, pkg, graph, shipped)


def _slave_class_name(module: str) -> str:
    return {v: k for k, v in FMUS.items()}[module]
