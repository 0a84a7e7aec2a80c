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

import importlib
from pathlib import Path

# matplotlib (~0.4 s of CPU to import) is loaded by the first figure, not with the session:
# every process that only parses, validates or runs (tests, sweep workers, the console's
# loop) does without it. The names below come from their modules on first use (PEP 562).
_FROM = {
    "MAX_POINTS": "common", "Every": "common", "RunInfo": "common",
    "errors_figure": "errors", "field_figure": "field", "timing_figure": "timing",
    "trajectory_figure": "trajectory",
}  # fmt: skip

__all__ = ["FIGURES", "save", "write_all", *_FROM]

# file name -> how it is drawn from (result, path, info); in the order they are written
FIGURES = {
    "trajectory.png": lambda r, p, i: _get("trajectory_figure")(r.ticks, p, i),
    "errors.png": lambda r, p, i: _get("errors_figure")(r.ticks, p, i),
    "field_coils.png": lambda r, p, i: _get("field_figure")(
        r.ticks, i, f'Path "{p.name}": field and coils'
    ),
    "timing.png": lambda r, p, i: _get("timing_figure")(r.timing),
}


def _module(name: str):
    import matplotlib

    matplotlib.use("Agg")  # no screen on a lab server or CI
    return importlib.import_module(f"firmware_host.plots.{name}")


def _get(name: str):
    return getattr(_module(_FROM[name]), name)


def save(fig, path: Path) -> None:
    """common.save: write one figure as PNG (here so that a test can replace it)."""
    _module("common").save(fig, path)


def __getattr__(name: str):
    if name in _FROM:
        return _get(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def write_all(result, path, run_dir: Path, rate_hz: float) -> list[str]:
    """Write every figure of FIGURES into run_dir; returns the lines of the ones that failed
    (also appended to events.log). Never raises for a figure (an OSError writing events.log
    is swallowed too: the run's own files are what count)."""
    run_dir = Path(run_dir)
    info = _get("RunInfo").from_run_dir(run_dir, rate_hz)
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
