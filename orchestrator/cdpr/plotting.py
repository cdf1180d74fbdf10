"""The paper's figures, drawn from results only (no simulation here).

The strategies beyond the paper (names in :data:`BEYOND`) are drawn apart from the paper's
four: in a panel of their own in the time plots, after a separator in the bar chart.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from components.physics.reference import MODELS  # noqa: E402

from .results import Results, position_error  # noqa: E402

#: Figure labels: the reference models' own (physics.reference's registry), then the strategies
#: beyond the paper.
LABELS = {**{name: cls.label for name, cls in MODELS.items()},
          "elasto_static_winch_ff": f"{MODELS['elasto_static'].label} + winch ff",
          "elasto_dynamic_winch_ff": f"{MODELS['elasto_dynamic'].label} + winch ff"}
COLOURS = {"rigid": "tab:blue", "elasto_static": "tab:green", "elasto_dynamic": "tab:red",
           "elasto_dynamic_open_loop": "tab:orange", "elasto_static_winch_ff": "tab:olive",
           "elasto_dynamic_winch_ff": "tab:purple"}
#: Strategies beyond the paper: the feed-forward with the winches' inverse dynamics.
BEYOND = ("elasto_static_winch_ff", "elasto_dynamic_winch_ff")


def plot_path(results: Results, path, exit_points) -> Path:
    """Fig. 2b: the robot, with the desired 3-D path of the end-effector.

    Draws the cable exit points b_i, the three cables at the start pose (from b_i to the EE's
    recorded position at the first row), the frame joining the exit points, and the helix
    x_rg(t) of eq. 10.

    Parameters
    ----------
    results : Results
        A run's results (``reference.x_rg[i]`` and ``plant.x[i]`` are used).
    path : path-like
        PNG file to write.
    exit_points : 3 sequences of 3 floats
        Exit points b_i [m], one row per cable.
    """
    x = results.vector("reference", "x_rg")
    ee0 = results.vector("plant", "x")[0]
    b = np.asarray(exit_points, dtype=float)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    frame = np.vstack([b, b[:1]])
    ax.plot(frame[:, 0], frame[:, 1], frame[:, 2], color="0.6", lw=1, ls="--")
    for i, bi in enumerate(b, start=1):
        ax.plot([bi[0], ee0[0]], [bi[1], ee0[1]], [bi[2], ee0[2]], color="tab:blue", lw=1.2,
                label="cables at the start pose" if i == 1 else None)
        ax.text(bi[0], bi[1], bi[2] + 0.12, f"b{i}")
    ax.scatter(b[:, 0], b[:, 1], b[:, 2], color="k", marker="^", s=40, label="exit points b_i")
    ax.plot(x[:, 0], x[:, 1], x[:, 2], color="k", lw=1, label="desired path x_rg (eq. 10)")
    ax.scatter(*ee0, color="tab:green", s=30, label="EE at the start")
    ax.scatter(*x[-1], color="tab:red", s=30, label="end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_zlim(0.0, max(3.6, float(b[:, 2].max()) + 0.1))
    ax.set_title("The robot and the desired end-effector path (Fig. 2b)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _draw(ax, runs, value):
    for name, res in runs.items():
        ax.plot(res.time, value(res) * 1e3, label=LABELS.get(name, name),
                color=COLOURS.get(name), lw=1)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _time_plot(runs: dict, path, value, ylabel, title) -> Path:
    paper = {n: r for n, r in runs.items() if n not in BEYOND}
    beyond = {n: r for n, r in runs.items() if n in BEYOND}
    if not beyond or not paper:
        fig, ax = plt.subplots(figsize=(7, 4))
        _draw(ax, runs, value)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
    else:
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
        _draw(top, paper, value)
        top.set_ylabel(ylabel)
        top.set_title(f"{title}: the paper's strategies")
        # The paper's best beside the ones beyond it, on their own (much smaller) scale.
        best = {"elasto_dynamic": paper["elasto_dynamic"]} if "elasto_dynamic" in paper else {}
        _draw(bottom, {**best, **beyond}, value)
        if best:
            bottom.lines[0].set_linestyle(":")
            bottom.lines[0].set_label(f"{LABELS['elasto_dynamic']}, the paper's best")
            bottom.legend(fontsize=8)
        bottom.set_ylabel(ylabel)
        bottom.set_xlabel("time [s]")
        bottom.set_title("beyond the paper: winch feed-forward")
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
    """Fig. 4: RMS of ||delta p|| and delta z per strategy, ours beside the paper's.

    The strategies beyond the paper come last, after a dashed separator. The axis is
    logarithmic (the values span more than two decades) and every bar carries its value.
    """
    names = [n for n in metrics if n not in BEYOND] + [n for n in metrics if n in BEYOND]
    n_paper = sum(n not in BEYOND for n in names)
    idx = np.arange(len(names)) + np.array([0.0 if n not in BEYOND else 0.5 for n in names])
    fig, ax = plt.subplots(figsize=(9, 4.5))
    w = 0.27
    bars = [ax.bar(idx - w, [metrics[n]["rms_norm_mm"] for n in names], w, label="RMS ||δp|| (ours)"),
            ax.bar(idx, [metrics[n]["rms_z_mm"] for n in names], w, label="RMS δz (ours)"),
            ax.bar(idx + w, [paper.get(n, {}).get("rms_norm_mm", np.nan) for n in names], w,
                   label="RMS ||δp|| (paper)", color="lightgray", edgecolor="k")]
    for group in bars:
        ax.bar_label(group, fmt="%.3g", fontsize=6, padding=1)
    ax.set_yscale("log")
    if n_paper < len(names):
        sep = (idx[n_paper - 1] + idx[n_paper]) / 2 if n_paper else idx[0] - 0.75
        ax.axvline(sep, color="0.4", ls="--", lw=1)
        ax.text(sep + 0.1, 0.97, "beyond the paper", transform=ax.get_xaxis_transform(),
                va="top", fontsize=9, style="italic")
    ax.set_xticks(idx, [LABELS.get(n, n).replace(" + ", "\n+ ").replace(" (", "\n(") for n in names], fontsize=8)
    ax.set_ylabel("RMS [mm] (log scale)")
    ax.set_title("RMS of the end-effector position error")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(True, axis="y", alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
