import math

import cv2
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hal import wrap_angle
from tracker.heading import dark_moments, darkness, resolve_heading

angles = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)


@given(angles, angles)
def test_resolve_heading_is_the_axis_direction_nearest_the_reference(axis, ref):
    h = resolve_heading(axis, ref)
    assert -math.pi <= h < math.pi
    assert abs(wrap_angle(h - ref)) <= 0.5 * math.pi + 1e-9
    # same axis modulo pi
    assert abs(math.sin(h - axis)) < 1e-9


def test_resolve_heading_stays_in_range_where_the_sum_rounds_below_minus_pi():
    h = resolve_heading(0.0, -2.00001)  # reference + (axis - reference - pi) < -pi by 1 ulp
    assert h == -math.pi


def test_dark_moments_measure_the_axis_of_a_rotated_bar():
    img = np.full((101, 101), 170, np.uint8)
    box = cv2.boxPoints(((50.0, 50.0), (70.0, 20.0), 30.0))  # cv2 angle: degrees, +x to +y
    cv2.fillConvexPoly(img, np.round(box).astype(np.int32), 50)
    blob = dark_moments(darkness(img, 127.0))
    assert blob is not None
    assert abs(math.degrees(blob.axis_rad) - 30.0) < 1.0
    assert abs(blob.u - 50.0) < 0.5 and abs(blob.v - 50.0) < 0.5
    assert blob.elongation > 8.0


def test_dark_moments_of_plain_water_is_none():
    assert dark_moments(darkness(np.full((20, 20), 170, np.uint8), 127.0)) is None
