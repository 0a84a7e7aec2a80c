"""Re-detection after a loss with the target's own appearance (not the darkest blob).

Coarse: the whole frame, downsampled, is back-projected through the target's histogram
likelihood ratio L_u = log(Q_u / O_u) (Q_u of eq. 8 inside the kernel, O_u of the water
around it at init; positive part), on the init gray scale (a global gain for the light);
the mean over about the body's size less the mean over the ring around it scores each place
(a body with water around it), and the best separated peaks are the candidates. Fine (the
tracker): the heading at each candidate from the template T_k, then a normal update there,
taken only when both similarity measures are good. Not RT-safe (touches the whole frame
once); called only while lost.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracker.geometry import to_gray
from tracker.histogram import bin_lut
from tracker.target import TargetModel

_EPS = 1e-3
# frame level: median of every 8th pixel (the water fills most of the frame)
_LEVEL_STEP = 8


def frame_level(image: np.ndarray) -> float:
    """Global gray level of a frame (median of a sparse grid), for the light's gain."""
    return float(np.median(to_gray(image[::_LEVEL_STEP, ::_LEVEL_STEP])))


def likelihood(model: TargetModel) -> np.ndarray:
    """L_u = max(log((Q_u + e) / (O_u + e)), 0) per bin: bins the target has and the water
    around it has not."""
    return np.maximum(np.log((model.q + _EPS) / (model.o + _EPS)), 0.0).astype(np.float32)


def appearance_peaks(
    image: np.ndarray,
    model: TargetModel,
    lik: np.ndarray,
    gain: float,
    downsample: int,
    max_peaks: int,
) -> list[tuple[float, float]]:
    """Centres (x, y) px of the max_peaks best separated places that look like the target,
    best first. Not RT-safe."""
    f = max(1, int(downsample))
    hgt, wid = image.shape[:2]
    g = to_gray(image)
    small = cv2.resize(g, (max(wid // f, 1), max(hgt // f, 1)), interpolation=cv2.INTER_AREA)
    # gray -> bin on the init scale -> L_u
    lut = lik[bin_lut(model.bins, gain)].astype(np.float32)
    back = cv2.LUT(small, lut)
    b = model.body
    side = max(3, round(0.5 * (b.length_px + b.width_px) / f)) | 1
    outer = 2 * side + 1
    # centre-surround: the mean L over about the body, less the mean over the ring of water
    # around it (a wide region of body-like gray, the bench outside the dish, scores nothing)
    inner = cv2.boxFilter(back, -1, (side, side))
    total = cv2.boxFilter(back, -1, (outer, outer))
    a_in, a_out = float(side * side), float(outer * outer)
    ring = (total * np.float32(a_out) - inner * np.float32(a_in)) / np.float32(a_out - a_in)
    score = inner - ring
    # local maxima at least a body length apart
    sep = max(3, round(b.length_px / f)) | 1
    peak = (score >= cv2.dilate(score, np.ones((sep, sep), np.uint8))) & (score > 0.0)
    # not where the box sums reach past the frame's edge (reflected, they see a band there
    # with water on both sides)
    e = side // 2 + 1
    peak[:e, :] = peak[-e:, :] = False
    peak[:, :e] = peak[:, -e:] = False
    vs, us = np.nonzero(peak)
    if vs.size == 0:
        return []
    order = np.argsort(score[vs, us])[::-1]
    kept: list[tuple[int, int]] = []
    for i in order:
        # a plateau has several maxima: keep the best one of each body-length neighbourhood
        if all((us[i] - ku) ** 2 + (vs[i] - kv) ** 2 >= sep * sep for ku, kv in kept):
            kept.append((int(us[i]), int(vs[i])))
            if len(kept) == max_peaks:
                break
    # pixel i of the small frame covers full-resolution pixels f i .. f i + f - 1
    return [(f * (u + 0.5) - 0.5, f * (v + 0.5) - 0.5) for u, v in kept]


def headings_to_try(reference_rad: float, n: int) -> list[float]:
    """n headings across the half turn centred on reference_rad (the symmetric body's
    direction is taken nearest the last heading)."""
    return [reference_rad + math.pi * ((k + 0.5) / n - 0.5) for k in range(n)]
