"""The fallback without a C compiler: FMI 2.0 FMUs that ship pythonfmu's own binary.

Where the C front end cannot be compiled (no C compiler, or no FMI 2.0 headers), an FMU keeps
what pythonfmu's builder wrote for its binary: ``binaries/``, the module that binary loads
(:data:`SHIM`) and ``resources/slavemodule.txt`` naming it. Such an FMU is of a second class: it
runs in Python hosts only (pythonfmu's binary needs the host's libpython), has none of the front
end's checks, no embedded runtime and no FMI 3.0 twin (FMI 3.0 is a face of the front end only).
It is kept because it still lets a machine without a C compiler build the FMUs and run every
scenario in this project's master, a Python host, at FMI 2.0. Everything the build does for it
lives here; the rest of the build knows it only as "no front end".
"""
from __future__ import annotations

from collections.abc import Iterable

#: ``BINARY_KIND_MEMBER`` of an FMU that ships pythonfmu's binary (the front end's: ``loader``).
KIND = b"pythonfmu"
#: The file pythonfmu's builder writes to name the module its binary loads.
SLAVE_MODULE_MEMBER = "resources/slavemodule.txt"

#: The module pythonfmu's own binary loads (``slavemodule.txt``), used only when an FMU ships that
#: binary (no C compiler); pythonfmu's builder also runs it, as the script it builds from.
#: pythonfmu 0.7 runs this file again at every fmi2Instantiate (to find
#: the slave class) and then releases a reference to the module's namespace that it never took
#: (a Py_DECREF of the borrowed result of PyModule_GetDict). Each run of the file takes the one
#: reference pythonfmu will drop, as a bare Py_IncRef (a holder, such as a list, would release it
#: again at exit). The first run, at import, is not followed by a release: the namespace keeps one
#: reference and is never freed. The C front end needs no such module: it imports the slave.
SHIM = '''"""FMU entry point: the slave class of package {package}."""
import ctypes as _ctypes

from {package}.{module} import {cls}  # noqa: F401

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))  # pythonfmu will Py_DECREF it
'''


def binary_members(members: Iterable[str], shim_member: str) -> set[str]:
    """The members of pythonfmu's FMU that only its binary needs (an FMU with the front end drops
    them): its binaries, the shim ``shim_member`` and ``slavemodule.txt``."""
    return {k for k in members if k.startswith("binaries/")
            or k in (shim_member, SLAVE_MODULE_MEMBER)}


def warning(why_not: str, fmi3_asked: bool) -> str:
    """The one line the build writes when its FMUs get pythonfmu's binary, since the front end
    cannot be compiled for the reason ``why_not``."""
    return (f"warning: FMUs get pythonfmu's own binary, which runs in Python hosts only and has "
            f"none of the C front end's checks"
            f"{' (and no FMI 3.0 FMUs are built)' if fmi3_asked else ''}: {why_not}\n")
