"""Heading from the second-order moments of the dark (body) pixels of a small patch.

The swimmer is two equal dark blocks: its axis is well defined but front and back look the
same, so the image gives the axis modulo pi and continuity with the previous heading picks
the direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from hal import wrap_angle


@dataclass(frozen=True, slots=True)
class DarkBlob:
    """Darkness-weighted moments of a patch, in patch pixels.

    u, v: centroid; axis_rad: major-axis angle in (-pi/2, pi/2] (from +u towards +v);
    elongation: major / minor eigenvalue of the covariance; mass: sum of darkness;
    sd_major, sd_minor: standard deviations along the axes, px."""

    u: float
    v: float
    axis_rad: float
    elongation: float
    mass: float
    sd_major: float
    sd_minor: float


def darkness(patch: np.ndarray, threshold: float, polarity: int = 1) -> np.ndarray:
    """max(polarity (threshold - I), 0) as float32: how far each pixel is beyond the body
    threshold, below it for a dark body (polarity +1), above it for a bright one (-1).

    A graded weight (not a binary mask) keeps the partial-coverage edge pixels, which is what
    makes the centroid and the axis sub-pixel accurate. RT-safe."""
    # the patch converted to float32 inside the subtraction (no float32 copy of it first)
    d = np.subtract(np.float32(threshold), patch, dtype=np.float32)
    if polarity < 0:
        np.negative(d, out=d)
    np.maximum(d, 0.0, out=d)
    return d


def dark_moments(weights: np.ndarray, min_mass: float = 1.0) -> DarkBlob | None:
    """Centroid and principal axis of a non-negative weight image (cv2.moments), or None
    when there is too little mass. RT-safe."""
    mo = cv2.moments(weights, binaryImage=False)
    m00 = mo["m00"]
    if m00 < min_mass:
        return None
    # covariance of the weight distribution: mu_pq / m00
    a, b, c = mo["mu20"] / m00, mo["mu11"] / m00, mo["mu02"] / m00
    # orientation of the major axis: theta = 1/2 atan2(2 mu11, mu20 - mu02)
    axis = 0.5 * math.atan2(2.0 * b, a - c)
    root = math.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0))
    lam1, lam2 = 0.5 * (a + c) + root, 0.5 * (a + c) - root
    lam2 = max(lam2, 1e-9)
    return DarkBlob(
        u=mo["m10"] / m00,
        v=mo["m01"] / m00,
        axis_rad=axis,
        elongation=lam1 / lam2,
        mass=m00,
        sd_major=math.sqrt(max(lam1, 0.0)),
        sd_minor=math.sqrt(lam2),
    )


def resolve_heading(axis_rad: float, reference_rad: float) -> float:
    """The one of axis_rad, axis_rad + pi closest to reference_rad, wrapped to [-pi, pi)."""
    d = wrap_angle(axis_rad - reference_rad)
    if d >= 0.5 * math.pi:
        d -= math.pi
    elif d < -0.5 * math.pi:
        d += math.pi
    return wrap_angle(reference_rad + d)
