"""The image tools.calibrate_camera writes beside its output, so its fit can be checked by eye.

Checkerboard: every detected inner corner (green ring), where the written map puts that
corner (the board's own grid through the map, lens model included) and the residual between
the two, magnified (red line), the board's first corner (its labelling's origin, yellow).
Rim: the edge points the circle was fitted to (green), the fitted circle (red) and its
centre. Both: the world axes the map defines (x magenta, y cyan, 10 mm long, from the world
origin) and a caption with the fit's figures on a dark band.

Drawn with OpenCV on a colour copy of the image at full resolution (a pixel's error must be
visible). Not RT-safe."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hal import CameraCalibration

# BGR; the world axes in colours of their own, apart from the fit's green and red
GREEN, RED, YELLOW, WHITE = (60, 200, 60), (40, 40, 230), (0, 220, 255), (255, 255, 255)
MAGENTA, CYAN = (230, 60, 230), (230, 200, 0)
AXIS_MM = 10.0
RESIDUAL_GAIN = 50.0  # residual lines drawn 50x their length


def _bgr(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()


def _pt(p) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _scale(img: np.ndarray) -> float:
    """Line and text size for this image (1 at 1280 px wide)."""
    return max(0.5, max(img.shape[:2]) / 1280.0)


def _axes(img: np.ndarray, cal: CameraCalibration, k: float) -> None:
    o = cal.to_px(0.0, 0.0)
    for (x, y), c, name in (((AXIS_MM, 0.0), MAGENTA, "x"), ((0.0, AXIS_MM), CYAN, "y")):
        tip = cal.to_px(x, y)
        cv2.arrowedLine(img, _pt(o), _pt(tip), c, max(1, round(2 * k)), cv2.LINE_AA, tipLength=0.2)
        cv2.putText(
            img,
            f"{name} {AXIS_MM:g} mm",
            _pt((tip[0] + 6 * k, tip[1] + 6 * k)),
            cv2.FONT_HERSHEY_SIMPLEX,
            max(0.42, 0.5 * k),
            c,
            max(1, round(k)),
            cv2.LINE_AA,
        )
    cv2.drawMarker(img, _pt(o), WHITE, cv2.MARKER_CROSS, round(14 * k), max(1, round(k)))


def _caption(img: np.ndarray, lines: list[str], k: float) -> None:
    """White text on a darkened band across the top (readable on any image)."""
    fs = max(0.45, 0.55 * k)
    step = round(24 * fs / 0.55)
    band = img[: step * len(lines) + round(8 * k)]
    band[:] = (0.35 * band).astype(img.dtype)
    y = step - round(4 * k)
    for text in lines:
        cv2.putText(
            img, text, (round(8 * k), y), cv2.FONT_HERSHEY_SIMPLEX, fs, WHITE, 1, cv2.LINE_AA
        )
        y += step


def predicted_corners_px(cal: CameraCalibration, grid_mm: np.ndarray, corners_px: np.ndarray):
    """Where the map puts each corner of the board: the board's grid, moved as a whole to
    where the map says the board lies (a given origin shifts the world, not the board),
    through cal.to_px (lens included)."""
    seen = np.array([cal.to_mm(u, v) for u, v in corners_px])
    offset = (seen - grid_mm).mean(axis=0)
    return np.array([cal.to_px(x, y) for x, y in grid_mm + offset])


def checkerboard_overlay(image: np.ndarray, result, cal: CameraCalibration, what: str):
    """The overlay (BGR) of a tools.camera_geometry.CheckerboardResult and its written map."""
    img = _bgr(image)
    k = _scale(img)
    corners = result.corners_px
    pred = predicted_corners_px(cal, result.grid_mm, corners)
    res = np.hypot(*(corners - pred).T)
    for c, p in zip(corners, pred, strict=True):
        end = p + RESIDUAL_GAIN * (c - p)
        cv2.line(img, _pt(p), _pt(end), RED, max(1, round(k)), cv2.LINE_AA)
        cv2.circle(img, _pt(c), round(max(5.0, 7 * k)), GREEN, max(1, round(k)), cv2.LINE_AA)
    cv2.circle(img, _pt(corners[0]), round(max(8.0, 10 * k)), YELLOW, 1 + round(k), cv2.LINE_AA)
    _axes(img, cal, k)
    _caption(
        img,
        [
            f"tools.calibrate_camera: {what}",
            f"{len(corners)} corners (green), the map's corners and residuals x{RESIDUAL_GAIN:g} "
            f"(red): rms {np.sqrt(np.mean(res**2)):.3f} px, max {res.max():.3f} px",
            f"{cal.px_per_mm:.4f} px/mm, origin ({cal.u0_px:.1f}, {cal.v0_px:.1f}) px, "
            f"rotation {np.degrees(cal.rotation_rad):.3f} deg"
            + (f", lens k1 {cal.lens_k1:.4g}" if cal.has_lens else ""),
        ],
        k,
    )
    return img


def rim_overlay(image: np.ndarray, result, cal: CameraCalibration, what: str) -> np.ndarray:
    """The overlay (BGR) of a tools.camera_geometry.RimResult and its map."""
    img = _bgr(image)
    k = _scale(img)
    pts = result.edge_px if result.edge_px is not None else np.zeros((0, 2))
    for p in pts:
        cv2.circle(img, _pt(p), max(1, round(2 * k)), GREEN, -1, cv2.LINE_AA)
    u, v = result.centre_px
    # the circle to a tenth of a pixel: OpenCV's shift gives sub-pixel centres and radii
    sh = 4
    cv2.circle(
        img,
        (round(u * 16), round(v * 16)),
        round(result.radius_px * 16),
        RED,
        max(1, round(k)),
        cv2.LINE_AA,
        sh,
    )
    _axes(img, cal, k)
    _caption(
        img,
        [
            f"tools.calibrate_camera: {what}",
            f"{result.n_points} edge points (green), circle (red): r = {result.radius_px:.2f} px, "
            f"rms {result.rms_px:.3f} px",
            f"{cal.px_per_mm:.4f} px/mm, centre ({u:.1f}, {v:.1f}) px = world origin",
        ],
        k,
    )
    return img


def write_overlay(path: str | Path, img: np.ndarray) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"cannot write {p}")
    return p
