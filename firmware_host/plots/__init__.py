"""Run figures, written into the run folder after the run (DESIGN "A run on disk"):

    trajectory.png   the path over the target letter, the error along it (paper Fig. 10)
    errors.png       displacement and heading error against time, +-5 deg band (Figs. 10-12)
    field_coils.png  B, f, field direction; coil currents commanded and sensed per axis
    timing.png       stage latency histograms (wall clock)

One module per figure; each `*_figure` function returns the matplotlib Figure unsaved (the
tests read its axes, labels and legends). A figure never ends a session: one that fails is
one line in events.log (and in the list write_all returns), and the run's data and exit code
stand. A long run is drawn from at most common.MAX_POINTS ticks (every k-th), read from the
tick log's columns (a memmap after a long run), so memory does not grow with it. Not RT-safe:
after the run only."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no screen on a lab server or CI

from firmware_host.plots.common import MAX_POINTS, Every, RunInfo, save  # noqa: E402
from firmware_host.plots.errors import errors_figure  # noqa: E402
from firmware_host.plots.field import field_figure  # noqa: E402
from firmware_host.plots.timing import timing_figure  # noqa: E402
from firmware_host.plots.trajectory import trajectory_figure  # noqa: E402

__all__ = [
    "FIGURES", "MAX_POINTS", "Every", "RunInfo", "errors_figure", "field_figure",
    "timing_figure", "trajectory_figure", "write_all",
]  # fmt: skip

# file name -> how it is drawn from (result, path, info); in the order they are written
FIGURES = {
    "trajectory.png": lambda r, p, i: trajectory_figure(r.ticks, p, i),
    "errors.png": lambda r, p, i: errors_figure(r.ticks, p, i),
    "field_coils.png": lambda r, p, i: field_figure(
        r.ticks, i, f'Path "{p.name}": field and coils'
    ),
    "timing.png": lambda r, p, i: timing_figure(r.timing),
}


def write_all(result, path, run_dir: Path, rate_hz: float) -> list[str]:
    """Write every figure of FIGURES into run_dir; returns the lines of the ones that failed
    (also appended to events.log). Never raises for a figure (an OSError writing events.log
    is swallowed too: the run's own files are what count)."""
    run_dir = Path(run_dir)
    info = RunInfo.from_run_dir(run_dir, rate_hz)
    failed = []
    for name, draw in FIGURES.items():
        try:
            save(draw(result, path, info), run_dir / name)
        except Exception as e:  # a plot is never worth a traceback: one line instead
            failed.append(f"plot {name} not written: {type(e).__name__}: {str(e)[:200]}")
    if failed:
        try:
            with open(run_dir / "events.log", "a") as f:
                f.write("".join(f"plots {line}\n" for line in failed))
        except OSError:
            pass
    return failed
