import math
from dataclasses import replace

import numpy as np
import pytest

from hal import CameraCalibration
from sim_hal import SimCameraParams, SwimmerParams, SwimmerRenderer
from sim_hal.features import BurnedInText, Glare
from sim_hal.render import ColourSwimmerRenderer

from .helpers import CAM_CAL, CLEAN_CAMERA, darkest_blob_centroid

SW = SwimmerParams()


def renderer(cam=CLEAN_CAMERA, features=(), seed=0):
    return SwimmerRenderer(cam, SW, CAM_CAL, 50.0, np.random.default_rng(seed), features)


CLEAN = renderer()


@pytest.mark.parametrize(
    "x_mm, y_mm, heading_deg, phase_rad",
    [
        (0.0, 0.0, 0.0, 0.0),
        (12.34, -7.81, 33.0, 1.0),
        (-20.05, 15.57, 118.0, 2.2),
        (3.3, 30.9, -71.0, 4.0),
    ],
)
def test_dark_blob_centroid_is_the_drawn_centre_to_a_tenth_of_a_pixel(
    x_mm, y_mm, heading_deg, phase_rad
):
    out = CLEAN.render(x_mm, y_mm, math.radians(heading_deg), phase_rad, 0.0)
    u, v = darkest_blob_centroid(out.image, CLEAN_CAMERA.water_gray)
    assert math.hypot(u - out.centre_px[0], v - out.centre_px[1]) < 0.1
    # the drawn centre is the true centre shifted sideways by the wobble only
    u0, v0 = CAM_CAL.to_px(x_mm, y_mm)
    w_px = SW.wobble_mm * math.sin(phase_rad) * CAM_CAL.px_per_mm
    assert math.hypot(out.centre_px[0] - u0, out.centre_px[1] - v0) == pytest.approx(
        abs(w_px), abs=1e-9
    )


def test_wobble_is_sideways_and_scales_with_the_field():
    a = CLEAN.render(0.0, 0.0, 0.0, 0.5 * math.pi, 0.0, field_scale=1.0)
    b = CLEAN.render(0.0, 0.0, 0.0, 0.5 * math.pi, 0.0, field_scale=2.0)
    k = CAM_CAL.px_per_mm
    assert a.centre_px == pytest.approx((640.0, 512.0 + SW.wobble_mm * k))  # heading +x: shift in y
    assert b.centre_px == pytest.approx((640.0, 512.0 + 2.0 * SW.wobble_mm * k))


def test_the_joint_is_seen_shorter_when_bent():
    water, body, joint = CLEAN_CAMERA.water_gray, CLEAN_CAMERA.body_gray, CLEAN_CAMERA.joint_gray
    k = CAM_CAL.px_per_mm

    def seen_length_px(img, row):
        """Darkness along the axis row, in block-equivalent pixels."""
        return (water - img[row].astype(float)).clip(0).sum() / (water - body)

    straight = CLEAN.render(0.0, 0.0, 0.0, 0.0, 0.0).image
    bent = CLEAN.render(0.0, 0.0, 0.0, 0.5 * math.pi, 0.0).image  # field vertical: full bend
    joint_share = (water - joint) / (water - body)
    l_straight = seen_length_px(straight, 512)
    l_bent = seen_length_px(bent, 513)  # the wobble moved it 1 px sideways
    assert l_straight == pytest.approx(
        (2 * SW.block_length_mm + SW.joint_length_mm * joint_share) * k, abs=0.05
    )
    # the blocks keep their length; the joint loses foreshortening * its length
    lost = SW.bend_foreshortening * SW.joint_length_mm * k * joint_share
    assert l_straight - l_bent == pytest.approx(lost, abs=0.05)


def test_bbox_holds_every_body_pixel():
    out = CLEAN.render(5.0, -3.0, 0.7, 1.0, 0.0, vx_mm_s=200.0, vy_mm_s=-100.0)
    dark = np.argwhere(out.image < CLEAN_CAMERA.water_gray - 1)
    u_min, v_min, u_max, v_max = out.bbox_px
    assert dark[:, 1].min() >= u_min - 1 and dark[:, 1].max() <= u_max + 1
    assert dark[:, 0].min() >= v_min - 1 and dark[:, 0].max() <= v_max + 1
    still = CLEAN.render(5.0, -3.0, 0.7, 1.0, 0.0)
    assert (out.bbox_px[2] - out.bbox_px[0]) > (still.bbox_px[2] - still.bbox_px[0]) + 3.0


