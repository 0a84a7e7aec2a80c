"""Operator start: MSFTM.init_at_point on rendered frames (sim_hal) of a dark swimmer on
bright water and a bright one on dark water, clicked on the body or a few px beside it."""

import math
from dataclasses import replace

import numpy as np
import pytest

from hal import CameraCalibration
from sim_hal import SimCameraParams, SwimmerParams, SwimmerRenderer
from tracker import MSFTM, TrackerInitError
from tracker.target import BRIGHT, DARK

CAL = CameraCalibration()
SW = SwimmerParams()
LOOKS = {
    DARK: SimCameraParams(),
    BRIGHT: replace(
        SimCameraParams(), water_gray=40.0, body_gray=220.0, joint_gray=170.0, rim_gray=90.0
    ),
}
HEADING = math.radians(35.0)


@pytest.fixture(scope="module", params=sorted(LOOKS))
def frame(request):
    """(polarity, image, drawn centre px, heading in the image) of one rendered frame."""
    r = SwimmerRenderer(LOOKS[request.param], SW, CAL, 50.0, np.random.default_rng(3))
    out = r.render(6.0, -4.0, HEADING, 0.5, 0.0)
    return request.param, out.image, out.centre_px, CAL.heading_to_px(HEADING)


def _clicks(c, h):
    """On the joint, on one block, and 4 px beside the body's side (off the body)."""
    half_w = 0.5 * SW.width_mm * CAL.px_per_mm
    along = 0.5 * (SW.joint_length_mm + SW.block_length_mm) * CAL.px_per_mm
    n = (-math.sin(h), math.cos(h))
    return {
        "joint": c,
        "block": (c[0] + along * math.cos(h), c[1] + along * math.sin(h)),
        "beside": (c[0] + (half_w + 4.0) * n[0], c[1] + (half_w + 4.0) * n[1]),
    }


@pytest.mark.parametrize("where", ["joint", "block", "beside"])
def test_a_click_on_or_beside_the_body_starts_the_tracker_on_it(frame, where):
    polarity, image, c, h = frame
    tr = MSFTM()
    r0 = tr.init_at_point(image, _clicks(c, h)[where], heading_rad=h)
    assert tr.model.polarity == polarity
    assert math.hypot(r0.center[0] - c[0], r0.center[1] - c[1]) < 0.5
    assert abs(r0.heading - h) < math.radians(2.0)
    body_px = SW.body_length_mm * CAL.px_per_mm
    assert tr.model.body.length_px == pytest.approx(body_px, rel=0.15)
    r = tr.update(image)
    assert not r.lost and math.hypot(r.center[0] - c[0], r.center[1] - c[1]) < 0.5


def test_a_click_on_open_water_is_refused_with_a_reason(frame):
    _, image, c, _ = frame
    with pytest.raises(TrackerInitError, match="no .* body"):
        MSFTM().init_at_point(image, (c[0] + 150.0, c[1] + 150.0))


@pytest.mark.parametrize("point", [(-1.0, 5.0), (1e9, 3.0), (math.nan, 2.0), (4.0,)])
def test_a_click_outside_the_image_is_refused_with_a_reason(frame, point):
    with pytest.raises(TrackerInitError, match="point"):
        MSFTM().init_at_point(frame[1], point)
