"""The build of every FMU: stage, build with pythonfmu, compile the front end, repackage, and
write the FMI 3.0 twins.
"""
from __future__ import annotations

import logging
import sys
import tempfile
import zipfile
from pathlib import Path

from . import pythonfmu_binary
from .fingerprint import source_fingerprint
from .layout import (BINARY_KIND_MEMBER, DEFAULT_OUT, FINGERPRINT_MEMBER, FMUS, FRONT_END_KIND,
                     VARIABLES_MEMBER, BuildError)
from .native import (WINDOWS_CC, CompilerSettings, compile_loader, compile_windows_loader,
                     compiler_settings, windows_compiler)
from .runtime import embedded_runtime, windows_embedded_runtime
from .staging import Staged, _stage
from .variables import variable_table

logger = logging.getLogger(__name__)


def _repackage(fmu: Path, model_identifier: str, staged: Staged, fingerprint: str,
               loader: Path | None, embedded: dict[str, bytes],
               windows_loader: Path | None = None) -> None:
    """Rewrite pythonfmu's FMU: with the front end, only our binaries (Linux, and Windows when
    ``windows_loader`` is given), the package and (if any) the embedded runtimes; without it,
    pythonfmu's binaries and the module they load as well."""
    with zipfile.ZipFile(fmu) as z:
        members = {info.filename: z.read(info) for info in z.infolist()}
    shim = f"resources/{staged.shim.name}"
    linux = f"binaries/linux64/{model_identifier}.so"
    if loader is not None:
        if linux not in members:
            raise BuildError(f"pythonfmu wrote no {linux} into {fmu.name}")
        dropped = pythonfmu_binary.binary_members(members, shim)
        members = {k: v for k, v in members.items() if k not in dropped}
        members[linux] = loader.read_bytes()
        if windows_loader is not None:
            members[f"binaries/win64/{model_identifier}.dll"] = windows_loader.read_bytes()
    out = {k: v for k, v in members.items() if not k.startswith("resources/pythonfmu/")
           and not k.startswith(f"resources/{staged.package.name}/")}
    out.update({f"resources/{relative}": data for relative, data in staged.shipped.items()})
    out.update(embedded)
    out[FINGERPRINT_MEMBER] = fingerprint.encode()
    slave = (f"{staged.package.name}.{FMUS[model_identifier]}", model_identifier)
    out[VARIABLES_MEMBER] = variable_table(out["modelDescription.xml"], slave).encode()
    out[BINARY_KIND_MEMBER] = FRONT_END_KIND if loader is not None else pythonfmu_binary.KIND
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in out.items():
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith((".so", ".dll")) else 0o644) << 16
            z.writestr(info, data)
    tmp.replace(fmu)


def _forget(shim: Path, pkg: Path) -> None:
    """Drop the staged modules from ``sys.modules`` and the staging folder from ``sys.path``."""
    for name in [m for m in sys.modules if m == shim.stem or m.split(".")[0] == pkg.name]:
        del sys.modules[name]
    while str(shim.parent) in sys.path:
        sys.path.remove(str(shim.parent))


def _build_one(name: str, stage: Path, out_dir: Path, fingerprint: str,
               settings: CompilerSettings | None, embed_python: bool,
               windows_loader: Path | None = None, robot: dict | None = None) -> Path:
    """Stage, build with pythonfmu, compile the front end and repackage one FMU."""
    from pythonfmu import FmuBuilder

    module = FMUS[name]
    staged = _stage(stage, module, fingerprint, embed_python, robot)
    _forget(staged.shim, staged.package)  # an FMU of this build, loaded here, is not the source
    try:
        path = Path(FmuBuilder.build_FMU(staged.shim, dest=out_dir / f"{name}.fmu",
                                         project_files=[staged.package], canGetAndSetFMUstate=True,
                                         canSerializeFMUstate=True))
        loader = None
        if settings is not None:
            loader = stage / f"{name}.so"
            warnings = compile_loader(loader, settings)
            if warnings:
                sys.stderr.write(f"warning: the C front end compiled with messages:\n{warnings}\n")
        embedded = embedded_runtime(staged.graph, stage / "python") if embed_python else {}
        if embed_python and windows_loader is not None:
            embedded.update(windows_embedded_runtime(staged.graph))
        for extension, libraries in staged.graph.left_out.items():
            sys.stderr.write(f"note: {name}: the embedded Python leaves out {extension}, which "
                             f"needs {', '.join(libraries)}; the FMU's code imports without it\n")
        _repackage(path, name, staged, fingerprint, loader, embedded, windows_loader)
    except BuildError:
        raise
    except Exception as exc:  # pythonfmu raises assorted types; name the FMU
        raise BuildError(f"building {name} from {module}.py failed: {exc}") from exc
    finally:
        _forget(staged.shim, staged.package)  # what pythonfmu's builder imported from the stage
    return path


