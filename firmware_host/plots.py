"""Run plots: trajectory.png (paper Fig. 10), errors.png (Fig. 11), timing.png.

A plot never ends a session: a plot that fails is one line in events.log (and in the list
write_all returns). A long run is drawn from at most MAX_POINTS ticks (every k-th), read
from the tick log's columns (a memmap after a long run), so memory does not grow with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_host.loop import LoopResult
from firmware_host.summary import path_distances
from firmware_host.ticklog import STAGES

MAX_POINTS = 200_000  # ticks per line or histogram drawn


def _pyplot():
    """matplotlib.pyplot on the Agg backend (no screen on a lab server or CI), imported when
    the first plot is drawn, not with the session: the import is most of the start-up of
    every `python -m firmware_host` process (~0.4 s of CPU here), which a console, a CLI
    check or a test run that draws nothing would otherwise pay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class _Every:
    """Every k-th row of a table's columns (k so that at most MAX_POINTS remain)."""

    def __init__(self, table) -> None:
        self._t = table
        self.step = max(1, -(-table.n // MAX_POINTS))
        self.n = len(range(0, table.n, self.step))

    def col(self, name: str) -> np.ndarray:
        return np.asarray(self._t.col(name)[:: self.step], dtype=np.float64)


def write_all(result: LoopResult, path, run_dir: Path, rate_hz: float) -> list[str]:
    """Write the three plots; returns the lines of the ones that failed (also appended to
    events.log). Never raises."""
    failed = []
    plt = _pyplot()
    for name, draw in (
        ("trajectory.png", _trajectory),
        ("errors.png", _errors),
        ("timing.png", _timing),
    ):
        try:
            draw(result, path, run_dir, rate_hz)
        except Exception as e:  # a plot is never worth a traceback: one line instead
            failed.append(f"plot {name} not written: {type(e).__name__}: {str(e)[:200]}")
        finally:
            plt.close("all")
    if failed:
        try:
            with open(run_dir / "events.log", "a") as f:
                f.write("".join(f"plots {line}\n" for line in failed))
        except OSError:
            pass
    return failed


def _trajectory(result: LoopResult, path, run_dir: Path, rate_hz: float) -> None:
    t = _Every(result.ticks)
    # Fig. 10: desired path against the tracked one.
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    p = path.points_mm
    ax.plot(p[:, 0], p[:, 1], "k--", lw=1.5, label="desired path")
    ax.plot(t.col("est_x_mm"), t.col("est_y_mm"), "b-", lw=1, label="tracked (estimate)")
    if np.isfinite(t.col("true_x_mm")).any():
        ax.plot(t.col("true_x_mm"), t.col("true_y_mm"), "g-", lw=0.8, alpha=0.7, label="true")
    ax.set_aspect("equal")
    ax.invert_yaxis()  # y points down the image
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f'Path "{path.name}": desired and tracked')
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(run_dir / "trajectory.png", dpi=110)
    plt.close(fig)


def _errors(result: LoopResult, path, run_dir: Path, rate_hz: float) -> None:
    t = _Every(result.ticks)
    ts = np.arange(0, result.ticks.n, t.step) / rate_hz
    # Fig. 11: displacement error and heading error over time.
    x, y = t.col("true_x_mm"), t.col("true_y_mm")
    if not np.isfinite(x).any():
        x, y = t.col("est_x_mm"), t.col("est_y_mm")
    ok = np.isfinite(x)
    disp = np.full(t.n, np.nan)
    disp[ok] = path_distances(path, x[ok], y[ok])
    hd = t.col("true_heading_deg")
    if not np.isfinite(hd).any():
        hd = t.col("est_heading_deg")
    herr = (t.col("ref_heading_deg") - hd + 180.0) % 360.0 - 180.0
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(ts, disp, "b-", lw=1)
    a1.set_ylabel("displacement error (mm)")
    a1.grid(alpha=0.3)
    a2.plot(ts, herr, "r-", lw=1)
    turn = t.col("phase") == 1
    if turn.any():
        a2.fill_between(ts, -180, 180, where=turn, color="0.85", label="turn in place")
        a2.legend(loc="upper right")
    a2.set_ylim(-30, 30)
    a2.set_ylabel("heading error (deg)")
    a2.set_xlabel("time (s)")
    a2.grid(alpha=0.3)
    fig.suptitle(f'Path "{path.name}": errors over time')
    fig.tight_layout()
    fig.savefig(run_dir / "errors.png", dpi=110)
    plt.close(fig)


def _timing(result: LoopResult, path, run_dir: Path, rate_hz: float) -> None:
    tm = _Every(result.timing)
    # Stage latencies (wall clock).
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for s in STAGES:
        v = tm.col(f"{s}_us") / 1e3
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=60, histtype="step", label=s, log=True)
    ax.set_xlabel("latency (ms)")
    ax.set_ylabel("ticks")
    ax.set_title("Stage latencies")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    fig.tight_layout()
    fig.savefig(run_dir / "timing.png", dpi=110)
    plt.close(fig)
