"""Synthetic top-view frames of the swimmer for the tracker tests (cv2 drawing, seeded noise).

1280 x 1024 Mono8 at 10 px/mm: light textured water (~170 gray) with vignetting and a dark
dish rim; the swimmer = two dark blocks (30 x 20 px, gray 50) joined by a lighter joint
(gray 110) whose apparent length changes as it bends; sensor noise, illumination gain,
slight motion blur. The body is drawn 4x supersampled and area-averaged, so its position
and angle are sub-pixel exact; the ground truth centre is the joint's midpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_SS = 4  # supersampling factor of the body drawing


@dataclass(frozen=True)
class Truth:
    """Ground truth of one frame (image frame, px and rad)."""

    x: float
    y: float
    heading: float
    joint_px: float
    gain: float
    visible: bool = True


class Scene:
    """Static background plus a renderer for the swimmer on it. All randomness from rng."""

    def __init__(
        self,
        rng: np.random.Generator,
        width: int = 1280,
        height: int = 1024,
        water_gray: float = 170.0,
        texture_gray: float = 6.0,
        vignetting: float = 0.25,
        rim_radius_px: float = 490.0,
        noise_sigma: float = 4.0,
        block_px: tuple[float, float] = (30.0, 20.0),
        block_gray: float = 50.0,
        joint_width_px: float = 14.0,
        joint_gray: float = 110.0,
    ) -> None:
        self.rng = rng
        self.size = (width, height)
        self.noise_sigma = noise_sigma
        self.block_px = block_px
        self.block_gray = block_gray
        self.joint_width_px = joint_width_px
        self.joint_gray = joint_gray
        self.water_gray = water_gray
        # texture: smoothed noise, a few gray levels of slow ripples
        tex = rng.standard_normal((height // 8, width // 8)).astype(np.float32)
        tex = cv2.resize(tex, (width, height), interpolation=cv2.INTER_CUBIC)
        tex = cv2.GaussianBlur(tex, (0, 0), 6.0)
        tex *= texture_gray / max(float(tex.std()), 1e-6)
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / ((width / 2) ** 2)
        bg = (water_gray + tex) * (1.0 - vignetting * r2)
        r = np.sqrt((xx - width / 2) ** 2 + (yy - height / 2) ** 2)
        bg = np.where(r > rim_radius_px, 45.0, bg)  # the dark dish rim
        bg = np.where(r > rim_radius_px + 25.0, 90.0, bg)  # the bench outside the dish
        self.background = bg.astype(np.float32)
        # an oversized noise field; each frame takes a random window of it
        self._noise = rng.standard_normal((height + 257, width + 263), dtype=np.float32)
        self._img: np.ndarray | None = None

    @property
    def body_length_px(self) -> float:
        return 2.0 * self.block_px[0] + 10.0

    def render(self, t: Truth, blur_px: float = 1.5) -> np.ndarray:
        """One noisy uint8 frame with the swimmer at t (absent when t.visible is False)."""
        width, height = self.size
        # one float frame reused from render to render (not returned): a new 5 MB array per
        # step costs its page faults; the same operations in the same order otherwise
        if self._img is None:
            self._img = np.empty_like(self.background)
        img = np.multiply(self.background, np.float32(t.gain), out=self._img)
        if t.visible:
            self._draw_body(img, t, blur_px)
        oy = int(self.rng.integers(0, self._noise.shape[0] - height))
        ox = int(self.rng.integers(0, self._noise.shape[1] - width))
        noise = self._noise[oy : oy + height, ox : ox + width]
        out = cv2.scaleAdd(noise, self.noise_sigma, img, dst=img)
        return cv2.convertScaleAbs(out)

    def _draw_body(self, img: np.ndarray, t: Truth, blur_px: float) -> None:
        bl, bw = self.block_px
        half = math.ceil(0.5 * math.hypot(2 * bl + t.joint_px, bw)) + 4
        ix, iy = math.floor(t.x), math.floor(t.y)
        n = 2 * half + 1
        cover = np.zeros((n * _SS, n * _SS), np.float32)
        gray = np.zeros_like(cover)
        c, s = math.cos(t.heading), math.sin(t.heading)
        # body centre in patch pixels, then in supersampled pixels (p -> 4 p + 1.5)
        pcx, pcy = t.x - ix + half, t.y - iy + half

        def rect(a0: float, a1: float, w: float) -> np.ndarray:
            pts = []
            for a, b in ((a0, -w / 2), (a1, -w / 2), (a1, w / 2), (a0, w / 2)):
                px, py = pcx + c * a - s * b, pcy + s * a + c * b
                pts.append(((_SS * px + 1.5) * 16, (_SS * py + 1.5) * 16))
            return np.round(np.array(pts)).astype(np.int32)

        j = 0.5 * t.joint_px
        joint = rect(-j - 1.0, j + 1.0, self.joint_width_px)  # overlaps the blocks a little
        blocks = (rect(j, j + bl, bw), rect(-j - bl, -j, bw))
        for poly, g in ((joint, self.joint_gray),) + tuple((b, self.block_gray) for b in blocks):
            cv2.fillConvexPoly(cover, poly, 1.0, cv2.LINE_8, 4)
            cv2.fillConvexPoly(gray, poly, float(g), cv2.LINE_8, 4)
        a = cv2.resize(cover, (n, n), interpolation=cv2.INTER_AREA)
        g = cv2.resize(gray, (n, n), interpolation=cv2.INTER_AREA)
        if blur_px > 0.0:
            # slight motion blur along the heading (the direction of travel)
            k = np.zeros((5, 5), np.float32)
            ln = max(blur_px, 1.0)
            for q in np.linspace(-0.5 * ln, 0.5 * ln, 9):
                k[round(2 + q * s), round(2 + q * c)] += 1.0
            k /= k.sum()
            a = cv2.filter2D(a, -1, k)
            g = cv2.filter2D(g, -1, k)
        x0, y0 = ix - half, iy - half
        win = img[y0 : y0 + n, x0 : x0 + n]
        # I = water (1 - coverage) + body gray * coverage, all under the same illumination
        win[:] = win * (1.0 - a) + g * np.float32(t.gain)


def swim(
    n_frames: int,
    fps: float,
    start: tuple[float, float] = (640.0, 512.0),
    heading0: float = 0.0,
    speed_px_s: float = 45.0,
    turn_rate_rad_s: float = 2.0 * math.pi / 4.0,
    wobble_px: float = 1.0,
    wobble_hz: float = 11.0,
    joint_px: tuple[float, float] = (10.0, 3.0),
    gain: tuple[float, float, float] = (1.0, 0.2, 0.25),
) -> list[Truth]:
    """Ground truth of a swimmer moving along its heading while turning at a constant rate,
    with a lateral wobble, a bending joint (mean, amplitude) and an illumination gain
    1 + amplitude sin(2 pi f t) (mean, amplitude, f_hz)."""
    out = []
    x, y, h = float(start[0]), float(start[1]), heading0
    dt = 1.0 / fps
    for i in range(n_frames):
        t = i * dt
        lat = wobble_px * math.sin(2.0 * math.pi * wobble_hz * t)
        out.append(
            Truth(
                x=x - math.sin(h) * lat,
                y=y + math.cos(h) * lat,
                heading=math.atan2(math.sin(h), math.cos(h)),
                joint_px=joint_px[0] + joint_px[1] * math.sin(2.0 * math.pi * wobble_hz * t),
                gain=gain[0] * (1.0 + gain[1] * math.sin(2.0 * math.pi * gain[2] * t)),
            )
        )
        x += speed_px_s * math.cos(h) * dt
        y += speed_px_s * math.sin(h) * dt
        h += turn_rate_rad_s * dt
    return out