def test_motion_blur_smears_the_body_along_its_motion():
    still = CLEAN.render(0.0, 0.0, 0.0, 0.0, 0.0).image[512].astype(float)
    fast = CLEAN.render(0.0, 0.0, 0.0, 0.0, 0.0, vx_mm_s=1000.0).image[512].astype(float)  # 2 mm
    water = CLEAN_CAMERA.water_gray
    assert (water - fast).clip(0).sum() == pytest.approx((water - still).clip(0).sum(), rel=0.02)
    assert np.count_nonzero(fast < water - 1) > np.count_nonzero(still < water - 1) + 15


def test_noise_has_the_configured_sigma_and_changes_between_slices():
    cam = replace(CLEAN_CAMERA, noise_sigma=4.0)
    r = renderer(cam)
    a = r.render(0.0, 0.0, 0.0, 0.0, 0.0, noise_offset=1000).image[100:300, 300:900].astype(float)
    b = (
        r.render(0.0, 0.0, 0.0, 0.0, 0.0, noise_offset=777_777)
        .image[100:300, 300:900]
        .astype(float)
    )
    assert np.std(a - b) / math.sqrt(2.0) == pytest.approx(4.0, rel=0.05)
    again = r.render(0.0, 0.0, 0.0, 0.0, 0.0, noise_offset=1000).image[100:300, 300:900]
    assert np.array_equal(again, a.astype(np.uint8))


def test_illumination_gain_follows_the_slow_sine():
    cam = replace(CLEAN_CAMERA, illumination_amplitude=0.2, illumination_period_s=20.0)
    r = renderer(cam)
    patch = (slice(100, 200), slice(600, 700))
    m0 = r.render(0.0, 0.0, 0.0, 0.0, 0.0).image[patch].mean()
    m5 = r.render(0.0, 0.0, 0.0, 0.0, 5.0).image[patch].mean()  # quarter period: peak
    assert m5 / m0 == pytest.approx(1.2, abs=0.01)
    assert r.illumination_gain(15.0) == pytest.approx(0.8)


def test_background_has_texture_rim_and_vignetting():
    r = renderer(SimCameraParams(noise_sigma=0.0, illumination_amplitude=0.0))
    img = r.render(0.0, -40.0, 0.0, 0.0, 0.0).image.astype(float)
    centre = img[462:562, 540:740]
    assert 3.0 < centre.std() < 12.0  # texture_gray 6
    assert img[512, 640 - 515] < 50.0  # the rim, 51.5 mm left of the dish centre
    assert img[5, 5] == pytest.approx(120.0 * 0.75, abs=3.0)  # outside the dish, corner falloff


class Patch:
    """A test feature: paints a square before the noise is added."""

    def __init__(self):
        self.calls = []

    def apply(self, image, t_s, gain, body_bbox_px):
        self.calls.append((t_s, gain, body_bbox_px))
        image[10:20, 10:20] = 0


def test_features_draw_into_every_frame_after_the_swimmer():
    f = Patch()
    r = renderer(features=(f,))
    out = r.render(1.0, 2.0, 0.0, 0.0, 3.0)
    assert np.all(out.image[10:20, 10:20] == 0)
    assert f.calls == [(3.0, out.gain, out.bbox_px)]


def test_a_bright_swimmer_on_dark_water_is_drawn_bright_at_the_drawn_centre():
    # the appearance params: body and joint above the water (a bright body on dark water)
    cam = replace(CLEAN_CAMERA, water_gray=40.0, body_gray=220.0, joint_gray=170.0)
    r = renderer(cam)
    out = r.render(5.0, -3.0, math.radians(40.0), 1.0, 0.0)
    u, v = (round(a) for a in out.centre_px)
    assert out.image[v, u] > 150  # the joint, brighter than the water
    # the bright body is the dark one of the inverted frame, at the same drawn centre
    cu, cv = darkest_blob_centroid(255 - out.image, 255.0 - 40.0)
    assert math.hypot(cu - out.centre_px[0], cv - out.centre_px[1]) < 0.1


