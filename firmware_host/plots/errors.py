"""errors.png: displacement error and heading error against time, as the paper's Figs. 10-12
(its result: heading within +-5 deg, displacement RMSD < 3 mm).

The displacement error is the distance from the swimmer (the simulator's truth, on a real
bench the estimate) to the nearest point of the desired path, as summary.json's rmsd_mm.
The heading error is the guidance's desired heading minus the swimmer's heading, wrapped. A
turn in place at a corner (shaded) has errors of tens of degrees by design; they are judged
apart (summary.json "turn") and the heading axis is scaled to the following phases."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from firmware_host.path_distance import for_path
from firmware_host.plots.common import (
    TITLE_Y,
    TURN,
    Every,
    RunInfo,
    heading_deg,
    new_figure,
    position,
    shade_turns,
    time_s,
    wrap_deg,
)

BAND_DEG = 5.0  # the paper's heading-error band


def errors_figure(ticks, path, info: RunInfo) -> Figure:
    """The figure (two axes sharing time: displacement, heading), not saved."""
    t = Every(ticks)
    ts = time_s(t, info.rate_hz)
    phase = t.col("phase")
    x, y, which = position(t)
    disp = for_path(path)(x, y)
    hd, h_which = heading_deg(t)
    herr = wrap_deg(t.col("ref_heading_deg") - hd)

    fig = new_figure(9.0, 6.0)
    a1, a2 = fig.subplots(2, 1, sharex=True)
    fig.subplots_adjust(left=0.09, right=0.97, top=0.9, bottom=0.09, hspace=0.12)
    ok = np.isfinite(disp)
    rms = float(np.sqrt(np.mean(disp[ok] ** 2))) if ok.any() else float("nan")
    shade_turns(a1, ts, phase, "turn in place")
    a1.plot(ts, disp, "-", color="#1f3fbf", lw=1.0,
            label=f"{which} position: rmsd {rms:.3f} mm")  # fmt: skip
    a1.set_ylim(bottom=0.0)
    a1.set_ylabel("displacement error (mm)")
    a1.set_title("(a) distance to the desired path", fontsize=10, loc="left", y=TITLE_Y)
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8, loc="upper right")

    follow = (phase != TURN) & np.isfinite(herr)
    shade_turns(a2, ts, phase, "turn in place (off scale)")
    a2.axhspan(-BAND_DEG, BAND_DEG, color="#2ca02c", alpha=0.15, lw=0, zorder=0,
               label=f"+-{BAND_DEG:g} deg (paper)")  # fmt: skip
    for v in (-BAND_DEG, BAND_DEG):
        a2.axhline(v, color="#2ca02c", lw=0.8, ls="--", zorder=1)
    within = float(np.mean(np.abs(herr[follow]) <= BAND_DEG)) if follow.any() else float("nan")
    what = f"{h_which} heading: {100 * within:.1f} % of following within the band"
    a2.plot(ts, herr, "-", color="#d62728", lw=1.0, label=what)
    big = float(np.max(np.abs(herr[follow]))) if follow.any() else 0.0
    lim = min(180.0, max(2.0 * BAND_DEG, 1.25 * big))
    a2.set_ylim(-lim, lim)
    a2.set_ylabel("heading error (deg)")
    a2.set_xlabel("time (s)")
    a2.set_title("(b) desired heading - heading", fontsize=10, loc="left", y=TITLE_Y)
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8, loc="upper right", ncol=3)
    fig.suptitle(f'Path "{path.name}": errors over time', fontsize=11)
    return fig
