"""Init's body measurement (tracker.target.measure_body) where the box holds more than the
body: dark debris touching the box, a shadow across it."""

import math

import cv2
import numpy as np
import pytest

from tests.tracker.synth import Truth
from tracker import MSFTMParams
from tracker.target import measure_body

P = MSFTMParams()
BOX = (590, 480, 100, 64)  # loose box around a body at (640, 512), heading 0.3


def _body(img, hint=0.3):
    return measure_body(img, BOX, P.contrast_fraction, hint)


def test_debris_beside_the_body_is_not_measured_as_body(scene):
    t = Truth(640.0, 512.0, 0.3, 10.0, 1.0)
    img = scene.render(t)
    clean = _body(img)
    # two dark specks of the body's gray in the box, ~3 and ~6 px clear of its sides
    cv2.circle(img, (620, 527), 7, 50, -1, cv2.LINE_AA)
    cv2.circle(img, (671, 495), 9, 45, -1, cv2.LINE_AA)
    b = _body(img)
    assert math.hypot(b.cx - t.x, b.cy - t.y) < 0.3
    assert abs(b.heading_rad - t.heading) < math.radians(1.0)
    assert b.length_px == pytest.approx(clean.length_px, abs=1.0)
    assert b.width_px == pytest.approx(clean.width_px, abs=1.0)


def test_a_shadow_gradient_across_the_box_does_not_move_or_stretch_the_body(scene):
    t = Truth(640.0, 512.0, 0.3, 10.0, 1.0)
    img = scene.render(t).astype(np.float32)
    # a Gaussian shadow 45 % deep centred 40 px beside the body (sigma 60 px)
    v, u = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(np.float32)
    img *= 1.0 - 0.45 * np.exp(-((u - 630.0) ** 2 + (v - 550.0) ** 2) / (2 * 60.0**2))
    b = _body(np.clip(img + 0.5, 0, 255).astype(np.uint8))
    assert math.hypot(b.cx - t.x, b.cy - t.y) < 0.4
    assert 66.0 <= b.length_px <= 74.0 and 17.0 <= b.width_px <= 23.0


def test_a_box_of_water_only_raises(scene):
    img = scene.render(Truth(640.0, 512.0, 0.3, 10.0, 1.0, visible=False))
    with pytest.raises(ValueError):
        _body(img)
