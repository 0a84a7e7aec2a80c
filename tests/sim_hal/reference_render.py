"""The renderer's pose and ROI path as it was at 4659b9f, kept as the reference the fast one is
held to (frames byte for byte).

A verbatim copy of that commit's BodyPose, blocks_coverage and SwimmerRenderer.render /
_pose / _body_patch / _composite, minus docstrings; the rest (the scene, the gained
background, the exposure's sample times, the helix and outline coverage) is sim_hal's own.
Do not optimise it: tests/sim_hal/test_render_reference.py renders the same frames with it
and with sim_hal.render and asserts they are the same bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_hal.body_coverage import helix_or_outline_coverage
from sim_hal.render import _ROI_MARGIN_PX, _TWO_PI, Rendered, SwimmerRenderer, _add_noise


@dataclass(frozen=True, slots=True)
class BodyPose:
    """The seen body at one instant, in pixels."""

    cu: float  # body centre, px
    cv: float
    c: float  # cos, sin of the body axis in the image
    s: float
    hj: float  # joint half length (seen), px
    ex: float  # half extents of the outline, px
    ey: float
    hb: float  # block half length (seen), px; helix: half the capsule's axis segment
    hw: float  # half width, px
    band: float  # helix band contrast (fades as the axis turns towards the camera)


def blocks_coverage(
    poses: list[BodyPose], u0: int, v0: int, u1: int, v1: int
) -> tuple[np.ndarray, np.ndarray]:
    k = np.array(
        [(q.cu, q.cv, q.c, q.s, q.hj + 0.5, q.hj + q.hb, q.hb + 0.5, q.hw + 0.5) for q in poses],
        dtype=np.float32,
    )[:, :, None, None]
    cu, cv, c, s, hj5, hjb, hb5, hw5 = (k[:, i] for i in range(8))
    du = np.arange(u0, u1, dtype=np.float32)[None, None, :] - cu  # (pose, 1, u)
    dv = np.arange(v0, v1, dtype=np.float32)[None, :, None] - cv  # (pose, v, 1)
    a = du * c + dv * s
    np.abs(a, out=a)
    b = dv * c - du * s
    np.abs(b, out=b)
    cw = np.subtract(hw5, b, out=b)
    np.clip(cw, 0.0, 1.0, out=cw)
    cj = hj5 - a
    np.clip(cj, 0.0, 1.0, out=cj)
    a -= hjb
    np.abs(a, out=a)
    cb = np.subtract(hb5, a, out=a)
    np.clip(cb, 0.0, 1.0, out=cb)
    cb *= cw
    cj *= cw
    return cb.sum(axis=0), cj.sum(axis=0)


class ReferenceRenderer(SwimmerRenderer):
    """SwimmerRenderer with 4659b9f's render path."""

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
        if self.p.helix_pitch_mm > 0.0:
            # a capsule of the body's length: an axis segment with round ends of radius hw
            hb = (2.0 * self._hb_px + self._hj0_px - self._hw_px) * along
            half_len, hj = hb + hw, 0.0
            ex, ey = abs(c) * hb + hw, abs(s) * hb + hw
            return BodyPose(cu, cv, c, s, hj, ex, ey, hb, hw, abs(math.cos(tilt_rad)))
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
            if noisy and self._wrap_exact:
                # no pixel can saturate: the modular add is the saturating one, in one pass
                np.add(clean, sc.noise_mod_u8[k : k + n].reshape(h_img, w_img), out=img)
            elif noisy:
                _add_noise(clean, pos, neg, img)
            else:
                np.copyto(img, clean)
            if body:
                patch = self._body_patch(clean, poses, u0, v0, u1, v1, g)
                if noisy:
                    _add_noise(patch, pos[v0:v1, u0:u1], neg[v0:v1, u0:u1], patch)
                img[v0:v1, u0:u1] = patch
        if p.helix_pitch_mm > 0.0:
            seen = (2.0 * (mid.hb + mid.hw), 2.0 * mid.hw)
        else:
            seen = (2.0 * (mid.hj + 2.0 * mid.hb), 2.0 * mid.hw)
        return Rendered(img, (mid.cu, mid.cv), bbox, g, seen)

    def _body_patch(
        self, src: np.ndarray, poses: list[BodyPose], u0: int, v0: int, u1: int, v1: int, g: float
    ) -> np.ndarray:
        t_px = self.p.outline_px
        helix = self.p.helix_pitch_mm > 0.0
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
        inv_n = np.float32(1.0 / n_poses)
        cov_b *= inv_n
        cov_j *= inv_n
        region = src[v0:v1, u0:u1]
        vig = self.scene.vignette_f32[v0:v1, u0:u1]
        p = self.p
        # I = bg (1 - cb - cj) + (body cb + joint cj) * vignette * gain
        body = (np.float32(p.body_gray * g) * cov_b + np.float32(p.joint_gray * g) * cov_j) * vig
        val = region.astype(np.float32) * (np.float32(1.0) - cov_b - cov_j) + body
        np.clip(val + np.float32(0.5), 0.0, 255.0, out=val)
        return val.astype(np.uint8)
