"""init on any box returns a tracker or raises TrackerInitError saying why; update never
raises on a valid frame (property tests, seeded profile of tests/conftest.py)."""

import math

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tracker import MSFTM, TrackerInitError

_SIZES = st.sampled_from([(48, 64), (120, 160), (97, 131)])
_KINDS = st.sampled_from(["noise", "flat", "blob", "bright_blob", "stripes", "black", "white"])


def _frame(kind: str, shape: tuple[int, int], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    h, w = shape
    if kind == "noise":
        return rng.integers(0, 256, shape, dtype=np.uint8)
    if kind in ("flat", "black", "white"):
        v = {"flat": int(rng.integers(0, 256)), "black": 0, "white": 255}[kind]
        return np.full(shape, v, np.uint8)
    if kind == "stripes":
        img = np.zeros(shape, np.uint8)
        img[:, :: int(rng.integers(2, 9))] = 200
        return img
    water, body = (170, 50) if kind == "blob" else (40, 210)
    img = np.full(shape, water, np.uint8)
    cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
    ax = (int(rng.integers(2, 30)), int(rng.integers(1, 12)))
    cv2.ellipse(img, (cx, cy), ax, float(rng.uniform(0, 180)), 0, 360, body, -1)
    noise = rng.normal(0.0, 4.0, shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


_INITS: list[str] = []  # kinds of frame a tracker started on (the property is not vacuous)
_COORD = st.one_of(st.floats(-80, 250), st.sampled_from([math.nan, math.inf, -math.inf]))
_BOX = st.tuples(_COORD, _COORD, _COORD, _COORD)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    size=_SIZES,
    kind=_KINDS,
    box=_BOX,
    seed=st.integers(0, 2**16),
    frames=st.lists(st.tuples(_KINDS, st.integers(0, 2**16)), min_size=1, max_size=4),
    colour=st.booleans(),
    on_blob=st.booleans(),
)
def test_init_returns_or_says_why_and_update_never_raises(
    size, kind, box, seed, frames, colour, on_blob
):
    img = _frame(kind, size, seed)
    if on_blob and kind in ("blob", "bright_blob"):
        # a box around the drawn ellipse (same draw as _frame), so that many inits succeed
        rng = np.random.default_rng(seed)
        cx, cy = int(rng.integers(0, size[1])), int(rng.integers(0, size[0]))
        r = int(rng.integers(2, 30)) + 4
        box = (cx - r, cy - r, 2 * r, 2 * r)
    if colour:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    tr = MSFTM()
    try:
        r0 = tr.init(img, box)
    except TrackerInitError as e:
        assert str(e)  # a reason, not an empty error
        return
    assert all(math.isfinite(c) for c in r0.center)
    _INITS.append(kind)
    for k, s in frames:
        f = _frame(k, size, s)
        r = tr.update(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if colour else f)
        assert 0.0 <= r.score <= 1.0
        assert all(math.isfinite(c) for c in r.center)


@settings(max_examples=40, deadline=None)
@given(box=_BOX)
def test_init_refuses_a_bad_image_with_a_reason(box):
    for bad in (np.zeros((0, 0), np.uint8), np.zeros((40, 40), np.float32),
                np.zeros((40, 40, 4), np.uint8), [[1, 2], [3, 4]]):  # fmt: skip
        try:
            MSFTM().init(bad, box)
        except TrackerInitError as e:
            assert str(e)
        else:
            raise AssertionError(f"init accepted {type(bad).__name__}")


def test_the_property_test_started_trackers_on_blobs_of_both_polarities():
    # runs after the property test in this module (pytest keeps file order)
    assert {"blob", "bright_blob"} <= set(_INITS)


def test_update_with_a_prediction_off_the_frame_does_not_raise():
    # found by the +120 glare run: a lost track's prediction 37 px above the frame put the
    # mean-shift kernel off its clipped ROI (a negative slice), and update raised
    img = _frame("blob", (240, 320), 3)
    tr = MSFTM()
    blob = np.argwhere(img < 110)
    (y0, x0), (y1, x1) = blob.min(axis=0), blob.max(axis=0)
    tr.init(img, (x0 - 4, y0 - 4, x1 - x0 + 9, y1 - y0 + 9))
    # every distance off each edge: some put the kernel off an ROI that is not yet empty
    priors = [p for d in range(1, 80, 2) for p in ((160.0, -d), (-d, 120.0), (320.0 + d, 120.0),
                                                    (160.0, 240.0 + d))]  # fmt: skip
    for prior in priors:
        r = tr.update(img, prior=prior)
        assert all(math.isfinite(v) for v in r.center)
