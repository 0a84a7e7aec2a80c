"""Apparent size (tracker.scale): the seen length and width of a body mask, robust to clutter
beside it, and when the model is due for a rebuild."""

import numpy as np
import pytest

from tracker.scale import REBUILD_RATIO, SizeTracker, probe_shape, seen_size


def _body(length: int, width: int, shape=(60, 140)) -> np.ndarray:
    m = np.zeros(shape, bool)
    h, w = shape
    r0, c0 = (h - width) // 2, (w - length) // 2
    m[r0 : r0 + width, c0 : c0 + length] = True
    return m


def test_the_seen_size_is_the_body_mask_s_length_and_width():
    assert seen_size(_body(80, 20)) == (80.0, 20.0)
    assert seen_size(_body(20, 20)) == (20.0, 20.0)  # a disk-like body: no axis, a size
    assert seen_size(np.zeros((60, 140), bool)) is None


def test_glare_lighting_the_body_s_middle_does_not_shorten_it():
    m = _body(80, 20)
    m[25:36, 45:95] = False  # a lit patch inside the body: its ends and sides remain
    m[:, 60:70] = False  # a light band right across it
    assert seen_size(m) == (80.0, 20.0)


def test_clutter_beside_or_across_part_of_the_body_does_not_change_its_size():
    m = _body(80, 20)
    m[5:12, 40:60] = True  # a speck beside the body
    m[:, 95:100] = True  # tweezers across its front end, to the patch's edge
    assert seen_size(m) == (80.0, 20.0)


def test_a_rebuild_is_due_once_the_smoothed_size_has_moved_past_the_ratio():
    s = SizeTracker(70.0, 20.0)
    s.update((70.0 * REBUILD_RATIO * 0.99, 20.0))
    assert not s.rebuild_due()
    for _ in range(10):
        s.update((70.0 * 1.3, 20.0))  # zooming in
    assert s.rebuild_due()
    s.rebuilt(91.0, 20.0)
    assert not s.rebuild_due() and s.model == (91.0, 20.0)
    for _ in range(10):
        s.update((91.0, 20.0 / 1.3))  # the width alone shrinks
    assert s.rebuild_due()


def test_the_probe_is_wider_than_the_body_so_that_it_can_grow_into_it():
    w, h = probe_shape(70.0, 20.0)
    assert w >= 1.5 * 70 and h >= 1.5 * 20
    assert probe_shape(100.0, 30.0)[0] > w == pytest.approx(132, abs=1)
