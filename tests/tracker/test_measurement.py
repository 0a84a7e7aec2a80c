"""to_measurement: the one pixel -> mm and heading-branch step, shared by start-up and tick."""

from __future__ import annotations

import math

import pytest

from hal import CameraCalibration
from tracker.measurement import to_measurement
from tracker.result import TrackResult

CAM = CameraCalibration(px_per_mm=10.0, u0_px=640.0, v0_px=512.0, rotation_rad=0.3)


def result(center, heading, score=0.8, lost=False) -> TrackResult:
    box = (int(center[0]) - 35, int(center[1]) - 10, 70, 20)
    return TrackResult(center, box, heading, score, lost, 0.9, 0.8, True, 3, center)


def test_the_position_goes_through_the_camera_map_and_keeps_the_capture_time():
    m = to_measurement(result((700.0, 452.0), None), CAM, 0.0, 123_456)
    assert (m.x_mm, m.y_mm) == pytest.approx(CAM.to_mm(700.0, 452.0))
    assert m.t_ns == 123_456 and m.heading_rad is None
    assert m.score == pytest.approx(0.8) and m.lost is False


@pytest.mark.parametrize("prior_rad", [-3.0, -1.0, 0.0, 1.2, 2.9])
def test_the_heading_is_the_axis_branch_nearest_the_prior(prior_rad):
    center = (600.0, 500.0)
    axis_mm = CAM.heading_to_mm(0.4, center)
    m = to_measurement(result(center, 0.4), CAM, prior_rad, 0)
    # one of the two ends of the body's axis, in [-pi, pi), within 90 deg of the prior
    d = (m.heading_rad - axis_mm) % math.pi
    assert min(d, math.pi - d) == pytest.approx(0.0, abs=1e-9)
    assert -math.pi <= m.heading_rad < math.pi
    off = (m.heading_rad - prior_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(off) <= math.pi / 2 + 1e-12


def test_a_lost_result_stays_lost_with_its_best_guess():
    m = to_measurement(result((10.0, 20.0), None, score=0.0, lost=True), CAM, 0.0, 5)
    assert m.lost and m.score == 0.0
    assert (m.x_mm, m.y_mm) == pytest.approx(CAM.to_mm(10.0, 20.0))
