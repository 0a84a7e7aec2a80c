"""Appearance classes beyond the two-block swimmer (issue 13): MSFTM starts on them from a
box or a click and follows them (the challenge suite scores whole runs)."""

import math

from tools.challenge_suite import build
from tracker import MSFTM


def test_a_transparent_outline_body_starts_from_a_click_inside_it_and_is_followed():
    # the click lands on the water showing through the body, 10 px from its long sides
    frames = list(build("outline", 30, seed=3).frames())
    image, gt = frames[0]
    tr = MSFTM()
    r0 = tr.init_at_point(image, gt.center_px, heading_rad=gt.heading_rad)
    assert math.hypot(r0.center[0] - gt.center_px[0], r0.center[1] - gt.center_px[1]) < 1.5
    for image, gt in frames[1:]:
        r = tr.update(image)
        assert not r.lost and r.template_accepted
        assert math.hypot(r.center[0] - gt.center_px[0], r.center[1] - gt.center_px[1]) < 2.0
