"""Image geometry for the camera calibration: the pixel -> mm map from a checkerboard or a rim.

The map is hal.CameraCalibration's similarity,

    p = t + a q,   p = u + j v (pixels),  q = x + j y (mm),  a = s exp(j theta),

so scale s = |a| px/mm, rotation theta = arg a, origin (u0, v0) = t. Writing both sides as
complex numbers makes the least-squares fit closed-form (Umeyama without reflection):

    a = sum (p_k - p_mean) conj(q_k - q_mean) / sum |q_k - q_mean|^2,   t = p_mean - a q_mean.

Checkerboard: OpenCV finds the inner corners; their world positions are the grid, centred
on the board (the board's centre is the world origin unless an origin pixel is given). The
grid's labelling is ambiguous by the board's symmetry (a half turn, a quarter turn for a
square grid, and a mirror), so the world axes are taken as the board axes nearest the
image axes. Lens distortion (radial k1 of OpenCV's model about the image centre; the model
hal.CameraCalibration applies) comes from
cv2.calibrateCamera on that one view with the focal length fixed: a fronto-parallel plane
can not separate the focal length from the distance (the distortion in pixels, which is what
matters, does not depend on that choice), and from one view k2 only trades off against k1,
so it stays 0.

Dish rim: the dish's circular edge of known diameter D gives the origin (its centre) and the
scale (2 r / D); a circle says nothing about rotation. A Hough transform finds the circle
roughly; then the edge is located to a fraction of a pixel along 720 rays (the gradient's
peak, parabola-interpolated) and a circle is fitted to those points (algebraic fit, then
Gauss-Newton on the geometric distance, outliers dropped at 3 robust sigmas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from hal import CameraCalibration


@dataclass(frozen=True)
class SimilarityFit:
    """A fitted map and how well the points agree with it (pixels)."""

    calibration: CameraCalibration
    rms_px: float
    max_px: float
    n_points: int


def fit_similarity(world_mm: np.ndarray, image_px: np.ndarray) -> SimilarityFit:
    """Least-squares similarity image = t + a world (see the module docstring)."""
    q = world_mm[:, 0] + 1j * world_mm[:, 1]
    p = image_px[:, 0] + 1j * image_px[:, 1]
    qm, pm = q.mean(), p.mean()
    dq = q - qm
    # a = sum (p - p_mean) conj(q - q_mean) / sum |q - q_mean|^2
    a = np.sum((p - pm) * np.conj(dq)) / np.sum(np.abs(dq) ** 2)
    t = pm - a * qm
    res = np.abs(p - (t + a * q))
    cal = CameraCalibration(
        px_per_mm=float(abs(a)),
        u0_px=float(t.real),
        v0_px=float(t.imag),
        rotation_rad=float(np.angle(a)),
    )
    return SimilarityFit(cal, float(np.sqrt(np.mean(res**2))), float(res.max()), len(q))


# ---- checkerboard -----------------------------------------------------------------------------


@dataclass(frozen=True)
class LensModel:
    """OpenCV's radial model about (cx, cy) with focal length f (fixed, not fitted)."""

    f_px: float
    cx_px: float
    cy_px: float
    k1: float
    k2: float

    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.f_px, 0, self.cx_px], [0, self.f_px, self.cy_px], [0, 0, 1.0]])

    def dist_coeffs(self) -> np.ndarray:
        return np.array([self.k1, self.k2, 0.0, 0.0, 0.0])

    def undistort_px(self, pts_px: np.ndarray) -> np.ndarray:
        """Pixel positions as an ideal (distortion-free) lens with the same f would see them."""
        k = self.camera_matrix()
        src = pts_px.reshape(-1, 1, 2).astype(np.float64)
        return cv2.undistortPoints(src, k, self.dist_coeffs(), P=k).reshape(-1, 2)


@dataclass(frozen=True)
class CheckerboardResult:
    fit: SimilarityFit  # on the corners as seen (an ideal lens assumed)
    lens: LensModel | None
    # on the corners with the lens model removed; its calibration carries the lens model, so
    # it maps the pixels the camera sees (what tools.calibrate_camera writes)
    fit_undistorted: SimilarityFit | None
    corners_px: np.ndarray
    grid_mm: np.ndarray | None = None  # the corners' board positions, as fitted (centred)


