"""The sweep's report: OUT/report.md and OUT/heatmaps.png.

- success rate overall, and the failure classes with their counts (tools.sweep.table);
- two heatmaps over the spec's two report axes: success rate and median rmsd_mm per cell
  (a value list: one cell per value; a continuous axis: `bins` equal bins over its range),
  each cell's run count written in it;
- the worst runs (errors, then failures, then the largest rmsd), each with the exact
  `python -m firmware_host run ... --set ...` line that reproduces it.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from tools.sweep.plan import RunJob
from tools.sweep.spec import Axis, SweepSpec


def _rmsd(row: dict) -> float:
    v = row.get("rmsd_mm")
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else math.inf


def worst(table: list[dict], n: int) -> list[dict]:
    """Errors first, then failed runs, then the rest; each group by rmsd, largest first. The
    failed runs are taken class by class in turn (the most common class first), so that a
    short list still shows one run of every failure class."""
    rank = lambda r: (r["status"] == "ok", -_rmsd(r), r["run"])  # noqa: E731
    failed = sorted((r for r in table if not r["success"]), key=rank)
    by_class: dict[str, list[dict]] = {}
    for r in failed:
        by_class.setdefault(r["failure"], []).append(r)
    groups = sorted(by_class.values(), key=lambda g: (g[0]["status"] == "ok", -len(g)))
    turns = [g[i] for i in range(max(map(len, groups), default=0)) for g in groups if i < len(g)]
    rest = sorted((r for r in table if r["success"]), key=rank)
    return (turns + rest)[:n]


def by_axis(table: list[dict], spec: SweepSpec) -> list[str]:
    """Markdown: success rate per value (a value list) or per bin (a continuous axis) of
    every axis: where in the box the failures are."""
    lines = ["| axis | cell | runs | success |", "|---|---|---|---|"]
    for axis in spec.axes:
        labels, cells = _edges(axis, [r[axis.key] for r in table], spec.bins)
        for i, label in enumerate(labels):
            hit = [r for r, c in zip(table, cells, strict=True) if c == i]
            if hit:
                rate = 100.0 * sum(bool(r["success"]) for r in hit) / len(hit)
                lines.append(f"| {axis.key} | {label} | {len(hit)} | {rate:.0f} % |")
    return lines


def _edges(axis: Axis, vals: list, bins: int) -> tuple[list[str], list[int]]:
    """Cell labels along one axis and each run's cell."""
    if axis.discrete:
        labels = [str(axis.label(v)) for v in axis.values]
        pos = {repr(axis.label(v)): i for i, v in enumerate(axis.values)}
        return labels, [pos[repr(v)] for v in vals]
    x = np.asarray(vals, float)
    lo, hi = (axis.lo, axis.hi) if math.isfinite(axis.lo) and math.isfinite(axis.hi) else (
        float(x.min()), float(x.max()))  # fmt: skip
    e = np.linspace(lo, hi, bins + 1)
    idx = np.clip(np.searchsorted(e, x, side="right") - 1, 0, bins - 1)
    return [f"{e[i]:.3g}-{e[i + 1]:.3g}" for i in range(bins)], idx.tolist()


def grids(table: list[dict], spec: SweepSpec) -> dict[str, Any] | None:
    """Success rate, median rmsd and run count per (y, x) cell of the report axes."""
    if len(spec.report_axes) != 2 or not table:
        return None
    ax_x, ax_y = (spec.axis(k) for k in spec.report_axes)
    lx, ix = _edges(ax_x, [r[ax_x.key] for r in table], spec.bins)
    ly, iy = _edges(ax_y, [r[ax_y.key] for r in table], spec.bins)
    count = np.zeros((len(ly), len(lx)), int)
    ok = np.zeros_like(count)
    rm: dict[tuple[int, int], list[float]] = {}
    for r, i, j in zip(table, iy, ix, strict=True):
        count[i, j] += 1
        ok[i, j] += bool(r["success"])
        if math.isfinite(_rmsd(r)):
            rm.setdefault((i, j), []).append(_rmsd(r))
    rate = np.where(count > 0, ok / np.maximum(count, 1), np.nan)
    med = np.full(count.shape, np.nan)
    for (i, j), v in rm.items():
        med[i, j] = float(np.median(v))
    return {"x": ax_x.key, "y": ax_y.key, "xl": lx, "yl": ly, "count": count, "rate": rate,
            "rmsd": med}  # fmt: skip


def _heatmaps(g: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    panels = (("rate", "success rate", "RdYlGn", (0.0, 1.0)), ("rmsd", "median rmsd (mm)",
              "viridis", (None, None)))  # fmt: skip
    for ax, (name, title, cmap, (vmin, vmax)) in zip(axes, panels, strict=True):
        m = np.ma.masked_invalid(g[name])
        im = ax.imshow(m, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
        fig.colorbar(im, ax=ax, label=title)
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                if g["count"][i, j]:
                    v = g[name][i, j]
                    txt = "-" if not np.isfinite(v) else f"{v:.2f}"
                    ax.text(j, i, f"{txt}\nn={g['count'][i, j]}", ha="center", va="center",
                            fontsize=7)  # fmt: skip
        ax.set_xticks(range(len(g["xl"])), g["xl"], rotation=30, ha="right", fontsize=7)
        ax.set_yticks(range(len(g["yl"])), g["yl"], fontsize=7)
        ax.set_xlabel(g["x"])
        ax.set_ylabel(g["y"])
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(table: list[dict], jobs: list[RunJob], spec: SweepSpec, config: str, out: str | Path,
          stats_line: str = "") -> Path:  # fmt: skip
    """report.md (and heatmaps.png) in OUT; returns the report's path."""
    out = Path(out)
    n = len(table)
    n_ok = sum(bool(r["success"]) for r in table)
    classes = Counter(r["failure"] for r in table if not r["success"])
    by_key = {j.key: j for j in jobs}
    lines = [f"# Sweep {spec.name}: {n} runs", ""]
    if stats_line:
        lines += [stats_line, ""]
    rate = f"{100.0 * n_ok / n:.1f} %" if n else "-"
    lines += [f"Success: {n_ok} of {n} ({rate}); success means {_success_words(spec)}.", ""]
    if classes:
        lines += ["| failure class | runs |", "|---|---|"]
        lines += [f"| {c} | {k} |" for c, k in classes.most_common()]
        lines.append("")
    g = grids(table, spec)
    if g is not None:
        _heatmaps(g, out / "heatmaps.png")
        lines += [f"![success rate and rmsd over {g['x']} and {g['y']}](heatmaps.png)", ""]
    if table and spec.axes:
        lines += ["## Success by axis", "", *by_axis(table, spec), ""]
    lines += [f"## The {min(spec.worst, n)} worst runs", ""]
    for r in worst(table, spec.worst):
        what = r["failure"] or "success"
        rmsd = r.get("rmsd_mm")
        figs = f"rmsd {'-' if rmsd is None else rmsd} mm, state {r.get('final_state')}"
        lines += [
            f"- run {r['run']} ({r['key']}): {what}; {figs}; folder `{r['run_dir']}`",
            f"  `{by_key[r['key']].command(config)}`",
        ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _success_words(spec: SweepSpec) -> str:
    s = spec.success
    parts = (["exit 0"] if s.exit_ok else []) + (["the path finished"] if s.path_completed else [])
    parts += [f"{k} <= {v:g}" for k, v in s.max]
    return ", ".join(parts) or "a summary was written"
