"""The model rebuild when the body's seen size changes (tracker.msftm): measured at half
resolution on a large body, agreeing with the full-resolution measurement; and the water
surface of measure_body (normal equations) equal to the least-squares fit."""

import math

import cv2
import numpy as np

from tracker.msftm import _measure_rebuilt
from tracker.params import MSFTMParams
from tracker.target import _water_surface, measure_body


def _body_image(cx: float, cy: float, heading: float, length: float, width: float) -> np.ndarray:
    """A dark rectangle (gray 50) on water (170) with a gentle light gradient, anti-aliased
    (drawn at 4x, area-averaged), sensor noise sigma 3."""
    s, n = 4, 240
    big = np.full((n * s, n * s), 170.0, np.float32)
    big += np.linspace(-10.0, 10.0, n * s, dtype=np.float32)[None, :]
    c, si = math.cos(heading), math.sin(heading)
    corners = [(u, v) for u, v in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    pts = [((cx + 0.5 * (c * u * length - si * v * width)) * s,
            (cy + 0.5 * (si * u * length + c * v * width)) * s) for u, v in corners]  # fmt: skip
    cv2.fillPoly(big, [np.round(np.array(pts)).astype(np.int32)], 50.0)
    img = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA)
    img += np.random.default_rng(2).normal(0.0, 3.0, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def test_a_large_body_measured_at_half_resolution_agrees_with_the_full_measurement():
    cx, cy, heading, length, width = 121.3, 118.6, 0.4, 112.0, 32.0
    img = _body_image(cx, cy, heading, length, width)
    c, s = abs(math.cos(heading)), abs(math.sin(heading))
    bw, bh = 1.3 * (length * c + width * s) + 8, 1.3 * (length * s + width * c) + 8
    box = (math.floor(cx - 0.5 * bw), math.floor(cy - 0.5 * bh), math.ceil(bw), math.ceil(bh))
    assert box[2] * box[3] > 4000  # the half-resolution path
    p = MSFTMParams()
    half = _measure_rebuilt(img, box, p, heading, "dark")
    full = measure_body(img, box, p.contrast_fraction, heading, "dark", p.min_contrast_gray)
    assert math.hypot(half.cx - full.cx, half.cy - full.cy) < 0.5
    # fillPoly puts integer coordinates on pixel centres: the centre of small pixel i is the
    # 4x image's 4 i + 1.5, so the drawn centre is at (cx - 0.375, cy - 0.375) small px
    assert math.hypot(half.cx - (cx - 0.375), half.cy - (cy - 0.375)) < 0.2
    assert abs(half.length_px - full.length_px) <= 2.0 and abs(half.width_px - full.width_px) <= 2.0
    assert abs(half.heading_rad - full.heading_rad) < math.radians(1.0)
    assert half.polarity == full.polarity and abs(half.water_level - full.water_level) < 3.0


def test_the_water_surface_is_the_least_squares_quadratic():
    rng = np.random.default_rng(4)
    h, w = 90, 140
    u = (2.0 * np.arange(w) / w - 1.0)[None, :]
    v = (2.0 * np.arange(h) / h - 1.0)[:, None]
    g = (150.0 + 12.0 * u - 7.0 * v + 5.0 * u * u - 3.0 * u * v + 4.0 * v * v).astype(np.float32)
    g += rng.normal(0.0, 2.0, g.shape).astype(np.float32)
    dark = np.zeros((h, w), np.uint8)
    dark[30:50, 40:90] = 1  # the body: left out of the fit (and 3 px around it)
    got = _water_surface(g, dark, np.zeros_like(g))
    # the reference: numpy's least squares on the same subsampled water pixels
    away = cv2.dilate(dark, np.ones((7, 7), np.uint8))[::2, ::2] == 0
    vs, us = np.nonzero(away)
    uu, vv = 4.0 * us / w - 1.0, 4.0 * vs / h - 1.0
    a = np.column_stack((np.ones_like(uu), uu, vv, uu * uu, uu * vv, vv * vv))
    coef, *_ = np.linalg.lstsq(a, g[::2, ::2][away].astype(np.float64), rcond=None)
    want = coef[0] + coef[1] * u + coef[2] * v + coef[3] * u * u + coef[4] * u * v + coef[5] * v * v
    assert np.abs(got - want).max() < 1e-3