def find_corners(image: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """Inner corners (rows * cols, 2) px, row by row, to a fraction of a pixel; or None."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ok, corners = cv2.findChessboardCornersSB(
        gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
    )
    if not ok:
        ok, corners = cv2.findChessboardCorners(
            gray, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not ok:
            return None
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(np.float64)


def board_grid_mm(cols: int, rows: int, square_mm: float) -> np.ndarray:
    """World positions of the inner corners (rows * cols, 2), centred on the board."""
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    x = (j.ravel() - 0.5 * (cols - 1)) * square_mm
    y = (i.ravel() - 0.5 * (rows - 1)) * square_mm
    return np.stack([x, y], axis=1)


def _orient_grid(grid_mm: np.ndarray, corners_px: np.ndarray, square: bool) -> np.ndarray:
    """The labelling of the grid whose axes are nearest the image axes (see the docstring)."""
    best = None
    turns = (0, 1, 2, 3) if square else (0, 2)
    for mirror in (False, True):
        g = grid_mm * np.array([1.0, -1.0]) if mirror else grid_mm
        for k in turns:  # q -> j^k q: the board's symmetries
            q = (g[:, 0] + 1j * g[:, 1]) * (1j**k)
            cand = np.stack([q.real, q.imag], axis=1)
            f = fit_similarity(cand, corners_px)
            key = (round(f.rms_px, 6), abs(f.calibration.rotation_rad))
            if best is None or key < best[0]:
                best = (key, cand)
    assert best is not None
    return best[1]


def calibrate_checkerboard(
    image: np.ndarray,
    cols: int,
    rows: int,
    square_mm: float,
    origin_px: tuple[float, float] | None = None,
    focal_px: float | None = None,
    lens: bool = True,
) -> CheckerboardResult:
    """The map from one image of a checkerboard (cols x rows inner corners, square_mm).

    origin_px: the pixel of the world origin (e.g. the dish centre found by the rim), else
    the board's centre. focal_px: lens focal length / pixel pitch for the distortion model
    (default 2 x image width, a typical lens for the field of view)."""
    corners = find_corners(image, cols, rows)
    if corners is None:
        raise ValueError(f"no {cols} x {rows} checkerboard (inner corners) found in the image")
    grid = _orient_grid(board_grid_mm(cols, rows, square_mm), corners, cols == rows)
    fit = _with_origin(fit_similarity(grid, corners), origin_px)
    model = fit_u = None
    if lens:
        h, w = image.shape[:2]
        model = _fit_lens(grid, corners, (w, h), focal_px or 2.0 * w)
        # a given origin is a pixel as the camera sees it: the similarity needs it ideal
        o = None if origin_px is None else tuple(model.undistort_px(np.array([origin_px]))[0])
        fit_u = _with_origin(fit_similarity(grid, model.undistort_px(corners)), o)
        fit_u = SimilarityFit(
            replace(
                fit_u.calibration,
                lens_f_px=model.f_px,
                lens_cx_px=model.cx_px,
                lens_cy_px=model.cy_px,
                lens_k1=model.k1,
            ),
            fit_u.rms_px,
            fit_u.max_px,
            fit_u.n_points,
        )
    return CheckerboardResult(fit, model, fit_u, corners, grid)


def _with_origin(fit: SimilarityFit, origin_px: tuple[float, float] | None) -> SimilarityFit:
    if origin_px is None:
        return fit
    c = fit.calibration
    cal = replace(c, u0_px=float(origin_px[0]), v0_px=float(origin_px[1]))
    return SimilarityFit(cal, fit.rms_px, fit.max_px, fit.n_points)


def _fit_lens(
    grid_mm: np.ndarray, corners_px: np.ndarray, size: tuple[int, int], f_px: float
) -> LensModel:
    w, h = size
    cx, cy = 0.5 * (w - 1), 0.5 * (h - 1)
    k0 = np.array([[f_px, 0, cx], [0, f_px, cy], [0, 0, 1.0]])
    obj = np.hstack([grid_mm, np.zeros((len(grid_mm), 1))]).astype(np.float32)
    img = corners_px.astype(np.float32).reshape(-1, 1, 2)
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_FIX_FOCAL_LENGTH
        | cv2.CALIB_FIX_PRINCIPAL_POINT
        | cv2.CALIB_FIX_ASPECT_RATIO
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K2  # one view: k1 and k2 trade off against each other, keep k1
        | cv2.CALIB_FIX_K3
    )
    _, k, dist, _, _ = cv2.calibrateCamera([obj], [img], (w, h), k0, np.zeros(5), flags=flags)
    return LensModel(
        float(k[0, 0]),
        float(k[0, 2]),
        float(k[1, 2]),
        float(dist.ravel()[0]),
        float(dist.ravel()[1]),
    )


# ---- dish rim -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RimResult:
    fit: SimilarityFit  # origin and scale from the rim; rotation as given
    centre_px: tuple[float, float]
    radius_px: float
    rms_px: float  # edge points about the fitted circle
    n_points: int
    edge_px: np.ndarray | None = None  # the edge points the circle was fitted to (inliers)


def _coarse_circle(gray: np.ndarray) -> tuple[float, float, float]:
    """The dominant large circle (Hough on a 1/4 image): (u, v, r) px."""
    h, w = gray.shape
    k = 4
    small = cv2.resize(gray, (w // k, h // k), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (5, 5), 1.5)
    lo, hi = int(0.15 * min(h, w) / k), int(0.75 * max(h, w) / k)
    circles = cv2.HoughCircles(
        small,
        cv2.HOUGH_GRADIENT,
        dp=1,
        minDist=max(h, w),
        param1=60,
        param2=20,
        minRadius=lo,
        maxRadius=hi,
    )
    if circles is None:
        raise ValueError("no dish rim (large circular edge) found in the image")
    u, v, r = circles[0, 0]
    return float(u) * k + 0.5 * (k - 1), float(v) * k + 0.5 * (k - 1), float(r) * k


def _edge_points(
    img: np.ndarray, u: float, v: float, r: float, band_px: float, edge: str
) -> np.ndarray:
    """Sub-pixel edge positions along 720 rays within r +- band_px: (n, 2) px."""
    h, w = img.shape
    th = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
    step = 0.25
    rr = np.arange(r - band_px, r + band_px + step, step)
    cu = (u + np.outer(np.cos(th), rr)).astype(np.float32)
    cv_ = (v + np.outer(np.sin(th), rr)).astype(np.float32)
    prof = cv2.remap(
        img, cu, cv_, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
    )
    grad = np.abs(np.gradient(prof, step, axis=1))
    inside = (cu >= 1) & (cu <= w - 2) & (cv_ >= 1) & (cv_ <= h - 2)
    grad[~inside | ~np.isfinite(grad)] = 0.0
    peak = grad.max(axis=1)
    strong = peak > 0.3 * np.median(peak[peak > 0]) if np.any(peak > 0) else peak > 0
    pts = []
    for k in np.flatnonzero(strong):
        g = grad[k]
        if edge == "strongest":
            i = int(np.argmax(g))
        else:  # innermost local maximum above half the ray's peak
            above = (g[1:-1] >= 0.5 * peak[k]) & (g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])
            idx = np.flatnonzero(above)
            if len(idx) == 0:
                continue
            i = int(idx[0]) + 1
        if i == 0 or i == len(g) - 1:
            continue
        # parabola through the peak and its neighbours: offset = (g- - g+) / (2 (g- - 2 g0 + g+))
        den = g[i - 1] - 2.0 * g[i] + g[i + 1]
        off = 0.5 * (g[i - 1] - g[i + 1]) / den if den < 0 else 0.0
        rk = rr[i] + off * step
        pts.append((u + rk * math.cos(th[k]), v + rk * math.sin(th[k])))
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def fit_circle(pts: np.ndarray) -> tuple[float, float, float, np.ndarray]:
    """Robust circle fit: (u, v, r, inlier mask)."""
    keep = np.ones(len(pts), bool)
    u = v = r = 0.0
    for _ in range(4):
        x, y = pts[keep, 0], pts[keep, 1]
        # algebraic (Kasa): x^2 + y^2 + D x + E y + F = 0, linear in D, E, F
        a = np.stack([x, y, np.ones_like(x)], axis=1)
        d, e, f = np.linalg.lstsq(a, -(x**2 + y**2), rcond=None)[0]
        u, v = -0.5 * d, -0.5 * e
        r = math.sqrt(max(u * u + v * v - f, 0.0))
        for _ in range(10):  # Gauss-Newton on the geometric distance rho_k = |p_k - c| - r
            dx, dy = x - u, y - v
            dist = np.hypot(dx, dy)
            jac = np.stack([-dx / dist, -dy / dist, -np.ones_like(dist)], axis=1)
            delta = np.linalg.lstsq(jac, -(dist - r), rcond=None)[0]
            u, v, r = u + delta[0], v + delta[1], r + delta[2]
            if np.max(np.abs(delta)) < 1e-6:
                break
        res = np.hypot(pts[:, 0] - u, pts[:, 1] - v) - r
        sigma = 1.4826 * np.median(np.abs(res[keep]))
        new = np.abs(res) <= max(3.0 * sigma, 0.05)
        if np.array_equal(new, keep):
            break
        keep = new
    return float(u), float(v), float(r), keep


def calibrate_rim(
    image: np.ndarray,
    diameter_mm: float,
    rotation_rad: float = 0.0,
    edge: str = "inner",
    guess: tuple[float, float, float] | None = None,
) -> RimResult:
    """The map from one image of the dish rim of known diameter (see the module docstring).

    edge: "inner" = the innermost strong circular edge near the found circle (the dish's
    inner wall at the water line), "strongest" = the highest-contrast one. guess: (u, v, r)
    px to start from instead of the Hough transform."""
    if edge not in ("inner", "strongest"):
        raise ValueError(f"edge {edge!r}: inner or strongest")
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    u, v, r = guess if guess is not None else _coarse_circle(gray)
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    keep = np.zeros(0, bool)
    pts = np.zeros((0, 2))
    for band in (max(0.08 * r, 12.0), 6.0):  # wide first (Hough is coarse), then close
        pts = _edge_points(smooth, u, v, r, band, edge)
        if len(pts) < 20:
            raise ValueError(f"the rim's edge was found on only {len(pts)} rays")
        u, v, r, keep = fit_circle(pts)
    res = np.hypot(pts[keep, 0] - u, pts[keep, 1] - v) - r
    s = 2.0 * r / diameter_mm
    cal = CameraCalibration(px_per_mm=s, u0_px=u, v0_px=v, rotation_rad=rotation_rad)
    rms = float(np.sqrt(np.mean(res**2)))
    fit = SimilarityFit(cal, rms, float(np.abs(res).max()), int(keep.sum()))
    return RimResult(fit, (u, v), r, rms, int(keep.sum()), pts[keep])
