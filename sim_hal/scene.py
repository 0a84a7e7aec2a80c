"""What the camera sees that does not move: water, dish rim, vignetting, and the noise bank.

All of it is made once (about 0.1 s) so a frame costs a small ROI and two saturating adds (and
a LUT when the illumination gain has moved a step). Pixel (u, v) is the pixel whose centre is
at integer (u, v) (the OpenCV convention).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from hal.camera_calibration import CameraCalibration
from sim_hal.params import SimCameraParams


@dataclass(frozen=True)
class StaticScene:
    """Precomputed images (H x W) at illumination gain 1.

    background_u8:  water with texture, rim and outside, times vignetting, rounded to gray
                    levels (the per-frame LUT input).
    vignette_f32:   the optical falloff alone (multiplies the swimmer too).
    noise_pos_u8, noise_neg_u8: flat banks (length H*W + H*W) of the positive and negative
                    parts of rounded N(0, sigma) noise; a frame uses H*W values from a random
                    offset, so one contiguous slice per frame. Empty when sigma is 0.
    """

    background_u8: np.ndarray
    vignette_f32: np.ndarray
    noise_pos_u8: np.ndarray
    noise_neg_u8: np.ndarray

    @property
    def noise_offsets(self) -> int:
        """Number of distinct noise slices (0: no noise)."""
        n = self.background_u8.size
        return max(0, self.noise_pos_u8.size - n + 1) if self.noise_pos_u8.size else 0

    @cached_property
    def noise_mod_u8(self) -> np.ndarray:
        """The noise as one bank of n mod 256 (pos - neg, wrapping): added to a uint8 image
        in one modular pass it is the saturating add wherever the sum stays in 0..255."""
        out = np.subtract(self.noise_pos_u8, self.noise_neg_u8)
        out.flags.writeable = False
        return out

    @cached_property
    def noise_max_gray(self) -> tuple[int, int]:
        """(largest positive, largest negative) noise value of the bank, gray levels."""
        if not self.noise_pos_u8.size:
            return (0, 0)
        return (int(self.noise_pos_u8.max()), int(self.noise_neg_u8.max()))

    @cached_property
    def background_range_u8(self) -> tuple[int, int]:
        """(darkest, brightest) level of background_u8."""
        return (int(self.background_u8.min()), int(self.background_u8.max()))


def _dish_map_mm(cal: CameraCalibration, w: int, h: int) -> np.ndarray:
    """Distance of every pixel centre from the dish centre, mm (float32, H x W)."""
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    # The map is a similarity, so the distance is the pixel distance over the scale.
    return np.hypot(u - cal.u0_px, v - cal.v0_px) / np.float32(cal.px_per_mm)


def _ramp(edge: np.ndarray, px_per_mm: float) -> np.ndarray:
    """Anti-aliased step: 1 well inside (edge > 0, in mm), 0 outside, 1 px wide ramp."""
    return np.clip(edge * np.float32(px_per_mm) + 0.5, 0.0, 1.0)


def _texture(p: SimCameraParams, cal: CameraCalibration, rng: np.random.Generator) -> np.ndarray:
    """Smooth zero-mean texture with std texture_gray and features of ~texture_scale_mm.

    White noise on a grid 4 cells per feature, Gaussian-blurred there (cheap), then cubic
    upsampling (no grid pattern survives the blur)."""
    w, h = p.width_px, p.height_px
    cell_px = max(1.0, 0.25 * p.texture_scale_mm * cal.px_per_mm)
    cw, ch = max(4, math.ceil(w / cell_px) + 1), max(4, math.ceil(h / cell_px) + 1)
    coarse = rng.standard_normal((ch, cw)).astype(np.float32)
    coarse = cv2.GaussianBlur(coarse, (0, 0), 1.5, borderType=cv2.BORDER_REFLECT)
    t = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    t -= np.float32(t.mean())
    s = float(t.std())
    return t * np.float32(p.texture_gray / s) if s > 0 else np.zeros_like(t)


def _vignette(w: int, h: int, strength: float) -> np.ndarray:
    """cos^4-law falloff about the image centre, 1 - strength at the corners."""
    u = (np.arange(w, dtype=np.float32) - 0.5 * (w - 1))[None, :]
    v = (np.arange(h, dtype=np.float32) - 0.5 * (h - 1))[:, None]
    rho2 = (u * u + v * v) / np.float32(0.25 * ((w - 1) ** 2 + (h - 1) ** 2))
    # cos^4(atan(k rho)) = 1 / (1 + k^2 rho^2)^2, with k^2 set by the corner value
    k2 = 1.0 / math.sqrt(1.0 - strength) - 1.0
    return (1.0 / (1.0 + np.float32(k2) * rho2) ** 2).astype(np.float32)


# The scenes made last, by their arguments and the Generator's state before (see below).
_SCENES: OrderedDict[tuple, tuple[StaticScene, dict]] = OrderedDict()
_SCENES_KEPT = 2  # ~12 MB each at 1280 x 1024
_SCENES_LOCK = threading.Lock()


def build_static_scene(
    p: SimCameraParams, cal: CameraCalibration, dish_radius_mm: float, rng: np.random.Generator
) -> StaticScene:
    """Make the static scene. Not RT-safe (about 0.06 s at 1280 x 1024, half of it the noise).

    A scene is a pure function of the arguments and the Generator's state: a repeat of one
    of the last two (same parameters, same state) returns that scene's read-only arrays and
    leaves the Generator where building it would have left it. A process that runs many
    benches of one config (the test suite, a demo after a test) builds it once."""
    bits = rng.bit_generator
    key = (p, cal, float(dish_radius_mm), type(bits).__name__, repr(bits.state))
    with _SCENES_LOCK:
        hit = _SCENES.get(key)
        if hit is not None:
            _SCENES.move_to_end(key)
    if hit is not None:
        scene, state_after = hit
        bits.state = state_after
        return scene
    scene = _make_scene(p, cal, dish_radius_mm, rng)
    for a in (scene.background_u8, scene.vignette_f32, scene.noise_pos_u8, scene.noise_neg_u8):
        a.flags.writeable = False  # shared by every renderer built from these arguments
    with _SCENES_LOCK:
        _SCENES[key] = (scene, bits.state)
        while len(_SCENES) > _SCENES_KEPT:
            _SCENES.popitem(last=False)
    return scene


def _make_scene(
    p: SimCameraParams, cal: CameraCalibration, dish_radius_mm: float, rng: np.random.Generator
) -> StaticScene:
    w, h = p.width_px, p.height_px
    r_mm = _dish_map_mm(cal, w, h)
    inside = _ramp(np.float32(dish_radius_mm) - r_mm, cal.px_per_mm)
    in_rim = _ramp(np.float32(dish_radius_mm + p.rim_width_mm) - r_mm, cal.px_per_mm)
    water = np.float32(p.water_gray) + _texture(p, cal, rng)
    base = (
        inside * water
        + (in_rim - inside) * np.float32(p.rim_gray)
        + (1.0 - in_rim) * np.float32(p.outside_gray)
    )
    vig = _vignette(w, h, p.vignetting)
    bg_u8 = np.rint(np.clip(base * vig, 0.0, 255.0)).astype(np.uint8)
    if p.noise_sigma > 0.0:
        n = np.rint(rng.standard_normal(2 * w * h, dtype=np.float32) * np.float32(p.noise_sigma))
        pos = np.clip(n, 0, 255).astype(np.uint8)
        neg = np.clip(-n, 0, 255).astype(np.uint8)
    else:
        pos = neg = np.zeros(0, dtype=np.uint8)
    return StaticScene(bg_u8, vig, pos, neg)
