"""Rendered calibration targets of known geometry: a checkerboard and the dish rim.

Pixel centres are at integer coordinates (OpenCV's convention). Each pixel averages ss x ss
sub-samples of the analytic pattern, so edges are anti-aliased as a real sensor sees them.
"""

from __future__ import annotations

import cv2
import numpy as np

from hal import CameraCalibration
from sim_hal import SimCameraParams, build_static_scene

BLACK, WHITE, PAPER = 30.0, 220.0, 200.0


def render_checkerboard(
    cal: CameraCalibration,
    cols: int,
    rows: int,
    square_mm: float,
    size: tuple[int, int],
    rng: np.random.Generator,
    noise: float = 2.0,
    ss: int = 4,
    lens: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Mono8 image of a board centred on the world origin; lens = (K, dist) distorts it."""
    w, h = size
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    if lens is not None:  # the ideal position of every distorted pixel centre
        k, dist = lens
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, k, dist, P=k).reshape(h, w, 2)
        uu, vv = ideal[..., 0], ideal[..., 1]
    # board coordinates in squares: X = x / square_mm + (cols - 1) / 2 with x, y in mm the
    # world's axes (the calibration's rotation, origin at the board's centre); linear in the
    # pixel, so a sub-sample only adds a constant to the pixel centre's. The square column
    # m = floor(X) + 1 is 0..cols on the board, and (m + n) even is a dark square.
    c, s = np.cos(cal.rotation_rad), np.sin(cal.rotation_rad)
    sq_per_px = 1.0 / (cal.px_per_mm * square_mm)
    du0, dv0 = uu - cal.u0_px, vv - cal.v0_px
    bx = (c * du0 + s * dv0) * sq_per_px + 0.5 * (cols - 1)
    by = (-s * du0 + c * dv0) * sq_per_px + 0.5 * (rows - 1)
    # the grey levels are whole numbers: their sum over the sub-samples is exact in int32, the
    # same sum as in float64 (a third of the time: no float array of levels per sub-sample)
    lut = np.array([PAPER, WHITE, BLACK], dtype=np.int32)  # off the board, light, dark
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    shifts = [((c * du + s * dv) * sq_per_px, (-s * du + c * dv) * sq_per_px)
              for du in offs for dv in offs]  # fmt: skip
    # A pixel whose sub-samples all fall in one square (or all off the board) sums ss * ss
    # times that square's level: bx + a is monotonic in a (IEEE rounding is), so the
    # smallest and the largest shift giving the same floor make every shift give it. Only
    # the other pixels, along the squares' edges (2-5 % of the image), are sampled one
    # sub-sample at a time, by the same operations as before on those pixels alone.
    (a_lo, b_lo), (a_hi, b_hi) = np.min(shifts, axis=0), np.max(shifts, axis=0)
    m_lo, n_lo = np.floor(bx + a_lo), np.floor(by + b_lo)
    edge = (m_lo != np.floor(bx + a_hi)) | (n_lo != np.floor(by + b_hi))
    acc = (ss * ss) * _levels(m_lo, n_lo, cols, rows, lut)
    bx_e, by_e = bx[edge], by[edge]
    acc_e = np.zeros(bx_e.shape, dtype=np.int32)
    m, n = np.empty(bx_e.shape), np.empty(bx_e.shape)
    for a, b in shifts:
        # square column and row, 0..cols and 0..rows on the board (floor(.) + 1)
        np.floor(np.add(bx_e, a, out=m), out=m)
        np.floor(np.add(by_e, b, out=n), out=n)
        acc_e += _levels(m, n, cols, rows, lut)
    acc[edge] = acc_e
    img = acc / (ss * ss) + rng.normal(0.0, noise, acc.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _levels(m: np.ndarray, n: np.ndarray, cols: int, rows: int, lut: np.ndarray) -> np.ndarray:
    """The grey level (int32) at square column floor m, row floor n of the board's
    coordinates: dark where m + n is even on the board, light where odd, paper off it."""
    mi, ni = m.astype(np.int32), n.astype(np.int32)  # |.| < 2**31: pixels, not mm
    mi += 1
    ni += 1
    on = (mi >= 0) & (mi <= cols) & (ni >= 0) & (ni <= rows)
    mi += ni
    mi &= 1
    dark = mi == 0
    dark &= on
    return lut[on.view(np.int8) + dark.view(np.int8)]


def render_dish(
    cal: CameraCalibration, dish_radius_mm: float, size: tuple[int, int], seed: int, **camera
) -> np.ndarray:
    """The simulated bench's own static scene: water, dark rim, outside, vignetting, noise.
    camera: SimCameraParams fields to change (rim_gray, outside_gray, ...)."""
    w, h = size
    p = SimCameraParams(width_px=w, height_px=h, **camera)
    scene = build_static_scene(p, cal, dish_radius_mm, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    img = scene.background_u8 + rng.normal(0.0, p.noise_sigma, (h, w))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
