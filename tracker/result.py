"""What a tracker update returns (image frame, pixels)."""

from __future__ import annotations

from dataclasses import dataclass

from hal import CameraCalibration, Measurement, wrap_angle


@dataclass(frozen=True, slots=True)
class TrackResult:
    """One tracker update.

    center:            (x, y) px, sub-pixel; the best guess even when lost.
    bbox:              (x, y, w, h) px, axis-aligned box around the body at its heading.
    heading:           rad in the image frame (from +x towards +y), [-pi, pi), or None when the
                       image gave no heading (no elongated dark blob, or lost).
    score:             confidence in [0, 1]. MSFTM: N when the template match was accepted,
                       else sqrt(rho * max(N, 0)); MeanShift: rho. 0 when lost.
    lost:              both similarity measures stayed low for lost_frames frames.
    bhattacharyya:     rho of eq. (10) between target and candidate models at the result.
    ncc:               best matching degree N in the search window (NaN without matching).
    template_accepted: N > epsilon, so X_p replaced the mean-shift position.
    iterations:        mean-shift iterations (eq. 11) used this frame.
    ms_center:         (x, y) px where mean shift converged (X_k of the paper).
    """

    center: tuple[float, float]
    bbox: tuple[int, int, int, int]
    heading: float | None
    score: float
    lost: bool
    bhattacharyya: float
    ncc: float
    template_accepted: bool
    iterations: int
    ms_center: tuple[float, float]

    def to_measurement(self, t_ns: int, cal: CameraCalibration) -> Measurement:
        """This result in world millimetres through the camera map, stamped t_ns. RT-safe."""
        x_mm, y_mm = cal.to_mm(self.center[0], self.center[1])
        h = None
        if self.heading is not None:
            h = wrap_angle(cal.heading_to_mm(self.heading, self.center))
        return Measurement(t_ns, x_mm, y_mm, h, self.score, self.lost)
