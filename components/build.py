"""Build the three FMUs with pythonfmu.

Each FMU carries, under ``resources/``, its slave script (a unique module name), the
``components`` package's FMI glue and pure physics, and pythonfmu itself, so it runs in any
Python host that has numpy, with nothing from this repository installed.
"""
from __future__ import annotations

import argparse
import hashlib
import logging
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: FMU file stem -> slave script in this package.
FMUS = {"CdprReference": "cdpr_reference.py", "CdprPid": "cdpr_pid.py", "CdprPlant": "cdpr_plant.py"}
DEFAULT_OUT = Path("fmus")
_SHIPPED = ("__init__.py", "fmi_support.py", "physics")
#: Written into every FMU: the fingerprint of the source it was built from.
FINGERPRINT_MEMBER = "resources/components/BUILD_FINGERPRINT"

logger = logging.getLogger(__name__)


class BuildError(RuntimeError):
    """An FMU could not be built."""


def source_fingerprint() -> str:
    """SHA-256 of every source file an FMU carries (slave scripts, glue and physics)."""
    files = sorted([HERE / f for f in FMUS.values()] + [HERE / "__init__.py", HERE / "fmi_support.py"]
                   + list((HERE / "physics").glob("*.py")))
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.name.encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()


def fmus_up_to_date(out_dir: Path | str = DEFAULT_OUT) -> bool:
    """True when every FMU exists in ``out_dir`` and was built from the current source."""
    current = source_fingerprint()
    for name in FMUS:
        path = Path(out_dir) / f"{name}.fmu"
        try:
            with zipfile.ZipFile(path) as z:
                if z.read(FINGERPRINT_MEMBER).decode() != current:
                    return False
        except (OSError, KeyError, zipfile.BadZipFile):
            return False
    return True


def _stage_package(tmp: Path) -> Path:
    pkg = tmp / "components"
    pkg.mkdir()
    for name in _SHIPPED:
        src = HERE / name
        if src.is_dir():
            shutil.copytree(src, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, pkg / name)
    (pkg / "BUILD_FINGERPRINT").write_text(source_fingerprint())
    return pkg


def build_fmus(out_dir: Path | str = DEFAULT_OUT) -> dict[str, Path]:
    """Build every FMU into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Destination folder, created if missing.

    Returns
    -------
    dict
        FMU name -> path of the written ``.fmu`` file.
    """
    from pythonfmu import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    built = {}
    with tempfile.TemporaryDirectory(prefix="cdpr_build_") as tmp:
        pkg = _stage_package(Path(tmp))
        for name, script in FMUS.items():
            try:
                path = FmuBuilder.build_FMU(HERE / script, dest=out_dir / f"{name}.fmu",
                                            project_files=[pkg], canGetAndSetFMUstate=True,
                                            canSerializeFMUstate=True)
            except Exception as exc:  # pythonfmu raises assorted types; name the FMU
                raise BuildError(f"building {name} from {script} failed: {exc}") from exc
            built[name] = Path(path)
            logger.info("built %s", path)
    return built


def main(argv=None) -> int:
    """Command-line entry: ``python -m components.build [--out DIR]``."""
    parser = argparse.ArgumentParser(description="Build the CDPR FMUs (FMI 2.0 co-simulation).")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: fmus/)")
    args = parser.parse_args(argv)
    try:
        built = build_fmus(args.out)
    except BuildError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 1
    for path in built.values():
        sys.stdout.write(f"{path}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
