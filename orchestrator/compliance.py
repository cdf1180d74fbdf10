"""Compliance checks of any FMI 2.0 co-simulation FMU: fmpy's validator plus our house rules."""
from __future__ import annotations

import zipfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.validation import validate_fmu


def check_fmu(path) -> list[str]:
    """Every compliance problem of one FMU, each prefixed with the file name.

    Runs ``fmpy.validation.validate_fmu`` (schema, names, ModelStructure, start values,
    causality/variability, units), then checks what this project promises on top: a
    co-simulation interface, a DefaultExperiment, a description on every variable and a
    declared unit on every Real, and start values inside [min, max].
    """
    path = Path(path)
    label = path.name
    if not path.exists():
        return [f"{label}: file does not exist"]
    if path.is_file() and not zipfile.is_zipfile(path):
        return [f"{label}: not an FMU (the file is not a ZIP archive)"]
    problems = [f"{label}: {p}" for p in validate_fmu(str(path))]
    try:
        md = read_model_description(str(path))
    except Exception as exc:  # a broken archive: fmpy has already said why
        return problems or [f"{label}: cannot be read: {exc}"]
    if md.coSimulation is None:
        problems.append(f"{label}: no CoSimulation interface")
    if md.defaultExperiment is None:
        problems.append(f"{label}: no DefaultExperiment")
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"{label}: variable '{v.name}' has no description")
        if v.type == "Real":
            unit = v.unit or (v.declaredType.unit if v.declaredType else None)
            if unit is None:
                problems.append(f"{label}: Real variable '{v.name}' has no unit")
        if v.type in ("Real", "Integer") and v.start is not None:
            start = float(v.start)
            if v.min is not None and start < float(v.min):
                problems.append(f"{label}: '{v.name}' start {v.start} is below min {v.min}")
            if v.max is not None and start > float(v.max):
                problems.append(f"{label}: '{v.name}' start {v.start} is above max {v.max}")
    return problems
