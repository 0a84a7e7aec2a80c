"""Polarity and contrast: init finds whether the body is darker or brighter than the water
from the box (or takes it from config), and the tracker follows either."""

import math

import numpy as np
import pytest

from tests.tracker.synth import Scene, Truth
from tools.challenge_suite import SCENARIOS, SPECS, build
from tracker import MSFTM, TrackerInitError
from tracker.colour import choose_projection
from tracker.target import BRIGHT, DARK, measure_body

BOX = (590, 480, 100, 64)  # loose box around a body at (640, 512), heading 0.3


@pytest.mark.parametrize("seed", [1, 11])
@pytest.mark.parametrize("name", SCENARIOS)
def test_auto_polarity_finds_the_swimmer_of_each_scenario_and_of_its_inverse(name, seed):
    # the first frame of each challenge scenario (shadows, debris, tweezers beside the body)
    image, gt = next(iter(build(name, 2, seed).frames()))
    spec = SPECS[name]
    body, water = spec.camera.body_gray, spec.camera.water_gray
    if spec.bgr is not None:  # a colour scenario: in the projection init would choose
        proj = choose_projection(image, gt.bbox)[0]
        image = proj.apply(image)
        w = proj.weights_bgr
        body, water = (sum(a * getattr(c, f) for a, c in zip(w, spec.bgr, strict=True))
                       for f in ("body_gray", "water_gray"))  # fmt: skip
    kind = BRIGHT if body > water else DARK
    found = measure_body(image, gt.bbox)
    inverse = measure_body(255 - image, gt.bbox)
    assert (found.polarity, inverse.polarity) == (kind, -kind)
    for b in (found, inverse):
        assert math.hypot(b.cx - gt.center_px[0], b.cy - gt.center_px[1]) < 1.0


def test_a_bright_swimmer_on_dark_water_is_tracked_like_the_dark_one(scene):
    truths = [Truth(640.0 + 2.0 * k, 512.0 + 1.0 * k, 0.3 + 0.01 * k, 10.0, 1.0) for k in range(30)]
    errs = {}
    for look in ("dark", "bright"):
        tr = MSFTM()
        frames = [scene.render(t) for t in truths]
        if look == "bright":
            frames = [255 - f for f in frames]
        tr.init(frames[0], BOX, heading_rad=0.3)
        e = []
        for f, t in zip(frames[1:], truths[1:], strict=True):
            r = tr.update(f)
            assert not r.lost and r.heading is not None
            e.append(math.hypot(r.center[0] - t.x, r.center[1] - t.y))
            assert abs(r.heading - t.heading) < math.radians(2.0)
        errs[look] = max(e)
    assert errs["bright"] < 0.5 and errs["dark"] < 0.5


def test_forced_polarity_refuses_a_body_of_the_other_kind_with_a_reason(scene):
    img = scene.render(Truth(640.0, 512.0, 0.3, 10.0, 1.0))
    with pytest.raises(TrackerInitError, match="bright"):
        MSFTM(polarity="bright").init(img, BOX)
    assert MSFTM(polarity="dark").init(img, BOX).center == pytest.approx((640, 512), abs=0.3)


def test_a_low_contrast_swimmer_is_measured_with_a_threshold_from_its_own_contrast(scene):
    # a 50-gray body (under half the reference contrast) measures the same size
    low = Scene(np.random.default_rng(5), block_gray=120.0, joint_gray=140.0)
    ref = measure_body(scene.render(Truth(640.0, 512.0, 0.3, 10.0, 1.0)), BOX)
    b = measure_body(low.render(Truth(640.0, 512.0, 0.3, 10.0, 1.0)), BOX)
    assert b.polarity == DARK
    assert math.hypot(b.cx - 640.0, b.cy - 512.0) < 0.5
    assert b.length_px == pytest.approx(ref.length_px, abs=3.0)
    assert b.width_px == pytest.approx(ref.width_px, abs=2.0)
