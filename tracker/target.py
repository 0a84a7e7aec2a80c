"""The target model built once at init: body pose and size, kernel, histograms, template.

Init is not on the hot path; it measures what the per-frame code then takes as given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.geometry import border_level, roi_gray, rotated_patch
from tracker.heading import dark_moments, resolve_heading
from tracker.histogram import (
    background_weights,
    bin_lut,
    kernel_histogram,
    weighted_model,
)
from tracker.params import MSFTMParams

# a projection column/row counts as body when it has this fraction of the peak darkness
_EXTENT_FRACTION = 0.1


class TrackerInitError(ValueError):
    """init could not build a target from the given box or point; the message says why."""


# polarity: +1 a body darker than the water, -1 brighter
DARK, BRIGHT = 1, -1
_POLARITY = {"dark": DARK, "bright": BRIGHT}
# the body's contrast is this percentile of the box's contrast (robust to a few hot pixels)
_PEAK_PERCENTILE = 98.0
# a body stands out of the water by at least this many robust sigmas of its texture and noise
_NOISE_SIGMAS = 4.0
# the contrast weight of a body pixel saturates at this fraction of (peak - threshold)
_SATURATION = 0.5
# the contrast is smoothed this much (px) before the noise test (sensor noise is not
# coherent; a body is, down to a thin outline of 2 px)
_SMOOTH_PX = 0.8


@dataclass(frozen=True)
class BodyPose:
    """Centre (px), heading (rad, image frame) and size (px) of the body in one image, the
    water level there, the polarity (+1 dark body, -1 bright) and the body's contrast against
    the water (gray levels, positive, at that water level)."""

    cx: float
    cy: float
    heading_rad: float
    length_px: float
    width_px: float
    water_level: float
    polarity: int = DARK
    contrast_gray: float = 120.0


def polarity_of(name: str) -> int | None:
    """+1 ("dark"), -1 ("bright") or None ("auto": measure it)."""
    if name == "auto":
        return None
    try:
        return _POLARITY[name]
    except KeyError:
        raise TrackerInitError(f"polarity {name!r} is not one of auto, dark, bright") from None


def check_image(image: object) -> np.ndarray:
    """The image if it is a non-empty H x W or H x W x 3 uint8 array, else TrackerInitError."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise TrackerInitError(f"expected a uint8 numpy image, got {type(image).__name__}"
                               f" {getattr(image, 'dtype', '')}")  # fmt: skip
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)) or image.size == 0:
        raise TrackerInitError(f"expected an H x W or H x W x 3 image, got shape {image.shape}")
    return image


def check_bbox(bbox: object, image: np.ndarray) -> tuple[float, float, float, float]:
    """bbox as four finite floats with w, h >= 2 px overlapping the image, else
    TrackerInitError."""
    try:
        x, y, w, h = (float(a) for a in bbox)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise TrackerInitError(f"bbox {bbox!r} is not (x, y, w, h)") from None
    if not all(math.isfinite(a) for a in (x, y, w, h)):
        raise TrackerInitError(f"bbox {bbox!r} is not finite")
    if w < 2.0 or h < 2.0:
        raise TrackerInitError(f"bbox {bbox!r} is smaller than 2 x 2 px")
    hgt, wid = image.shape[:2]
    if x + w <= 0 or y + h <= 0 or x >= wid or y >= hgt:
        raise TrackerInitError(f"bbox {bbox!r} lies outside the {wid}x{hgt} image")
    return x, y, w, h


def _closing(g: np.ndarray, k: int) -> np.ndarray:
    return cv2.morphologyEx(g, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))


