"""Where the swimmer's body covers the pixels of a small ROI: analytic box-filter coverage.

Each pose is the body at one instant of the exposure (centre, axis, seen half lengths, in px).
The coverage of a pixel is its area inside the shape, computed in the body frame (a along the
axis, b across it) as a box filter one pixel wide, so edges are anti-aliased and the ink's
centroid is the drawn centre to a small fraction of a pixel. The renderer sums it over the
poses of an exposure (motion blur) and composites it on the background (sim_hal.render).

Shapes: the two-block body (two blocks and the joint between them), a helix (a capsule with
helical bands) and a transparent body's outline (a rim of the rectangle). All RT-safe: numpy
on the ROI only, no Python loop over pixels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Pixel coordinates 0 .. 8192 (the largest image SimCameraParams allows), exact in float32: an
# ROI's are a slice of it, not a new arange per frame.
_COORD_F32 = np.arange(8193, dtype=np.float32)
_COORD_F32.flags.writeable = False


class BodyPose(NamedTuple):
    """The seen body at one instant, in pixels (a NamedTuple: several are made per frame, and
    a tuple is built in a third of a frozen dataclass's time)."""

    cu: float  # body centre, px
    cv: float
    c: float  # cos, sin of the body axis in the image
    s: float
    hj: float  # joint half length (seen), px
    ex: float  # half extents of the outline, px
    ey: float
    hb: float  # block half length (seen), px; helix: half the capsule's axis segment
    hw: float  # half width, px
    band: float  # helix band contrast (fades as the axis turns towards the camera)


def blocks_coverage(
    poses: list[BodyPose], u0: int, v0: int, u1: int, v1: int
) -> tuple[np.ndarray, np.ndarray]:
    """Summed (block, joint) coverage of the two-block body over the poses, ROI-sized.

    All poses at once on a (pose, v, u) stack (one numpy pass per operation instead of one
    per pose and operation; the same float32 arithmetic as pose by pose):
        across:  clip(hw + 1/2 - |b|, 0, 1)
        joint:   clip(hj + 1/2 - |a|, 0, 1)               (|a| < hj)
        blocks:  clip(hb + 1/2 - ||a| - (hj + hb)|, 0, 1)  (hj < |a| < hj + 2 hb, both blocks)"""
    # one row per quantity, one column per pose: (8, pose, 1, 1), unpacked into (pose, 1, 1)
    cu, cv, c, s, hj5, hjb, hb5, hw5 = np.array(
        [(q.cu, q.cv, q.c, q.s, q.hj + 0.5, q.hj + q.hb, q.hb + 0.5, q.hw + 0.5) for q in poses],
        dtype=np.float32,
    ).T[:, :, None, None]
    du = _COORD_F32[None, None, u0:u1] - cu  # (pose, 1, u)
    dv = _COORD_F32[None, v0:v1, None] - cv  # (pose, v, 1)
    a = du * c + dv * s
    np.abs(a, out=a)
    b = dv * c - du * s
    np.abs(b, out=b)
    # ndarray.clip: np.clip's own ufunc, without the two wrappers around it
    cw = np.subtract(hw5, b, out=b).clip(0.0, 1.0, out=b)
    cj = hj5 - a
    cj.clip(0.0, 1.0, out=cj)
    a -= hjb
    np.abs(a, out=a)
    cb = np.subtract(hb5, a, out=a).clip(0.0, 1.0, out=a)
    cb *= cw
    cj *= cw
    return cb.sum(axis=0), cj.sum(axis=0)


def helix_or_outline_coverage(
    poses: list[BodyPose],
    u0: int,
    v0: int,
    u1: int,
    v1: int,
    outline_px: float,
    helix: bool,
    pitch_rad_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Summed (body, joint) coverage of a helix (bands of pitch 2 pi / pitch_rad_px px) or,
    with outline_px > 0, of the rim of the body's outline, pose by pose, ROI-sized."""
    cov_b = np.zeros((v1 - v0, u1 - u0), dtype=np.float32)
    cov_j = np.zeros_like(cov_b)
    us = np.arange(u0, u1, dtype=np.float32)[None, :]
    vs = np.arange(v0, v1, dtype=np.float32)[:, None]
    pitch = np.float32(pitch_rad_px)
    for q in poses:
        hb, hw = q.hb, q.hw
        if outline_px > 0.0:
            half_len = hb + hw if helix else q.hj + 2.0 * hb
            cov_b += _outline_coverage(us, vs, q, half_len, hw, outline_px)
            continue
        du = us - np.float32(q.cu)
        dv = vs - np.float32(q.cv)
        a = du * np.float32(q.c) + dv * np.float32(q.s)
        b = dv * np.float32(q.c) - du * np.float32(q.s)
        # capsule: distance to the axis segment, anti-aliased over a pixel
        d = np.hypot(np.maximum(np.abs(a) - np.float32(hb), 0.0), b)
        cov = np.clip(np.float32(hw + 0.5) - d, 0.0, 1.0)
        # helical bands along the axis: joint_gray at their crests, body_gray between
        band = np.float32(0.5 * q.band) * (np.float32(1.0) + np.cos(a * pitch))
        cov_j += cov * band
        cov_b += cov * (np.float32(1.0) - band)
    return cov_b, cov_j


def _outline_coverage(
    us: np.ndarray, vs: np.ndarray, q: BodyPose, half_len: float, half_w: float, t_px: float
) -> np.ndarray:
    """Coverage of the rim (t_px wide) of a half_len x half_w rectangle at pose q: the outer
    rectangle's box-filter coverage less the inner one's (transparent inside)."""
    du = us - np.float32(q.cu)
    dv = vs - np.float32(q.cv)
    a = np.abs(du * np.float32(q.c) + dv * np.float32(q.s))
    b = np.abs(dv * np.float32(q.c) - du * np.float32(q.s))

    def cov(hl: float, hw: float) -> np.ndarray:
        if hl <= 0.0 or hw <= 0.0:
            return np.zeros_like(a)
        ca = np.clip(np.float32(hl + 0.5) - a, 0.0, 1.0)
        return ca * np.clip(np.float32(hw + 0.5) - b, 0.0, 1.0)

    return cov(half_len, half_w) - cov(half_len - t_px, half_w - t_px)
