"""hal.CameraCalibration: the similarity, the lens model against OpenCV's, the round trips
and headings through the lens, and a lens model without a focal length refused."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from firmware_host import config
from firmware_host.bench_config import BenchConfig
from firmware_host.config import ConfigError
from hal import CameraCalibration

PLAIN = CameraCalibration(7.3, 650.0, 500.0, math.radians(-2.1))
LENS = CameraCalibration(
    7.3, 650.0, 500.0, math.radians(-2.1),
    lens_f_px=2560.0, lens_cx_px=639.5, lens_cy_px=511.5, lens_k1=-0.15,
)  # fmt: skip
GRID_PX = [(u, v) for u in (0.0, 300.0, 639.5, 1000.0, 1279.0) for v in (0.0, 511.5, 1023.0)]


def test_without_a_lens_the_map_is_the_similarity():
    x, y = 12.0, -7.5
    c, s = math.cos(PLAIN.rotation_rad), math.sin(PLAIN.rotation_rad)
    u, v = PLAIN.to_px(x, y)
    assert (u, v) == pytest.approx((650.0 + 7.3 * (c * x - s * y), 500.0 + 7.3 * (s * x + c * y)))
    assert PLAIN.to_mm(u, v) == pytest.approx((x, y), abs=1e-12)
    assert PLAIN.undistort_px(100.0, 200.0) == (100.0, 200.0) and not PLAIN.has_lens
    assert PLAIN.heading_to_mm(0.3, (100.0, 200.0)) == pytest.approx(0.3 + math.radians(2.1))


def test_the_lens_bends_pixels_as_opencv_projects_them():
    k = np.array([[2560.0, 0, 639.5], [0, 2560.0, 511.5], [0, 0, 1.0]])
    dist = np.array([-0.15, 0.0, 0.0, 0.0, 0.0])
    ideal = np.array(GRID_PX)
    # OpenCV: an ideal pixel is the point (u - cx, v - cy, f) in camera coordinates
    obj = np.hstack([ideal - [639.5, 511.5], np.full((len(ideal), 1), 2560.0)])
    cv_px, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, dist)
    ours = np.array([LENS.distort_px(u, v) for u, v in ideal])
    np.testing.assert_allclose(ours, cv_px.reshape(-1, 2), atol=1e-9)
    # barrel (k1 < 0): the corners come in by pixels
    du, dv = np.array(LENS.distort_px(0.0, 0.0)) - [0.0, 0.0]
    assert du > 1.0 and dv > 1.0


def test_undistort_inverts_distort_across_the_image_and_agrees_with_opencv():
    k = np.array([[2560.0, 0, 639.5], [0, 2560.0, 511.5], [0, 0, 1.0]])
    dist = np.array([-0.15, 0.0, 0.0, 0.0, 0.0])
    seen = np.array(GRID_PX)
    ours = np.array([LENS.undistort_px(u, v) for u, v in seen])
    cv_ideal = cv2.undistortPoints(seen.reshape(-1, 1, 2), k, dist, P=k).reshape(-1, 2)
    np.testing.assert_allclose(ours, cv_ideal, atol=1e-3)  # OpenCV iterates 5 times
    back = np.array([LENS.distort_px(u, v) for u, v in ours])
    np.testing.assert_allclose(back, seen, atol=1e-9)


def test_world_to_image_and_back_is_exact_through_the_lens():
    for x in (-60.0, -20.0, 0.0, 35.0, 80.0):
        for y in (-60.0, 0.0, 60.0):
            u, v = LENS.to_px(x, y)
            assert LENS.to_mm(u, v) == pytest.approx((x, y), abs=1e-9)
    # the lens matters: the same pixel maps 0.5 mm away from where an ideal lens puts it
    far = LENS.to_px(80.0, 60.0)
    assert math.dist(PLAIN.to_mm(*far), (80.0, 60.0)) > 0.5


def test_headings_through_the_lens_depend_on_where_they_are_and_round_trip():
    at_mm = (70.0, 55.0)
    at_px = LENS.to_px(*at_mm)
    for h_mm in np.linspace(-math.pi, math.pi, 13)[:-1]:
        h_px = LENS.heading_to_px(float(h_mm), at_mm)
        back = LENS.heading_to_mm(h_px, at_px)
        assert math.remainder(back - h_mm, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    # radial and tangential directions (about the principal point) keep their angle; one at
    # 45 deg between them is bent by ~|k1| r^2 (the radial and tangential scales of the lens,
    # 1 + 3 k1 r^2 and 1 + k1 r^2, differ by 2 k1 r^2); here r^2 = 0.063: 0.55 deg. (The 1 px
    # step that measures the direction adds ~1e-5 rad of curvature.)
    du, dv = at_px[0] - LENS.lens_cx_px, at_px[1] - LENS.lens_cy_px
    r2 = (du * du + dv * dv) / LENS.lens_f_px**2
    radial = math.atan2(dv, du)
    k1r2 = abs(LENS.lens_k1) * r2
    for h_px, bend in ((radial, 0.0), (radial + math.pi / 2, 0.0), (radial + math.pi / 4, k1r2)):
        bent = (h_px - LENS.rotation_rad) - LENS.heading_to_mm(h_px, at_px)
        assert abs(math.remainder(bent, 2 * math.pi)) == pytest.approx(bend, rel=0.1, abs=1e-4)
    # without a position the answer is the rotation alone
    assert LENS.heading_to_mm(0.4) == pytest.approx(0.4 - LENS.rotation_rad)


def test_a_lens_k1_without_a_focal_length_is_refused_in_the_config(tmp_path):
    with pytest.raises(ValueError, match="lens_k1 = -0.1 needs lens_f_px > 0"):
        CameraCalibration(lens_k1=-0.1)
    with pytest.raises(ConfigError, match="lens_f_px"):
        config.load(BenchConfig, "configs/sim.toml", ["camera_map.lens_k1=-0.1"])
    cal = config.load(
        BenchConfig, "configs/sim.toml", ["camera_map.lens_k1=-0.1", "camera_map.lens_f_px=2000"]
    ).camera_map
    assert cal.has_lens and cal.lens_cx_px == 639.5
