"""Whole-frame acquisition of the swimmer, coarse to fine (start-up and re-acquisition).

Coarse: downsample, estimate the water by a gray closing (which erases dark structures
narrower than the body is wide, but keeps the wide dish rim and the vignetting), keep pixels
darker than the water by a contrast fraction, and take connected blobs of about the body's
area; a bright body is searched for the same way on the inverted frame. Fine: measure each
blob's centre, axis and extent at full resolution.
Not RT-safe (touches the whole frame once); the tracker calls it only when lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.geometry import rotated_bbox, to_gray
from tracker.params import MSFTMParams
from tracker.target import measure_body

# accepted ratio of a blob's (dilated) area to the expected one, and of the measured size
_AREA_RANGE = (0.35, 2.5)
_LENGTH_RANGE = (0.5, 1.6)
_WIDTH_RANGE = (0.4, 2.2)
_BBOX_PAD_PX = 4
# the coarse threshold adapts down to this many robust sigmas of the water, never below the floor
_NOISE_SIGMAS = 6.0
_MIN_CONTRAST = 0.08


@dataclass(frozen=True, slots=True)
class Candidate:
    """A swimmer-like blob: centre (px), axis (rad, in (-pi/2, pi/2]), size (px), score."""

    cx: float
    cy: float
    heading_rad: float
    length_px: float
    width_px: float
    score: float

    def bbox(self, pad_px: int = _BBOX_PAD_PX) -> tuple[int, int, int, int]:
        return rotated_bbox(
            self.cx, self.cy, self.heading_rad, self.length_px + 2 * pad_px,
            self.width_px + 2 * pad_px,
        )  # fmt: skip


def find_candidates(
    image: np.ndarray,
    *,
    length_px: float,
    width_px: float,
    downsample: int,
    contrast: float,
    contrast_fraction: float = 0.35,
    polarity: str = "auto",
    min_contrast_gray: float = 15.0,
) -> list[Candidate]:
    """Swimmer-like blobs of the whole frame, best first: dark ones, bright ones, or both
    ("auto"; a bright body is a dark one of the inverted frame, so both are scored alike)."""
    f = max(1, int(downsample))
    hgt, wid = image.shape[:2]
    if f > 1:
        small = cv2.resize(image, (wid // f, hgt // f), interpolation=cv2.INTER_AREA)
    else:
        small = image
    g = to_gray(small).astype(np.float32)
    out: list[Candidate] = []
    kinds = ("dark", "bright") if polarity == "auto" else (polarity,)
    for kind in kinds:
        gk = g if kind == "dark" else np.float32(255.0) - g
        out += _candidates(image, gk, f, length_px, width_px, contrast, kind,
                           contrast_fraction, min_contrast_gray)  # fmt: skip
    out.sort(key=lambda c: c.score, reverse=True)
    return out


def _candidates(
    image: np.ndarray,
    g: np.ndarray,
    f: int,
    length_px: float,
    width_px: float,
    contrast: float,
    kind: str,
    contrast_fraction: float,
    min_contrast_gray: float,
) -> list[Candidate]:
    """Dark blobs of the (downsampled by f, inverted for bright) gray frame g."""
    # water estimate: closing with a square wider than the body erases the body only
    k = 2 * math.ceil(width_px / f) + 1
    se = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    water = cv2.morphologyEx(g, cv2.MORPH_CLOSE, se)
    # darkening as a fraction of the local water: (W - I) / W > contrast, or less where the
    # frame's own water is calm enough to see a fainter body (_NOISE_SIGMAS of its spread)
    rel = (water - g) / np.maximum(water, 1.0)
    med, p16 = (float(a) for a in np.percentile(rel[::2, ::2], (50.0, 16.0)))
    thr = min(contrast, max(med + _NOISE_SIGMAS * (med - p16), _MIN_CONTRAST))
    mask = (rel > thr).astype(np.uint8)
    # join the two blocks across the lighter joint
    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    expected = (length_px / f + 2.0) * (width_px / f + 2.0)
    out: list[Candidate] = []
    for i in range(1, n):
        area = float(stats[i, cv2.CC_STAT_AREA])
        ratio = area / expected
        if not _AREA_RANGE[0] <= ratio <= _AREA_RANGE[1]:
            continue
        x, y, w, h = (int(stats[i, j]) for j in range(4))
        bbox = (x * f, y * f, w * f, h * f)
        try:
            body = measure_body(image, bbox, contrast_fraction, None, kind, min_contrast_gray)
        except ValueError:
            continue
        lr, wr = body.length_px / length_px, body.width_px / width_px
        if not (_LENGTH_RANGE[0] <= lr <= _LENGTH_RANGE[1]):
            continue
        if not (_WIDTH_RANGE[0] <= wr <= _WIDTH_RANGE[1]):
            continue
        # closer to the expected size and darker is better
        peak = float(rel[y : y + h, x : x + w].max())
        score = peak / (1.0 + abs(math.log(lr)) + abs(math.log(wr)) + abs(math.log(ratio)))
        cand = Candidate(body.cx, body.cy, body.heading_rad, body.length_px,
                         body.width_px, score)  # fmt: skip
        try:
            # the box handed to init must give the same body back (init measures again)
            measure_body(image, cand.bbox(), contrast_fraction, None, kind, min_contrast_gray)
        except ValueError:
            continue
        out.append(cand)
    return out


def find_swimmer(
    image: np.ndarray,
    params: MSFTMParams | None = None,
    *,
    length_px: float | None = None,
    width_px: float | None = None,
    downsample: int | None = None,
    contrast: float | None = None,
) -> tuple[int, int, int, int] | None:
    """(x, y, w, h) px box around the most swimmer-like blob of the frame, or None.

    Defaults come from params (MSFTMParams: body_length_px, body_width_px, acquire_downsample,
    acquire_contrast, contrast_fraction, polarity, min_contrast_gray); a keyword overrides its
    field. length_px, width_px:
    expected body size; downsample: coarse scale factor; contrast: min darkening of a blob as
    a fraction of the local water level (of its headroom to white for a bright blob). Not
    RT-safe."""
    p = params if params is not None else MSFTMParams()
    c = find_candidates(
        image,
        length_px=p.body_length_px if length_px is None else length_px,
        width_px=p.body_width_px if width_px is None else width_px,
        downsample=p.acquire_downsample if downsample is None else downsample,
        contrast=p.acquire_contrast if contrast is None else contrast,
        contrast_fraction=p.contrast_fraction,
        polarity=p.polarity,
        min_contrast_gray=p.min_contrast_gray,
    )
    return c[0].bbox() if c else None
