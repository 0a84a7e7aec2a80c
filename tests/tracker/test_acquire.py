import math

import numpy as np

from tests.tracker.synth import Truth
from tracker import MSFTMParams, acquire, find_swimmer
from tracker.acquire import find_candidates

P = MSFTMParams()
KW = dict(
    length_px=P.body_length_px, width_px=P.body_width_px, downsample=P.acquire_downsample,
    contrast=P.acquire_contrast, contrast_fraction=P.contrast_fraction,
)  # fmt: skip


def test_find_swimmer_finds_it_anywhere_in_the_dish(scene, monkeypatch):
    # find_swimmer ranks the frame's candidates with find_candidates and boxes the best: the
    # list it ranked (kept by the spy below) is the one find_candidates(img, **KW) gives, so
    # the frame is searched once, not twice (the search is ~0.05 s of CPU a frame)
    seen = []

    def spy(image, **kw):
        seen.append((image, kw, find_candidates(image, **kw)))
        return seen[-1][2]

    monkeypatch.setattr(acquire, "find_candidates", spy)
    rng = np.random.default_rng(7)
    for _ in range(12):
        r, a = rng.uniform(0.0, 380.0), rng.uniform(-math.pi, math.pi)
        t = Truth(
            640.0 + r * math.cos(a), 512.0 + r * math.sin(a), rng.uniform(-math.pi, math.pi),
            rng.uniform(6.0, 12.0), rng.uniform(0.6, 1.4),
        )  # fmt: skip
        img = scene.render(t)
        bbox = find_swimmer(img)
        assert bbox is not None
        x, y, w, h = bbox
        assert x < t.x < x + w and y < t.y < y + h
        assert w < 100 and h < 100  # a box around the body, not the rim
        image, kw, cands = seen.pop()
        assert image is img and kw == {**KW, "polarity": "auto", "min_contrast_gray": 15.0}
        best = cands[0]  # = find_candidates(img, **KW)[0]
        assert math.hypot(best.cx - t.x, best.cy - t.y) < 1.0
        assert abs(math.sin(best.heading_rad - t.heading)) < math.sin(math.radians(3.0))
        assert 60.0 < best.length_px < 80.0 and 15.0 < best.width_px < 26.0


def test_find_swimmer_returns_none_on_empty_water(scene):
    gone = Truth(640.0, 512.0, 0.0, 10.0, 1.0, visible=False)
    assert find_swimmer(scene.render(gone)) is None


def test_find_swimmer_ignores_a_blob_of_the_wrong_size(scene):
    t = Truth(500.0, 400.0, 0.5, 10.0, 1.0)
    img = scene.render(t)
    img[700:760, 700:760] = 40  # a dark square, much wider than the body
    img[300:304, 800:806] = 40  # a speck
    x, y, w, h = find_swimmer(img)
    assert x < t.x < x + w and y < t.y < y + h


def test_find_swimmer_uses_the_expected_size_from_the_parameters(scene):
    t = Truth(600.0, 500.0, 0.2, 10.0, 1.0)
    img = scene.render(t)
    assert find_swimmer(img, MSFTMParams(body_length_px=70.0, body_width_px=20.0)) is not None
    # a swimmer half the expected length is not taken for one, by table or by keyword
    assert find_swimmer(img, MSFTMParams(body_length_px=160.0, body_width_px=45.0)) is None
    assert find_swimmer(img, length_px=160.0, width_px=45.0) is None
