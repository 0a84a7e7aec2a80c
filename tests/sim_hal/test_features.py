import math

import numpy as np
import pytest

from sim_hal import SwimmerParams, SwimmerRenderer
from sim_hal.features import Debris, ExtraBlur, MovingShadow, Occluder, Twin

from .helpers import CAM_CAL, CLEAN_CAMERA, darkest_blob_centroid

WATER = CLEAN_CAMERA.water_gray


def render(features, x_mm=0.0, y_mm=0.0, t_s=0.0):
    r = SwimmerRenderer(
        CLEAN_CAMERA, SwimmerParams(), CAM_CAL, 50.0, np.random.default_rng(0), features
    )
    return r.render(x_mm, y_mm, 0.0, 0.0, t_s)


def test_debris_specks_drift_with_the_water_and_leave_the_rest_alone():
    d = Debris([(20.0, 10.0)], CAM_CAL, radius_mm=0.4, gray=60.0, velocity_mm_s=(1.0, 0.0))
    img = render([d], t_s=2.0).image  # the speck is at (22, 10) mm
    u, v = CAM_CAL.to_px(22.0, 10.0)
    win = img[round(v) - 8 : round(v) + 9, round(u) - 8 : round(u) + 9]
    cu, cv = darkest_blob_centroid(win, WATER)
    assert math.hypot(cu - 8 - (u - round(u)), cv - 8 - (v - round(v))) < 0.2
    assert win.min() <= 61
    assert np.count_nonzero(img < WATER) == np.count_nonzero(
        render([]).image < WATER
    ) + np.count_nonzero(win < WATER)


def test_scattered_debris_is_seeded_and_inside_the_disc():
    a = Debris.scattered(np.random.default_rng(4), 50, CAM_CAL, 40.0)
    b = Debris.scattered(np.random.default_rng(4), 50, CAM_CAL, 40.0)
    assert a.positions_mm == b.positions_mm
    assert max(math.hypot(x, y) for x, y in a.positions_mm) <= 40.0


def test_an_occluder_hides_the_swimmer_it_covers():
    o = Occluder([(-5.0, -2.0), (5.0, -2.0), (5.0, 2.0), (-5.0, 2.0)], CAM_CAL, gray=WATER)
    img = render([o]).image
    assert np.all(img[500:525, 600:680] == WATER)  # the body was here: now water-gray cover


def test_a_moving_shadow_dims_by_its_depth_where_it_is():
    s = MovingShadow((0.0, -30.0), (0.0, 10.0), CAM_CAL, sigma_mm=5.0, depth=0.4)
    img = render([s], x_mm=30.0, t_s=1.0).image  # shadow centre at (0, -20) mm
    u, v = CAM_CAL.to_px(0.0, -20.0)
    assert img[round(v), round(u)] == pytest.approx(WATER * 0.6, abs=1.0)
    u2, v2 = CAM_CAL.to_px(0.0, -30.0)  # its start, 2 sigma behind: nearly undimmed
    assert img[round(v2), round(u2)] == pytest.approx(WATER * (1 - 0.4 * math.exp(-2.0)), abs=1.0)


def test_extra_blur_softens_the_swimmer_edges_but_keeps_its_centre():
    sharp = render([])
    soft = render([ExtraBlur(sigma_px=3.0)])
    row_s, row_b = sharp.image[512].astype(float), soft.image[512].astype(float)
    assert np.abs(np.diff(row_b)).max() < 0.5 * np.abs(np.diff(row_s)).max()
    u, v = darkest_blob_centroid(soft.image, WATER)
    assert math.hypot(u - soft.centre_px[0], v - soft.centre_px[1]) < 0.1


def test_a_twin_is_a_second_swimmer_of_the_same_look_moving_along_its_axis():
    twin = Twin((-10.0, 5.0), (8.0, 0.0), CAM_CAL)  # heading +x at 8 mm/s
    img = np.full((1024, 1280), 170, np.uint8)
    twin.apply(img, 1.0, 1.0, (0, 0, 0, 0))  # at (-2, 5) mm after 1 s
    u, v = (round(a) for a in CAM_CAL.to_px(-2.0, 5.0))
    k = CAM_CAL.px_per_mm
    assert img[v, u] == 110  # the joint at its centre
    assert img[v, u + round(2.0 * k)] == 50 and img[v, u - round(2.0 * k)] == 50  # blocks
    assert img[v, u + round(3.8 * k)] == 170 and img[v + round(1.2 * k), u] == 170
    dark = (img < 100).sum()
    assert dark == pytest.approx(2 * 3.0 * 2.0 * k * k, rel=0.05)  # two 3 x 2 mm blocks
