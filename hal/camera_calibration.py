"""Camera calibration: the map between image pixels and world millimetres.

World frame: x to the right, y down the image (so angles measured from +x towards +y read
the same in pixels and millimetres), origin at the dish centre. A world point maps to an
ideal (distortion-free) pixel by a similarity,

    (u', v') = (u0, v0) + s * Rot(rotation_rad) @ (x_mm, y_mm),   s = px_per_mm,

and the lens bends that to the pixel the camera sees by OpenCV's radial model about the
principal point (cx, cy), in coordinates normalised by the focal length f:

    (u, v) = (cx, cy) + f * (1 + k1 r^2) * p,   p = ((u', v') - (cx, cy)) / f,   r = |p|.

lens_f_px = 0 (the default, and the simulated bench) means no lens model: (u, v) = (u', v').
tools.calibrate_camera fits both from one view of a checkerboard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.params import param

_UNDISTORT_ITERATIONS = 12  # fixed point; each shrinks the error by ~2 |k1| r^2 (<< 1)
_HEADING_STEP_PX = 1.0  # the local direction of a heading through the lens, over 1 px


@dataclass(frozen=True)
class CameraCalibration:
    """[camera_map] in the config."""

    px_per_mm: float = param(10.0, "px/mm", 0.1, 1000.0, "image scale")
    u0_px: float = param(640.0, "px", -1e5, 1e5, "column of the world origin (ideal lens)")
    v0_px: float = param(512.0, "px", -1e5, 1e5, "row of the world origin (ideal lens)")
    rotation_rad: float = param(0.0, "rad", -math.pi, math.pi, "world -> image rotation")
    lens_f_px: float = param(
        0.0, "px", 0.0, 1e6, "lens model: focal length / pixel pitch (0: no lens distortion)"
    )
    lens_cx_px: float = param(639.5, "px", -1e5, 1e5, "lens model: principal point, column")
    lens_cy_px: float = param(511.5, "px", -1e5, 1e5, "lens model: principal point, row")
    lens_k1: float = param(0.0, "-", -1.0, 1.0, "lens model: radial distortion (OpenCV k1)")

    def __post_init__(self) -> None:
        if self.lens_k1 != 0.0 and self.lens_f_px <= 0.0:
            raise ValueError(
                f"camera_map: lens_k1 = {self.lens_k1} needs lens_f_px > 0 (the focal length "
                "the distortion is normalised by)"
            )
        # the rotation's cos and sin, for the per-tick maps (not fields: asdict, == and
        # repr see the parameters only)
        object.__setattr__(self, "_cos", math.cos(self.rotation_rad))
        object.__setattr__(self, "_sin", math.sin(self.rotation_rad))

    @property
    def has_lens(self) -> bool:
        return self.lens_f_px > 0.0 and self.lens_k1 != 0.0

    # ---- the lens -------------------------------------------------------------------------
    def distort_px(self, u_px: float, v_px: float) -> tuple[float, float]:
        """Ideal pixel -> the pixel the camera sees."""
        if not self.has_lens:
            return u_px, v_px
        f, cx, cy = self.lens_f_px, self.lens_cx_px, self.lens_cy_px
        x, y = (u_px - cx) / f, (v_px - cy) / f
        g = 1.0 + self.lens_k1 * (x * x + y * y)
        return cx + f * g * x, cy + f * g * y

    def undistort_px(self, u_px: float, v_px: float) -> tuple[float, float]:
        """The pixel the camera sees -> ideal pixel (the inverse of distort_px). RT-safe."""
        if not self.has_lens:
            return u_px, v_px
        f, cx, cy, k1 = self.lens_f_px, self.lens_cx_px, self.lens_cy_px, self.lens_k1
        xd, yd = (u_px - cx) / f, (v_px - cy) / f
        x, y = xd, yd
        for _ in range(_UNDISTORT_ITERATIONS):  # x = x_d / (1 + k1 |x|^2)
            g = 1.0 + k1 * (x * x + y * y)
            x, y = xd / g, yd / g
        return cx + f * x, cy + f * y

    # ---- world <-> image ------------------------------------------------------------------
    def to_px(self, x_mm: float, y_mm: float) -> tuple[float, float]:
        """World mm -> the pixel the camera sees. RT-safe."""
        c, s = self._cos, self._sin
        k = self.px_per_mm
        u = self.u0_px + k * (c * x_mm - s * y_mm)
        v = self.v0_px + k * (s * x_mm + c * y_mm)
        return self.distort_px(u, v)

    def to_mm(self, u_px: float, v_px: float) -> tuple[float, float]:
        """The pixel the camera sees -> world mm. RT-safe."""
        u_px, v_px = self.undistort_px(u_px, v_px)
        c, s = self._cos, self._sin
        du, dv = (u_px - self.u0_px) / self.px_per_mm, (v_px - self.v0_px) / self.px_per_mm
        return (c * du + s * dv, -s * du + c * dv)

    def heading_to_mm(
        self, heading_px_rad: float, at_px: tuple[float, float] | None = None
    ) -> float:
        """An image-frame angle as a world-frame angle. Through a lens the answer depends on
        where in the image the direction is (at_px); without one, or without at_px, it is
        the rotation alone."""
        if not self.has_lens or at_px is None:
            return heading_px_rad - self.rotation_rad
        u, v = at_px
        x0, y0 = self.to_mm(u, v)
        x1, y1 = self.to_mm(
            u + _HEADING_STEP_PX * math.cos(heading_px_rad),
            v + _HEADING_STEP_PX * math.sin(heading_px_rad),
        )
        return math.atan2(y1 - y0, x1 - x0)

    def heading_to_px(
        self, heading_mm_rad: float, at_mm: tuple[float, float] | None = None
    ) -> float:
        """A world-frame angle as an image-frame angle (at world point at_mm, see above)."""
        if not self.has_lens or at_mm is None:
            return heading_mm_rad + self.rotation_rad
        x, y = at_mm
        step_mm = _HEADING_STEP_PX / self.px_per_mm
        u0, v0 = self.to_px(x, y)
        u1, v1 = self.to_px(
            x + step_mm * math.cos(heading_mm_rad), y + step_mm * math.sin(heading_mm_rad)
        )
        return math.atan2(v1 - v0, u1 - u0)
