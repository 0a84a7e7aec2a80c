"""The renderer draws what 4659b9f's drew, byte for byte (tests/sim_hal/reference_render.py).

Every look the simulated bench offers (the two-block body dark or bright, saturating levels,
no noise, no exposure, a helix, a transparent outline, a lens and a rotated camera, a scene
feature), each over random poses with motion blur, tilt and magnification, some half out of
the frame: the same image bytes and the same truth (centre, box, gain, seen size)."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from hal import CameraCalibration
from sim_hal import SimCameraParams, SwimmerParams, SwimmerRenderer
from sim_hal.features import Glare

from .reference_render import ReferenceRenderer

SW = SwimmerParams()
CAL = CameraCalibration(px_per_mm=10.0, u0_px=160.0, v0_px=128.0)
LENS_CAL = CameraCalibration(
    px_per_mm=10.0, u0_px=150.0, v0_px=120.0, rotation_rad=0.3, lens_f_px=400.0,
    lens_cx_px=159.5, lens_cy_px=127.5, lens_k1=-0.08,
)  # fmt: skip
SMALL = SimCameraParams(width_px=320, height_px=256)  # the default levels, noise and flicker

LOOKS = {
    "default": (SMALL, CAL, ()),
    "bright_on_dark": (replace(SMALL, water_gray=60.0, body_gray=220.0, joint_gray=160.0), CAL, ()),
    # bright water, black rim and body: the frame and the body's ROI saturate both ways
    "saturating": (
        replace(SMALL, water_gray=250.0, rim_gray=0.0, body_gray=0.0, noise_sigma=8.0),
        CAL,
        (),
    ),
    "no_noise_no_exposure": (replace(SMALL, noise_sigma=0.0, exposure_ms=0.0), CAL, ()),
    "helix": (replace(SMALL, helix_pitch_mm=1.5), CAL, ()),
    "outline": (replace(SMALL, outline_px=2.0), CAL, ()),
    "lens_rotated": (SMALL, LENS_CAL, ()),
    "glare": (SMALL, CAL, (Glare((2.0, -1.0), (0.5, 0.0), CAL, 3.0, 80.0),)),
}


@pytest.mark.parametrize("look", LOOKS)
def test_frames_and_truth_are_byte_identical_to_the_reference_renderer(look):
    cam, cal, features = LOOKS[look]
    fast = SwimmerRenderer(cam, SW, cal, 10.0, np.random.default_rng(3), features)
    ref = ReferenceRenderer(cam, SW, cal, 10.0, np.random.default_rng(3), features)
    rng = np.random.default_rng(4)
    slot = np.zeros((cam.height_px, cam.width_px), dtype=np.uint8)
    for i in range(12):
        x_mm, y_mm = rng.uniform(-6.0, 6.0, 2) if i % 4 else rng.uniform(14.0, 17.0, 2)
        kw = dict(
            field_scale=float(rng.uniform(0.0, 1.6)),
            vx_mm_s=float(300.0 * rng.standard_normal()),  # motion blur: several poses
            vy_mm_s=float(-90.0 * rng.random()),
            turn_rate_rad_s=float(20.0 * rng.standard_normal()),
            bend_rate_rad_s=69.0,
            tilt_rad=float(rng.uniform(0.0, 1.2)) if i % 3 == 0 else 0.0,
            size_scale=float(rng.uniform(0.7, 1.4)) if i % 2 else 1.0,
        )
        if cam.noise_sigma > 0.0:
            kw["noise_offset"] = int(rng.integers(fast.scene.noise_offsets))
        heading = float(rng.uniform(-math.pi, math.pi))
        phase = float(rng.uniform(-math.pi, math.pi))
        t_s = float(rng.uniform(0.0, 20.0))  # the illumination gain's whole sine
        a = fast.render(x_mm, y_mm, heading, phase, t_s, **kw)
        b = ref.render(x_mm, y_mm, heading, phase, t_s, **kw)
        assert a.image.tobytes() == b.image.tobytes(), (look, i)
        assert (a.centre_px, a.bbox_px, a.gain, a.size_px) == (
            b.centre_px, b.bbox_px, b.gain, b.size_px
        )  # fmt: skip
        into = fast.render(x_mm, y_mm, heading, phase, t_s, out=slot, **kw)
        assert into.image is slot and slot.tobytes() == b.image.tobytes()


def test_the_gained_background_is_the_lut_of_the_scene_at_every_gain_step():
    # gains 0.5 .. 1.5 on the 1/512 grid: the illumination's whole range and beyond, bright
    # water that saturates at the top (levels up to 250)
    cam = replace(SMALL, water_gray=250.0, texture_gray=20.0)
    r = SwimmerRenderer(cam, SW, CAL, 10.0, np.random.default_rng(5))
    bg = r.scene.background_u8
    assert bg.min() < 40 and bg.max() >= 250  # rim, water and outside: a wide range of levels
    levels = np.arange(256, dtype=np.float32)
    fast_path = []
    for key in range(256, 769):
        gq = np.float32(key / 512)
        lut = np.clip(levels * gq + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
        assert np.array_equal(r._background_at(key / 512), cv2.LUT(bg, lut)), key
        # the levels where rounding half to even and half up part (a level on a half)
        half = cv2.convertScaleAbs(np.arange(256, dtype=np.uint8), alpha=key / 512)
        fast_path.append(np.array_equal(half.ravel(), lut))
    assert 0.3 < np.mean(fast_path) < 0.9  # both ways to the background were taken
