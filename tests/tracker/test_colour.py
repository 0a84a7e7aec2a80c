"""Colour frames (issue 13): init chooses the gray projection of a BGR frame in which the
robot separates best from the water; updates project only their ROI; Mono8 is untouched."""

import math

import cv2
import numpy as np
import pytest

from tools.challenge_suite import build
from tracker import MSFTM, TrackerInitError
from tracker.colour import CANDIDATES, Projection, Projector, choose_projection


@pytest.fixture(scope="module")
def colour_frames():
    """20 BGR frames of the isoluminant robot (red-brown on green water, same luminance)."""
    return list(build("colour", 20, seed=3).frames())


def test_the_projection_that_separates_an_isoluminant_robot_is_chosen(colour_frames):
    image, gt = colour_frames[0]
    best, scores = choose_projection(image, gt.bbox)
    assert set(scores) == {p.name for p in CANDIDATES}
    # luminance hardly sees it (a few sigmas of the water); a colour view sees it clearly
    assert scores["gray"] < 4.0
    assert best.name != "gray" and scores[best.name] > 5.0 * scores["gray"]
    assert scores[best.name] == max(scores.values())


def test_a_bgr_frame_is_tracked_where_its_luminance_alone_is_refused(colour_frames):
    image, gt = colour_frames[0]
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    with pytest.raises(TrackerInitError, match="contrast"):
        MSFTM().init(gray, gt.bbox, heading_rad=gt.heading_rad)
    tr = MSFTM()
    tr.init(image, gt.bbox, heading_rad=gt.heading_rad)
    assert tr.projector is not None and tr.projector.projection.name != "gray"
    for image, gt in colour_frames[1:]:
        r = tr.update(image)
        assert not r.lost and r.template_accepted
        assert math.hypot(r.center[0] - gt.center_px[0], r.center[1] - gt.center_px[1]) < 1.0
        assert abs(math.degrees(r.heading - gt.heading_rad)) < 3.0


def test_a_click_on_a_colour_frame_starts_the_tracker(colour_frames):
    image, gt = colour_frames[0]
    r = MSFTM().init_at_point(image, gt.center_px, heading_rad=gt.heading_rad)
    assert math.hypot(r.center[0] - gt.center_px[0], r.center[1] - gt.center_px[1]) < 1.0


def test_a_mono8_frame_keeps_the_fast_path(colour_frames):
    image, gt = next(build("clean", 2, seed=3).frames())
    tr = MSFTM()
    tr.init(image, gt.bbox)
    assert tr.projector is None


def test_an_update_projects_only_its_roi_and_exactly_as_the_whole_frame():
    rng = np.random.default_rng(4)
    bgr = rng.integers(0, 256, (200, 300, 3), dtype=np.uint8)
    p = Projection("red-green", (0.0, -0.5, 0.5), 127.5)
    pr = Projector(p, bgr.shape[:2])
    canvas = pr.project_roi(bgr, 100.0, 50.0, 20)
    full = p.apply(bgr)
    assert np.array_equal(canvas[30:71, 80:121], full[30:71, 80:121])
    outside = np.ones(canvas.shape, bool)
    outside[30:71, 80:121] = False
    assert not canvas[outside].any()  # never written
    # the projection is I = w . (B, G, R) + offset, saturated
    b, g, r = (int(v) for v in bgr[40, 90])
    assert int(full[40, 90]) == pytest.approx(min(max(0.5 * (r - g) + 127.5, 0), 255), abs=1)


def test_every_candidate_projection_is_the_linear_map_it_names():
    # the fast paths (cvtColor, extractChannel, addWeighted) must give what
    # w . (B, G, R) + offset gives (cv2.transform), the map choose_projection scored
    rng = np.random.default_rng(5)
    bgr = rng.integers(0, 256, (64, 80, 3), dtype=np.uint8)
    for p in CANDIDATES:
        w = np.array(p.weights_bgr, np.float64)
        want = np.clip(np.rint(bgr.astype(np.float64) @ w + p.offset), 0, 255)
        got = p.apply(bgr)
        assert got.shape == bgr.shape[:2] and got.dtype == np.uint8
        # the luminance in OpenCV's fixed point: within a gray level; the others exact up to
        # the rounding of a value that lies on .5
        assert np.abs(got.astype(np.float64) - want).max() <= 1.0, p.name
        assert np.mean(got != want) < 0.01, p.name
    odd = Projection("odd", (0.2, 0.3, 0.5), 10.0)  # any other map: cv2.transform
    want = np.clip(np.rint(bgr.astype(np.float64) @ np.array(odd.weights_bgr) + 10.0), 0, 255)
    assert np.abs(odd.apply(bgr).astype(np.float64) - want).max() <= 1.0
