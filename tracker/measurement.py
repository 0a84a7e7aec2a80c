"""From a tracker update (pixels) to a measurement (world millimetres): the one place where
the camera map and the heading branch are applied, for start-up and for every tick alike."""

from __future__ import annotations

from hal import CameraCalibration, Measurement
from tracker.heading import resolve_heading
from tracker.result import TrackResult


def to_measurement(
    result: TrackResult, camera_map: CameraCalibration, prior_heading_rad: float, t_ns: int
) -> Measurement:
    """result through camera_map, stamped t_ns (the frame's capture time). Pure, RT-safe.

    The body is symmetric end to end: the image gives only its axis, so the heading is the
    branch (axis or axis + pi) nearest prior_heading_rad, the filter's heading or, before the
    filter exists, the path's start heading. heading_rad is None when the image gave none."""
    u_px, v_px = result.center
    x_mm, y_mm = camera_map.to_mm(u_px, v_px)
    h = None
    if result.heading is not None:
        axis_rad = camera_map.heading_to_mm(result.heading, result.center)
        h = resolve_heading(axis_rad, prior_heading_rad)
    return Measurement(t_ns, x_mm, y_mm, h, float(result.score), bool(result.lost))
