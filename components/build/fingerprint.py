"""The source fingerprint: what an FMU is built from, and whether built FMUs are current."""
from __future__ import annotations

import hashlib
import sys
import zipfile
from pathlib import Path

from .layout import _CANDIDATES, DEFAULT_OUT, FINGERPRINT_MEMBER, FMUS, HERE, NATIVE
from .native import windows_compiler
from .robot import default_robot


#: This package: the build, whose every module decides what goes into an FMU.
BUILD = Path(__file__).resolve().parent


def _source_files() -> list[Path]:
    """Every file an FMU is built from: the slave modules, this package's modules, the C front
    end and the candidate modules (see ``_CANDIDATES``)."""
    files = [HERE / f"{m}.py" for m in FMUS.values()]
    files += sorted(BUILD.glob("*.py"))
    files += sorted(NATIVE.glob("*.c")) + sorted(NATIVE.glob("*.h"))
    for name in _CANDIDATES:
        path = HERE / name
        files += sorted(path.glob("*.py")) if path.is_dir() else [path]
    return sorted(files)


def source_fingerprint(robot: dict | None = None) -> str:
    """SHA-256 of what an FMU is built from: every source file it may carry (slave modules, glue,
    physics, C front end), the robot data (``robot``, default :func:`default_robot`: so the
    default build and one for ``robots/paper.toml`` are the same), this build package,
    pythonfmu's version and the building Python's."""
    import pythonfmu

    digest = hashlib.sha256()
    for f in _source_files():
        digest.update(str(f.relative_to(HERE)).encode() + b"\0" + f.read_bytes())
    digest.update(b"robot\0" + repr(sorted((default_robot() if robot is None else robot).items()))
                  .encode())
    digest.update(f"pythonfmu {pythonfmu.__version__}\0python {sys.version}\0{sys.base_prefix}".encode())
    # The binaries an FMU gets: one built before the cross compiler was installed is not current.
    digest.update(f"\0binaries linux64{' win64' if windows_compiler() else ''}".encode())
    return digest.hexdigest()


def package_name(module: str, fingerprint: str) -> str:
    """The FMU's unique package name: ``_<slave module>_<first 12 hex digits of the source hash>``."""
    return f"_{module}_{fingerprint[:12]}"


def fmus_up_to_date(out_dir: Path | str = DEFAULT_OUT, robot: dict | None = None) -> bool:
    """True when every FMU exists in ``out_dir`` and was built from the current source for the
    robot data ``robot`` (default: :func:`default_robot`)."""
    current = source_fingerprint(robot)
    for name in FMUS:
        path = Path(out_dir) / f"{name}.fmu"
        try:
            with zipfile.ZipFile(path) as z:
                if z.read(FINGERPRINT_MEMBER).decode() != current:
                    return False
        except (OSError, KeyError, zipfile.BadZipFile):
            return False
    return True