def test_glare_adds_light_at_its_centre_saturating_at_white():
    g = Glare((0.0, 0.0), (10.0, 0.0), CAM_CAL, sigma_mm=2.5, add_gray=60.0)
    out = renderer(features=(g,)).render(30.0, 30.0, 0.0, 0.0, 0.5)
    u, v = (round(a) for a in CAM_CAL.to_px(5.0, 0.0))  # moved 5 mm in 0.5 s
    water = CLEAN_CAMERA.water_gray
    assert out.image[v, u] == pytest.approx(water + 60.0, abs=1.0)
    hot = Glare((0.0, 0.0), (0.0, 0.0), CAM_CAL, add_gray=200.0)
    u0, v0 = (round(a) for a in CAM_CAL.to_px(0.0, 0.0))
    assert renderer(features=(hot,)).render(30.0, 30.0, 0.0, 0.0, 0.0).image[v0, u0] == 255


def test_burned_in_text_changes_with_time_and_leaves_the_dish_alone():
    r = renderer(features=(BurnedInText(CAM_CAL),))
    a = r.render(0.0, 0.0, 0.0, 0.0, 0.0).image
    b = r.render(0.0, 0.0, 0.0, 0.0, 1.0).image
    plain = CLEAN.render(0.0, 0.0, 0.0, 0.0, 0.0).image
    assert (a[:60, :300] == 255).any() and not np.array_equal(a[:60, :300], b[:60, :300])
    assert (a[-60:, -120:] == 255).any()  # the scale bar
    assert np.array_equal(a[100:-100, 100:-100], plain[100:-100, 100:-100])


def test_a_transparent_body_is_drawn_as_its_outline_only_with_the_water_inside():
    # outline_px: a hydrogel robot seen only by its rim; the water shows through inside
    cam = replace(CLEAN_CAMERA, outline_px=2.0, body_gray=90.0)
    out = renderer(cam).render(0.0, 0.0, 0.0, 0.0, 0.0)  # heading +x, no bend, no wobble
    water, k = CLEAN_CAMERA.water_gray, CAM_CAL.px_per_mm
    u, v = (round(a) for a in out.centre_px)
    half_len, half_w = 0.5 * SW.body_length_mm * k, 0.5 * SW.width_mm * k
    img = out.image.astype(float)
    assert img[v, u] == water and img[v, u + 20] == water  # inside: water
    # across the body: two dark lines 2 px wide (coverage sums) at +-half width
    col = water - img[v - 15 : v + 16, u]
    assert col.sum() / (water - 90.0) == pytest.approx(2 * 2.0, abs=0.05)
    dark = np.flatnonzero(col > 0) - 15
    assert dark.min() >= -half_w - 1 and dark.max() <= half_w + 1
    # along it: the two end lines, the same darkness on both sides of the centre
    row = water - img[v, u - 45 : u + 46]
    assert row.sum() / (water - 90.0) == pytest.approx(2 * 2.0, abs=0.05)
    assert row[:45].sum() == pytest.approx(row[46:].sum())
    assert np.flatnonzero(row > 0).min() - 45 >= -half_len - 1
    # the outline's ink centroid is the drawn centre
    cu, cv = darkest_blob_centroid(out.image, water)
    assert math.hypot(cu - out.centre_px[0], cv - out.centre_px[1]) < 0.1


def test_a_colour_renderer_draws_each_channel_with_its_own_levels_at_one_place():
    levels = ((70.0, 60.0), (160.0, 95.0), (60.0, 190.0))  # (water, body) of B, G, R
    cams = [
        replace(CLEAN_CAMERA, water_gray=w, body_gray=b, joint_gray=b, rim_gray=w, outside_gray=w)
        for w, b in levels
    ]
    r = ColourSwimmerRenderer(cams, SW, CAM_CAL, 50.0, np.random.default_rng(1))
    out = r.render(4.0, -2.0, math.radians(30.0), 0.0, 0.0)
    assert out.image.shape == (1024, 1280, 3)
    u, v = (round(a) for a in out.centre_px)
    for c, cam in enumerate(cams):
        plane = out.image[:, :, c]
        assert plane[10, 640] == cam.water_gray and plane[v, u] == cam.body_gray
    # the same body outline in every channel: the red one's bright blob centroid is the centre
    cu, cv = darkest_blob_centroid(255 - out.image[:, :, 2], 255.0 - 60.0)
    assert math.hypot(cu - out.centre_px[0], cv - out.centre_px[1]) < 0.1


