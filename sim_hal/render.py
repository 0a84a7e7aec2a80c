"""The synthetic top view: one Mono8 frame of the swimmer in the dish.

Usable on its own (a tracker benchmark renders scenarios with ground truth):

    r = SwimmerRenderer(SimCameraParams(), SwimmerParams(), CameraCalibration(), 50.0, rng)
    out = r.render(x_mm, y_mm, heading_rad, bend_phase_rad, t_s)   # out.image, out.bbox_px

The swimmer is two dark blocks (block_length x width) with a lighter joint between them. The
joint is seen shorter as it bends (sin^2 of the field's rotation angle: it bends most when
the field is vertical), and the whole body is seen shifted sideways by the wobble
(wobble_mm * field_scale * sin(angle)). Coverage is computed analytically per pixel (box
filter along and across the body axis), so edges are anti-aliased and the centroid is exact
to a small fraction of a pixel (sim_hal.body_coverage). Only a small ROI around the body is
touched. With
camera.outline_px > 0 the body is transparent (a hydrogel robot): only a rim that wide around
its outline is drawn, in body_gray, and the water shows through inside.

Frame = LUT(background, illumination gain) -> swimmer in the ROI (blur: coverage averaged over
poses across the exposure, at least blur_samples of them and <= 1 px apart) -> extra features
(hooks) -> sensor noise. The gained background is made once per step of a 1/512 gain grid and
shared by the frames in between (by cv2.convertScaleAbs at a step where it is the LUT, level for
level); without features the noise goes on over the whole frame in one pass from it, and the
swimmer's ROI is composited apart with the same noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from hal.camera_calibration import CameraCalibration
from sim_hal.body_coverage import BodyPose, blocks_coverage, helix_or_outline_coverage
from sim_hal.params import SimCameraParams, SwimmerParams
from sim_hal.scene import build_static_scene

_TWO_PI = 2.0 * math.pi
_ROI_MARGIN_PX = 2
_MAX_BLUR_SAMPLES = 64
_GAIN_STEPS = 512  # the background's illumination gain is held on a 1/512 grid
# every gray level at every position modulo 64 (a period of 257, 64 times): the probe on
# which a gain step's fast path is checked against its LUT, SIMD lanes included
_LEVEL_PROBE_U8 = np.tile(np.append(np.arange(256, dtype=np.uint8), np.uint8(0)), 64)


@dataclass(frozen=True, slots=True)
class Rendered:
    """One rendered frame and its ground truth in pixels.

    centre_px: drawn body centre (wobble included) at mid-exposure, (u, v).
    bbox_px:   (u_min, v_min, u_max, v_max) of the body outline over the exposure.
    gain:      illumination gain of this frame.
    size_px:   (length, width) of the body's outline as seen at mid-exposure (tilt and
               size_scale included).
    """

    image: np.ndarray
    centre_px: tuple[float, float]
    bbox_px: tuple[float, float, float, float]
    gain: float
    size_px: tuple[float, float] = (0.0, 0.0)


class SceneFeature(Protocol):
    """An extra scene element (debris, occluder, moving shadow, extra blur, ...).

    Called for every frame after the swimmer is drawn and before sensor noise; draws in place
    on the uint8 image. t_s is the capture time, gain the illumination gain, body_bbox_px the
    swimmer's box (so a feature can blur or occlude around it). Must be RT-safe."""

    def apply(
        self,
        image: np.ndarray,
        t_s: float,
        gain: float,
        body_bbox_px: tuple[float, float, float, float],
    ) -> None: ...


def _add_noise(src: np.ndarray, pos: np.ndarray, neg: np.ndarray, dst: np.ndarray) -> None:
    """dst = src + pos - neg, saturating at 0 and 255 (noise split in its positive and
    negative parts, uint8). RT-safe."""
    cv2.add(src, pos, dst=dst)
    cv2.subtract(dst, neg, dst=dst)


