"""Arc-length parametrised polyline paths in world millimetres.

World frame (hal.camera_calibration): x right, y down the image, origin at the dish centre,
angles from +x towards +y. The named figures (the paper's "O" and "N", and more) are in
servo.shapes, paths from CSV and SVG files in servo.path_files.

A path is a polyline through points_mm. A closed path also has the segment from the last point
back to the first, so one lap ends where it started; its arc length s is periodic. closest_in()
searches only an arc-length window, so a follower that passes its last progress as a hint never
jumps across a self-crossing figure or across a closed loop's seam.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

_MIN_SEGMENT_MM = 1e-9
_DEFAULT_CORNER_RAD = math.radians(45.0)
# closest_in: a window of at most _SCALAR_MAX segments is searched in scalar Python, in blocks
# of _BLOCK segments between anchor vertices (below); a longer one with numpy over all of it
_BLOCK = 16
_SCALAR_MAX = 128
# slack on the blocks' lower bound for rounding (the coordinates' errors are ~1e-13 mm)
_BOUND_SLACK_MM = 1e-6


def _wrap(a_rad: float) -> float:
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


class Path:
    """A polyline path parametrised by arc length s (mm) from its first point."""

    def __init__(self, points_mm: np.ndarray, closed: bool = False, name: str = "path") -> None:
        p = np.array(points_mm, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"path {name!r}: points_mm must be an (N, 2) array, got {p.shape}")
        if not np.isfinite(p).all():
            bad = int(np.flatnonzero(~np.isfinite(p).all(axis=1))[0])
            raise ValueError(f"path {name!r}: point {bad} is not finite: {p[bad].tolist()}")
        if closed and len(p) > 1 and np.array_equal(p[0], p[-1]):
            p = p[:-1]  # the closing segment is implicit; a repeated first point is dropped
        need = 3 if closed else 2
        if len(p) < need:
            kind = "closed" if closed else "open"
            raise ValueError(f"path {name!r}: an {kind} path needs at least {need} points")
        ends = np.vstack([p, p[:1]]) if closed else p
        d = np.diff(ends, axis=0)
        seg_len = np.hypot(d[:, 0], d[:, 1])
        if (seg_len <= _MIN_SEGMENT_MM).any():
            i = int(np.flatnonzero(seg_len <= _MIN_SEGMENT_MM)[0])
            j = (i + 1) % len(p)
            raise ValueError(
                f"path {name!r}: zero-length segment between point {i} and point {j} "
                f"at {p[i].tolist()} mm"
            )
        self.name = str(name)
        self.closed = bool(closed)
        self._points = p
        self._points.setflags(write=False)
        # Per-segment start, unit direction, length, start arc length, heading.
        self._ax = np.ascontiguousarray(ends[:-1, 0])
        self._ay = np.ascontiguousarray(ends[:-1, 1])
        self._ux = d[:, 0] / seg_len
        self._uy = d[:, 1] / seg_len
        self._len = seg_len
        self._s0 = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
        self._s1 = self._s0 + seg_len
        self._heading = np.arctan2(d[:, 1], d[:, 0])
        self._length = float(self._s1[-1])
        self._n_seg = n_seg = len(seg_len)
        # The same numbers as Python floats for the per-tick scalar lookups: a list item costs
        # a fifth of a numpy scalar, bisect a tenth of searchsorted on one value.
        self._s0_l: list[float] = self._s0.tolist()
        self._s1_l: list[float] = self._s1.tolist()
        self._len_l: list[float] = seg_len.tolist()
        self._ax_l: list[float] = self._ax.tolist()
        self._ay_l: list[float] = self._ay.tolist()
        self._ux_l: list[float] = self._ux.tolist()
        self._uy_l: list[float] = self._uy.tolist()
        self._heading_l: list[float] = self._heading.tolist()
        # per segment (s0, ax, ay, ux, uy, length), the scalar search's one lookup a segment
        cols = (self._s0_l, self._ax_l, self._ay_l, self._ux_l, self._uy_l, self._len_l)
        self._segs = list(zip(*cols, strict=True))
        # anchors of the scalar search: (x, y, s) of every _BLOCK-th vertex and of the end
        idx = [*range(0, n_seg, _BLOCK), n_seg]
        s_vertex = [*self._s0_l, self._length]
        self._anchors = [(float(ends[i, 0]), float(ends[i, 1]), s_vertex[i]) for i in idx]

    # -- geometry ----------------------------------------------------------------------------

    @property
    def points_mm(self) -> np.ndarray:
        """The polyline's points (N, 2), read-only (no repeated closing point)."""
        return self._points

    @property
    def length_mm(self) -> float:
        """Total arc length (one lap for a closed path), mm."""
        return self._length

    def _segment(self, s_mm: float) -> tuple[int, float]:
        """(segment index, arc length along it) for s; closed paths wrap, open ones clamp."""
        if self.closed:
            s_mm = s_mm % self._length
        else:
            s_mm = min(max(s_mm, 0.0), self._length)
        i = bisect_right(self._s0_l, s_mm) - 1  # = searchsorted(s0, s, "right") - 1
        i = min(max(i, 0), self._n_seg - 1)
        return i, min(s_mm - self._s0_l[i], self._len_l[i])

    def point_at(self, s_mm: float) -> tuple[float, float]:
        """The point (x_mm, y_mm) at arc length s. RT-safe."""
        i, t = self._segment(s_mm)
        return (self._ax_l[i] + t * self._ux_l[i], self._ay_l[i] + t * self._uy_l[i])

    def tangent_rad_at(self, s_mm: float) -> float:
        """Direction of travel at arc length s (at a vertex: the outgoing segment). RT-safe."""
        return self._heading_l[self._segment(s_mm)[0]]

    def pose_at(self, s_mm: float) -> tuple[float, float, float]:
        """(x_mm, y_mm, tangent_rad) at arc length s: point_at and tangent_rad_at in one
        lookup. RT-safe."""
        i, t = self._segment(s_mm)
        return (
            self._ax_l[i] + t * self._ux_l[i],
            self._ay_l[i] + t * self._uy_l[i],
            self._heading_l[i],
        )

    def start_pose(self) -> tuple[float, float, float]:
        """(x_mm, y_mm, heading_rad) at the start of the path."""
        x, y = self.point_at(0.0)
        return (x, y, self.tangent_rad_at(0.0))

    def end_point(self) -> tuple[float, float]:
        """Where the path ends (a closed path: its start)."""
        return self.point_at(self._length) if not self.closed else self.point_at(0.0)

    def corners(self, threshold_rad: float = _DEFAULT_CORNER_RAD) -> tuple[float, ...]:
        """Arc lengths of the vertices where the tangent turns by more than threshold_rad,
        ascending (a closed path's seam vertex counts, at s = 0)."""
        h = self._heading
        turn = np.abs((np.diff(h) + math.pi) % (2.0 * math.pi) - math.pi)
        out = [float(self._s0[i + 1]) for i in np.flatnonzero(turn > threshold_rad)]
        if self.closed and abs(_wrap(float(h[0] - h[-1]))) > threshold_rad:
            out.insert(0, 0.0)
        return tuple(out)

    def vertex_turns(self) -> tuple[np.ndarray, np.ndarray]:
        """(s_mm, turn_rad) of every vertex where two segments meet, ascending in s: the signed
        turn (outgoing minus incoming tangent, wrapped). A closed path's seam is at s = 0."""
        h = self._heading
        turn = (np.diff(h) + math.pi) % (2.0 * math.pi) - math.pi
        s = self._s0[1:].copy()
        if self.closed:
            s = np.concatenate([[0.0], s])
            turn = np.concatenate([[_wrap(float(h[0] - h[-1]))], turn])
        return s, turn

    def turn_angle_rad_at(self, s_mm: float) -> float:
        """Signed turn (outgoing minus incoming tangent, wrapped) at the vertex at s_mm; 0 on
        a segment's interior."""
        i, t = self._segment(s_mm)
        if t > 1e-9 or (i == 0 and not self.closed):
            return 0.0
        return _wrap(float(self._heading[i] - self._heading[i - 1]))

    # -- closest point -----------------------------------------------------------------------

    def _closest_span(self, x: float, y: float, lo: float, hi: float) -> tuple[float, float]:
        """Closest point with s in [lo, hi] within [0, L]: (s, squared distance). RT-safe.

        Every segment that reaches into the window is compared (ties: the lowest s); the
        scalar search skips a block only when no point of it can be as close (exact)."""
        i0 = min(bisect_left(self._s1_l, lo), self._n_seg - 1)  # searchsorted(s1, lo, "left")
        i1 = max(bisect_right(self._s0_l, hi), i0 + 1)  # searchsorted(s0, hi, "right")
        if i1 - i0 > _SCALAR_MAX:
            return self._span_numpy(x, y, lo, hi, i0, i1)
        # Blocks of _BLOCK segments between anchor vertices a and b (arc lengths s_a < s_b):
        # a chord is never longer than its arc, so a point at s in [s_a, s_b] is at least
        # d_a - (s - s_a) and d_b - (s_b - s) from p, hence at least (d_a + d_b - (s_b - s_a))/2.
        # The block with the lowest bound is searched first; any other whose bound exceeds
        # the best distance so far cannot hold the closest point.
        b0, b1 = i0 // _BLOCK, (i1 - 1) // _BLOCK + 1
        anc = self._anchors[b0 : b1 + 1]
        d = [math.hypot(x - ax, y - ay) for ax, ay, _ in anc]
        bounds = [0.5 * (d[k] + d[k + 1] - (anc[k + 1][2] - anc[k][2])) for k in range(b1 - b0)]
        first = bounds.index(min(bounds))
        j0 = (b0 + first) * _BLOCK
        best = self._span_scalar(x, y, lo, hi, max(i0, j0), min(i1, j0 + _BLOCK))
        for k, bound in enumerate(bounds):
            if k == first or bound > math.sqrt(best[0]) + _BOUND_SLACK_MM:
                continue
            j0 = (b0 + k) * _BLOCK
            r = self._span_scalar(x, y, lo, hi, max(i0, j0), min(i1, j0 + _BLOCK))
            if r[0] < best[0] or (r[0] == best[0] and r[1] < best[1]):  # argmin: the first
                best = r
        return best[1], best[0]

    def _span_scalar(
        self, x: float, y: float, lo: float, hi: float, j0: int, j1: int
    ) -> tuple[float, float]:
        """(squared distance, s) of the closest point on segments j0..j1-1 within [lo, hi]:
        _span_numpy's arithmetic, one segment at a time (the same floats). RT-safe."""
        best_d2, best_s = math.inf, math.nan
        for s0, ax, ay, ux, uy, ln in self._segs[j0:j1]:
            t = (x - ax) * ux + (y - ay) * uy
            t_lo = lo - s0
            t_lo = t_lo if t_lo > 0.0 else 0.0
            t_hi = hi - s0
            t_hi = t_hi if t_hi < ln else ln
            t = t if t > t_lo else t_lo
            t = t if t < t_hi else t_hi
            dx = x - (ax + t * ux)
            dy = y - (ay + t * uy)
            d2 = dx * dx + dy * dy
            if d2 < best_d2:
                best_d2, best_s = d2, s0 + t
        return best_d2, best_s

    def _span_numpy(
        self, x: float, y: float, lo: float, hi: float, i0: int, i1: int
    ) -> tuple[float, float]:
        """_closest_span over segments i0..i1-1, vectorized (a long window). RT-safe."""
        s0 = self._s0[i0:i1]
        ux, uy = self._ux[i0:i1], self._uy[i0:i1]
        ax, ay = self._ax[i0:i1], self._ay[i0:i1]
        # projection of p on each segment's line, clipped to the segment and to the window
        t = (x - ax) * ux + (y - ay) * uy
        t = np.minimum(
            np.maximum(t, np.maximum(lo - s0, 0.0)), np.minimum(hi - s0, self._len[i0:i1])
        )
        dx = x - (ax + t * ux)
        dy = y - (ay + t * uy)
        d2 = dx * dx + dy * dy
        j = int(np.argmin(d2))
        return float(s0[j] + t[j]), float(d2[j])

    def closest_in(
        self, x_mm: float, y_mm: float, s_lo_mm: float, s_hi_mm: float
    ) -> tuple[float, float]:
        """Closest point on the path with arc length in [s_lo_mm, s_hi_mm]: (s_mm, distance_mm).

        Open path: the window is clipped to [0, L]. Closed path: s is periodic, the window may
        extend below 0 or above L (one lap at most) and the returned s is unwrapped into the
        window, so a follower's progress stays continuous across the seam. RT-safe.
        """
        if not (math.isfinite(x_mm) and math.isfinite(y_mm)):
            raise ValueError(f"closest: point ({x_mm!r}, {y_mm!r}) is not finite")
        if not s_hi_mm >= s_lo_mm:
            raise ValueError(f"closest: empty window [{s_lo_mm!r}, {s_hi_mm!r}]")
        big_l = self._length
        if not self.closed:
            lo = min(max(s_lo_mm, 0.0), big_l)
            hi = min(max(s_hi_mm, 0.0), big_l)
            s, d2 = self._closest_span(x_mm, y_mm, lo, hi)
            return s, math.sqrt(d2)
        if s_hi_mm - s_lo_mm >= big_l:
            s_hi_mm = s_lo_mm + big_l
        best_s, best_d2 = math.nan, math.inf
        for k in range(math.floor(s_lo_mm / big_l), math.floor(s_hi_mm / big_l) + 1):
            off = k * big_l
            lo, hi = max(s_lo_mm - off, 0.0), min(s_hi_mm - off, big_l)
            if hi < lo:
                continue
            s, d2 = self._closest_span(x_mm, y_mm, lo, hi)
            if d2 < best_d2:
                best_s, best_d2 = s + off, d2
        return best_s, math.sqrt(best_d2)

    def closest(
        self, x_mm: float, y_mm: float, s_hint_mm: float | None = None, window_mm: float = 10.0
    ) -> tuple[float, float]:
        """Closest point (s_mm, distance_mm). With a hint only s in s_hint +- window_mm is
        searched, so a figure that crosses itself or a closed loop's seam does not make s jump;
        without one, the whole path. A closed path's s is returned in [0, L). RT-safe."""
        if s_hint_mm is None:
            s, d = self.closest_in(x_mm, y_mm, 0.0, self._length)
        else:
            s, d = self.closest_in(x_mm, y_mm, s_hint_mm - window_mm, s_hint_mm + window_mm)
        if self.closed:
            s %= self._length
        return s, d

    def distance_to(self, x_mm: float, y_mm: float) -> float:
        """Distance (mm) from the point to the nearest point anywhere on the path."""
        return self.closest_in(x_mm, y_mm, 0.0, self._length)[1]

    def check_inside(self, radius_mm: float) -> None:
        """Raise ValueError if any point lies farther than radius_mm from the dish centre."""
        r = np.hypot(self._points[:, 0], self._points[:, 1])
        if (r > radius_mm).any():
            i = int(np.argmax(r))
            x, y = self._points[i]
            raise ValueError(
                f"path {self.name!r}: point {i} at ({x:.3f}, {y:.3f}) mm is {r[i]:.3f} mm from "
                f"the dish centre, outside the allowed radius {radius_mm:g} mm"
            )

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return f"Path({self.name!r}, {kind}, {len(self._points)} points, {self._length:.3f} mm)"
