"""The image tools.calibrate_camera writes beside its output, so its fit can be checked by eye.

Checkerboard: every detected inner corner (green ring), where the written map puts that
corner (the board's own grid through the map, lens model included) and the residual between
the two, magnified (red line), the board's first corner (its labelling's origin, yellow).
Rim: the edge points the circle was fitted to (green), the fitted circle (red) and its
centre. Both: the world axes the map defines (x magenta, y cyan, 10 mm long, from the world
origin), and below the image (which is left uncovered) a strip with the fit's figures and
magnified views: the four corners with the largest residuals, or the rim at four places.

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
LOUPES = 4  # magnified views below the image
LOUPE_GAIN = 6  # loupe px per image px
LOUPE_HALF_PX = 12  # a loupe shows 25 x 25 image px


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


def _loupe(raw: np.ndarray, at_px, gain: int, half: int, draw) -> np.ndarray:
    """A (2 half + 1)^2 px crop of the undrawn image about at_px, each pixel gain x gain
    (nearest: the pixels stay visible), with draw(loupe, to_loupe) adding the fit at that
    scale; to_loupe maps image px -> loupe px (OpenCV's pixel centres at integers)."""
    cu, cv_ = round(float(at_px[0])), round(float(at_px[1]))
    h, w = raw.shape[:2]
    pad = cv2.copyMakeBorder(raw, half, half, half, half, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    crop = pad[cv_ : cv_ + 2 * half + 1, cu : cu + 2 * half + 1]
    big = cv2.resize(crop, None, fx=gain, fy=gain, interpolation=cv2.INTER_NEAREST)

    def to_loupe(p) -> np.ndarray:
        return (np.asarray(p, dtype=np.float64) - (cu - half, cv_ - half)) * gain + 0.5 * (gain - 1)

    draw(big, to_loupe)
    cv2.rectangle(big, (0, 0), (big.shape[1] - 1, big.shape[0] - 1), WHITE, 1)
    return big


def _sub(p) -> tuple[int, int]:
    """A point for OpenCV's shift = 4 (1/16 px) drawing."""
    return round(float(p[0]) * 16), round(float(p[1]) * 16)


def _compose(img: np.ndarray, lines: list[str], loupes: list[tuple[str, np.ndarray]], k: float):
    """The drawn image with a strip below it: the caption, then the magnified views (the
    image itself is not covered anywhere)."""
    fs = max(0.45, 0.5 * k)
    step = round(22 * fs / 0.5)
    text_h = step * len(lines) + round(10 * k)
    lh = max((lp.shape[0] for _, lp in loupes), default=0)
    strip = np.full((text_h + lh + step + round(10 * k), img.shape[1], 3), 30, np.uint8)
    y = step - round(4 * k)
    for text in lines:
        cv2.putText(
            strip, text, (round(8 * k), y), cv2.FONT_HERSHEY_SIMPLEX, fs, WHITE, 1, cv2.LINE_AA
        )
        y += step
    x = round(8 * k)
    for label, lp in loupes:
        if x + lp.shape[1] > strip.shape[1]:
            break  # a narrow image shows the loupes that fit
        lf = 0.85 * fs  # shrunk until the label fits over its loupe
        (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, lf, 1)
        lf *= min(1.0, (lp.shape[1] - 4) / tw)
        org = (x, text_h + step - round(6 * k))
        cv2.putText(strip, label, org, cv2.FONT_HERSHEY_SIMPLEX, lf, WHITE, 1, cv2.LINE_AA)
        strip[text_h + step : text_h + step + lp.shape[0], x : x + lp.shape[1]] = lp
        x += lp.shape[1] + round(16 * k)
    return np.vstack([img, strip])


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
    raw = img.copy()
    k = _scale(img)
    corners = result.corners_px
    pred = predicted_corners_px(cal, result.grid_mm, corners)
    res = np.hypot(*(corners - pred).T)
    loupes = []
    worst = np.argsort(res)[::-1][:LOUPES]
    for i in worst:

        def draw(big, to, c=corners[i], p=pred[i]):
            g = LOUPE_GAIN
            cv2.circle(big, _sub(to(c)), 16 * g, GREEN, 1, cv2.LINE_AA, 4)
            a, b = to(p), to(c)
            cv2.drawMarker(big, _pt(a), RED, cv2.MARKER_CROSS, 2 * g, 1, cv2.LINE_AA)
            cv2.line(big, _sub(a), _sub(b), RED, 1, cv2.LINE_AA, 4)

        label = f"corner {i}: {res[i]:.3f} px (x{LOUPE_GAIN})"
        loupes.append((label, _loupe(raw, corners[i], LOUPE_GAIN, LOUPE_HALF_PX, draw)))
    for c, p in zip(corners, pred, strict=True):
        end = p + RESIDUAL_GAIN * (c - p)
        cv2.line(img, _pt(p), _pt(end), RED, max(1, round(k)), cv2.LINE_AA)
        cv2.circle(img, _pt(c), round(max(5.0, 7 * k)), GREEN, max(1, round(k)), cv2.LINE_AA)
    cv2.circle(img, _pt(corners[0]), round(max(8.0, 10 * k)), YELLOW, 1 + round(k), cv2.LINE_AA)
    _axes(img, cal, k)
    lines = [
        f"tools.calibrate_camera: {what}",
        f"{len(corners)} corners (green), the map's corners and residuals x{RESIDUAL_GAIN:g} "
        f"(red): rms {np.sqrt(np.mean(res**2)):.3f} px, max {res.max():.3f} px",
        f"{cal.px_per_mm:.4f} px/mm, origin ({cal.u0_px:.1f}, {cal.v0_px:.1f}) px, "
        f"rotation {np.degrees(cal.rotation_rad):.3f} deg"
        + (f", lens k1 {cal.lens_k1:.4g}" if cal.has_lens else ""),
        "below: the largest residuals, pixels magnified (red cross: the map's corner)",
    ]
    return _compose(img, lines, loupes, k)


def rim_overlay(image: np.ndarray, result, cal: CameraCalibration, what: str) -> np.ndarray:
    """The overlay (BGR) of a tools.camera_geometry.RimResult and its map."""
    img = _bgr(image)
    raw = img.copy()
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
    loupes = []
    r = result.radius_px
    for name, deg in (("right", 0.0), ("bottom", 90.0), ("left", 180.0), ("top", 270.0)):
        th = np.radians(deg)
        at = (u + r * np.cos(th), v + r * np.sin(th))

        def draw(big, to, th=th):
            g = LOUPE_GAIN
            arc = th + np.linspace(-0.2, 0.2, 200)  # the circle through the view
            ring = np.column_stack([u + r * np.cos(arc), v + r * np.sin(arc)])
            cv2.polylines(
                big, [np.array([_sub(to(p)) for p in ring])], False, RED, 1, cv2.LINE_AA, 4
            )
            for p in pts:
                q = to(p)
                if 0 <= q[0] < big.shape[1] and 0 <= q[1] < big.shape[0]:
                    cv2.circle(big, _sub(q), 16 * max(1, g // 3), GREEN, -1, cv2.LINE_AA, 4)

        label = f"{name} of the rim (x{LOUPE_GAIN})"
        loupes.append((label, _loupe(raw, at, LOUPE_GAIN, LOUPE_HALF_PX, draw)))
    lines = [
        f"tools.calibrate_camera: {what}",
        f"{result.n_points} edge points (green), circle (red): r = {result.radius_px:.2f} px, "
        f"rms {result.rms_px:.3f} px",
        f"{cal.px_per_mm:.4f} px/mm, centre ({u:.1f}, {v:.1f}) px = world origin",
        "below: the rim at four places, pixels magnified",
    ]
    img = _compose(img, lines, loupes, k)
    return img


def write_overlay(path: str | Path, img: np.ndarray) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"cannot write {p}")
    return p