def measure_body(
    image: np.ndarray,
    bbox: tuple[float, float, float, float],
    contrast_fraction: float = 0.35,
    heading_hint_rad: float | None = None,
    polarity: str = "auto",
    min_contrast_gray: float = 15.0,
    check_noise: bool = True,
) -> BodyPose:
    """Centre, axis and extent of the body inside bbox (x, y, w, h) px, dark or bright.

    The polarity is forced ("dark", "bright") or measured ("auto": the side of the water the
    box departs most from). A bright body is measured as a dark one on the inverted ROI. The
    water is estimated locally by a gray closing wider than the body is wide (it erases
    the body but follows shadows, vignetting and the rim), then a quadratic surface through
    the water pixels. The body's contrast c = 1 - I / water is measured in the box (a high
    percentile: the body itself); pixels with c above contrast_fraction of it are body, and
    of their connected blobs the one covering most of bbox is the body (debris beside it, a
    shadow's edge or the rim are other blobs). Its centre and axis are the contrast-weighted
    moments of that blob alone.

    check_noise=False leaves out the test of the body's contrast against the water's noise
    (a rebuild of a body being tracked: ~0.3 ms of full-ROI percentiles).

    Raises TrackerInitError (a ValueError) saying why when the box holds no body. Not
    RT-safe (init and acquisition)."""
    image = check_image(image)
    x, y, w, h = check_bbox(bbox, image)
    forced = polarity_of(polarity)
    grow = 0.25 * max(w, h) + 2.0
    x0, y0 = math.floor(x - grow), math.floor(y - grow)
    roi, ox, oy = roi_gray(image, x0, y0, math.ceil(x + w + grow), math.ceil(y + h + grow))
    if roi.size == 0 or min(roi.shape) < 3:
        raise TrackerInitError(f"bbox {bbox} lies outside the image")
    # pixels of the given box (not the grown ROI)
    bx0, by0 = max(math.floor(x) - ox, 0), max(math.floor(y) - oy, 0)
    bx1, by1 = min(math.ceil(x + w) - ox, roi.shape[1]), min(math.ceil(y + h) - oy, roi.shape[0])
    # the closing must not fit inside the body: wider than the box's short side
    k = 2 * math.ceil(0.6 * max(min(w, h), 2.0)) + 1
    sign = forced
    if sign is None:
        # auto: does the box reach further below the water (the ring of the ROI around the
        # box, mostly water) or above it; a shadow or a gradient across the ROI moves both
        ring = np.ones(roi.shape, bool)
        ring[by0:by1, bx0:bx1] = False
        box = roi[by0:by1, bx0:bx1]
        level = float(np.median(roi[ring])) if ring.any() else float(np.median(box))
        lo, hi = (
            float(a) for a in np.percentile(box, (100.0 - _PEAK_PERCENTILE, _PEAK_PERCENTILE))
        )
        sign = DARK if level - lo >= hi - level else BRIGHT
    # a bright body on the inverted ROI is a dark one: one measurement for both
    g = roi.astype(np.float32) if sign == DARK else (255.0 - roi).astype(np.float32)
    water = np.maximum(_closing(g, k), 1.0)
    c = 1.0 - g / water
    peak = max(float(np.percentile(c[by0:by1, bx0:bx1], _PEAK_PERCENTILE)), 0.0)
    # then a quadratic surface through the water pixels: a shadow's curvature is not filled
    water = np.maximum(
        _water_surface(g, (c > contrast_fraction * peak).astype(np.uint8), water), 1.0
    )
    c = 1.0 - g / water
    box_c = c[by0:by1, bx0:bx1]
    peak = float(np.percentile(box_c, _PEAK_PERCENTILE))
    cyi = min(max(round(y + 0.5 * h) - oy, 0), g.shape[0] - 1)
    cxi = min(max(round(x + 0.5 * w) - ox, 0), g.shape[1] - 1)
    kind = "dark" if sign == DARK else "bright"
    if check_noise:
        _check_noise(c, (by0, by1, bx0, bx1), float(water[cyi, cxi]), min_contrast_gray, kind,
                     bbox)  # fmt: skip
    thr = np.float32(contrast_fraction * peak)
    mask = (c > thr).astype(np.uint8)
    n, labels, _, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        raise TrackerInitError(f"no {kind} target inside bbox {bbox}")
    inside = np.bincount(labels[by0:by1, bx0:bx1].ravel(), minlength=n)
    inside[0] = 0
    best = int(np.argmax(inside))
    if inside[best] < 10:
        raise TrackerInitError(f"no {kind} target inside bbox {bbox}: fewer than 10 px of body")
    # graded contrast of that blob (grown by a pixel to keep its anti-aliased edge), relative
    # to the local water so that a shadow across the body does not move the centroid
    sel = cv2.dilate((labels == best).astype(np.uint8), np.ones((3, 3), np.uint8))
    # saturated at half the body's contrast: inside the body the water's texture and the
    # noise then weigh nothing (a faint body would be pulled by them), the edge stays graded
    d = np.clip(c - thr, 0.0, _SATURATION * (peak - float(thr))) * sel
    # at least ~20 px of full-contrast body
    blob = dark_moments(d, min_mass=20.0 * max(peak - float(thr), 1e-3))
    if blob is None:
        raise TrackerInitError(f"no {kind} target inside bbox {bbox}: too little contrast mass")
    cx, cy = ox + blob.u, oy + blob.v
    axis = blob.axis_rad
    heading = axis if heading_hint_rad is None else resolve_heading(axis, heading_hint_rad)
    # extents along and across the axis: contrast-weighted projections of the blob
    vs, us = np.nonzero(d > 0.0)
    wts = d[vs, us]
    co, si = math.cos(heading), math.sin(heading)
    du, dv = us + ox - cx, vs + oy - cy
    length = _extent(du * co + dv * si, wts)
    width = _extent(dv * co - du * si, wts)
    if length < 2.0 or width < 1.0:
        raise TrackerInitError(
            f"{kind} target in bbox {bbox} is too small ({length:g} x {width:g} px)"
        )
    cyi = min(max(round(cy) - oy, 0), g.shape[0] - 1)
    cxi = min(max(round(cx) - ox, 0), g.shape[1] - 1)
    wl = float(water[cyi, cxi])
    # back to the image's gray scale: the inverted water level is 255 - level
    level = wl if sign == DARK else 255.0 - wl
    return BodyPose(cx, cy, heading, length, width, level, sign, max(peak * wl, 1.0))


