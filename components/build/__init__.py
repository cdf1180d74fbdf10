"""Build the FMUs of ``FMUS`` with pythonfmu (``python -m components.build``, ``cdpr-cosim build``).

Each FMU is made to run in any FMI host, unchanged:

- **Its own code only.** Under ``resources/`` it carries one package with a name no other FMU
  or host package uses, ``_<slave module>_<source fingerprint>`` (for instance
  ``_cdpr_plant_3fa2c1d4e5b6``), holding exactly the modules its slave imports, found from the
  slave's import graph (:func:`import_graph`): of this package, of pythonfmu's Python side
  (copied in as ``pythonfmu/``), nothing else. So a host that has imported this repository's
  ``components``, or another FMU built from other source, never lends its modules to this FMU.
- **Standard library only.** Nothing the FMU runs imports numpy or any other package; the build
  fails, naming the module, if the graph reaches outside the standard library.
- **Any host.** ``binaries/linux64/<modelIdentifier>.so`` is our C front end
  (``components/native/``: the FMI functions, the Python runtime, the calls into the slave),
  compiled here with the system C compiler. It needs no Python headers and works with any
  CPython 3.10 or newer that it finds at run time, or (``--embed-python``) the minimal runtime
  the build puts into ``resources/python/``: this Python's libpython, the standard-library
  modules of the import graph and of the interpreter's start as a zip of ``.pyc`` files, and the
  extension modules among them. Without a C compiler or FMI headers the build says so in one
  line and ships pythonfmu's own binary (and the module it loads), which runs in Python hosts
  only and has none of the front end's checks.
- **Windows hosts too.** Where a mingw-w64 cross compiler (``x86_64-w64-mingw32-gcc``) is
  found, the same front end is also compiled into ``binaries/win64/<modelIdentifier>.dll``
  (``python_runtime_win.c`` is its runtime layer); with ``--embed-python`` the FMU then also
  carries python.org's embeddable CPython for Windows in ``resources/python-win64/`` (see
  :func:`windows_embedded_runtime`). Without the cross compiler the build says so in one line.

One job per module: :mod:`.layout` (what is built, from where, the members every FMU gets),
:mod:`.fingerprint` (the source files and their fingerprint, whether FMUs are current),
:mod:`.robot` (the robot an FMU is built for), :mod:`.imports` (the slave's import graph),
:mod:`.staging` (an FMU's package, cut to that graph), :mod:`.native` (compiling the front end),
:mod:`.runtime` (the embedded Python runtimes), :mod:`.cache` (this user's private cache),
:mod:`.variables` (the front end's variable table, whose contract is
``components/native/model_table.h``), :mod:`.package` (building and repackaging every FMU),
:mod:`.fmi3_description` (the FMI 3.0 twins), :mod:`.pythonfmu_binary` (the fallback without
a C compiler) and :mod:`.cli` (the command line). The names other modules use are re-exported
here.
"""
from __future__ import annotations

from .cache import PrivateCacheError, check_private, private_cache, private_folder
from .cli import main
from .fingerprint import fmus_up_to_date, package_name, source_fingerprint
from .imports import (GLIBC_LIBRARIES, ImportGraph, direct_imports, import_graph, needed_libraries,
                      portable_graph, resolved_libraries)
from .layout import (BINARY_KIND_MEMBER, DEFAULT_OUT, EMBEDDED_PYTHON, EMBEDDED_PYTHON_WIN64,
                     FINGERPRINT_MEMBER, FMUS, FRONT_END_KIND, HERE, NATIVE, ROBOT_MODULE,
                     VARIABLES_MEMBER, BuildError)
from .native import (C_FLAGS, WINDOWS_C_FLAGS, WINDOWS_CC, CompilerSettings, compile_loader,
                     compile_windows_loader, compiler_settings, shared_libpython, windows_compiler)
from .package import build_fmus
from .pythonfmu_binary import SHIM
from .robot import default_robot, robot_build, robot_module_text
from .runtime import (WINDOWS_PYTHON, WINDOWS_PYTHON_FILES, WindowsPython, embedded_runtime,
                      pip_download_command, windows_embedded_runtime, windows_python_distribution)
from .staging import PYTHONFMU_RUNTIME, Staged
from .variables import variable_table

__all__ = [
    "BINARY_KIND_MEMBER", "C_FLAGS", "DEFAULT_OUT", "EMBEDDED_PYTHON", "EMBEDDED_PYTHON_WIN64",
    "FINGERPRINT_MEMBER", "FMUS", "FRONT_END_KIND", "GLIBC_LIBRARIES", "HERE", "NATIVE",
    "PYTHONFMU_RUNTIME", "ROBOT_MODULE", "SHIM", "VARIABLES_MEMBER", "WINDOWS_CC",
    "WINDOWS_C_FLAGS", "WINDOWS_PYTHON", "WINDOWS_PYTHON_FILES", "BuildError",
    "CompilerSettings", "ImportGraph", "PrivateCacheError", "Staged", "WindowsPython",
    "build_fmus", "check_private", "compile_loader", "compile_windows_loader",
    "compiler_settings", "default_robot", "direct_imports", "embedded_runtime",
    "fmus_up_to_date", "import_graph", "main", "needed_libraries", "package_name",
    "pip_download_command", "portable_graph", "private_cache", "private_folder",
    "resolved_libraries", "robot_build", "robot_module_text", "shared_libpython",
    "source_fingerprint", "variable_table", "windows_compiler", "windows_embedded_runtime",
    "windows_python_distribution",
]
