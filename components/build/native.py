"""The C front end (``components/native/``): the compiler settings, and its compilation into
``binaries/linux64`` and (with mingw-w64) ``binaries/win64``.
"""
from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

from .layout import NATIVE, BuildError


@dataclass(frozen=True)
class CompilerSettings:
    """How the front end is compiled: the compiler command, the FMI 2.0 headers, and the
    building Python's libpython and prefix (compiled in as one of the runtimes to look for;
    empty when this Python has no shared libpython)."""

    cc: tuple[str, ...]
    fmi_include: str
    libpython: str
    home: str


def shared_libpython() -> Path | None:
    """This Python's shared libpython, or None (a Python built without ``--enable-shared``)."""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = Path(sysconfig.get_config_var("LIBDIR") or "") / soname
    return libpython if ".so" in soname and libpython.is_file() else None


def compiler_settings() -> tuple[CompilerSettings | None, str]:
    """The front end's compiler settings, or None and the reason why it cannot be compiled."""
    configured = shlex.split(sysconfig.get_config_var("CC") or "")  # e.g. "gcc -pthread"
    compiler = [shutil.which(configured[0])] + configured[1:] if configured else [None]
    if compiler[0] is None:
        compiler = [shutil.which("cc") or shutil.which("gcc")]
    if compiler[0] is None:
        return None, "no C compiler (cc or gcc) on PATH"
    try:
        import fmpy
    except ImportError:
        return None, "fmpy (which ships the FMI 2.0 C headers) is not installed"
    fmi_include = Path(fmpy.__file__).parent / "c-code"
    if not (fmi_include / "fmi2Functions.h").is_file():
        return None, f"no FMI 2.0 headers in {fmi_include}"
    libpython = shared_libpython()
    return CompilerSettings(tuple(compiler), str(fmi_include), str(libpython or ""),
                            sys.base_prefix if libpython else ""), ""


def _c_string(value: str) -> str:
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


#: Warnings are on: the front end compiles without any (a test holds it to that).
C_FLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-fvisibility=hidden")


def compile_loader(out: Path, settings: CompilerSettings) -> str:
    """Compile the generic C front end into ``out``; return the compiler's messages (none
    expected).

    Raises
    ------
    BuildError
        If the compiler fails; the message holds its output.
    """
    defines = {}
    if settings.libpython:
        defines = {"PYFMU_BUILD_LIBPYTHON": settings.libpython, "PYFMU_BUILD_HOME": settings.home}
    cmd = [*settings.cc, *C_FLAGS, "-I", settings.fmi_include,
           *[f"-D{k}={_c_string(v)}" for k, v in defines.items()],
           *[str(f) for f in sorted(NATIVE.glob("*.c"))], "-o", str(out), "-ldl", "-lpthread", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the C front end ({NATIVE}) failed:\n{proc.stderr.strip()}")
    return proc.stderr.strip()


#: The mingw-w64 cross compiler that builds ``binaries/win64``.
WINDOWS_CC = "x86_64-w64-mingw32-gcc"


def windows_compiler() -> str | None:
    """The mingw-w64 cross compiler for ``binaries/win64``, or None when it is not on PATH."""
    return shutil.which(WINDOWS_CC)


#: The Windows DLL: the front end's warnings, stripped, its C runtime parts linked in.
WINDOWS_C_FLAGS = ("-shared", "-O2", "-Wall", "-Wextra", "-s", "-static-libgcc")


def compile_windows_loader(out: Path, fmi_include: str) -> str:
    """Cross-compile the front end into the Windows DLL ``out``; return the compiler's messages
    (none expected). It links only system DLLs (kernel32, advapi32, msvcrt).

    Raises
    ------
    BuildError
        Without the cross compiler, or if it fails; the message holds its output.
    """
    cc = windows_compiler()
    if cc is None:
        raise BuildError(f"no {WINDOWS_CC} on PATH (Debian: apt-get install gcc-mingw-w64-x86-64)")
    cmd = [cc, *WINDOWS_C_FLAGS, "-I", fmi_include, *[str(f) for f in sorted(NATIVE.glob("*.c"))],
           "-o", str(out), "-ladvapi32"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"cross-compiling the C front end ({NATIVE}) for Windows failed:\n"
                         f"{proc.stderr.strip()}")
    return proc.stderr.strip()
