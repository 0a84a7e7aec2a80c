"""timing.png: the wall-clock latency of each stage of the tick, as histograms.

Latencies span four decades (a few us for the control law, ms for tracking, a start-up tick
of hundreds of ms), so the bins are logarithmic on a log axis and each stage's p50 / p99 is
in the legend. Wall-clock figures are not deterministic (timing.csv): the machine's load is
in them."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from firmware_host.plots.common import TITLE_Y, Every, new_figure
from firmware_host.ticklog import STAGES

BINS = 80
SPAN_MS = (1e-3, 1e4)  # the bins' widest range


def timing_figure(timing) -> Figure:
    """The figure (one axes), not saved."""
    tm = Every(timing)
    fig = new_figure(8.0, 4.0)
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.09, right=0.64, top=0.9, bottom=0.13)
    cols = {s: tm.col(f"{s}_us") / 1e3 for s in STAGES}
    cols = {s: v[np.isfinite(v) & (v > 0)] for s, v in cols.items()}
    every = np.concatenate([v for v in cols.values()] + [np.zeros(0)])
    if every.size:
        # 1 us .. 10 s: anything beyond is counted in the end bins (a corrupt row, not a tick)
        lo = min(max(float(every.min()), SPAN_MS[0]), SPAN_MS[1] / 10)
        hi = max(min(float(every.max()), SPAN_MS[1]), lo * 10)
        bins = np.geomspace(lo / 1.05, hi * 1.05, BINS)
        for s, v in cols.items():
            if v.size:
                p50, p99 = np.percentile(v, (50, 99))
                ax.hist(np.clip(v, bins[0], bins[-1]), bins=bins, histtype="step", lw=1.3,
                        label=f"{s}: p50 {p50:.3g}, p99 {p99:.3g} ms")  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("latency (ms, wall clock, log scale)")
    ax.set_ylabel("ticks (count)")
    ax.set_title(f"Stage latencies, {timing.n} ticks", y=TITLE_Y)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.grid(alpha=0.3)
    return fig
