"""Extra scene features for challenge scenarios (render.SceneFeature implementations).

Pass them to SwimmerRenderer(features=...) or SimBench(features=...). Each draws in place on
the uint8 frame after the swimmer and before sensor noise, touching only its own ROI, and
scales its brightness with the illumination gain like the rest of the scene.

    Debris       dark floating specks drifting with the water (distractors)
    Occluder     a fixed opaque polygon (a wire, tweezers, the edge of a tool)
    MovingOccluder an opaque polygon carried along a pose track (tweezers following the
                 swimmer), present only while the track gives a pose
    MovingShadow a soft dark blob crossing the dish (a hand, a cloud of turbidity)
    ExtraBlur    defocus around the swimmer (Gaussian, ROI only)
    Glare        a soft bright specular patch crossing the dish (additive, saturating)
    BurnedInText a frame-time stamp and a scale bar burned into the image (microscope style)
    Twin         a second swimmer of the same look swimming straight past (a similar object)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from hal.camera_calibration import CameraCalibration

_SHIFT = 4  # fixed-point bits for sub-pixel OpenCV drawing
_ONE = 1 << _SHIFT


def _fx(v: float) -> int:
    return round(v * _ONE)


class Debris:
    """Dark specks at p_k + v t (mm), radius radius_mm, brightness gray (times the gain)."""

    def __init__(
        self,
        positions_mm: Sequence[tuple[float, float]],
        cal: CameraCalibration,
        radius_mm: float = 0.3,
        gray: float = 60.0,
        velocity_mm_s: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.positions_mm = tuple((float(x), float(y)) for x, y in positions_mm)
        self.cal = cal
        self.radius_px = radius_mm * cal.px_per_mm
        self.gray = gray
        self.velocity_mm_s = velocity_mm_s

    @staticmethod
    def scattered(
        rng: np.random.Generator,
        n: int,
        cal: CameraCalibration,
        within_mm: float,
        radius_mm: float = 0.3,
        gray: float = 60.0,
        velocity_mm_s: tuple[float, float] = (0.0, 0.0),
    ) -> Debris:
        """n specks uniformly over a disc of radius within_mm about the dish centre."""
        r = within_mm * np.sqrt(rng.random(n))
        a = rng.random(n) * 2.0 * math.pi
        pts = [
            (float(ri * math.cos(ai)), float(ri * math.sin(ai)))
            for ri, ai in zip(r, a, strict=True)
        ]
        return Debris(pts, cal, radius_mm, gray, velocity_mm_s)

    def positions_at(self, t_s: float) -> list[tuple[float, float]]:
        vx, vy = self.velocity_mm_s
        return [(x + vx * t_s, y + vy * t_s) for x, y in self.positions_mm]

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe for a few hundred specks (one anti-aliased cv2.circle each)."""
        g = int(min(255.0, max(0.0, self.gray * gain)))
        rad = max(1, _fx(self.radius_px))
        for x, y in self.positions_at(t_s):
            u, v = self.cal.to_px(x, y)
            cv2.circle(image, (_fx(u), _fx(v)), rad, g, -1, cv2.LINE_AA, _SHIFT)


class Occluder:
    """A fixed opaque polygon (vertices in mm) of brightness gray (times the gain)."""

    def __init__(
        self, vertices_mm: Sequence[tuple[float, float]], cal: CameraCalibration, gray: float = 30.0
    ) -> None:
        pts = [cal.to_px(x, y) for x, y in vertices_mm]
        self._pts = np.array([[_fx(u), _fx(v)] for u, v in pts], dtype=np.int32)
        self.gray = gray

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe."""
        g = int(min(255.0, max(0.0, self.gray * gain)))
        cv2.fillPoly(image, [self._pts], g, cv2.LINE_AA, _SHIFT)


class MovingOccluder:
    """An opaque polygon (vertices in mm, in its own frame) placed by pose_at(t_s).

    pose_at returns (x_mm, y_mm, angle_rad) of the polygon's frame in the world (x along
    angle_rad), or None while the occluder is out of view. A hand holding tweezers over the
    moving swimmer is a pose track that follows the swimmer."""

    def __init__(
        self,
        vertices_mm: Sequence[tuple[float, float]],
        pose_at: Callable[[float], tuple[float, float, float] | None],
        cal: CameraCalibration,
        gray: float = 30.0,
    ) -> None:
        self.vertices_mm = np.array(vertices_mm, dtype=np.float64)
        self.pose_at = pose_at
        self.cal = cal
        self.gray = gray

    def polygon_mm(self, t_s: float) -> np.ndarray | None:
        """World vertices (n x 2, mm) at t_s, or None when out of view."""
        pose = self.pose_at(t_s)
        if pose is None:
            return None
        x, y, a = pose
        c, s = math.cos(a), math.sin(a)
        v = self.vertices_mm
        return np.column_stack((x + c * v[:, 0] - s * v[:, 1], y + s * v[:, 0] + c * v[:, 1]))

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe (a handful of vertices)."""
        world = self.polygon_mm(t_s)
        if world is None:
            return
        pts = np.array(
            [[_fx(u), _fx(v)] for u, v in (self.cal.to_px(x, y) for x, y in world)],
            dtype=np.int32,
        )
        g = int(min(255.0, max(0.0, self.gray * gain)))
        cv2.fillPoly(image, [pts], g, cv2.LINE_AA, _SHIFT)


