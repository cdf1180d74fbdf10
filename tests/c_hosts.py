"""Hosts with no Python in them, for the tests: the C masters of ``tests/c_host/``, the system
files they read, and a machine whose Pythons are hidden (a private mount namespace).

Hiding: ``unshare -m`` gives the command its own mount table, in which a tmpfs is mounted over
each hidden Python's standard library and /dev/null over its libpython and executables, so that
for the command (and only for it) that Python is not installed. It needs root (CI runs as root)
and a kernel that allows mount namespaces; :func:`hiding_works` tells.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

HERE = Path(__file__).resolve().parent
#: The environment of a host that knows nothing about Python: no LD_PRELOAD, LD_LIBRARY_PATH,
#: PYTHONPATH or PYTHONHOME.
BARE_ENV = {"PATH": "/usr/bin:/bin"}


def compile_c_host(name: str, out_dir: Path) -> Path | None:
    """Compile ``tests/c_host/<name>.c`` into ``out_dir``; None when there is no C compiler."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    out = out_dir / name
    proc = subprocess.run([cc, "-O1", "-I",
                           str(Path(fmpy.__file__).parent / "c-code"), "-o", str(out),
                           str(HERE / "c_host" / f"{name}.c"), "-ldl", "-lpthread"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def wine_path(path: Path) -> str:
    """The Windows name of a file of this machine under wine (drive Z: is /)."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


def wine_uri(path: Path) -> str:
    """The file URI a Windows host gives for ``path`` under wine: file:///Z:/..."""
    return "file:///Z:" + Path(path).resolve().as_uri()[len("file://"):]


def fmi3_counterpart(fmu: Path) -> Path:
    """The FMI 3.0 build of an FMI 2.0 FMU of ours: ``<its folder>/fmi3/<its name>``."""
    return Path(fmu).parent / "fmi3" / Path(fmu).name


class Binary(NamedTuple):
    """What a host passes to instantiate an unzipped FMU: the shared library, the resources (an
    FMI 2.0 URI or an FMI 3.0 path) and the GUID or instantiation token."""

    library: str
    resources: str
    token: str


def unzipped_binary(md, unzipped: Path, windows: bool = False) -> Binary:
    """The :class:`Binary` of the FMU of model description ``md`` unzipped in ``unzipped``, for a
    Linux host or (``windows``) a Windows one under wine; FMI 2.0 or 3.0 as ``md`` says."""
    identifier = md.coSimulation.modelIdentifier
    resources = unzipped / "resources"
    if md.fmiVersion.startswith("3"):  # binaries/<arch>-<os>, a resource path with its separator
        if windows:
            return Binary(wine_path(unzipped / "binaries" / "x86_64-windows" / f"{identifier}.dll"),
                          wine_path(resources) + "\\", md.instantiationToken)
        return Binary(str(unzipped / "binaries" / "x86_64-linux" / f"{identifier}.so"),
                      f"{resources}/", md.instantiationToken)
    if windows:
        return Binary(wine_path(unzipped / "binaries" / "win64" / f"{identifier}.dll"),
                      wine_uri(resources), md.guid)
    return Binary(str(unzipped / "binaries" / "linux64" / f"{identifier}.so"), resources.as_uri(),
                  md.guid)


def c_master_system(run, workdir: Path, stop: float, h: float, logging: bool = False,
                    windows: bool = False, fmi: int = 2, fmi3_dir: Path | None = None) -> Path:
    """The system file of tests/c_host/master.c for a resolved run, with the FMUs unzipped
    into ``workdir`` (a fresh folder outside the repository and the virtual environment);
    ``windows``: for the master's Windows build under wine (binaries/win64, Z: paths);
    ``fmi=3``: for ``fmi3_host master``, on the FMI 3.0 builds of the run's FMUs (the same
    value references; an Enumeration set as an Int64), taken from ``fmi3_dir`` when given (the
    same file names), else from the ``fmi3/`` folder beside each."""
    from fmpy import extract, read_model_description
    lines = ["logging"] if logging else []
    vrs = {}
    for inst in run.system.order:
        source = Path(run.system.fmus[inst])
        fmu = workdir / source.name
        if fmi == 3:
            source = fmi3_dir / source.name if fmi3_dir else fmi3_counterpart(source)
        shutil.copy2(source, fmu)
        md = read_model_description(str(fmu))
        vrs[inst] = {v.name: v.valueReference for v in md.modelVariables}
        unzipped = Path(extract(str(fmu), unzipdir=str(workdir / inst)))
        binary = unzipped_binary(md, unzipped, windows)
        lines.append(f"fmu {inst} {binary.library} {binary.resources} {binary.token}")
    for inst, values in run.parameters.items():
        for name, value in values.items():
            kind = run.types[inst][name].lower()
            if kind == "enumeration" and fmi == 2:
                kind = "integer"  # set with fmi2SetInteger
            text = repr(float(value)) if kind == "real" else str(int(value))
            lines.append(f"{kind} {inst} {vrs[inst][name]} {text}")
    for c in run.system.connections:
        lines.append(f"connect {c.source} {vrs[c.source][c.source_var]} {c.target} "
                     f"{vrs[c.target][c.target_var]}")
    for i in (1, 2, 3):
        lines.append(f"record plant {vrs['plant'][f'x[{i}]']} x{i}")
    lines.append(f"run 0.0 {h!r} {int(round(stop / h))}")
    path = workdir / "system.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def threaded_instances(fmus: dict[str, Path], workdir: Path, windows: bool = False) -> list[str]:
    """The INSTANCE arguments of tests/c_host/threaded_host.c (of ``fmi3_host threads`` for FMI
    3.0 FMUs): instance name -> FMU file, each unzipped into ``workdir``, printing all its Real
    (Float64) outputs (``windows``: for its Windows build under wine)."""
    from fmpy import extract, read_model_description
    out = []
    for inst, fmu in fmus.items():
        md = read_model_description(str(fmu))
        unzipped = Path(extract(str(fmu), unzipdir=str(workdir / inst)))
        binary = unzipped_binary(md, unzipped, windows)
        vrs = ":".join(str(v.valueReference) for v in md.modelVariables
                       if v.causality == "output" and v.type in ("Real", "Float64"))
        out.append(f"{inst},{binary.library},{binary.resources},{binary.token},{vrs}")
    return out


def state_host_args(fmu: Path, workdir: Path, starts: dict[str, float], outputs: list[str],
                    windows: bool = False) -> list[str]:
    """The arguments of tests/c_host/state_host.c (of ``fmi3_host state`` for an FMI 3.0 FMU)
    for ``fmu``, unzipped into ``workdir``: LIBRARY RESOURCES GUID-OR-TOKEN, then the start
    values ``starts`` (variable name -> value) and the Real ``outputs`` to print, by name
    (``windows``: for its Windows build under wine)."""
    from fmpy import extract, read_model_description
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    unzipped = Path(extract(str(fmu), unzipdir=str(workdir / fmu.stem)))
    kinds = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b",
             "Float64": "r", "Int32": "i"}
    if md.fmiVersion.startswith("3"):
        kinds["Enumeration"] = "e"  # an Int64 in FMI 3.0
    args = list(unzipped_binary(md, unzipped, windows))
    for name, value in starts.items():
        v = variables[name]
        text = repr(float(value)) if kinds[v.type] == "r" else str(int(value))
        args.append(f"{kinds[v.type]}:{v.valueReference}={text}")
    args += [f"o:{variables[name].valueReference}" for name in outputs]
    return args


# --- Windows hosts under wine -----------------------------------------------------------------------
WINDOWS_CC = "x86_64-w64-mingw32-gcc"


def wine_missing() -> str | None:
    """None when Windows hosts can be built and run here, else what is missing."""
    missing = [tool for tool in (WINDOWS_CC, "wine") if shutil.which(tool) is None]
    return (f"no {' or '.join(missing)} (Debian: apt-get install gcc-mingw-w64-x86-64 wine64)"
            if missing else None)


def compile_windows_c_host(name: str, out_dir: Path) -> Path:
    """Cross-compile ``tests/c_host/<name>.c`` into ``out_dir/<name>.exe`` (static: the exe
    needs no mingw DLL)."""
    import fmpy
    out = out_dir / f"{name}.exe"
    proc = subprocess.run([WINDOWS_CC, "-O1", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                           "-o", str(out), str(HERE / "c_host" / f"{name}.c"), "-static",
                           "-lpthread"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


@dataclass(frozen=True)
class Wine:
    """A private wine prefix (a Windows "machine" with no Python installed) and how to run a
    Windows program in it, its output captured through pipes (a Windows Python's standard
    streams need pipes under wine, not files)."""

    prefix: Path

    def env(self, **extra: str) -> dict[str, str]:
        return {"PATH": "/usr/bin:/bin", "HOME": str(self.prefix.parent), "WINEPREFIX": str(self.prefix),
                "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml=", "LANG": "C.UTF-8",
                **extra}

    def run(self, argv: list[str], cwd: Path, timeout: float = 600,
            **extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(["wine", *argv], capture_output=True, text=True, cwd=cwd,
                              env=self.env(**extra), timeout=timeout)

    def drive_c(self) -> Path:
        return self.prefix / "drive_c"


def make_wine(folder: Path) -> Wine:
    """A fresh wine prefix in ``folder`` (wineboot: about two seconds)."""
    wine = Wine(folder / "wineprefix")
    proc = subprocess.run(["wineboot", "--init"], capture_output=True, text=True,
                          env=wine.env(), timeout=300)
    assert proc.returncode == 0 and wine.drive_c().is_dir(), proc.stderr[-2000:]
    subprocess.run(["wineserver", "--wait"], env=wine.env(), timeout=300)
    return wine


# --- the machine's Pythons, and hiding them -------------------------------------------------------
@dataclass
class Installed:
    """A CPython installation: its prefix, 3.X, and the files that make it usable."""

    prefix: Path
    minor: int
    stdlib: Path
    libraries: list[Path] = field(default_factory=list)  # its shared libpython files
    executables: list[Path] = field(default_factory=list)

    @property
    def libpython(self) -> Path | None:
        named = [p for p in self.libraries if p.name == f"libpython3.{self.minor}.so.1.0"]
        return named[0] if named else None


def _prefixes() -> set[Path]:
    """Where CPythons live here: the system prefixes, this Python's, its siblings (pyenv)."""
    base = Path(sys.base_prefix)
    found = {Path("/usr"), Path("/usr/local"), base, *base.parent.glob("*")}
    return {p for p in found if p.is_dir()}


def machine_pythons() -> list[Installed]:
    """Every CPython 3 found under the usual prefixes, with its libpython and executables."""
    out = []
    for prefix in sorted(_prefixes()):
        for stdlib in sorted((prefix / "lib").glob("python3.*")):
            match = re.fullmatch(r"python3\.(\d+)", stdlib.name)
            if not match or not (stdlib / "os.py").is_file():
                continue
            minor = int(match.group(1))
            libs = [*(prefix / "lib").glob(f"libpython3.{minor}.so*"),
                    *(prefix / "lib").glob(f"*/libpython3.{minor}.so*")]
            exes = [p for p in (prefix / "bin").glob(f"python3.{minor}*") if p.is_file()]
            out.append(Installed(prefix, minor, stdlib,
                                 sorted({p.resolve() for p in libs if p.exists()}),
                                 sorted({p.resolve() for p in exes})))
    return out


def hide_script(hidden: list[Installed]) -> str:
    """Shell lines that hide these Pythons in the current mount namespace."""
    lines = []
    for python in hidden:
        lines.append(f"mount -t tmpfs none '{python.stdlib}'")
        lines += [f"mount --bind /dev/null '{f}'" for f in (*python.libraries, *python.executables)]
    return "\n".join(lines)


def hiding_works() -> str | None:
    """None when a private mount namespace with a tmpfs can be made here, else why not."""
    if shutil.which("unshare") is None:
        return "unshare is not installed"
    proc = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs none \"$(mktemp -d)\""],
                          capture_output=True, text=True)
    return None if proc.returncode == 0 else f"no private mount namespace: {proc.stderr.strip()}"


def run_hidden(hidden: list[Installed], argv: list[str], env: dict[str, str], cwd: Path,
               timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``argv`` with ``env`` only, on this machine with the ``hidden`` Pythons absent."""
    script = hide_script(hidden) + '\nexec env -i "$@"\n'
    assignments = [f"{k}={v}" for k, v in env.items()]
    return subprocess.run(["unshare", "-m", "sh", "-e", "-c", script, "sh", *assignments, *argv],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)