class SwimmerRenderer:
    """Renders frames of the swimmer at a given pose. Construction is not RT-safe (~0.1 s)."""

    def __init__(
        self,
        camera: SimCameraParams,
        swimmer: SwimmerParams,
        camera_cal: CameraCalibration,
        dish_radius_mm: float,
        rng: np.random.Generator,
        features: Sequence[SceneFeature] = (),
    ) -> None:
        self.p = camera
        self.sw = swimmer
        self.cal = camera_cal
        self.features = tuple(features)
        self.scene = build_static_scene(camera, camera_cal, dish_radius_mm, rng)
        self._rng = rng  # noise offsets when the caller gives none (standalone use)
        self._levels = np.arange(256, dtype=np.float32)
        k = camera_cal.px_per_mm
        self._hb_px = 0.5 * swimmer.block_length_mm * k
        self._hw_px = 0.5 * swimmer.width_mm * k
        self._hj0_px = 0.5 * swimmer.joint_length_mm * k
        self._k = k
        self._helix = camera.helix_pitch_mm > 0.0
        self._exposure_s = camera.exposure_ms * 1e-3
        self._taus_cache: dict[int, tuple[float, ...]] = {}
        self._gain_key = -1  # the gain step of _gained (the background at that gain)
        self._gained = self.scene.background_u8
        self._wrap_exact = False  # whether _gained + any noise stays within 0..255

    def __getstate__(self) -> dict:
        """Pickled (to a render process) without the gained background: it is remade there."""
        state = self.__dict__.copy()
        state["_gain_key"], state["_gained"] = -1, self.scene.background_u8
        return state

    def illumination_gain(self, t_s: float) -> float:
        """Slow illumination change: 1 + A sin(2 pi t / T). RT-safe."""
        p = self.p
        return 1.0 + p.illumination_amplitude * math.sin(_TWO_PI * t_s / p.illumination_period_s)

    def draw_noise_offset(self, rng: np.random.Generator) -> int:
        """A random start into the noise bank (0 when there is no noise)."""
        n = self.scene.noise_offsets
        return int(rng.integers(n)) if n > 0 else 0

    def _taus(self, sweep_px: float) -> tuple[float, ...]:
        """Sample times across the exposure: mid-points of n equal slices (a box filter)."""
        e_s = self._exposure_s
        if e_s <= 0.0:
            return (0.0,)
        n = min(_MAX_BLUR_SAMPLES, max(self.p.blur_samples, math.ceil(sweep_px) + 1))
        taus = self._taus_cache.get(n)
        if taus is None:
            taus = tuple(e_s * ((i + 0.5) / n - 0.5) for i in range(n))
            self._taus_cache[n] = taus
        return taus

    def _pose(
        self,
        x_mm: float,
        y_mm: float,
        heading_rad: float,
        phase_rad: float,
        field_scale: float,
        tilt_rad: float = 0.0,
        size_scale: float = 1.0,
    ) -> BodyPose:
        sw = self.sw
        sp = math.sin(phase_rad)
        w = sw.wobble_mm * field_scale * sp * size_scale
        # the wobble is sideways: along the body's normal (-sin, cos)
        cu, cv = self.cal.to_px(x_mm - w * math.sin(heading_rad), y_mm + w * math.cos(heading_rad))
        hd = self.cal.heading_to_px(heading_rad)
        c, s = math.cos(hd), math.sin(hd)
        # the axis tilted out of the image plane is seen shorter by cos(tilt); the size scale
        # is the magnification (focus, zoom)
        along = size_scale * abs(math.cos(tilt_rad))
        hw = self._hw_px * size_scale
        if self._helix:
            # a capsule of the body's length: an axis segment with round ends of radius hw
            hb = (2.0 * self._hb_px + self._hj0_px - self._hw_px) * along
            ex, ey = abs(c) * hb + hw, abs(s) * hb + hw
            return BodyPose(cu, cv, c, s, 0.0, ex, ey, hb, hw, abs(math.cos(tilt_rad)))
        bend = min(1.0, abs(field_scale)) * sp * sp
        hj = self._hj0_px * (1.0 - sw.bend_foreshortening * bend) * along
        hb = self._hb_px * along
        half_len = hj + 2.0 * hb
        ex = abs(c) * half_len + abs(s) * hw
        ey = abs(s) * half_len + abs(c) * hw
        return BodyPose(cu, cv, c, s, hj, ex, ey, hb, hw, 0.0)

    def render(
        self,
        x_mm: float,
        y_mm: float,
        heading_rad: float,
        bend_phase_rad: float,
        t_s: float,
        *,
        field_scale: float = 1.0,
        vx_mm_s: float = 0.0,
        vy_mm_s: float = 0.0,
        turn_rate_rad_s: float = 0.0,
        bend_rate_rad_s: float = 0.0,
        noise_offset: int | None = None,
        tilt_rad: float = 0.0,
        size_scale: float = 1.0,
        out: np.ndarray | None = None,
    ) -> Rendered:
        """Render the swimmer with its true (un-wobbled) centre at (x_mm, y_mm). RT-safe.

        bend_phase_rad is the field's rotation angle (0: horizontal along the heading);
        field_scale = B / reference_field_gauss scales wobble and bend. The rates move the
        body across the exposure (motion blur). noise_offset picks the noise slice (the
        camera draws it per capture so a frame does not depend on when it is read); None
        draws one from the renderer's own Generator. tilt_rad tilts the body's axis out of
        the image plane (pi/2: seen end-on, a helix is then a disk); size_scale magnifies the
        body alone (focus, zoom on the robot; the water is not rescaled). out: a C-contiguous
        uint8 H x W array to render into (a render process's shared slot: no copy), else a
        new one."""
        p = self.p
        g = self.illumination_gain(t_s)
        clean = self._background_at(g)
        h_img, w_img = clean.shape

        def pose_at(tau: float) -> BodyPose:
            return self._pose(
                x_mm + vx_mm_s * tau,
                y_mm + vy_mm_s * tau,
                heading_rad + turn_rate_rad_s * tau,
                bend_phase_rad + bend_rate_rad_s * tau,
                field_scale,
                tilt_rad,
                size_scale,
            )

        e_s = self._exposure_s
        # enough samples that consecutive ones are <= 1 px apart (at least blur_samples)
        sweep_px = e_s * (
            math.hypot(vx_mm_s, vy_mm_s) * self._k
            + abs(turn_rate_rad_s) * (self._hj0_px + 2.0 * self._hb_px)
        )
        poses = [pose_at(tau) for tau in self._taus(sweep_px)]
        mid = self._pose(x_mm, y_mm, heading_rad, bend_phase_rad, field_scale, tilt_rad, size_scale)
        ends = (pose_at(-0.5 * e_s), pose_at(0.5 * e_s)) if e_s > 0.0 else (mid,)
        outline = (*poses, *ends)
        bbox = (
            min(q.cu - q.ex for q in outline),
            min(q.cv - q.ey for q in outline),
            max(q.cu + q.ex for q in outline),
            max(q.cv + q.ey for q in outline),
        )
        u0 = max(0, math.floor(bbox[0]) - _ROI_MARGIN_PX)
        v0 = max(0, math.floor(bbox[1]) - _ROI_MARGIN_PX)
        u1 = min(w_img, math.ceil(bbox[2]) + _ROI_MARGIN_PX + 1)
        v1 = min(h_img, math.ceil(bbox[3]) + _ROI_MARGIN_PX + 1)
        body = u1 > u0 and v1 > v0
        sc = self.scene
        noisy = p.noise_sigma > 0.0
        if noisy:
            k = self.draw_noise_offset(self._rng) if noise_offset is None else noise_offset
            n = h_img * w_img
            pos = sc.noise_pos_u8[k : k + n].reshape(h_img, w_img)
            neg = sc.noise_neg_u8[k : k + n].reshape(h_img, w_img)
        if out is None:
            out = np.empty_like(clean)
        elif out.shape != clean.shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
            raise ValueError(f"render: out must be C-contiguous uint8 {clean.shape}")
        img = out
        if self.features:
            # features draw on the whole frame between the swimmer and the noise
            np.copyto(img, clean)
            if body:
                img[v0:v1, u0:u1] = self._body_patch(img, poses, u0, v0, u1, v1, g)
            for f in self.features:
                f.apply(img, t_s, g, bbox)
            if noisy:
                _add_noise(img, pos, neg, img)
        else:
            # the noise goes on over the whole frame in one pass, straight from the (cached)
            # gained background; the swimmer's ROI is composited on that background apart and
            # given the same slice of noise (the same pixels as drawing first and adding the
            # noise after)
            wrap = noisy and self._wrap_exact
            if wrap:
                # no pixel can saturate: the modular add is the saturating one, in one pass
                mod = sc.noise_mod_u8[k : k + n].reshape(h_img, w_img)
                np.add(clean, mod, out=img)
            elif noisy:
                _add_noise(clean, pos, neg, img)
            else:
                np.copyto(img, clean)
            if body:
                patch = self._body_patch(clean, poses, u0, v0, u1, v1, g)
                if wrap and self._noise_fits(int(patch.min()), int(patch.max())):
                    # the same in one pass, from the modular bank the frame has just read
                    # (the positive and negative banks' ROI rows are cold in the cache)
                    np.add(patch, mod[v0:v1, u0:u1], out=patch)
                elif noisy:
                    _add_noise(patch, pos[v0:v1, u0:u1], neg[v0:v1, u0:u1], patch)
                img[v0:v1, u0:u1] = patch
        if self._helix:
            seen = (2.0 * (mid.hb + mid.hw), 2.0 * mid.hw)
        else:
            seen = (2.0 * (mid.hj + 2.0 * mid.hb), 2.0 * mid.hw)
        return Rendered(img, (mid.cu, mid.cv), bbox, g, seen)

    def _background_at(self, g: float) -> np.ndarray:
        """The static scene at illumination gain g, read-only, shared by frames. RT-safe.

        The gain is held on a grid of 1/_GAIN_STEPS (at most 0.25 gray level from the exact
        gain at full scale, a sixteenth of the default noise sigma), so one LUT pass over the
        frame serves every frame until the slow illumination moves a step (every ~5 frames
        on average, 3 at the steepest, at 100 fps under the default 20 s, +-20 % sine): the
        LUT was ~0.35 ms of every frame."""
        key = round(g * _GAIN_STEPS)
        if key != self._gain_key:
            gq = np.float32(key / _GAIN_STEPS)
            lut = np.clip(self._levels * gq + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
            sc = self.scene
            alpha = key / _GAIN_STEPS
            if np.array_equal(
                cv2.convertScaleAbs(_LEVEL_PROBE_U8, alpha=alpha), cv2.LUT(_LEVEL_PROBE_U8, lut)
            ):
                # at this gain no level lands on a half, so convertScaleAbs's rounding (half
                # to even) is the LUT's (half up) at every level: the same pixels in ~0.55 of
                # the LUT's time (a gather per pixel). About 2 gain steps in 3 take it.
                bg = cv2.convertScaleAbs(sc.background_u8, alpha=alpha)
            else:
                bg = cv2.LUT(sc.background_u8, lut)
            bg.flags.writeable = False
            # the LUT is monotonic: the gained range is the LUT of the scene's range
            lo, hi = (int(lut[v]) for v in sc.background_range_u8)
            self._wrap_exact = self._noise_fits(lo, hi)
            self._gained, self._gain_key = bg, key
        return self._gained

    def _noise_fits(self, lo: int, hi: int) -> bool:
        """Whether gray levels lo..hi plus any noise of the bank stay within 0..255, so that
        the modular add is the saturating one. RT-safe."""
        up, down = self.scene.noise_max_gray
        return lo >= down and hi + up <= 255

    def _body_patch(
        self, src: np.ndarray, poses: list[BodyPose], u0: int, v0: int, u1: int, v1: int, g: float
    ) -> np.ndarray:
        """The body coverage (averaged over the poses) composited on src[v0:v1, u0:u1]: a new
        uint8 patch of that ROI."""
        t_px = self.p.outline_px
        helix = self._helix
        if t_px > 0.0 or helix:
            pitch = _TWO_PI / (max(self.p.helix_pitch_mm, 1e-3) * self._k)
            cov_b, cov_j = helix_or_outline_coverage(poses, u0, v0, u1, v1, t_px, helix, pitch)
        else:
            cov_b, cov_j = blocks_coverage(poses, u0, v0, u1, v1)
        return self._composite(src, cov_b, cov_j, u0, v0, u1, v1, g, len(poses))

    def _composite(
        self,
        src: np.ndarray,
        cov_b: np.ndarray,
        cov_j: np.ndarray,
        u0: int,
        v0: int,
        u1: int,
        v1: int,
        g: float,
        n_poses: int,
    ) -> np.ndarray:
        """src's ROI with the body of summed coverage (cov_b, cov_j) over n_poses drawn in."""
        inv_n = np.float32(1.0 / n_poses)
        cov_b *= inv_n
        cov_j *= inv_n
        region = src[v0:v1, u0:u1]
        vig = self.scene.vignette_f32[v0:v1, u0:u1]
        p = self.p
        # I = bg (1 - cb - cj) + (body cb + joint cj) * vignette * gain
        body = (np.float32(p.body_gray * g) * cov_b + np.float32(p.joint_gray * g) * cov_j) * vig
        val = region.astype(np.float32) * (np.float32(1.0) - cov_b - cov_j) + body
        val += np.float32(0.5)  # rounds half up in the cast below
        val.clip(0.0, 255.0, out=val)
        return val.astype(np.uint8)


class ColourSwimmerRenderer:
    """BGR frames of the same scene: one SwimmerRenderer per channel (B, G, R), each with its
    camera's levels for that channel (water, body, joint, rim, outside; texture and vignetting
    alike), the same water texture (one seed for the three scenes) and its own noise slice.
    Construction is not RT-safe (three scenes, ~0.3 s)."""

    def __init__(
        self,
        cameras_bgr: Sequence[SimCameraParams],
        swimmer: SwimmerParams,
        camera_cal: CameraCalibration,
        dish_radius_mm: float,
        rng: np.random.Generator,
        features: Sequence[SceneFeature] = (),
    ) -> None:
        if len(cameras_bgr) != 3:
            raise ValueError(f"expected 3 channel cameras (B, G, R), got {len(cameras_bgr)}")
        seed = int(rng.integers(2**63))
        self.channels = tuple(
            SwimmerRenderer(c, swimmer, camera_cal, dish_radius_mm, np.random.default_rng(seed),
                            features)
            for c in cameras_bgr
        )  # fmt: skip
        self.p = cameras_bgr[1]
        self.scene = self.channels[1].scene
        self._rng = rng

    def illumination_gain(self, t_s: float) -> float:
        """The light's gain (the green channel's camera). RT-safe."""
        return self.channels[1].illumination_gain(t_s)

    def render(
        self,
        x_mm: float,
        y_mm: float,
        heading_rad: float,
        bend_phase_rad: float,
        t_s: float,
        **kw: float,
    ) -> Rendered:
        """SwimmerRenderer.render for each channel, merged to H x W x 3 BGR; the noise slices
        are drawn per channel (kw noise_offset is ignored; out is not taken: the channels are
        merged into a new image). RT-safe but 3x the Mono8 cost."""
        kw.pop("noise_offset", None)
        if kw.pop("out", None) is not None:
            raise ValueError("ColourSwimmerRenderer.render: out is for Mono8 frames only")
        outs = [
            ch.render(x_mm, y_mm, heading_rad, bend_phase_rad, t_s,
                      noise_offset=ch.draw_noise_offset(self._rng), **kw)
            for ch in self.channels
        ]  # fmt: skip
        first = outs[0]
        return Rendered(cv2.merge([o.image for o in outs]), first.centre_px, first.bbox_px,
                        first.gain, first.size_px)  # fmt: skip
