"""A run's progress on stderr: path progress %, sim time, cross-track error so far (tqdm).

A virtual-clock run of a long path takes tens of seconds of wall time with nothing to read:
`run` draws one bar, e.g.

    path N  43%|████▎     | t 41.2/120 s sim, cross-track rms 0.38 mm [00:12<00:16]

It is a reader of the run log (RunLog.add_reader): it sees the tick records as the tick log
spills them, between ticks, never in a tick or a stage call. Per spilled chunk it adds the
chunk's squared cross-track errors (one numpy sum over ~32 rows, microseconds) and redraws
the bar at most every MIN_INTERVAL_S of wall time: nothing measurable per tick.

Drawn only on a terminal (`isatty`, injectable) and not with `--quiet`; the bar is cleared
when the run ends, before the summary is printed. The wall clock is read only to limit the
redraw rate (a display matter, like tqdm's own): loop time stays the record's t_ns.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np
from tqdm import tqdm

from firmware_host.ticklog import IDX, PHASE_NAMES

MIN_INTERVAL_S = 0.25  # redraws at most 4 times a second
_DONE = PHASE_NAMES.index("done")
_T, _S, _CT, _PHASE = IDX["t_ns"], IDX["s_mm"], IDX["cross_track_mm"], IDX["phase"]


class _Bar(tqdm):
    """tqdm with one more field for bar_format, {stats} (tqdm's {postfix} starts with ", ")."""

    stats = ""

    @property
    def format_dict(self):
        return {**super().format_dict, "stats": self.stats}


def _screen(stream: TextIO) -> tuple[int, int]:
    """The terminal's (columns, rows); (100, 24) where it says 0, as a pseudo-terminal
    without a size does (tqdm would draw nothing at all with 0 rows)."""
    try:
        size = os.get_terminal_size(stream.fileno())
        cols, rows = size.columns, size.lines
    except (AttributeError, OSError, ValueError):
        cols = rows = 0
    return (cols if cols > 0 else 100, rows if rows > 0 else 24)


class RunProgress:
    """The bar of one run, fed chunks of tick records (k x N_FIELDS) by the run log.

    Not RT-safe (tqdm writes to the stream), and never called from the tick."""

    def __init__(
        self,
        path_name: str,
        path_length_mm: float,
        duration_s: float,
        *,
        stream: TextIO,
        wall_ns: Callable[[], int] = time.monotonic_ns,
        min_interval_s: float = MIN_INTERVAL_S,
    ) -> None:
        self._length_mm = float(path_length_mm)
        self._duration_s = float(duration_s)
        self._wall_ns = wall_ns
        self._interval_ns = int(min_interval_s * 1e9)
        self._last_ns: int | None = None
        self._t0_ns: float | None = None
        self._sum_sq = 0.0
        self._n = 0
        self.percent = 0.0
        self.t_s = 0.0
        self.redraws = 0
        cols, rows = _screen(stream)
        self._bar = _Bar(
            total=100,
            desc=f"path {path_name}",
            file=stream,
            leave=False,
            ncols=cols,
            nrows=rows,
            mininterval=0.0,  # the redraw rate is limited here, from the record
            bar_format="{desc} {percentage:3.0f}%|{bar}| {stats} [{elapsed}<{remaining}]",
        )

    @property
    def cross_track_rms_mm(self) -> float:
        return math.sqrt(self._sum_sq / self._n) if self._n else math.nan

    def __call__(self, rows: np.ndarray) -> None:
        """A chunk of finished tick records, in order (RunLog reader)."""
        if len(rows) == 0:
            return
        ct = rows[:, _CT]
        ok = np.isfinite(ct)
        self._sum_sq += float(np.dot(ct[ok], ct[ok]))
        self._n += int(ok.sum())
        last = rows[-1]
        if self._t0_ns is None:
            self._t0_ns = float(rows[0, _T])
        self.t_s = (float(last[_T]) - self._t0_ns) * 1e-9
        s = float(last[_S])
        if last[_PHASE] == _DONE:
            self.percent = 100.0
        elif math.isfinite(s) and self._length_mm > 0.0:
            self.percent = min(100.0, max(self.percent, 100.0 * s / self._length_mm))
        now = self._wall_ns()
        if self._last_ns is not None and now - self._last_ns < self._interval_ns:
            return
        self._last_ns = now
        self.redraw()

    def redraw(self) -> None:
        rms = self.cross_track_rms_mm
        err = f"{rms:.2f} mm" if math.isfinite(rms) else "-"
        self._bar.n = round(self.percent, 1)
        self._bar.stats = f"t {self.t_s:.1f}/{self._duration_s:g} s sim, cross-track rms {err}"
        self._bar.refresh()
        self.redraws += 1

    def close(self) -> None:
        """Clear the bar (the summary line follows)."""
        self._bar.close()


def for_run(
    path,
    duration_s: float,
    *,
    enabled: bool,
    stream: TextIO | None = None,
    isatty: Callable[[], bool] | None = None,
    wall_ns: Callable[[], int] = time.monotonic_ns,
) -> RunProgress | None:
    """The run's bar, or None: not enabled (`--quiet`), or the stream (stderr) is not a
    terminal (a pipe, a file, CI)."""
    stream = sys.stderr if stream is None else stream
    tty = isatty if isatty is not None else getattr(stream, "isatty", lambda: False)
    if not enabled or not tty():
        return None
    return RunProgress(path.name, path.length_mm, duration_s, stream=stream, wall_ns=wall_ns)
