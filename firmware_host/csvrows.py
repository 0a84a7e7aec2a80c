"""Whole-chunk CSV formatting of tick records: the bytes of ticks.csv and timing.csv.

One `%` over a template repeated for every row of the chunk formats the whole chunk in C,
where a Python f-string per cell took ~1 us a cell. The bytes are those of the per-cell rule
(`cell`), which stays as the reference the tests hold the fast path to:
- NaN (not measured) is an empty cell;
- integer columns (INT_COLUMNS) print as `str(int(v))`: truncated, no sign on zero;
- state and phase print as their names (STATE_NAMES, PHASE_NAMES);
- every other column prints `f"{v:.4f}"` (fixed decimals: ticks.csv is deterministic).

Not RT-safe (allocates a string the size of the chunk): between ticks only.
"""

from __future__ import annotations

import numpy as np

from firmware_host.ticklog import INT_COLUMNS, PHASE_NAMES, STATE_NAMES

_NAMES = {"state": STATE_NAMES, "phase": PHASE_NAMES}


def cell(name: str, v: float) -> str:
    """One cell, the reference rule (slow: one call per cell)."""
    if v != v:  # NaN: nothing measured
        return ""
    if name in INT_COLUMNS:
        return str(int(v))
    if name in _NAMES:
        return _NAMES[name][int(v)]
    return f"{v:.4f}"


def header(names: tuple[str, ...]) -> bytes:
    return (",".join(names) + "\n").encode()


def format_rows(names: tuple[str, ...], rows: np.ndarray) -> bytes:
    """rows (k x len(names) float64) as k whole CSV lines, byte-identical to `cell`."""
    k = len(rows)
    if k == 0:
        return b""
    cells = np.empty((k, len(names)), dtype=object)
    fmts = []
    for j, name in enumerate(names):
        v = rows[:, j]
        nan = np.isnan(v)
        if name in _NAMES:
            # NaN -> the extra "" at the end of the name table
            labels = np.array([*_NAMES[name], ""], dtype=object)
            idx = np.where(nan, len(labels) - 1, np.nan_to_num(v, nan=0.0)).astype(np.int64)
            cells[:, j] = labels[idx]
            fmts.append("%s")
            continue
        if name in INT_COLUMNS:
            # str(int(v)): truncate; + 0.0 turns -0.0 into 0.0; '%.0f' of an integral double
            # prints its exact digits, as int() does
            v = np.trunc(v) + 0.0
            fmts.append("%.0f")
        else:
            fmts.append("%.4f")
        cells[:, j] = v  # NaN prints "nan"; removed below (no number prints those letters)
    text = ((",".join(fmts) + "\n") * k) % tuple(cells.ravel().tolist())
    return text.replace("nan", "").encode()