# -- the fast paths draw what the plain order draws -------------------------------------------

SMALL_CAL = CameraCalibration(px_per_mm=10.0, u0_px=160.0, v0_px=128.0)
SMALL = SimCameraParams(width_px=320, height_px=256)  # the default levels, noise and flicker


class NoOp:
    """A feature that draws nothing: it makes render() take the plain order (the swimmer on
    the whole frame, the features, then the saturating noise over everything)."""

    def apply(self, image, t_s, gain, body_bbox_px):
        pass


@pytest.mark.parametrize(
    "cam, one_pass",
    [
        (SMALL, True),  # the default levels: no pixel can saturate, the modular add is used
        # bright water and a black rim saturate both ways; a black body saturates in its ROI
        (replace(SMALL, water_gray=250.0, rim_gray=0.0, body_gray=0.0, noise_sigma=8.0), False),
    ],
)
def test_the_fast_frame_is_byte_identical_to_drawing_first_and_adding_noise_after(cam, one_pass):
    fast = SwimmerRenderer(cam, SW, SMALL_CAL, 10.0, np.random.default_rng(3))
    plain = SwimmerRenderer(cam, SW, SMALL_CAL, 10.0, np.random.default_rng(3), (NoOp(),))
    rng = np.random.default_rng(4)
    for t_s in (0.0, 0.37, 4.9, 11.2, 15.0):  # gains 1.0 .. 1.2 .. 0.8
        x_mm, y_mm = rng.uniform(-6.0, 6.0, 2)
        heading = rng.uniform(-math.pi, math.pi)
        kw = dict(
            vx_mm_s=300.0 * rng.standard_normal(),  # motion blur: several poses
            vy_mm_s=-90.0,
            turn_rate_rad_s=20.0,
            bend_rate_rad_s=69.0,
            noise_offset=int(rng.integers(fast.scene.noise_offsets)),
        )
        a = fast.render(x_mm, y_mm, heading, 1.3, t_s, **kw)
        b = plain.render(x_mm, y_mm, heading, 1.3, t_s, **kw)
        assert fast._wrap_exact is one_pass  # the path under test was the one taken
        assert np.array_equal(a.image, b.image)
        slot = np.zeros_like(a.image)  # a render process's frame buffer
        for r in (fast, plain):
            into = r.render(x_mm, y_mm, heading, 1.3, t_s, out=slot, **kw)
            assert into.image is slot and np.array_equal(slot, a.image)
        assert a.gain == b.gain and a.bbox_px == b.bbox_px
        u0, v0, u1, v1 = (round(c) for c in a.bbox_px)
        assert a.image[v0:v1, u0:u1].min() < 0.5 * cam.water_gray  # the body is in the frame


def test_the_background_is_within_one_gray_level_of_the_exact_illumination_gain():
    cam = replace(SMALL, noise_sigma=0.0)
    r = SwimmerRenderer(cam, SW, SMALL_CAL, 10.0, np.random.default_rng(3))
    bg = r.scene.background_u8.astype(np.float64)
    far = (slice(0, 60), slice(0, 320))  # away from the body at the origin
    diffs = []
    for t_s in np.linspace(0.0, 20.0, 41):
        out = r.render(0.0, 0.0, 0.0, 0.0, float(t_s))
        exact = np.clip(np.floor(bg * out.gain + 0.5), 0, 255)[far]
        diff = np.abs(out.image[far].astype(np.float64) - exact)
        assert diff.max() <= 1.0
        diffs.append(diff.mean())
    # the gain is held at most 1/1024 from the exact one: a pixel at level L rounds the other
    # way with probability <= L/1024 (~0.1 at these levels), about half that on average
    assert np.mean(diffs) < 0.1
