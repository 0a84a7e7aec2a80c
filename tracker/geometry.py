"""Small-ROI image access: clipped slices and heading-normalized (rotated) patches.

Everything the tracker does per frame goes through these, so no per-update step touches the
full frame. A BGR frame is converted to gray only inside the ROI.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

_WARP_FLAGS = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP


def to_gray(image: np.ndarray) -> np.ndarray:
    """H x W uint8 view of a Mono8 frame, or the gray conversion of a BGR one."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise ValueError(f"expected H x W or H x W x 3 uint8 image, got shape {image.shape}")


def roi_gray(image: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> tuple[np.ndarray, int, int]:
    """Gray pixels of [x0, x1) x [y0, y1) clipped to the image, and the clipped origin.

    May return an empty array when the box lies outside the image. RT-safe."""
    hgt, wid = image.shape[:2]
    x0c, y0c = max(x0, 0), max(y0, 0)
    x1c, y1c = min(x1, wid), min(y1, hgt)
    if x1c <= x0c or y1c <= y0c:
        return np.zeros((0, 0), np.uint8), x0c, y0c
    return to_gray(image[y0c:y1c, x0c:x1c]), x0c, y0c


def patch_transform(cx: float, cy: float, angle_rad: float, w: int, h: int) -> np.ndarray:
    """2 x 3 map from patch pixel (u, v, 1) to image pixel (x, y).

    The patch is centred on (cx, cy) and its +u axis points along angle_rad in the image
    (angle from +x towards +y), so a body at that heading lies along the patch rows."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    cu, cv = (w - 1) * 0.5, (h - 1) * 0.5
    # x = cx + c (u - cu) - s (v - cv);  y = cy + s (u - cu) + c (v - cv)
    return np.array([[c, -s, cx - c * cu + s * cv], [s, c, cy - s * cu - c * cv]], dtype=np.float64)


def rotated_patch(
    image: np.ndarray, cx: float, cy: float, angle_rad: float, w: int, h: int
) -> tuple[np.ndarray, np.ndarray]:
    """Gray w x h patch sampled (bilinear) around (cx, cy), rotated by angle_rad, and its
    patch -> image map. Border pixels are replicated. RT-safe (cost ~ w * h)."""
    m = patch_transform(cx, cy, angle_rad, w, h)
    out = cv2.warpAffine(image, m, (w, h), flags=_WARP_FLAGS, borderMode=cv2.BORDER_REPLICATE)
    return to_gray(out), m


def apply(m: np.ndarray, u: float, v: float) -> tuple[float, float]:
    """Patch pixel (u, v) -> image pixel (x, y) through a patch_transform map. RT-safe."""
    return (
        float(m[0, 0] * u + m[0, 1] * v + m[0, 2]),
        float(m[1, 0] * u + m[1, 1] * v + m[1, 2]),
    )


def rotated_bbox(
    cx: float, cy: float, angle_rad: float, length: float, width: float
) -> tuple[int, int, int, int]:
    """Axis-aligned (x, y, w, h) px box around a length x width rectangle at angle_rad."""
    c, s = abs(math.cos(angle_rad)), abs(math.sin(angle_rad))
    bw = length * c + width * s
    bh = length * s + width * c
    x0, y0 = math.floor(cx - bw * 0.5), math.floor(cy - bh * 0.5)
    return (x0, y0, math.ceil(cx + bw * 0.5) - x0, math.ceil(cy + bh * 0.5) - y0)


def border_level(gray: np.ndarray, thickness: int = 2) -> float:
    """Local water level: median of the mean gray of the four border strips of an ROI.

    The median of the four strips ignores one strip that crosses a dark object (the dish rim,
    the body itself near a corner). RT-safe."""
    h, w = gray.shape[:2]
    t = max(1, min(thickness, h // 2, w // 2))
    if gray.dtype == np.uint8 and gray.ndim == 2:
        # cv2.mean's own value, sum * (1 / n), from cv2.sumElems (its sum of uint8 is exact):
        # cv2.mean costs ~3.5 us on a column strip, sumElems ~0.9 (every update takes one)
        row, col = 1.0 / (t * w), 1.0 / (t * h)
        strips = (
            cv2.sumElems(gray[:t, :])[0] * row,
            cv2.sumElems(gray[-t:, :])[0] * row,
            cv2.sumElems(gray[:, :t])[0] * col,
            cv2.sumElems(gray[:, -t:])[0] * col,
        )
    else:
        # (float T_k: cv2.mean's sum is not sumElems' exact one; kept as it is)
        strips = (
            cv2.mean(gray[:t, :])[0],
            cv2.mean(gray[-t:, :])[0],
            cv2.mean(gray[:, :t])[0],
            cv2.mean(gray[:, -t:])[0],
        )
    s = sorted(strips)
    return 0.5 * (s[1] + s[2])
