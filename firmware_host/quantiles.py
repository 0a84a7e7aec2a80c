"""Exact percentiles of series too long to hold in memory, in bounded memory.

The values are read in passes over chunks (the tick log's records.npy, via a memmap), not
loaded. Each pass narrows, for every wanted rank, the interval of values that holds it: the
values inside are collected once there are at most CAP of them (then sorted), else counted in
BINS sub-intervals and the one holding the rank is kept. Memory: CAP values and BINS counts
per wanted rank, whatever the length of the series; a pass per factor BINS of narrowing
(two or three for 10^7 values).

The result is numpy's own (np.percentile, method "linear"; np.median), to the last bit:
the same order statistics, the same interpolation arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

CAP = 8192  # values collected per wanted rank before sorting
BINS = 4096  # sub-intervals per pass


def ranks_for(n: int, pct: float) -> tuple[int, int, float]:
    """(lower rank, upper rank, gamma) of np.percentile(a, pct) for len(a) == n (linear)."""
    q = np.true_divide(np.float64(pct), 100)
    virtual = (n - 1) * q
    lo = int(np.floor(virtual))
    hi = min(lo + 1, n - 1)
    return lo, hi, float(virtual - lo)


def lerp(a: float, b: float, gamma: float) -> float:
    """numpy's interpolation between two order statistics (numpy.lib _lerp)."""
    a64, b64, t = np.float64(a), np.float64(b), np.float64(gamma)
    d = b64 - a64
    return float(b64 - d * (1 - t)) if t >= 0.5 else float(a64 + d * t)


class _Target:
    __slots__ = ("below", "count_lo", "hi", "incl", "lo", "pop", "rank", "value", "vals", "vmax")
    __slots__ += ("vmin", "counts", "edges")

    def __init__(self, rank: int, lo: float, hi: float, n: int) -> None:
        self.rank, self.lo, self.hi, self.incl = rank, lo, hi, True
        self.below, self.pop = 0, n
        self.value: float | None = None

    def start_pass(self) -> None:
        self.vals: list[np.ndarray] | None = [] if self.pop <= CAP else None
        e = np.unique(np.linspace(self.lo, self.hi, BINS + 1))
        e[0], e[-1] = self.lo, self.hi
        self.edges = e
        self.counts = np.zeros(max(1, len(e) - 1), dtype=np.int64)
        self.vmin, self.vmax, self.count_lo = math.inf, -math.inf, 0

    def see(self, v: np.ndarray) -> None:
        m = (v >= self.lo) & ((v < self.hi) | (self.incl & (v == self.hi)))
        v = v[m]
        if not v.size:
            return
        self.vmin = min(self.vmin, float(v.min()))
        self.vmax = max(self.vmax, float(v.max()))
        self.count_lo += int(np.count_nonzero(v == self.lo))
        if self.vals is not None:
            self.vals.append(v)
        else:
            j = np.searchsorted(self.edges, v, side="right") - 1
            np.minimum(j, len(self.counts) - 1, out=j)
            self.counts += np.bincount(j, minlength=len(self.counts))

    def end_pass(self) -> None:
        k = self.rank - self.below  # the wanted value is the k-th (0-based) in the interval
        if self.vals is not None:
            self.value = float(np.sort(np.concatenate(self.vals))[k])
        elif self.vmin == self.vmax:  # all equal (a quantised series)
            self.value = self.vmin
        elif np.nextafter(self.lo, math.inf) >= self.hi:  # two adjacent floats: cannot split
            self.value = self.lo if k < self.count_lo else self.hi
        else:
            cum = np.cumsum(self.counts)
            j = int(np.searchsorted(cum, k, side="right"))
            self.below += int(cum[j - 1]) if j else 0
            self.pop = int(self.counts[j])
            last = j == len(self.counts) - 1
            self.lo, self.hi = float(self.edges[j]), float(self.edges[j + 1])
            self.incl = self.incl and last
        self.vals = None


def order_statistics(
    chunks: Callable[[], Iterable[dict[str, np.ndarray]]],
    wanted: dict[str, tuple[int, float, float, set[int]]],
) -> dict[tuple[str, int], float]:
    """The values at the wanted ranks (0-based, ascending) of each series.

    chunks(): a fresh iterator over the data, each item {series: finite values of a chunk};
    wanted: series -> (count, min, max, ranks), count/min/max as the stream saw them."""
    targets = {
        (name, r): _Target(r, lo, hi, n)
        for name, (n, lo, hi, ranks) in wanted.items()
        for r in ranks
        if n > 0
    }
    todo = list(targets.items())
    while todo:
        for _, t in todo:
            t.start_pass()
        for chunk in chunks():
            for (name, _), t in todo:
                v = chunk.get(name)
                if v is not None and v.size:
                    t.see(v)
        for _, t in todo:
            t.end_pass()
        todo = [(k, t) for k, t in todo if t.value is None]
    return {k: t.value for k, t in targets.items()}  # type: ignore[misc]
