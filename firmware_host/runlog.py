"""The run folder of DESIGN.md: runs/<UTC stamp>-<name>/ with config.toml, ticks.csv,
timing.csv, events.log, summary.json and plots.

Rows are kept in memory on the hot path and written in chunks between ticks, so a tick never
formats text or touches the disk. ticks.csv is deterministic (fixed decimals, sim time only);
timing.csv holds wall-clock latencies and is not.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np

from firmware_host.ticklog import INT_COLUMNS, PHASE_NAMES, STATE_NAMES


def make_run_dir(out_root: str | Path, name: str, now: _dt.datetime | None = None) -> Path:
    now = now or _dt.datetime.now(_dt.UTC)
    stamp = now.strftime("%Y%m%dT%H%M%SZ")
    base = Path(out_root) / f"{stamp}-{name}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    path.mkdir(parents=True)
    return path


class TickTable:
    """Preallocated per-tick records (one row per tick), so the hot path only stores floats.

    Text columns (state, phase) are stored as indices into STATE_NAMES / PHASE_NAMES.
    """

    def __init__(self, columns: tuple[str, ...], max_rows: int) -> None:
        self.columns = columns
        self.index = {c: i for i, c in enumerate(columns)}
        self.data = np.full((max_rows, len(columns)), np.nan)
        self.n = 0

    def new_row(self) -> np.ndarray:
        """The next row (all NaN), to be filled in place. RT-safe."""
        if self.n >= len(self.data):  # grow rarely, by doubling
            self.data = np.concatenate([self.data, np.full_like(self.data, np.nan)])
        row = self.data[self.n]
        self.n += 1
        return row

    def col(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.index[name]]


def _cell(name: str, v: float) -> str:
    if v != v:  # NaN: nothing measured
        return ""
    if name in INT_COLUMNS:
        return str(int(v))
    if name == "state":
        return STATE_NAMES[int(v)]
    if name == "phase":
        return PHASE_NAMES[int(v)]
    return f"{v:.4f}"


def _no_nan(v):
    if isinstance(v, dict):
        return {k: _no_nan(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_no_nan(x) for x in v]
    if isinstance(v, float) and v != v:
        return None
    return v


class RunLog:
    """Owns the open files of one run. event() is flushed at once; the tables are written
    in chunks by flush() between ticks or at the end."""

    def __init__(self, run_dir: Path, now_ns: Callable[[], int]) -> None:
        self.dir = run_dir
        self._now_ns = now_ns
        self._files: dict[str, TextIO] = {}
        self._written: dict[str, int] = {}
        self._events: TextIO = open(run_dir / "events.log", "w")  # noqa: SIM115

    def event(self, message: str) -> None:
        """One line in events.log, stamped with loop time; flushed at once (faults matter)."""
        self._events.write(f"{self._now_ns()} {message}\n")
        self._events.flush()

    def flush_table(self, filename: str, table: TickTable) -> None:
        start = self._written.get(filename, 0)
        self.write_rows(filename, table.columns, table.data[start : table.n])

    def write_rows(self, filename: str, names: tuple[str, ...], rows: np.ndarray) -> None:
        """Append rows (columns `names`) to a CSV table; the header on first use."""
        f = self._files.get(filename)
        if f is None:
            f = self._files[filename] = open(self.dir / filename, "w", newline="")  # noqa: SIM115
            f.write(",".join(names) + "\n")
            self._written[filename] = 0
        f.write(
            "".join(
                ",".join(_cell(c, v) for c, v in zip(names, row, strict=True)) + "\n"
                for row in rows.tolist()
            )
        )
        self._written[filename] += len(rows)
        f.flush()

    def write_config(self, text: str) -> None:
        (self.dir / "config.toml").write_text(text)

    def write_summary(self, summary: dict) -> None:
        clean = _no_nan(summary)  # NaN is not JSON: a figure that was not measured is null
        (self.dir / "summary.json").write_text(json.dumps(clean, indent=2) + "\n")

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._events.close()
