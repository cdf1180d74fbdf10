"""What the build makes, from which source, and the members it writes into every FMU."""
from __future__ import annotations

from pathlib import Path

#: The source folder the FMUs are built from (``components/``).
HERE = Path(__file__).resolve().parent.parent
#: FMU file stem -> slave module in this package (and the class it defines).
FMUS = {"CdprReference": "cdpr_reference", "CdprPid": "cdpr_pid", "CdprPlant": "cdpr_plant",
        "CdprEstimator": "cdpr_estimator", "CdprCablePlant": "cdpr_cable_plant"}
DEFAULT_OUT = Path("fmus")
#: What of this package may go into an FMU (the import graph picks from it).
_CANDIDATES = ("__init__.py", "fmi_support.py", "pythonfmu_api.py", "cdpr_variables.py", "physics")
#: The module of the robot an FMU is built for: the build writes its own into the FMU's package
#: (:func:`robot_module_text`), never into the source tree; its data enter the fingerprint.
ROBOT_MODULE = "robot_data.py"
NATIVE = HERE / "native"
#: Written into every FMU: the fingerprint of the source it was built from.
FINGERPRINT_MEMBER = "resources/BUILD_FINGERPRINT"
#: The model's variables, log categories and slave class, for the C front end (see variable_table).
VARIABLES_MEMBER = "resources/fmi2_variables.txt"
#: Members that tell how the FMU's binary was made (``loader`` or ``pythonfmu``).
BINARY_KIND_MEMBER = "resources/BUILD_BINARY"
#: What ``BINARY_KIND_MEMBER`` holds in an FMU with the C front end (see
#: :mod:`components.build.pythonfmu_binary` for the other kind).
FRONT_END_KIND = b"loader"
#: Where an FMU built with ``embed_python`` keeps its Python runtime.
EMBEDDED_PYTHON = "resources/python"
#: Where an FMU built with ``embed_python`` keeps the Windows Python runtime (the Windows front
#: end looks there).
EMBEDDED_PYTHON_WIN64 = "resources/python-win64"


class BuildError(RuntimeError):
    """An FMU could not be built."""
