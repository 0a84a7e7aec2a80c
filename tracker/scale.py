"""Apparent size of the body: what the box follows when the robot tumbles, or focus and zoom
change its magnification.

On confident frames the body's seen length and width are measured in a heading-normalized
patch wider than the body (1.6 x its size plus a margin, so that it can grow into it): of
the body pixels (beyond contrast_fraction of the body's contrast from the local water) the
span of each row and column is taken, and the length is the median span over the rows near
the axis, the width the median over the columns of most of its length. Spans, so that glare
or a light band inside the body does not shorten it; medians, so that debris beside the body
or tweezers across part of it change only a minority of rows and columns. The size is
smoothed (SizeTracker); the tracker rebuilds its target model when the smoothed
size departs from the model's by more than REBUILD_RATIO (tracker.msftm).
"""

from __future__ import annotations

import math

import numpy as np

# the probe patch: this many times the current size, plus a margin on each side (px)
PROBE_GROW = 1.6
PROBE_MARGIN_PX = 10
# rows within this fraction of the width about the axis vote for the length; columns within
# this fraction of the length about the centre vote for the width (most of the body: a
# lighter joint at the centre is a minority of them)
_BAND_FRACTION = 0.3
_WIDTH_BAND_FRACTION = 0.8
# blend of each measurement into the smoothed size
_SIZE_BLEND = 0.3
# the model is rebuilt when the smoothed size departs from it by more than this ratio
REBUILD_RATIO = 1.05


def probe_shape(length_px: float, width_px: float) -> tuple[int, int]:
    """(w, h) px of the probe patch for a body of this seen size."""
    return (
        round(PROBE_GROW * length_px) + 2 * PROBE_MARGIN_PX,
        round(PROBE_GROW * width_px) + 2 * PROBE_MARGIN_PX,
    )


def median(a: np.ndarray) -> float:
    """np.median of an integer array (the mean of the two middle values for an even count),
    without its Python overhead (a sort of a few hundred values costs less than np.median's
    dispatch): the probe takes six medians on every probed frame. RT-safe."""
    s = a.flatten()  # a copy, sorted in place (np.sort's wrapper costs as much as the sort)
    s.sort()
    n = s.size
    if n % 2:
        return float(s[n // 2])
    # as np.median: the two middle values' mean, in float64 (exact for integers)
    return (float(s[n // 2 - 1]) + float(s[n // 2])) / 2.0


def _extents(mask: np.ndarray) -> np.ndarray:
    """Per row: last - first + 1 of its True pixels (0 for a row without any)."""
    w = mask.shape[1]
    first = mask.argmax(axis=1)
    last = w - 1 - mask[:, ::-1].argmax(axis=1)
    return np.where(mask.any(axis=1), last - first + 1, 0)


def seen_size(body: np.ndarray) -> tuple[float, float] | None:
    """(length, width) px of the body mask of a body-frame probe patch (axis along u, body
    centred), or None when the rows or columns near the centre hold no body. Spans, not
    counts: glare lighting the body's middle leaves its ends, a lighter band or joint leaves
    its sides. RT-safe (a few passes over the probe patch)."""
    h, w = body.shape
    cu, cv = (w - 1) * 0.5, (h - 1) * 0.5
    rows = np.flatnonzero(body.any(axis=1))
    cols = np.flatnonzero(body.any(axis=0))
    if rows.size == 0 or cols.size == 0:
        return None
    # the body's own extent first (non-empty rows / columns), then the bands about its centre
    half_w = max(1.0, _BAND_FRACTION * 0.5 * (rows[-1] - rows[0] + 1))
    half_l = max(1.0, _WIDTH_BAND_FRACTION * 0.5 * (cols[-1] - cols[0] + 1))
    r0, r1 = max(math.floor(cv - half_w), 0), min(math.ceil(cv + half_w) + 1, h)
    c0, c1 = max(math.floor(cu - half_l), 0), min(math.ceil(cu + half_l) + 1, w)
    length = median(_extents(body[r0:r1]))
    width = median(_extents(body[:, c0:c1].T))
    if length < 1.0 or width < 1.0:
        return None
    return length, width


class SizeTracker:
    """The smoothed seen size (length, width) px, and whether it has left the model's."""

    def __init__(self, length_px: float, width_px: float) -> None:
        self.length_px = float(length_px)
        self.width_px = float(width_px)
        self.model = (float(length_px), float(width_px))

    def update(self, measured: tuple[float, float]) -> None:
        """Blend one measurement in (s <- (1 - a) s + a m). RT-safe."""
        a = _SIZE_BLEND
        self.length_px = (1.0 - a) * self.length_px + a * measured[0]
        self.width_px = (1.0 - a) * self.width_px + a * measured[1]

    def rebuild_due(self) -> bool:
        """The smoothed size is more than REBUILD_RATIO off the model's, in length or width."""
        lm, wm = self.model
        r_l = self.length_px / max(lm, 1.0)
        r_w = self.width_px / max(wm, 1.0)
        return max(r_l, 1.0 / r_l, r_w, 1.0 / r_w) > REBUILD_RATIO

    def rebuilt(self, length_px: float, width_px: float) -> None:
        """The model now has this size (measured at the rebuild)."""
        self.model = (float(length_px), float(width_px))
        self.length_px, self.width_px = float(length_px), float(width_px)
