"""field_coils.png: the field the servo commanded (B, f, direction) and the coil currents,
commanded and sensed per axis, against time.

The current columns are amplitudes of each axis's sinusoid (hal.SinusoidSet), not samples of
it: a line per axis stays readable however fast the field rotates. A sensed current is that
of the command the coils carry, one tick older (summary.json coil_sense), so the dashed line
lags the solid one by a tick. The field direction is drawn as points: it wraps at +-180 deg."""

from __future__ import annotations

from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from firmware_host.plots.common import (
    TITLE_Y,
    Every,
    RunInfo,
    new_figure,
    shade_turns,
    time_s,
    wrap_deg,
)

AXES = ("x", "y", "z")
PANELS = (
    "(a) field amplitude",
    "(b) field frequency",
    "(c) field direction (world frame, from +x towards +y)",
    "(d) coil currents per axis: solid commanded, dashed sensed",
)
AXIS_COLOURS = {"x": "#1f77b4", "y": "#ff7f0e", "z": "#2ca02c"}


def field_figure(ticks, info: RunInfo, title: str = "") -> Figure:
    """The figure (four axes sharing time: B, f, direction, currents), not saved."""
    t = Every(ticks)
    ts = time_s(t, info.rate_hz)
    phase = t.col("phase")
    fig = new_figure(9.0, 8.0)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": (1, 1, 1, 1.6)})
    fig.subplots_adjust(left=0.1, right=0.8, top=0.92, bottom=0.07, hspace=0.3)
    ab, af, ad, ai = axs
    for ax in axs:
        shade_turns(ax, ts, phase, "turn in place" if ax is ab else None)
        ax.grid(alpha=0.3)
    ab.plot(ts, t.col("b_gauss"), "-", color="#9467bd", lw=1.2, label="B commanded")
    ab.set_ylabel("B (G)")
    af.plot(ts, t.col("f_hz"), "-", color="#8c564b", lw=1.2, label="f commanded")
    af.set_ylabel("f (Hz)")
    ad.plot(ts, wrap_deg(t.col("direction_deg")), ".", color="#17becf", ms=1.5,
            label="field direction")  # fmt: skip
    ad.set_ylim(-180.0, 180.0)
    ad.set_yticks((-180, -90, 0, 90, 180))
    ad.set_ylabel("direction (deg)")
    sensed = False
    for a in AXES:
        c = AXIS_COLOURS[a]
        ai.plot(ts, t.col(f"i_{a}_amp"), "-", color=c, lw=1.4, label=f"{a} commanded")
        if t.has(f"sense_{a}_amp"):
            ai.plot(ts, t.col(f"sense_{a}_amp"), "--", color=_darker(c), lw=0.9, dashes=(3, 2),
                    label=f"{a} sensed")  # fmt: skip
            sensed = True
    ai.set_ylabel("coil current amplitude (A)")
    ai.set_ylim(bottom=0.0)
    ai.set_xlabel("time (s)")
    if not sensed:
        ai.text(0.01, 0.95, "no current sense on this coil driver", transform=ai.transAxes,
                va="top", fontsize=8, color="0.3")  # fmt: skip
    for ax in axs:  # legends outside on the right: nothing drawn over the data
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    for ax, what in zip(axs, PANELS, strict=True):
        ax.set_title(what, fontsize=9, loc="left", pad=3, y=TITLE_Y)
    fig.suptitle(title or "Field and coils", fontsize=11)
    return fig


def _darker(c: str) -> tuple[float, float, float]:
    r, g, b = to_rgb(c)
    return (0.55 * r, 0.55 * g, 0.55 * b)
