"""timing.png: the wall-clock latency of each stage of the tick, as histograms (log count).

Wall-clock figures are not deterministic (timing.csv): the machine's load is in them."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from firmware_host.plots.common import Every, new_figure
from firmware_host.ticklog import STAGES


def timing_figure(timing) -> Figure:
    """The figure (one axes), not saved."""
    tm = Every(timing)
    fig = new_figure(8.0, 4.0)
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.09, right=0.97, top=0.9, bottom=0.13)
    for s in STAGES:
        v = tm.col(f"{s}_us") / 1e3
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=60, histtype="step", label=s, log=True)
    ax.set_xlabel("latency (ms, wall clock)")
    ax.set_ylabel("ticks")
    ax.set_title("Stage latencies")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return fig
