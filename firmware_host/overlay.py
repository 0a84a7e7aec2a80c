"""One overlay frame for a talk: the camera image with what the loop saw and wanted drawn on.

The same marks as the console's live view (firmware_host/console/static/view.js), in the
same colours: the path (blue), the trail of estimates so far (violet), the reference point
(amber ring), the tracker's box and the heading arrow (green; red box when lost), and one
line of text (sim time, state, phase, B, f). Everything comes from the tick's record (a row
of firmware_host.ticklog.RECORD_DTYPE) and the camera map (mm -> px), so a recorded run and
its ticks.csv show the same numbers.

Not RT-safe: drawn in the recorder process (firmware_host.recorder_process), never in the
loop's process.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_host.ticklog import IDX, PHASE_NAMES, STATE_NAMES
from hal import CameraCalibration

# BGR, as view.js draws them
PATH_BGR = (255, 140, 40)
TRAIL_BGR = (230, 90, 170)
REF_BGR = (0, 190, 255)
BOX_BGR = (60, 220, 60)
LOST_BGR = (40, 40, 230)
TEXT_BGR = (255, 255, 255)
ARROW_MM = 8.0  # the heading arrow's length: beyond the 7 mm body
_PATH_STEP_MM = 0.5  # the path drawn as a polyline at this spacing


def path_px(path, camera_map: CameraCalibration) -> np.ndarray:
    """The path as int32 image points (k, 1, 2) for cv2.polylines, every 0.5 mm."""
    n = max(2, math.ceil(path.length_mm / _PATH_STEP_MM) + 1)
    pts = [camera_map.to_px(*path.point_at(s)) for s in np.linspace(0.0, path.length_mm, n)]
    return np.round(np.array(pts)).astype(np.int32).reshape(-1, 1, 2)


class OverlayPainter:
    """Draws the overlay on successive frames; keeps the trail of estimates between them.
    `path_points_px`: the path as path_px() gives it (the loop computes it, the recorder
    process draws it)."""

    def __init__(self, path_points_px: np.ndarray, camera_map: CameraCalibration) -> None:
        import cv2  # the recording's own dependency (firmware_host.recording checks it)

        self._cv2 = cv2
        self.cam = camera_map
        self.path_px = np.asarray(path_points_px, np.int32).reshape(-1, 1, 2)
        self._trail: list[tuple[int, int]] = []

    def _px(self, x_mm: float, y_mm: float) -> tuple[int, int]:
        u, v = self.cam.to_px(x_mm, y_mm)
        return (round(u), round(v))

    def draw(self, image: np.ndarray, rec: np.ndarray) -> np.ndarray:
        """A BGR copy of the (Mono8 or BGR) image with the overlay of this record."""
        cv2 = self._cv2
        out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
        h_px = out.shape[0]
        thick = max(1, round(h_px / 400))
        cv2.polylines(out, [self.path_px], self.path_px.shape[0] > 2, PATH_BGR, thick)
        ex, ey, eh = rec[IDX["est_x_mm"]], rec[IDX["est_y_mm"]], rec[IDX["est_heading_deg"]]
        if math.isfinite(ex) and math.isfinite(ey):
            self._trail.append(self._px(ex, ey))
        if len(self._trail) > 1:
            trail = np.array(self._trail, dtype=np.int32).reshape(-1, 1, 2)
            cv2.polylines(out, [trail], False, TRAIL_BGR, thick)
        rx, ry = rec[IDX["ref_x_mm"]], rec[IDX["ref_y_mm"]]
        if math.isfinite(rx) and math.isfinite(ry):
            r_px = max(3, round(1.0 * self.cam.px_per_mm))  # a 1 mm ring
            cv2.circle(out, self._px(rx, ry), r_px, REF_BGR, thick, cv2.LINE_AA)
        box = [rec[IDX[k]] for k in ("box_u_px", "box_v_px", "box_w_px", "box_h_px")]
        lost = rec[IDX["lost"]] == 1.0
        if all(math.isfinite(b) for b in box):
            u, v, w, h = (round(b) for b in box)
            cv2.rectangle(out, (u, v), (u + w, v + h), LOST_BGR if lost else BOX_BGR, thick)
        if math.isfinite(ex) and math.isfinite(ey) and math.isfinite(eh):
            a = math.radians(eh)
            tip = self._px(ex + ARROW_MM * math.cos(a), ey + ARROW_MM * math.sin(a))
            cv2.arrowedLine(out, self._px(ex, ey), tip, BOX_BGR, thick, cv2.LINE_AA, 0, 0.3)
        scale = h_px / 900
        cv2.putText(
            out, status_text(rec), (round(8 * scale) + 4, round(28 * scale) + 8),
            cv2.FONT_HERSHEY_SIMPLEX, max(0.35, 0.8 * scale), TEXT_BGR, thick, cv2.LINE_AA,
        )  # fmt: skip
        return out


def status_text(rec: np.ndarray) -> str:
    """The overlay's text line: 't 12.34 s  RUNNING follow  B 60.0 G  f 11.0 Hz'."""

    def name(names: tuple[str, ...], v: float) -> str:
        return names[int(v)] if math.isfinite(v) and 0 <= v < len(names) else "-"

    t_s = rec[IDX["t_ns"]] / 1e9
    b, f = rec[IDX["b_gauss"]], rec[IDX["f_hz"]]
    state, phase = name(STATE_NAMES, rec[IDX["state"]]), name(PHASE_NAMES, rec[IDX["phase"]])
    return f"t {t_s:.2f} s  {state} {phase}  B {b:.1f} G  f {f:.1f} Hz"
