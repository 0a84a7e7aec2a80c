"""trajectory.png: the path over the target letter, as the paper's Fig. 10, and the error
along it, magnified.

Desired, estimated and true paths agree to a few hundredths of a millimetre on the simulated
bench, so they are told apart by style, not by position: the true path wide and light at the
bottom, the estimate thin and dark on top of it, the desired path dashed above both. The
second panel is the distance to the desired path against the arc length s of the follower's
progress, on a scale some hundred times the first panel's."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from firmware_host.path_distance import for_path
from firmware_host.plots.common import TITLE_Y, TURN, Every, RunInfo, new_figure, position

LETTER_STROKE_MM = 3.0  # the target letter's stroke: about the swimmer's body width
N_ARROWS = 6
FIG_IN = (11.0, 5.6)
TRAJ_RECT = (0.06, 0.09, 4.6 / FIG_IN[0], 4.6 / FIG_IN[1])  # square in inches
ZOOM_RECT = (0.575, 0.55, 2.1 / FIG_IN[0], 2.1 / FIG_IN[1])  # square in inches
ERR_RECT = (0.585, 0.09, 0.39, 0.34)
C_LETTER, C_DESIRED, C_TRUE, C_EST = "#eadfb4", "black", "#2ca02c", "#1f3fbf"
C_DISH, C_REGION, C_CORNER = "0.35", "#d62728", "#ff7f0e"


def trajectory_figure(ticks, path, info: RunInfo) -> Figure:
    """The figure, not saved: three axes, the trajectory, the error along the path, and the
    zoom on the largest error (hidden when no position was measured)."""
    t = Every(ticks)
    fig = new_figure(*FIG_IN)
    ax = fig.add_axes(TRAJ_RECT)
    p = np.asarray(path.points_mm, dtype=np.float64)
    closed = bool(getattr(path, "closed", False))
    line = np.vstack([p, p[:1]]) if closed else p
    x, y, which = position(t)
    ex, ey = t.col("est_x_mm"), t.col("est_y_mm")

    span, centre = _view(line, x, y, info)
    ax.set_xlim(centre[0] - span / 2, centre[0] + span / 2)
    ax.set_ylim(centre[1] + span / 2, centre[1] - span / 2)  # y points down the image
    ax.set_aspect("equal")
    pt_per_mm = TRAJ_RECT[2] * FIG_IN[0] * 72.0 / span

    # the dish and the safety region
    ang = np.linspace(0.0, 2.0 * np.pi, 361)
    if info.dish_radius_mm:
        r = info.dish_radius_mm
        ax.plot(r * np.cos(ang), r * np.sin(ang), "-", color=C_DISH, lw=2.0,
                label=f"dish wall (r = {r:g} mm)", zorder=1)  # fmt: skip
    if info.region_radius_mm:
        r = info.region_radius_mm
        ax.plot(r * np.cos(ang), r * np.sin(ang), ":", color=C_REGION, lw=1.0,
                label=f"safety region (r = {r:g} mm)", zorder=1)  # fmt: skip

    # the target letter under everything, then true (wide), estimate (thin), desired (dashed)
    ax.plot(line[:, 0], line[:, 1], "-", color=C_LETTER, lw=LETTER_STROKE_MM * pt_per_mm,
            solid_capstyle="round", solid_joinstyle="round", zorder=2,
            label=f"target letter ({LETTER_STROKE_MM:g} mm stroke)")  # fmt: skip
    if which == "true":
        ax.plot(x, y, "-", color=C_TRUE, lw=3.2, alpha=0.55, zorder=3, label="true (simulator)")
    ax.plot(ex, ey, "-", color=C_EST, lw=0.9, zorder=4, label="estimated (Kalman)")
    ax.plot(line[:, 0], line[:, 1], "--", color=C_DESIRED, lw=0.9, dashes=(4, 3), zorder=5,
            label="desired path")  # fmt: skip
    _arrows(ax, path, span)

    corners = _corners(path, info)
    if corners:
        cp = np.array([path.point_at(s) for s in corners])
        n_turns, turn_s = _turns(t, info)
        what = (
            f"corner: turn in place\n({n_turns} turn{'s' * (n_turns != 1)}, {turn_s:.1f} s in all)"
        )
        ax.plot(cp[:, 0], cp[:, 1], "D", ms=8, mfc="none", mec=C_CORNER, mew=1.8, zorder=6,
                label=what)  # fmt: skip
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if ok.size:
        i0, i1 = ok[0], ok[-1]
        # the end smaller and above: on a closed path both stay visible
        ax.plot(x[i0], y[i0], "o", ms=11, mfc="#2ca02c", mec="white", mew=1.2, zorder=7,
                label="start")  # fmt: skip
        ax.plot(x[i1], y[i1], "s", ms=6, mfc="#d62728", mec="white", mew=1.0, zorder=8,
                label="end")  # fmt: skip
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, down the image)")
    ax.set_title(f'Path "{path.name}": desired, estimated and true', fontsize=11, y=TITLE_Y)
    ax.grid(alpha=0.2)

    err = fig.add_axes(ERR_RECT)
    worst = _error_panel(err, t, path, corners, x, y, ex, ey, which, pt_per_mm)
    zoom = fig.add_axes(ZOOM_RECT)
    _zoom_panel(zoom, ax, line, x, y, ex, ey, which, worst)
    handles, labels = ax.get_legend_handles_labels()
    at = (ZOOM_RECT[0] + ZOOM_RECT[2] + 0.02, ZOOM_RECT[1] + ZOOM_RECT[3])  # beside the zoom
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=at, fontsize=8, frameon=False)
    return fig


def _view(line: np.ndarray, x, y, info: RunInfo) -> tuple[float, np.ndarray]:
    """(side, centre) of the square view: the whole dish when there is one (its centre is
    the world origin), else the path and the swimmer with a margin."""
    r = info.dish_radius_mm or info.region_radius_mm
    if r:
        return 2.1 * r, np.zeros(2)
    pts = [line]
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.any():
        pts.append(np.column_stack([x[ok], y[ok]]))
    a = np.vstack(pts)
    lo, hi = a.min(axis=0), a.max(axis=0)
    return 1.15 * float(max(hi - lo)) + 2.0, 0.5 * (lo + hi)


def _arrows(ax, path, span: float) -> None:
    """Direction of travel: N_ARROWS heads along the desired path."""
    big_l = path.length_mm
    d = 0.03 * span
    for i in range(N_ARROWS):
        s = big_l * (i + 0.5) / N_ARROWS
        x0, y0 = path.point_at(s)
        th = path.tangent_rad_at(s)
        ax.annotate(
            "", xy=(x0 + d * np.cos(th), y0 + d * np.sin(th)), xytext=(x0, y0),
            arrowprops={"arrowstyle": "-|>,head_length=0.6,head_width=0.3", "color": "0.15",
                        "lw": 1.2, "shrinkA": 0, "shrinkB": 0},
            zorder=6,
        )  # fmt: skip


def _corners(path, info: RunInfo) -> tuple[float, ...]:
    """Arc lengths where the servo turns in place (servo.controller: the path's corners
    sharper than servo.corner_angle_rad, the start excluded)."""
    corners = getattr(path, "corners", None)
    if corners is None:
        return ()
    return tuple(s for s in corners(info.corner_angle_rad) if s > 0.0)


def _turns(t: Every, info: RunInfo) -> tuple[int, float]:
    """(turns in place the run made, their total time s) from the phase column."""
    turn = t.col("phase") == TURN
    starts = int(np.count_nonzero(turn[1:] & ~turn[:-1]) + (1 if turn[:1].any() else 0))
    return starts, float(np.count_nonzero(turn) * t.step / info.rate_hz)


def _error_panel(ax, t, path, corners, x, y, ex, ey, which, traj_pt_per_mm) -> None:
    s = t.col("s_mm")
    dist = for_path(path)
    # the estimate's tick-to-tick noise under the true error, which is what the summary judges
    lines = [(dist(ex, ey), "#7f9fe0", 0.7, 2, "estimated")]
    if which == "true":
        lines.append((dist(x, y), C_TRUE, 1.4, 3, "true"))
    top, worst = 0.0, None
    for d, c, lw, z, name in lines:
        ok = np.isfinite(s) & np.isfinite(d)
        if not ok.any():
            continue
        rms = float(np.sqrt(np.mean(d[ok] ** 2)))
        ax.plot(s[ok], d[ok], "-", color=c, lw=lw, zorder=z,
                label=f"{name}: rmsd {rms:.3f} mm, max {d[ok].max():.3f} mm")  # fmt: skip
        top = max(top, float(np.percentile(d[ok], 99.5)))
        worst = (int(np.flatnonzero(ok)[np.argmax(d[ok])]), float(d[ok].max()))
    for k, c in enumerate(corners):
        ax.axvline(c, color=C_CORNER, ls=":", lw=1.2, label="corner" if k == 0 else None)
    top = 1.4 * top if top > 0 else 1.0  # room for the legend above the data
    ax.set_ylim(0.0, top)
    ax.set_xlim(0.0, max(path.length_mm, float(np.nanmax(s)) if np.isfinite(s).any() else 0.0))
    mag = (ERR_RECT[3] * FIG_IN[1] * 72.0 / top) / traj_pt_per_mm  # the y scale against panel 1's
    ax.set_title(f"error along the path (y magnified x{mag:.0f})", fontsize=10, y=TITLE_Y)
    ax.set_xlabel("arc length along the path s (mm)")
    ax.set_ylabel("distance to the desired path (mm)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper right")
    return worst


def _zoom_panel(ax, main, line, x, y, ex, ey, which, worst) -> None:
    """The three paths around the largest error (of the last line of the error panel), at a
    scale where their styles tell them apart; its window is marked on the main panel."""
    if worst is None:
        ax.set_visible(False)
        return
    i, d_max = worst
    px, py = (x[i], y[i]) if which == "true" else (ex[i], ey[i])
    half = max(3.0 * d_max, 0.4)
    if which == "true":
        ax.plot(x, y, "-", color=C_TRUE, lw=3.2, alpha=0.55, zorder=3)
    ax.plot(ex, ey, "-", color=C_EST, lw=0.9, zorder=4)
    ax.plot(line[:, 0], line[:, 1], "--", color=C_DESIRED, lw=0.9, dashes=(4, 3), zorder=5)
    ax.set_xlim(px - half, px + half)
    ax.set_ylim(py + half, py - half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)", fontsize=8, labelpad=1)
    ax.set_ylabel("y (mm)", fontsize=8, labelpad=1)
    ax.tick_params(labelsize=7)
    ax.set_title(f"zoom: largest error, +-{half:.2g} mm", fontsize=9, y=TITLE_Y)
    main.indicate_inset_zoom(ax, edgecolor="0.2", alpha=0.8)