def build_fmus(out_dir: Path | str = DEFAULT_OUT, embed_python: bool = False,
               fmi: str = "both", robot: dict | None = None) -> dict[str, Path]:
    """Build every FMU into ``out_dir`` (FMI 2.0) and ``out_dir/fmi3`` (FMI 3.0).


    Parameters
    ----------
    out_dir : path
        Destination folder, created if missing.
    embed_python : bool
        Put a minimal Python runtime into each FMU (``resources/python``), so that it runs on a
        machine without Python. Needs the C front end and a shared libpython. Where the Windows
        DLL is built too, the Windows embeddable CPython goes into ``resources/python-win64``.
    fmi : {"2", "3", "both"}
        The FMI versions to build; FMI 3.0 needs the C front end (see
        :mod:`components.build.fmi3_description`).
    robot : dict or None
        The robot the FMUs are built for (the keys of ``components/robot_data.py``'s ROBOT;
        ``orchestrator.cdpr.robot_file.fmu_robot`` makes it from a robot file), written as the
        FMUs' own ``robot_data.py``; None: the source tree's (the paper robot).

    Returns
    -------
    dict
        FMU name (``fmi3/<name>`` for FMI 3.0) -> path of the written ``.fmu`` file.
    """
    from . import fmi3_description

    try:
        versions = fmi3_description.fmi_versions(fmi)
    except fmi3_description.Fmi3Error as err:
        raise BuildError(str(err)) from None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fingerprint = source_fingerprint(robot)
    settings, why_not = compiler_settings()
    if settings is None and versions == (3,):
        raise BuildError(f"FMI 3.0 FMUs need the C front end, which cannot be compiled: {why_not}")
    if settings is None and embed_python:
        raise BuildError(f"--embed-python needs the C front end, which cannot be compiled: {why_not}")
    if settings is None:
        sys.stderr.write(pythonfmu_binary.warning(why_not, 3 in versions))
    windows = settings is not None and windows_compiler() is not None
    if settings is not None and not windows:
        sys.stderr.write(f"note: no binaries/win64 (the FMUs will not run in Windows hosts): no "
                         f"mingw-w64 cross compiler {WINDOWS_CC} on PATH\n")
    built = {}
    with tempfile.TemporaryDirectory(prefix="cdpr_build_") as tmp:
        windows_loader = Path(tmp) / "front_end.dll" if windows else None
        if windows_loader is not None:  # the same DLL for every FMU
            warnings = compile_windows_loader(windows_loader, settings.fmi_include)
            if warnings:
                sys.stderr.write(f"warning: the Windows front end compiled with messages:\n"
                                 f"{warnings}\n")
        fmi2_dir = out_dir if 2 in versions else Path(tmp) / "fmi2"
        for name in FMUS:
            stage = Path(tmp) / name
            stage.mkdir()
            fmu = _build_one(name, stage, fmi2_dir, fingerprint, settings, embed_python,
                             windows_loader, robot)
            if 2 in versions:
                built[name] = fmu
                logger.info("built %s", fmu)
            if 3 in versions and settings is not None:
                fmi3 = out_dir / fmi3_description.FMI3_FOLDER / f"{name}.fmu"
                try:
                    built[f"{fmi3_description.FMI3_FOLDER}/{name}"] = fmi3_description.write_fmu(
                        fmu, fmi3, VARIABLES_MEMBER, BINARY_KIND_MEMBER)
                except fmi3_description.Fmi3Error as err:
                    raise BuildError(str(err)) from None
                logger.info("built %s", fmi3)
    return built
