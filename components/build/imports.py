"""What an FMU carries: the slave's import graph (its own package's files, the standard-library
modules and extension modules it loads, and the libraries those need).
"""
from __future__ import annotations

import ast
import json
import modulefinder
import subprocess
import sys
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

from .layout import BuildError

#: Libraries every Linux x86-64 machine has (glibc's); an embedded extension module may need
#: no other.
GLIBC_LIBRARIES = {"libc.so.6", "libm.so.6", "libpthread.so.0", "libdl.so.2", "librt.so.1",
                   "libutil.so.1", "ld-linux-x86-64.so.2"}


@dataclass
class ImportGraph:
    """What a slave module imports, transitively: the files of its own package to ship, and the
    standard-library modules an interpreter loads for it (pure ones and extension modules, by
    name and file; the interpreter's start-up modules included)."""

    package_files: set[Path] = field(default_factory=set)
    stdlib: dict[str, Path] = field(default_factory=dict)
    extensions: dict[str, Path] = field(default_factory=dict)
    #: Libraries beyond glibc's that extension modules need, carried along: soname -> file.
    bundled: dict[str, Path] = field(default_factory=dict)
    #: Extension modules left out (they need libraries that cannot be carried) -> those libraries.
    left_out: dict[str, list[str]] = field(default_factory=dict)


def _stdlib_dir() -> Path:
    return Path(sysconfig.get_paths()["stdlib"]).resolve()


def direct_imports(files) -> set[str]:
    """The absolute module names that ``import`` statements in ``files`` name, at any depth
    (inside functions too)."""
    names = set()
    for path in files:
        for node in ast.walk(ast.parse(Path(path).read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module)
    return names


#: Run by this Python, isolated: import what the FMU's code imports (with the modules named in
#: argv[2] made unimportable), take an instance of the slave class argv[4] of module argv[3]
#: through a life cycle with an FMU state (modules imported inside functions load then), and
#: print what got loaded.
_PROBE = """
import importlib, json, sys
sys.path.insert(0, sys.argv[1])
for name in filter(None, sys.argv[2].split(",")):
    sys.modules[name] = None
for name in [sys.argv[3], *sys.argv[5:]]:
    importlib.import_module(name)
cls = getattr(sys.modules[sys.argv[3]], sys.argv[4])
slave = cls(instance_name="probe", resources=sys.argv[1], visible=False)
slave.setup_experiment(0.0, None, None)
slave.enter_initialization_mode()
slave.exit_initialization_mode()
slave.do_step(0.0, 1e-3)
state = cls._fmu_state_from_bytes(cls._fmu_state_to_bytes(slave._get_fmu_state()), slave)
slave._set_fmu_state(state)
slave.terminate()
print(json.dumps({n: getattr(m, "__file__", None) for n, m in sys.modules.items()}))
"""


def import_graph(search_dir: Path, module: str, cls: str,
                 blocked: tuple[str, ...] = ()) -> ImportGraph:
    """The modules importing ``module`` (found in ``search_dir``) needs.

    Its package's own modules are found by following its imports (modulefinder); every
    standard-library module those name directly is then imported, with the slave module, in an
    isolated interpreter of this Python, which also takes an instance of the slave class ``cls``
    through a life cycle; what that interpreter has loaded is the standard-library part (so a module the standard library imports only in a branch or
    function that the FMU's code never reaches is not shipped). ``blocked`` modules are made
    unimportable in that interpreter (optional imports then take their fallbacks).

    Raises
    ------
    BuildError
        If the FMU's code imports a module outside the standard library and its own package.
    """
    finder = modulefinder.ModuleFinder(path=[str(search_dir)])
    finder.import_hook(module)
    own = search_dir.resolve()
    graph = ImportGraph(package_files={Path(m.__file__).resolve() for m in finder.modules.values()
                                       if m.__file__ and Path(m.__file__).resolve().is_relative_to(own)})
    direct = sorted(n for n in direct_imports(graph.package_files) if n != "__future__")
    foreign = [n for n in direct if n.split(".")[0] not in sys.stdlib_module_names]
    if foreign:
        raise BuildError(f"{module} imports modules outside the standard library and the FMU's "
                         f"package: {', '.join(foreign)}")
    proc = subprocess.run([sys.executable, "-I", "-S", "-c", _PROBE, str(search_dir),
                           ",".join(blocked), module, cls, *direct], capture_output=True, text=True)
    if proc.returncode != 0:
        without = f" without {', '.join(blocked)}" if blocked else ""
        raise BuildError(f"importing {module} in an isolated interpreter{without} failed:\n"
                         f"{proc.stderr.strip()}")
    stdlib = _stdlib_dir()
    for name, file in json.loads(proc.stdout).items():
        path = Path(file).resolve() if file else None
        if path is None or not path.is_relative_to(stdlib) or "site-packages" in path.parts:
            continue  # built in, frozen without a file, or the FMU's own package
        (graph.extensions if path.suffix == ".so" else graph.stdlib)[name] = path
    return graph


def needed_libraries(binary: Path) -> list[str]:
    """The sonames a shared object needs (its ELF DT_NEEDED entries, read with objdump)."""
    proc = subprocess.run(["objdump", "-p", str(binary)], capture_output=True, text=True)
    return [line.split()[1] for line in proc.stdout.splitlines() if line.strip().startswith("NEEDED")]


def resolved_libraries(binary: Path) -> dict[str, Path]:
    """Soname -> file of the libraries the dynamic linker gives ``binary`` here (ldd)."""
    proc = subprocess.run(["ldd", str(binary)], capture_output=True, text=True)
    found = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[1] == "=>" and parts[2].startswith("/"):
            found[parts[0]] = Path(parts[2])
    return found


def _beyond_glibc(graph: ImportGraph) -> tuple[dict[str, Path], dict[str, list[str]]]:
    """The libraries beyond glibc's that the graph's extension modules need: those the FMU can
    carry (found here, needing nothing beyond glibc themselves), and per extension module the
    ones it cannot."""
    bundled, missing = {}, {}
    for name, path in graph.extensions.items():
        extra = sorted(set(needed_libraries(path)) - GLIBC_LIBRARIES)
        found = resolved_libraries(path) if extra else {}
        portable = {so: found[so] for so in extra if so in found
                    and not set(needed_libraries(found[so])) - GLIBC_LIBRARIES}
        if len(portable) == len(extra):
            bundled.update(portable)
        else:
            missing[name] = extra
    return bundled, missing


def portable_graph(search_dir: Path, module: str, cls: str) -> ImportGraph:
    """The import graph for an embedded runtime. An extension module that needs a library
    beyond glibc's brings that library along (``graph.bundled``) when the library itself needs
    only glibc; otherwise it is left out, and the graph is found again without it, so the FMU's
    code is known to import without it (the standard library imports such modules optionally);
    where it cannot, the build fails naming the module."""
    graph = import_graph(search_dir, module, cls)
    bundled, left_out = _beyond_glibc(graph)
    if left_out:
        try:
            graph = import_graph(search_dir, module, cls, blocked=tuple(sorted(left_out)))
        except BuildError as exc:
            needs = "; ".join(f"{n} needs {', '.join(l)}" for n, l in sorted(left_out.items()))
            raise BuildError(f"cannot embed Python: {needs}, which a machine without Python may "
                             f"lack, and the FMU's code does not import without them ({exc})") from exc
        bundled, _ = _beyond_glibc(graph)
    graph.bundled, graph.left_out = bundled, left_out
    return graph
