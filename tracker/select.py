"""Operator start: the box around the body an operator clicked on (or a few px beside).

The console's click-to-select gives one point; MSFTM.init needs a box. Around the point the
water level is the median of a ring, the polarity the side the click's neighbourhood departs
to (or the configured one), and the body the connected region that departs from the water by
contrast_fraction of the neighbourhood's contrast and holds the click or lies nearest to it.
A region cut by the ROI's edge grows the ROI (a robot larger than expected). Not RT-safe.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracker.geometry import roi_gray
from tracker.target import DARK, TrackerInitError, check_image, polarity_of

# a click this far from the body (px) still selects it
CLICK_TOLERANCE_PX = 12
# the box given to init is the region's box grown by this fraction and margin (water around)
_PAD_FRACTION = 0.25
_PAD_PX = 4
_MAX_GROWTHS = 3


def box_at_point(
    image: np.ndarray,
    point: tuple[float, float],
    *,
    size_px: float,
    contrast_fraction: float,
    polarity: str = "auto",
    min_contrast_gray: float = 15.0,
) -> tuple[int, int, int, int]:
    """(x, y, w, h) px box around the body at or near point (u, v) px, for init.

    size_px: expected body size (the first ROI is about twice it). Raises TrackerInitError
    saying why when there is no body there. Not RT-safe."""
    image = check_image(image)
    try:
        u, v = (float(a) for a in point)
    except (TypeError, ValueError):
        raise TrackerInitError(f"point {point!r} is not (u, v)") from None
    hgt, wid = image.shape[:2]
    if not (math.isfinite(u) and math.isfinite(v) and 0 <= u < wid and 0 <= v < hgt):
        raise TrackerInitError(f"point {point!r} is not inside the {wid}x{hgt} image")
    forced = polarity_of(polarity)
    half = max(math.ceil(size_px), 2 * CLICK_TOLERANCE_PX)
    for _ in range(_MAX_GROWTHS + 1):
        x0, y0 = math.floor(u) - half, math.floor(v) - half
        roi, ox, oy = roi_gray(image, x0, y0, x0 + 2 * half + 1, y0 + 2 * half + 1)
        box, cut = _region_box(roi, u - ox, v - oy, contrast_fraction, forced, min_contrast_gray)
        if not cut:
            break
        half *= 2
    bx, by, bw, bh = box
    pad_w, pad_h = _PAD_FRACTION * bw + _PAD_PX, _PAD_FRACTION * bh + _PAD_PX
    x = max(math.floor(ox + bx - pad_w), 0)
    y = max(math.floor(oy + by - pad_h), 0)
    x1 = min(math.ceil(ox + bx + bw + pad_w), wid)
    y1 = min(math.ceil(oy + by + bh + pad_h), hgt)
    return (x, y, x1 - x, y1 - y)


def _region_box(
    roi: np.ndarray,
    u: float,
    v: float,
    contrast_fraction: float,
    forced: int | None,
    min_contrast_gray: float,
) -> tuple[tuple[int, int, int, int], bool]:
    """The body region's (x, y, w, h) in ROI pixels and whether it touches the ROI's edge."""
    g = cv2.GaussianBlur(roi.astype(np.float32), (0, 0), 1.0)
    ring = np.ones(g.shape, bool)
    ring[2:-2, 2:-2] = False
    level = float(np.median(g[ring]))
    # the click's neighbourhood: how far it reaches below and above the water
    r = CLICK_TOLERANCE_PX
    iu, iv = round(u), round(v)
    near = g[max(iv - r, 0) : iv + r + 1, max(iu - r, 0) : iu + r + 1]
    lo, hi = (float(a) for a in np.percentile(near, (2.0, 98.0)))
    sign = forced if forced is not None else (DARK if level - lo >= hi - level else -DARK)
    contrast = level - lo if sign == DARK else hi - level
    kind = "dark" if sign == DARK else "bright"
    if contrast < min_contrast_gray:
        raise TrackerInitError(
            f"no {kind} body at ({u:.0f}, {v:.0f}) px of the ROI: contrast {contrast:.1f} gray"
            f" < {min_contrast_gray:g}"
        )
    mask = (sign * (level - g) > contrast_fraction * contrast).astype(np.uint8)
    # join the parts of a body across a lighter joint or a thin outline's gaps
    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    vs, us = np.nonzero(mask)
    if vs.size == 0:
        raise TrackerInitError(f"no {kind} body near ({u:.0f}, {v:.0f}) px")
    d2 = (us - u) ** 2 + (vs - v) ** 2
    k = int(np.argmin(d2))
    if d2[k] > r * r:
        raise TrackerInitError(f"no {kind} body within {r} px of the click")
    lab = int(labels[vs[k], us[k]])
    x, y, w, h = (int(stats[lab, j]) for j in range(4))
    cut = x == 0 or y == 0 or x + w >= g.shape[1] or y + h >= g.shape[0]
    return (x, y, w, h), cut
