"""Distance from many points to a path, fast enough for the log's slack time.

`servo.paths.Path.distance_to` costs ~100 us a point (every segment, one call per point);
the summary needs it for every tick while the run goes (rmsd_mm, paper Fig. 11a), 32 ticks
per spill. Here the path's segments are indexed once on a grid: a point is compared only
with the segments that can be nearest to anything in its cell. Exact: for a point within
h (the cell's half diagonal) of the cell centre c, the nearest segment s* has
d(c, s*) <= d(p, s*) + h <= d(p, s_c) + h <= d(c, s_c) + 2h, with s_c the segment nearest
to c; every segment within d(c, s_c) + 2h of c is a candidate. Each (point, segment) pair is
computed with the arithmetic of Path._closest_span over the whole path, so the result is
the one of comparing every segment, bit for bit.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

GRID = 64  # cells per side over the path's box and a margin
_BLOCK = 256  # points per block of the all-segment comparison
_KEPT = 8  # indexes kept by for_path (a few paths: a sweep's, a console's, a test worker's)
_INDEXES: OrderedDict[tuple[bytes, bool], PathDistance] = OrderedDict()
# cell centres per block when the grid is built: a block's (cells x segments) temporaries stay
# within the CPU's cache (256 cells of a 720-segment circle made 1.5 MB each, 3x slower)
_BUILD_BLOCK = 32


def for_path(path) -> PathDistance:
    """PathDistance(path), built once per process for the same points: the index costs
    ~0.3-0.5 s of CPU for path O (4096 cells against every segment), and a run's summary,
    its figures and the next run of a sweep on the same path all ask for it. The index is
    never changed after it is built. Not RT-safe (indexes on a miss)."""
    key = (np.asarray(path.points_mm, dtype=np.float64).tobytes(), bool(path.closed))
    pd = _INDEXES.get(key)
    if pd is None:
        pd = _INDEXES[key] = PathDistance(path)
        while len(_INDEXES) > _KEPT:
            _INDEXES.popitem(last=False)
    else:
        _INDEXES.move_to_end(key)
    return pd


class PathDistance:
    """`d = PathDistance(path)(x_mm, y_mm)`: distance (mm) from each point to the path.

    Not RT-safe (allocates per call): between ticks, ~1-2 us a point. NaN in, NaN out."""

    def __init__(self, path) -> None:
        p = np.asarray(path.points_mm, dtype=np.float64)
        ends = np.vstack([p, p[:1]]) if path.closed else p
        d = np.diff(ends, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        self._ux, self._uy = d[:, 0] / seg, d[:, 1] / seg
        self._ax, self._ay = ends[:-1, 0].copy(), ends[:-1, 1].copy()
        s0 = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        big_l = float((s0 + seg)[-1])
        self._t_lo = np.maximum(0.0 - s0, 0.0)  # the window [0, L] of distance_to
        self._t_hi = np.minimum(big_l - s0, seg)
        lo, hi = ends.min(axis=0), ends.max(axis=0)
        span = float(max(hi - lo)) + 1.0
        self._x0, self._y0 = float(lo[0]) - span / 4, float(lo[1]) - span / 4
        self._cell = 1.5 * span / GRID
        h = self._cell * math.sqrt(0.5) * (1 + 1e-9) + 1e-9 * span  # rounding: a hair wider
        g = (np.arange(GRID) + 0.5) * self._cell
        cx, cy = np.meshgrid(self._x0 + g, self._y0 + g, indexing="ij")
        cx, cy = cx.ravel(), cy.ravel()
        counts, flats = [], []
        for i in range(0, len(cx), _BUILD_BLOCK):
            dc = np.sqrt(self._d2_all(cx[i : i + _BUILD_BLOCK], cy[i : i + _BUILD_BLOCK]))
            near = dc <= dc.min(axis=1, keepdims=True) + 2 * h
            rows, segs = np.nonzero(near)  # row by row, each row's segments ascending
            counts.append(np.bincount(rows, minlength=len(near)))
            flats.append(segs)
        self._count = np.concatenate(counts).astype(np.int64)
        self._start = np.concatenate([[0], np.cumsum(self._count)[:-1]])
        self._flat = np.concatenate(flats)

    def _d2_all(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Squared distance of each point to every segment (k x segments)."""
        x, y = x[:, None], y[:, None]
        # t = (x - ax) ux + (y - ay) uy, clipped; d2 = (x - (ax + t ux))^2 + (y - ...)^2:
        # the same operations in the same order, in place (fewer block-sized temporaries)
        t = x - self._ax
        t *= self._ux
        dy = y - self._ay
        dy *= self._uy
        t += dy
        np.maximum(t, self._t_lo, out=t)
        np.minimum(t, self._t_hi, out=t)
        dx = t * self._ux
        dx += self._ax
        np.subtract(x, dx, out=dx)
        np.multiply(t, self._uy, out=dy)
        dy += self._ay
        np.subtract(y, dy, out=dy)
        dx *= dx
        dy *= dy
        dx += dy
        return dx

    def __call__(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        x = np.asarray(x_mm, dtype=np.float64).ravel()
        y = np.asarray(y_mm, dtype=np.float64).ravel()
        out = np.full(len(x), np.nan)
        ok = np.isfinite(x) & np.isfinite(y)
        ix = np.floor((np.where(ok, x, self._x0) - self._x0) / self._cell)
        iy = np.floor((np.where(ok, y, self._y0) - self._y0) / self._cell)
        inside = ok & (ix >= 0) & (ix < GRID) & (iy >= 0) & (iy < GRID)
        far = np.flatnonzero(ok & ~inside)  # outside the grid: every segment
        for i in range(0, len(far), _BLOCK):
            j = far[i : i + _BLOCK]
            out[j] = np.sqrt(self._d2_all(x[j], y[j]).min(axis=1))
        pts = np.flatnonzero(inside)
        for i in range(0, len(pts), _BLOCK):
            j = pts[i : i + _BLOCK]
            cell = ix[j].astype(np.int64) * GRID + iy[j].astype(np.int64)
            n = self._count[cell]
            first = np.cumsum(n) - n
            pid = np.repeat(np.arange(len(j)), n)
            s = self._flat[np.repeat(self._start[cell] - first, n) + np.arange(int(n.sum()))]
            px, py = x[j][pid], y[j][pid]
            ax, ay, ux, uy = self._ax[s], self._ay[s], self._ux[s], self._uy[s]
            t = (px - ax) * ux + (py - ay) * uy
            t = np.minimum(np.maximum(t, self._t_lo[s]), self._t_hi[s])
            dx = px - (ax + t * ux)
            dy = py - (ay + t * uy)
            out[j] = np.sqrt(np.minimum.reduceat(dx * dx + dy * dy, first))
        return out
