"""hal.messages.wrap_angle: the range is [-pi, pi), just below -pi included."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from hal.messages import wrap_angle


def test_an_angle_a_hair_below_minus_pi_wraps_to_minus_pi_not_pi():
    # (a + pi) % 2 pi is 2 pi - 4e-16 here, which rounds to 2 pi: the naive result is pi
    # (the case hypothesis found through tracker.heading.resolve_heading(0.0, -2.00001))
    a = math.nextafter(-math.pi, -math.inf)
    assert (a + math.pi) % (2 * math.pi) - math.pi == math.pi
    assert wrap_angle(a) == -math.pi
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi / 2) == -math.pi / 2


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_is_in_range_and_the_same_angle(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