class MovingShadow:
    """A Gaussian shadow (std sigma_mm) centred at c0 + v t, dimming by `depth` at its centre."""

    def __init__(
        self,
        centre_mm: tuple[float, float],
        velocity_mm_s: tuple[float, float],
        cal: CameraCalibration,
        sigma_mm: float = 8.0,
        depth: float = 0.4,
    ) -> None:
        self.centre_mm = centre_mm
        self.velocity_mm_s = velocity_mm_s
        self.cal = cal
        self.sigma_px = sigma_mm * cal.px_per_mm
        self.depth = depth

    def centre_px_at(self, t_s: float) -> tuple[float, float]:
        (x, y), (vx, vy) = self.centre_mm, self.velocity_mm_s
        return self.cal.to_px(x + vx * t_s, y + vy * t_s)

    def _gaussian_roi(self, image: np.ndarray, t_s: float):
        """(the ROI of 6 sigma square around the centre at t_s, exp(-r^2 / (2 sigma^2)) over
        it as float32), or None when it lies outside the image. RT-safe."""
        h, w = image.shape[:2]
        cu, cv = self.centre_px_at(t_s)
        r = 3.0 * self.sigma_px
        u0, u1 = max(0, math.floor(cu - r)), min(w, math.ceil(cu + r) + 1)
        v0, v1 = max(0, math.floor(cv - r)), min(h, math.ceil(cv + r) + 1)
        if u1 <= u0 or v1 <= v0:
            return None
        k = np.float32(-0.5 / self.sigma_px**2)
        du = np.arange(u0, u1, dtype=np.float32)[None, :] - np.float32(cu)
        dv = np.arange(v0, v1, dtype=np.float32)[:, None] - np.float32(cv)
        return image[v0:v1, u0:u1], np.exp(k * (du * du + dv * dv))

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe (one float ROI of 6 sigma square)."""
        got = self._gaussian_roi(image, t_s)
        if got is None:
            return
        roi, g = got
        # I *= 1 - depth exp(-r^2 / (2 sigma^2))
        m = np.float32(1.0) - np.float32(self.depth) * g
        roi[...] = np.clip(roi * m + np.float32(0.5), 0.0, 255.0).astype(np.uint8)


class ExtraBlur:
    """Defocus: a Gaussian blur of std sigma_px over the swimmer's box plus 4 sigma."""

    def __init__(self, sigma_px: float = 2.0) -> None:
        self.sigma_px = sigma_px

    def apply(
        self,
        image: np.ndarray,
        t_s: float,
        gain: float,
        body_bbox_px: tuple[float, float, float, float],
    ) -> None:
        """RT-safe (ROI only)."""
        h, w = image.shape[:2]
        m = 4.0 * self.sigma_px
        u0, v0, u1, v1 = body_bbox_px
        u0, v0 = max(0, math.floor(u0 - m)), max(0, math.floor(v0 - m))
        u1, v1 = min(w, math.ceil(u1 + m) + 1), min(h, math.ceil(v1 + m) + 1)
        if u1 <= u0 or v1 <= v0:
            return
        roi = image[v0:v1, u0:u1]
        roi[...] = cv2.GaussianBlur(roi, (0, 0), self.sigma_px, borderType=cv2.BORDER_REPLICATE)


