"""The paper's figures, drawn from results only (no simulation here)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from .results import Results, position_error  # noqa: E402

LABELS = {"rigid": "rigid", "elasto_static": "elasto-static",
          "elasto_dynamic": "elasto-dynamic (predictor)",
          "elasto_dynamic_open_loop": "elasto-dynamic (open-loop)"}
COLOURS = {"rigid": "tab:blue", "elasto_static": "tab:green", "elasto_dynamic": "tab:red",
           "elasto_dynamic_open_loop": "tab:orange"}


def plot_path(results: Results, path) -> Path:
    """Fig. 2b: the desired 3-D path of the end-effector."""
    x = results.vector("reference", "x_rg")
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(x[:, 0], x[:, 1], x[:, 2], color="k", lw=1)
    ax.scatter(*x[0], color="tab:green", label="start")
    ax.scatter(*x[-1], color="tab:red", label="end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("Desired end-effector path (eq. 10)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _time_plot(runs: dict, path, value, ylabel, title) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, res in runs.items():
        ax.plot(res.time, value(res) * 1e3, label=LABELS.get(name, name),
                color=COLOURS.get(name), lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_error_norm(runs: dict, path) -> Path:
    """Fig. 3a: ||delta p||(t) for every strategy."""
    return _time_plot(runs, path, lambda r: np.linalg.norm(position_error(r), axis=1),
                      "||δp|| [mm]", "End-effector position error norm")


def plot_error_z(runs: dict, path) -> Path:
    """Fig. 3b: delta z(t) for every strategy."""
    return _time_plot(runs, path, lambda r: position_error(r)[:, 2], "δz [mm]",
                      "End-effector position error along z")


def plot_rms_bars(metrics: dict, paper: dict, path) -> Path:
    """Fig. 4: RMS of ||delta p|| and delta z per strategy, ours beside the paper's."""
    names = list(metrics)
    idx = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4))
    w = 0.27
    ax.bar(idx - w, [metrics[n]["rms_norm_mm"] for n in names], w, label="RMS ||δp|| (ours)")
    ax.bar(idx, [metrics[n]["rms_z_mm"] for n in names], w, label="RMS δz (ours)")
    ax.bar(idx + w, [paper.get(n, {}).get("rms_norm_mm", np.nan) for n in names], w,
           label="RMS ||δp|| (paper)", color="lightgray", edgecolor="k")
    ax.set_xticks(idx, [LABELS.get(n, n) for n in names], rotation=10)
    ax.set_ylabel("RMS [mm]")
    ax.set_title("RMS of the end-effector position error")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
