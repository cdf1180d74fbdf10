"""What a study writes from its samples: summary.json, table.md and the figures."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np


def strategy_stats(rows: list) -> dict:
    """n_ok, n_failed and the median, 95th percentile (linear interpolation) and maximum of
    RMS ||delta p|| [mm] over the completed rows (:class:`~.rows.SampleRow`) of one scenario."""
    ok = [v for v in (r.metric("rms_norm_mm") for r in rows) if v is not None]
    failed = sum(1 for r in rows if r.status == "failed")
    out = {"n_ok": len(ok), "n_failed": failed}
    if ok:
        a = np.array(ok)
        out.update(median_rms_mm=float(np.median(a)), p95_rms_mm=float(np.percentile(a, 95)),
                   max_rms_mm=float(np.max(a)))
    else:
        out.update(median_rms_mm=None, p95_rms_mm=None, max_rms_mm=None)
    return out


def _fmt(v):
    if v is None:
        return "–"
    return f"{v:.3f}" if abs(v) < 1 else f"{v:.2f}"


def write_table(summary: dict, path) -> str:
    """Markdown table of the strategies' statistics."""
    n = summary["study"]["samples_per_scenario"]
    lines = [f"| strategy | runs ok / failed (of {n}) | median RMS ‖δp‖ [mm] | p95 RMS ‖δp‖ [mm] "
             "| max RMS ‖δp‖ [mm] |", "|---|---|---|---|---|"]
    for name, s in summary["strategies"].items():
        lines.append(f"| {name} | {s['n_ok']} / {s['n_failed']} | {_fmt(s['median_rms_mm'])} "
                     f"| {_fmt(s['p95_rms_mm'])} | {_fmt(s['max_rms_mm'])} |")
    if summary["study"]["n_missing"]:
        lines.append(f"\n**Incomplete: {summary['study']['n_missing']} runs missing.**")
    text = "\n".join(lines) + "\n"
    Path(path).write_text(text)
    return text


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def plot_box(by_strategy: dict, path, title: str) -> None:
    """Box plot of RMS ||delta p|| per strategy (log scale), whiskers at 5 and 95 %."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [n for n, v in by_strategy.items() if v]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(names)), 4.5))
    ax.boxplot([by_strategy[n] for n in names], whis=(5, 95), showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), [n.replace("_", "\n") for n in names], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("RMS ‖δp‖ [mm]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_against(column: str, points: dict, path, unit: str = "") -> None:
    """RMS ||delta p|| against the drawn value of one parameter, one series per strategy;
    ``unit`` is the unit its FMU declares (the axis says "no unit declared" without one)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, (x, y) in points.items():
        if x:
            ax.plot(x, y, "o", ms=3, label=name)
    ax.set_yscale("log")
    ax.set_xlabel(f"{column} [{unit}]" if unit else f"{column} (no unit declared)")
    ax.set_ylabel("RMS ‖δp‖ [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _float(text):
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _vary_entry(v) -> dict:
    spread = ({"relative" if v.relative else "absolute": v.spread} if v.random
              else {"values": list(v.values)})
    return {"parameter": v.column, "draw": v.draw, **spread}


def _study_entry(study, plan, n_missing: int, workers, scheduler) -> dict:
    return {"name": study.name, "source": study.source, "description": study.description,
            "seed": study.seed, "samples": study.samples,
            "samples_per_scenario": study.n_samples(), "scenarios": plan.scenarios,
            "simulation": study.simulation, "vary": [_vary_entry(v) for v in study.vary],
            "fingerprint": plan.fingerprint, "n_runs": len(plan.tasks), "n_missing": n_missing,
            "complete": n_missing == 0, "workers": workers, "scheduler": scheduler or "LocalCluster"}


def plot_study(study, by_name: dict, out_dir: Path, n_missing: int, units=None) -> None:
    """box_rms.png, and rms_vs_<parameter>.png for every varied parameter with values, its
    axis in the unit of ``units`` (column -> unit)."""
    rms = {n: [v for v in (r.metric("rms_norm_mm") for r in rows) if v is not None]
           for n, rows in by_name.items()}
    if not any(rms.values()):
        return
    title = f"{study.name}: {study.n_samples()} samples per strategy"
    if n_missing:
        title += f" ({n_missing} runs missing)"
    plot_box(rms, out_dir / "box_rms.png", title)
    for v in study.vary:
        points = {}
        for n, rows in by_name.items():
            pairs = [(_float(r.values.get(v.column)), r.metric("rms_norm_mm")) for r in rows]
            pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
            points[n] = ([x for x, _ in pairs], [y for _, y in pairs])
        if any(p[0] for p in points.values()):
            plot_against(v.column, points, out_dir / f"rms_vs_{_safe(v.column)}.png",
                         (units or {}).get(v.column, ""))


def write_report(study, plan, rows: dict, out_dir, wall_time_s: float, workers=None,
                 scheduler=None, timings=None) -> dict:
    """Write summary.json, table.md, box_rms.png and rms_vs_<parameter>.png.

    ``rows``: (sample, scenario) -> :class:`~.rows.SampleRow`. ``wall_time_s`` and
    ``timings`` (planning, running) cover this invocation up to the report; writing the
    report itself is not included. Only the rows the plan asks for count (a samples.csv may
    hold more, from a run with a larger ``--samples``); the last row of a (sample, scenario)
    wins.

    Returns
    -------
    dict
        The content of summary.json.
    """
    out_dir = Path(out_dir)
    wanted = [t.key for t in plan.tasks]
    final = {k: rows[k] for k in wanted if k in rows and rows[k].status in ("completed", "failed")}
    by_name = {n: [r for (k, s), r in final.items() if s == n] for n in plan.scenarios}
    n_missing = len(wanted) - len(final)
    failures = [{"sample": k, "scenario": s, "error": r.error}
                for (k, s), r in sorted(final.items()) if r.status == "failed"]
    summary = {"strategies": {n: strategy_stats(rs) for n, rs in by_name.items()},
               "study": _study_entry(study, plan, n_missing, workers, scheduler),
               "failures": failures[:50], "wall_time_s": wall_time_s, "timings_s": timings or {}}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_table(summary, out_dir / "table.md")
    plot_study(study, by_name, out_dir, n_missing, plan.units)
    return summary