class Glare(MovingShadow):
    """A Gaussian specular patch (std sigma_mm) at c0 + v t adding up to `add_gray` (times
    the gain) at its centre, saturating at white: reflections of the lamp on the water."""

    def __init__(
        self,
        centre_mm: tuple[float, float],
        velocity_mm_s: tuple[float, float],
        cal: CameraCalibration,
        sigma_mm: float = 2.5,
        add_gray: float = 120.0,
    ) -> None:
        super().__init__(centre_mm, velocity_mm_s, cal, sigma_mm, 0.0)
        self.add_gray = add_gray

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe (one float ROI of 6 sigma square)."""
        got = self._gaussian_roi(image, t_s)
        if got is None:
            return
        roi, g = got
        # I += add gain exp(-r^2 / (2 sigma^2)), clipped at 255
        a = np.float32(self.add_gray * gain) * g
        roi[...] = np.clip(roi + a + np.float32(0.5), 0.0, 255.0).astype(np.uint8)


class BurnedInText:
    """A time stamp ("t = 1.23 s", top left) and a scale bar with its label (bottom right)
    burned into the frame in `gray`, as microscope cameras and lab recordings have them."""

    def __init__(
        self, cal: CameraCalibration, bar_mm: float = 5.0, gray: float = 255.0, scale: float = 1.2
    ) -> None:
        self.bar_px = round(bar_mm * cal.px_per_mm)
        self.bar_label = f"{bar_mm:g} mm"
        self.gray = float(gray)
        self.scale = scale

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe (OpenCV text and one rectangle)."""
        h, w = image.shape[:2]
        font, th = cv2.FONT_HERSHEY_SIMPLEX, 2
        cv2.putText(image, f"t = {t_s:6.2f} s", (20, 45), font, self.scale, self.gray, th,
                    cv2.LINE_AA)  # fmt: skip
        x1, y1 = w - 30, h - 30
        cv2.rectangle(image, (x1 - self.bar_px, y1 - 8), (x1, y1), self.gray, -1)
        cv2.putText(image, self.bar_label, (x1 - self.bar_px, y1 - 20), font, self.scale,
                    self.gray, th, cv2.LINE_AA)  # fmt: skip


class Twin:
    """A second swimmer like the first (two blocks of body_gray joined by joint_gray, times
    the gain) at c0 + v t (mm), its axis along its motion: a similar object passing by."""

    def __init__(
        self,
        centre_mm: tuple[float, float],
        velocity_mm_s: tuple[float, float],
        cal: CameraCalibration,
        block_length_mm: float = 3.0,
        joint_length_mm: float = 1.0,
        width_mm: float = 2.0,
        body_gray: float = 50.0,
        joint_gray: float = 110.0,
    ) -> None:
        self.centre_mm = centre_mm
        self.velocity_mm_s = velocity_mm_s
        self.cal = cal
        self.heading_rad = math.atan2(velocity_mm_s[1], velocity_mm_s[0])
        hj, hb, hw = 0.5 * joint_length_mm, block_length_mm, 0.5 * width_mm
        # (from, to) along the axis, mm: the two blocks and the joint between them
        self._parts = (((-hj - hb, -hj), body_gray), ((hj, hj + hb), body_gray),
                       ((-hj, hj), joint_gray))  # fmt: skip
        self._hw = hw

    def centre_at(self, t_s: float) -> tuple[float, float]:
        (x, y), (vx, vy) = self.centre_mm, self.velocity_mm_s
        return x + vx * t_s, y + vy * t_s

    def apply(self, image: np.ndarray, t_s: float, gain: float, body_bbox_px: object) -> None:
        """RT-safe (three anti-aliased polygons)."""
        x, y = self.centre_at(t_s)
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        hw = self._hw
        for (a0, a1), gray in self._parts:
            corners = ((a0, -hw), (a1, -hw), (a1, hw), (a0, hw))
            pts = [self.cal.to_px(x + c * u - s * v, y + s * u + c * v) for u, v in corners]
            poly = np.array([[_fx(u), _fx(v)] for u, v in pts], dtype=np.int32)
            g = int(min(255.0, max(0.0, gray * gain)))
            cv2.fillPoly(image, [poly], g, cv2.LINE_AA, _SHIFT)
