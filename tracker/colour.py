"""Colour frames: the one gray view of a BGR frame in which the robot stands out most.

A BGR frame is turned into one channel by a fixed linear projection I = w . (B, G, R) + c,
chosen at init among the gray luminance, each channel alone and the three opponent
differences (a robot that is red on green water has little luminance contrast but a large
R - G one). The choice is measured on the init box: the robot's departure from the water
(the box's extreme percentile against the median of the ring around it) over the water's
own spread (robust sigma of the ring), so noise and texture count against a projection.
Everything after init runs on the projected gray; a Mono8 frame is used as it is (the fast
path). Per frame only the tracker's ROI is projected (Projector.project_roi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# the box's robot extreme: this percentile from either end (robust to hot pixels)
_EXTREME_PERCENTILE = 2.0
# the ring around the box (water) is this fraction of the box's larger side wide
_RING_FRACTION = 0.5


@dataclass(frozen=True)
class Projection:
    """I = b B + g G + r R + offset, saturated to uint8. name says which one."""

    name: str
    weights_bgr: tuple[float, float, float]
    offset: float = 0.0

    @property
    def matrix(self) -> np.ndarray:
        """The 1 x 4 cv2.transform matrix (weights, then the offset)."""
        return np.array([[*self.weights_bgr, self.offset]], dtype=np.float32)

    def apply(self, bgr: np.ndarray) -> np.ndarray:
        """H x W uint8 projection of an H x W x 3 uint8 image. Cost ~ H * W (not RT-safe on a
        whole frame; RT-safe on an ROI).

        The candidates' shapes take OpenCV's specialised paths (cv2.transform's general 3 ->
        1 matrix costs ~0.4 ns/px, here: ~100 us on the tracker's ROI of a colour frame): the
        luminance is cv2.cvtColor's (the same weights, fixed point: within a gray level), one
        channel is extracted, two channels are blended with cv2.addWeighted (the same
        rounding as cv2.transform); any other projection falls back to cv2.transform."""
        nz = [(i, w) for i, w in enumerate(self.weights_bgr) if w != 0.0]
        if self.name == "gray" and self.offset == 0.0:
            return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        if len(nz) == 1 and nz[0][1] == 1.0 and self.offset == 0.0:
            return cv2.extractChannel(bgr, nz[0][0])
        if len(nz) == 2:
            (i, wi), (j, wj) = nz
            a, b = cv2.extractChannel(bgr, i), cv2.extractChannel(bgr, j)
            return cv2.addWeighted(a, wi, b, wj, self.offset)
        out = cv2.transform(bgr, self.matrix)
        return out[:, :, 0] if out.ndim == 3 else out


# gray first: on a tie the usual luminance is kept; opponent pairs centred on mid-gray
CANDIDATES: tuple[Projection, ...] = (
    Projection("gray", (0.114, 0.587, 0.299)),
    Projection("blue", (1.0, 0.0, 0.0)),
    Projection("green", (0.0, 1.0, 0.0)),
    Projection("red", (0.0, 0.0, 1.0)),
    Projection("red-green", (0.0, -0.5, 0.5), 127.5),
    Projection("green-blue", (-0.5, 0.5, 0.0), 127.5),
    Projection("blue-red", (0.5, 0.0, -0.5), 127.5),
)


def separation(gray: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """How far the box's robot stands out of the water around it, in robust sigmas of the
    water: max(median_ring - p2_box, p98_box - median_ring) / sigma_ring, gray an ROI with
    the box (x, y, w, h in ROI pixels) inside it and a ring of water around."""
    x, y, w, h = box
    inner = gray[y : y + h, x : x + w].astype(np.float32)
    ring = np.ones(gray.shape, bool)
    ring[y : y + h, x : x + w] = False
    water = gray[ring].astype(np.float32)
    if inner.size == 0 or water.size < 10:
        return 0.0
    p16, med, p84 = (float(a) for a in np.percentile(water, (16.0, 50.0, 84.0)))
    lo, hi = (
        float(a) for a in np.percentile(inner, (_EXTREME_PERCENTILE, 100.0 - _EXTREME_PERCENTILE))
    )
    sigma = max(0.5 * (p84 - p16), 1.0)  # at least a gray level: quantisation
    return max(med - lo, hi - med) / sigma


def choose_projection(
    image: np.ndarray, bbox: tuple[float, float, float, float]
) -> tuple[Projection, dict[str, float]]:
    """The candidate projection in which the robot inside bbox (x, y, w, h px) separates best
    from the water around it, and every candidate's separation. Not RT-safe (init)."""
    x, y, w, h = bbox
    hgt, wid = image.shape[:2]
    grow = _RING_FRACTION * max(w, h) + 2.0
    x0, y0 = max(math.floor(x - grow), 0), max(math.floor(y - grow), 0)
    x1, y1 = min(math.ceil(x + w + grow), wid), min(math.ceil(y + h + grow), hgt)
    roi = image[y0:y1, x0:x1]
    bx, by = max(math.floor(x) - x0, 0), max(math.floor(y) - y0, 0)
    box = (bx, by, math.ceil(x + w) - x0 - bx, math.ceil(y + h) - y0 - by)
    scores = {p.name: separation(p.apply(roi), box) for p in CANDIDATES}
    best = max(CANDIDATES, key=lambda p: scores[p.name])
    return best, scores


class Projector:
    """A tracker's gray view of BGR frames: a full-size uint8 canvas into which each update
    projects only the ROI it will read (the rest of the canvas is stale and never read)."""

    def __init__(self, projection: Projection, shape_hw: tuple[int, int]) -> None:
        self.projection = projection
        self.canvas = np.zeros(shape_hw, np.uint8)

    def project_all(self, bgr: np.ndarray) -> np.ndarray:
        """The whole frame projected into the canvas (init, re-detection). Not RT-safe."""
        self.canvas = self.projection.apply(bgr)
        return self.canvas

    def project_roi(self, bgr: np.ndarray, cx: float, cy: float, half: int) -> np.ndarray:
        """The square of half-size half px around (cx, cy) projected into the canvas; the
        canvas returned. RT-safe (cost ~ (2 half)^2)."""
        hgt, wid = bgr.shape[:2]
        x0, y0 = max(round(cx) - half, 0), max(round(cy) - half, 0)
        x1, y1 = min(round(cx) + half + 1, wid), min(round(cy) + half + 1, hgt)
        if x1 > x0 and y1 > y0:
            self.canvas[y0:y1, x0:x1] = self.projection.apply(bgr[y0:y1, x0:x1])
        return self.canvas