def _check_noise(
    c: np.ndarray,
    box: tuple[int, int, int, int],
    wc: float,
    min_contrast_gray: float,
    kind: str,
    bbox: object,
) -> None:
    """Raise TrackerInitError unless the body in box (rows, cols of c) stands out of the
    water's own texture and noise: a robust sigma from the water side of the ROI's contrast
    distribution (the body lies all on the other side), smoothed first (the body is a
    coherent blob, the sensor noise is not); wc is the water level there."""
    by0, by1, bx0, bx1 = box
    cs = cv2.GaussianBlur(c, (0, 0), _SMOOTH_PX)
    med, p16 = (float(a) for a in np.percentile(cs, (50.0, 16.0)))
    sigma = med - p16
    peak_s = float(np.percentile(cs[by0:by1, bx0:bx1], _PEAK_PERCENTILE))
    need = max(min_contrast_gray, _NOISE_SIGMAS * sigma * wc)
    if (peak_s - med) * wc < need:
        raise TrackerInitError(
            f"no {kind} target inside bbox {bbox}: contrast {(peak_s - med) * wc:.1f} gray is "
            f"below {need:.1f} (min_contrast_gray, or {_NOISE_SIGMAS:g} sigma of the water)"
        )


def _water_surface(g: np.ndarray, dark: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Least-squares quadratic I(u, v) over the pixels away from the dark ones."""
    hgt, wid = g.shape
    away = cv2.dilate(dark, np.ones((7, 7), np.uint8))[::2, ::2] == 0
    vs, us = np.nonzero(away)
    if vs.size < 30:
        return fallback
    # subsampled index i is full-resolution pixel 2 i; coordinates scaled to [-1, 1]
    u, v = 4.0 * us / max(wid, 1) - 1.0, 4.0 * vs / max(hgt, 1) - 1.0
    a = np.column_stack((np.ones_like(u), u, v, u * u, u * v, v * v))
    y = g[::2, ::2][away].astype(np.float64)
    # the normal equations (A'A) c = A'y: a 6 x 6 solve, where lstsq's SVD of the tall A cost
    # ~4 ms of CPU on a zoomed body (init and rebuild); the coordinates are in [-1, 1], so A'A
    # is well conditioned
    try:
        coef = np.linalg.solve(a.T @ a, a.T @ y)
    except np.linalg.LinAlgError:  # the water pixels on a line: no unique surface
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    uu = (2.0 * np.arange(wid) / max(wid, 1) - 1.0)[None, :]
    vv = (2.0 * np.arange(hgt) / max(hgt, 1) - 1.0)[:, None]
    c0, c1, c2, c3, c4, c5 = coef
    return (c0 + c1 * uu + c2 * vv + c3 * uu * uu + c4 * uu * vv + c5 * vv * vv).astype(np.float32)


def _extent(coord: np.ndarray, weights: np.ndarray) -> float:
    """Length of the span of 1-px bins of coord whose weight is at least a tenth of the
    heaviest bin's (isolated noise pixels do not stretch it)."""
    idx = np.floor(coord - coord.min()).astype(np.intp)
    prof = np.bincount(idx, weights=weights)
    keep = np.flatnonzero(prof > _EXTENT_FRACTION * prof.max())
    return float(keep[-1] - keep[0] + 1) if keep.size else 0.0


class TargetModel:
    """Kernel geometry and the histograms Q_u (eq. 8), background factors v_u and the
    background-weighted model Q'_u of one target, plus the body-frame template size."""

    def __init__(self, image: np.ndarray, body: BodyPose, p: MSFTMParams) -> None:
        """Not RT-safe, but bounded: ~0.4 ms of CPU for a body 1.6 x the reference (a
        rebuild on the hot path, tracker.msftm), ~0.15 ms at the reference size."""
        self.body = body
        self.bins = p.bins
        # bandwidth h: the kernel circle must hold the body at any heading
        self.h = p.bandwidth_scale * 0.5 * math.hypot(body.length_px, body.width_px)
        self.half = math.ceil(self.h)
        self.level_half = self.half + 2
        self.offsets = np.arange(-self.half, self.half + 1, dtype=np.float32)
        # scratch for the kernel weights of one mean-shift step (tracker.mean_shift)
        self.kernel_buffer = np.empty((self.offsets.size, self.offsets.size), np.float32)
        # ... its w_i lookup (bins used, padded to cv2.LUT's 256) and its GEMM's right-hand
        # side (column 0 rewritten each step, column 1 stays ones)
        self.ratio_lut = np.zeros(256, np.float32)
        self.shift_buffer = np.ones((self.offsets.size, 2), np.float32)
        # water level on the same strips that each update uses (illumination reference)
        cxi, cyi = round(body.cx), round(body.cy)
        lv, _, _ = self._square(image, cxi, cyi, self.level_half)
        self.water_level = border_level(lv)
        self.polarity = body.polarity
        # the body's contrast relative to this water level: thresholds scale with the light
        self._contrast_rel = body.contrast_gray / max(self.water_level, 1.0)
        # Q_u (eq. 8) inside the kernel, O_u of the background box outside it
        bh = math.ceil(p.background_scale * self.h)
        roi, ox, oy = self._square(image, cxi, cyi, bh)
        b = cv2.LUT(roi, bin_lut(p.bins))
        # ||(X - X_i) / h||^2 as a sum of the column and row terms (one full-size pass)
        ih2 = 1.0 / (self.h * self.h)
        dx = np.arange(roi.shape[1]) + ox - body.cx
        dy = np.arange(roi.shape[0]) + oy - body.cy
        r2 = (dx * dx * ih2)[None, :] + (dy * dy * ih2)[:, None]
        # k = max(1 - r2, 0), the Epanechnikov profile, in place
        k = np.subtract(1.0, r2)
        np.maximum(k, 0.0, out=k)
        self.q = kernel_histogram(b, k, p.bins)
        # O_u: a plain count of the pixels outside the kernel circle (cv2.calcHist on a mask)
        outside = (r2 >= 1.0).view(np.uint8)
        o = cv2.calcHist([b], [0], outside, [p.bins], [0, p.bins]).ravel().astype(np.float64)
        self.o = o / o.sum() if o.sum() > 0.0 else o
        if p.background_weighted:
            self.v = background_weights(self.o)
        else:
            self.v = np.ones(p.bins)
        self.qw = weighted_model(self.q, self.v)
        # template T_0: body plus pad, in the body frame (axis along +u)
        self.template_w = round(body.length_px) + 2 * p.template_pad_px
        self.template_h = round(body.width_px) + 2 * p.template_pad_px
        self.window_w = self.template_w + 2 * p.search_margin_px
        self.window_h = self.template_h + 2 * p.search_margin_px

    @staticmethod
    def _square(image: np.ndarray, cx: int, cy: int, half: int) -> tuple[np.ndarray, int, int]:
        return roi_gray(image, cx - half, cy - half, cx + half + 1, cy + half + 1)

    @property
    def contrast_rel(self) -> float:
        """The body's contrast relative to the water level (init's gray scale)."""
        return self._contrast_rel

    def body_threshold(self, level: float, fraction: float) -> float:
        """The gray level fraction of the body's contrast away from the water level (towards
        the body's side): a pixel beyond it is body. RT-safe."""
        return level * (1.0 - self.polarity * fraction * self._contrast_rel)

    def first_template(self, image: np.ndarray) -> np.ndarray:
        """T_0: the body-frame patch at the init pose, float32."""
        b = self.body
        t, _ = rotated_patch(image, b.cx, b.cy, b.heading_rad, self.template_w, self.template_h)
        return t.astype(np.float32)
