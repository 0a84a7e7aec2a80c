"""Re-detection after a loss searches with the target's own appearance (histogram, then
template), not for the darkest swimmer-sized blob."""

import dataclasses
import math

import cv2

from tests.tracker.synth import Truth
from tracker import MSFTM
from tracker.geometry import rotated_bbox


def _lose(scene, tr, t):
    img = scene.render(t)
    tr.init(img, rotated_bbox(t.x, t.y, t.heading, scene.body_length_px + 8, 28), t.heading)
    gone = dataclasses.replace(t, visible=False)
    for _ in range(tr.params.lost_frames):
        r = tr.update(scene.render(gone))
    assert r.lost


def _decoys(img):
    # three swimmer-sized bars, darker than the swimmer and without its lighter joint
    for cx, cy, a in ((400, 300, 20.0), (900, 350, -50.0), (600, 760, 80.0)):
        box = cv2.boxPoints(((cx, cy), (70, 20), a))
        cv2.fillConvexPoly(img, box.round().astype("int32"), 15, cv2.LINE_AA)
    return img


def test_the_lost_swimmer_is_found_again_beside_darker_swimmer_sized_decoys(scene):
    tr = MSFTM()
    _lose(scene, tr, Truth(500.0, 500.0, 0.4, 10.0, 1.0))
    back = Truth(820.0, 640.0, 1.4, 10.0, 0.9)
    r = tr.update(_decoys(scene.render(back)))
    assert not r.lost and r.template_accepted
    assert math.hypot(r.center[0] - back.x, r.center[1] - back.y) < 0.5


def test_decoys_alone_are_not_taken_for_the_lost_swimmer(scene):
    tr = MSFTM()
    _lose(scene, tr, Truth(500.0, 500.0, 0.4, 10.0, 1.0))
    gone = Truth(820.0, 640.0, 1.4, 10.0, 0.9, visible=False)
    for _ in range(3):
        assert tr.update(_decoys(scene.render(gone))).lost
