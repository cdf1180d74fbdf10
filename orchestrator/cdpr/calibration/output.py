"""What ``cdpr-cosim calibrate`` writes: the parameter file scenarios name
(``[model] parameters = "calibration.toml"``), a markdown report and a residual plot.

Every file is written into a temporary folder beside the output and moved into place only
when all are written, so a failure leaves no half of them.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from components.physics.params import cable_stiffness_product

from . import Calibration
from .model import PARAMETER_NAMES, PARAMETER_UNITS, parameter_vector
from ..outputs import claim_output

FILES = ("calibration.toml", "report.md", "residuals.png")


def reference_parameters(cal: Calibration) -> dict:
    """The reference FMU's parameters of the identified model, by FMI name (E from ES with
    the reference model's cable diameter)."""
    out = {}
    for name, value in zip(PARAMETER_NAMES, cal.result.theta):
        if name == "ES":
            out["E"] = float(value) / cable_stiffness_product(1.0, cal.setup.d_cable)
        else:
            out[name] = float(value)
    return out


def _toml(cal: Calibration, source: str) -> str:
    r, ident = cal.result, cal.result.identifiability
    lines = [f"# Identified by cdpr-cosim calibrate from {source} ({len(cal.poses)} poses).",
             "# [parameters]: the reference FMU's parameters by FMI name (SI units);",
             "# a scenario uses them with [model] parameters = \"<this file>\".",
             "[calibration]", f"poses = {len(cal.poses)}",
             f"noise_x_m = {cal.settings.noise_x!r}", f"noise_zeta_Nm = {cal.settings.noise_zeta!r}",
             f"seed = {cal.settings.seed}", f"residual_variance = {r.residual_variance!r}",
             f"rank = {ident.rank}", f"condition_number = {ident.condition!r}", "", "[parameters]"]
    lines += [f'"{k}" = {v!r}' for k, v in reference_parameters(cal).items()]
    lines += ["", "[standard_deviation]  # of each identified unknown, in its unit (ES in N)"]
    lines += [f'"{n}" = {float(s)!r}' for n, s in zip(PARAMETER_NAMES, r.std)]
    return "\n".join(lines) + "\n"


def _report(cal: Calibration, source: str) -> str:
    r, ident = cal.result, cal.result.identifiability
    truth = parameter_vector(cal.setup.plant)
    nominal = parameter_vector(cal.setup.nominal)
    rows = ["| unknown | unit | nominal | identified | std | plant | (identified - plant) / std |",
            "|---|---|---:|---:|---:|---:|---:|"]
    for n, u, a, b, s, t in zip(PARAMETER_NAMES, PARAMETER_UNITS, nominal, r.theta, r.std, truth):
        rows.append(f"| {n} | {u} | {a:.9g} | {b:.9g} | {s:.3g} | {t:.9g} | {(b - t) / s:+.2f} |")
    rx = np.linalg.norm(r.residuals_x, axis=1)
    parts = [f"# Calibration of {source}", "",
             f"{len(cal.poses)} poses held, EE measured with noise {cal.settings.noise_x:g} m per "
             f"axis, torques with {cal.settings.noise_zeta:g} N.m (seed {cal.settings.seed}).", "",
             f"- Jacobian rank {ident.rank} of {len(PARAMETER_NAMES)}, condition number "
             f"{ident.condition:.4g} (unit-norm columns)",
             f"- residual variance s^2 = {r.residual_variance:.4g} (1 when the noise is as assumed)",
             f"- RMS position residual {math.sqrt(np.mean(rx ** 2)) * 1e3:.4f} mm, RMS torque residual "
             f"{math.sqrt(np.mean(r.residuals_zeta ** 2)):.3g} N.m",
             "- undetermined combinations: " + ("; ".join(ident.undetermined) or "none"), "",
             "The plant column holds the plant FMU's own parameters (the truth for our CdprPlant;",
             "ES = E pi d^2 / 4 of the plant). q0 is the winch offset with the plant homed on the",
             "reference FMU's l0.", "", *rows, "", "![residuals](residuals.png)", ""]
    return "\n".join(parts)


def _plot(cal: Calibration, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    r = cal.result
    k = np.arange(1, len(cal.poses) + 1)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, axis in enumerate("xyz"):
        ax1.plot(k, r.residuals_x[:, i] * 1e3, "o", label=axis)
        ax2.plot(k, r.residuals_zeta[:, i], "o", label=f"winch {i + 1}")
    ax1.set_ylabel("EE position residual [mm]")
    ax2.set_ylabel("torque residual [N.m]")
    ax2.set_xlabel("pose")
    for ax in (ax1, ax2):
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: What calibrate writes in its folder (a folder of calibrate's holding anything else is refused
#: unless --overwrite); ``.calibration-*`` is the folder it writes in before the files move.
CALIBRATION_FILES = ("calibration.toml", "report.md", "residuals.png", ".calibration-*")


def write_calibration(cal: Calibration, out_dir, source: str, overwrite: bool = False,
                      inputs=()) -> dict:
    """Write calibration.toml, report.md and residuals.png into ``out_dir``, all or none.

    ``out_dir`` is claimed for ``calibrate`` (:func:`~..outputs.claim_output`, with
    ``overwrite``, which never deletes ``source`` or ``inputs``: the FMUs, the pose file).

    Returns
    -------
    dict
        File name -> path written.
    """
    out_dir = Path(out_dir)
    claim_output(out_dir, "calibrate", overwrite, inputs=[source, *inputs],
                 writes=CALIBRATION_FILES)
    tmp = Path(tempfile.mkdtemp(prefix=".calibration-", dir=out_dir))
    try:
        (tmp / "calibration.toml").write_text(_toml(cal, source))
        (tmp / "report.md").write_text(_report(cal, source))
        _plot(cal, tmp / "residuals.png")
        for name in FILES:
            os.replace(tmp / name, out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {name: str(out_dir / name) for name in FILES}
