"""MSFTM: mean shift followed by fast template matching (paper section III-A, Fig. 5).

Per frame: mean shift (eq. 11) from the prior (the Kalman prediction when the loop gives one,
else constant velocity) gives X_k; the search window S(k) around X_k is rotated into the body
frame by the predicted heading, so one template T_k serves every heading through 360 deg;
normalized cross-correlation with T_k gives X_p and N. X_p is the result when N > epsilon,
else X_k. The heading is measured from the image: the dark-pixel moments of the matched body
footprint, less the pixels that are dark where T_k has water (tweezers, debris, a shadow's
core touching the body). The direction of the symmetric body follows continuity, and the
motion turns it round when the body keeps moving backwards (MeanShift._direction). T_k is
updated only when N is high, and always keeps a share of T_0 (drift guard).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from hal import wrap_angle
from tracker.geometry import apply, border_level, rotated_bbox, rotated_patch
from tracker.mean_shift import MeanShift, mean_shift
from tracker.params import MSFTMParams
from tracker.redetect import headings_to_try
from tracker.result import TrackResult
from tracker.scale import SizeTracker, median, probe_shape, seen_size
from tracker.target import DARK, BodyPose, TargetModel, TrackerInitError, measure_body
from tracker.template import TemplateModel, match

# growth of the body footprint that limits the heading moments, px
_FOOTPRINT_GROW_PX = 4
# blend of each confident frame's (mean-shift - template) offset into the seed offset
_OFFSET_BLEND = 0.3
# a match away from the prediction (mean shift left the search window) wins over the
# prediction's own window only by more than this NCC
_JUMP_NCC = 0.05
# a template pixel within this fraction of the body's contrast from T_k's water is water; an
# image pixel beyond this fraction of it from the local water is body-like (both far from the
# body's anti-aliased edge values)
_WATER_FRACTION = 0.15
_BODY_FRACTION = 0.55
# a re-detected place is taken only where T_k matches at least this well (a wrong place, the
# rim or a shadow's edge, can pass epsilon: taken, it is then tracked for good)
_FOUND_NCC = 0.75
# headings tried at a re-detected place (across the half turn: 15 deg apart)
_REDETECT_HEADINGS = 12
# a body whose clearly-body pixels cover less than this fraction of its measured rectangle is
# hollow (a transparent robot seen as an outline): it is matched filled (MSFTM._look)
_HOLLOW_FILL = 0.5
# the seen size is measured only on frames where T_k matched at least this well
_SIZE_NCC = 0.7
# the seen size is measured on every this-many-th committed frame (0.05 s at 100 fps)
_SIZE_EVERY = 5
# ... or every this-many-th while it is changing (the smoothed size off the model's by more
# than _SIZE_MOVING): a tumble or a zoom is followed with less lag
_SIZE_EVERY_MOVING = 2
_SIZE_MOVING = 1.03
# ... and only where the probe's four edges see the water within this fraction of its level
# per _SIZE_EVEN_LIGHT_PX of the probe's length (a wider spread is a step, the dish rim, not
# a gradient; the vignetting's gradient spreads the edges of a longer probe further)
_SIZE_EVEN_LIGHT = 0.1
_SIZE_EVEN_LIGHT_PX = 132.0
# a rebuild's measured body must be within these ratios of the seen (smoothed) size: the
# width hardly changes as the body tumbles, the length does (and the smoothed size lags it)
_REBUILD_AGREE_WIDTH = 1.25
_REBUILD_AGREE_LENGTH = 1.6
# the step of a rebuild due on the next good frame (MSFTM._commit)
_NONE, _BUILD = 0, 1


class MSFTM(MeanShift):
    """Mean shift + fast template matching tracker. Keyword params: fields of MSFTMParams."""

    def _start(self, image: np.ndarray, body: BodyPose) -> None:
        super()._start(image, body)
        self._start_template(image)
        m = self.model
        assert m is not None
        b = m.body
        # the seen size as the probe measures it here is the reference of the box's scale
        ref = self._probe(image, b.cx, b.cy, b.heading_rad, b.length_px, b.width_px)
        self._size = SizeTracker(*(ref or (b.length_px, b.width_px)))
        self._size_count = 0
        # no probe here (uneven light): the first one that succeeds becomes the reference
        self._size_ref_pending = ref is None
        self._rebuild_step = _NONE
        self._rebuild_body: tuple[BodyPose, tuple[float, float], float] | None = None

    def _start_template(self, image: np.ndarray) -> None:
        """T_0, the fill kernel and the body footprint of the model, at its body pose in
        this image. RT-safe (template-sized patches)."""
        self._ms_offset = (0.0, 0.0)
        m = self.model
        assert m is not None
        self._fill_kernel = self._hollow_kernel(m.first_template(image))
        b = m.body
        raw, _ = rotated_patch(image, b.cx, b.cy, b.heading_rad, m.template_w, m.template_h)
        t0 = self._look(raw).astype(np.float32)
        self.template = TemplateModel(t0, self.params.template_blend, self.params.template_anchor)
        # where the body may be inside the matched patch: its measured rectangle, grown to
        # allow the residual rotation and bending between T_0 and this frame (geometric, so a
        # shadow or debris at init does not shape it)
        th, tw = t0.shape
        half_l = 0.5 * m.body.length_px + _FOOTPRINT_GROW_PX
        half_w = 0.5 * m.body.width_px + _FOOTPRINT_GROW_PX
        u = np.abs(np.arange(tw, dtype=np.float32) - 0.5 * (tw - 1))
        v = np.abs(np.arange(th, dtype=np.float32) - 0.5 * (th - 1))
        self._footprint = ((v[:, None] <= half_w) & (u[None, :] <= half_l)).astype(np.float32)

    def _flip_direction(self) -> None:
        super()._flip_direction()
        # the body-frame template and footprint turn with the heading: 180 deg about the centre
        self.template.rotate_half_turn()
        self._footprint = np.ascontiguousarray(self._footprint[::-1, ::-1])

    def _heading_at(self, image: np.ndarray, cx: float, cy: float) -> float:
        """Heading to start a re-detected target with: of the headings across the half turn
        nearest the last one, where T_k matches best. Not RT-safe (a dozen matches)."""
        best_n, best_h = -math.inf, self._heading
        for h in headings_to_try(self._heading, _REDETECT_HEADINGS):
            n = self._match_at(image, cx, cy, h)[0]
            if n > best_n:
                best_n, best_h = n, h
        return best_h

    def _is_found(self, r: TrackResult) -> bool:
        """A re-detected place is the target only when both measures are good: rho not low
        and T_k accepted there (a wrong place can pass one of them)."""
        return (
            r.bhattacharyya >= self.params.lost_bhattacharyya and r.template_accepted
            and r.ncc >= _FOUND_NCC
        )  # fmt: skip

    def _is_low(self, r: TrackResult) -> bool:
        p = self.params
        return r.bhattacharyya < p.lost_bhattacharyya and not r.ncc >= p.lost_ncc

    def _box_size(self) -> tuple[float, float]:
        """The model's size times the seen size's change since the model was built."""
        m = self.model
        assert m is not None
        s = self._size
        lm, wm = s.model
        return m.body.length_px * s.length_px / lm, m.body.width_px * s.width_px / wm

    def _commit(self, image: np.ndarray, r: TrackResult) -> None:
        super()._commit(image, r)
        # (not for a hollow body yet: the probe's filled outline is not a reliable size under
        # glare, and its rebuilds lost the outline scenario's body)
        # only where T_k matched well (a body half washed out by glare is not a smaller body),
        # and every _SIZE_EVERY-th frame (the size changes slowly against the frame rate)
        self._size_count += 1
        if self._fill_kernel is None and r.template_accepted:
            # a rebuild is spread over two frames: the probe that calls for it measures the
            # body, the next frame builds the model, so that no update pays for all of it
            # (issue 13: p99 <= 2.5 ms while the size changes); T_k of the old size matches a
            # changed body less well, so the second step only needs T_k accepted
            if self._rebuild_step == _BUILD:
                self._build_rebuild(image, r)
            elif self._size_count >= self._size_every() and (
                r.ncc >= _SIZE_NCC or self._size_moving()
            ):
                self._size_count = 0
                self._follow_size(image, r)
        # T_k follows the body only on a confident match at a measured heading
        if r.template_accepted and r.ncc >= self.params.template_update_threshold:
            a = _OFFSET_BLEND
            ox, oy = self._ms_offset
            dx, dy = r.ms_center[0] - r.center[0], r.ms_center[1] - r.center[1]
            self._ms_offset = ((1.0 - a) * ox + a * dx, (1.0 - a) * oy + a * dy)
            if r.heading is not None:
                th, tw = self.template.shape
                patch, _ = rotated_patch(image, r.center[0], r.center[1], r.heading, tw, th)
                self.template.update(self._look(patch))

    def _track(self, image: np.ndarray, start: tuple[float, float], pred: float) -> TrackResult:
        """One MSFTM step from start with predicted heading pred. RT-safe."""
        m = self.model
        assert m is not None
        p = self.params
        # mean shift settles a small, steady offset from the body centre (the background-
        # weighted histogram is not symmetric about it): seed it there
        ox, oy = self._ms_offset
        fix = mean_shift(image, (start[0] + ox, start[1] + oy), m, p)
        best = self._match_at(image, fix.x - ox, fix.y - oy, pred)
        if math.hypot(fix.x - ox - start[0], fix.y - oy - start[1]) > p.search_margin_px:
            # mean shift left S(k) of its seed: dark clutter (the dish rim) can pull it off a
            # thin body, so the seed's own window competes; the body does not jump, so the
            # match away from the prediction must be clearly the better one (a glare-lit
            # outline matches T_k nearly as well one body-width along its own sides)
            alt = self._match_at(image, float(start[0]), float(start[1]), pred)
            if alt[0] > best[0] - _JUMP_NCC:
                best = alt
        n, cu, cv, window, tf = best
        accepted = n > p.epsilon
        if accepted:
            center = apply(tf, cu, cv)
            # moments over the matched body footprint only (less clutter than all of S(k))
            th, tw = self.template.shape
            u0 = min(max(round(cu - (tw - 1) * 0.5), 0), m.window_w - tw)
            v0 = min(max(round(cv - (th - 1) * 0.5), 0), m.window_h - th)
            sub = window[v0 : v0 + th, u0 : u0 + tw]
            blob = self._blob(sub, fix.level, self._consistent(sub, fix.level))
            heading = self._heading_from(blob, pred)
        else:
            center = (fix.x, fix.y)
            heading = self._heading_from(self._blob(window, fix.level), pred)
        score = n if accepted else math.sqrt(max(fix.rho, 0.0) * max(n, 0.0))
        return self._result(
            center, (fix.x, fix.y), heading, score, fix.rho, n, accepted, fix.iterations
        )

    def _consistent(self, sub: np.ndarray, level: float) -> np.ndarray:
        """The body footprint less the pixels that are clearly dark now where T_k clearly
        has water: tweezers, debris or a shadow's core touching the body, which would drag the
        moments' axis. RT-safe (a few passes over the template-sized patch)."""
        t = self.template.current
        m = self.model
        assert m is not None
        # s (t - thr) > 0 and s (thr - sub) > 0 as comparisons (no temporaries): the same
        # as the subtractions in the same promoted type (a - b > 0 exactly when a > b)
        thr_t = m.body_threshold(border_level(t), _WATER_FRACTION)
        thr_sub = m.body_threshold(level, _BODY_FRACTION)
        if m.polarity == DARK:
            foreign = (t > thr_t) & (sub < thr_sub)
        else:
            foreign = (t < thr_t) & (sub > thr_sub)
        return self._footprint * ~foreign

    def _match_at(
        self, image: np.ndarray, x: float, y: float, pred: float
    ) -> tuple[float, float, float, np.ndarray, np.ndarray]:
        """NCC of T_k in the body-frame search window S(k) centred at (x, y): N, the match
        centre (u, v) in window pixels, the window and its window -> image map. RT-safe."""
        m = self.model
        assert m is not None
        # S(k), rotated into the body frame of the predicted heading
        raw, tf = rotated_patch(image, x, y, pred, m.window_w, m.window_h)
        window = self._look(raw)
        du, dv, n = match(window.astype(np.float32), self.template.current)
        return n, (m.window_w - 1) * 0.5 + du, (m.window_h - 1) * 0.5 + dv, window, tf

    def _hollow_kernel(self, t0: np.ndarray) -> np.ndarray | None:
        """The fill kernel of a hollow body (wider than its inside), None for a solid one:
        the share of T_0's body rectangle that is clearly body (half its contrast) says which.
        Not RT-safe (init)."""
        m = self.model
        assert m is not None
        b = m.body
        clear = m.polarity * (m.body_threshold(border_level(t0), 0.5) - t0) > 0.0
        if np.count_nonzero(clear) >= _HOLLOW_FILL * b.length_px * b.width_px:
            return None
        # a line across the body (the patches are in the body frame, axis along u): it fits
        # in the water above and below the body (open to the patch's replicated edge), not
        # between the outline's two long sides
        k = 2 * math.ceil(0.5 * b.width_px) + 1
        return cv2.getStructuringElement(cv2.MORPH_RECT, (1, k))

    def _look(self, patch: np.ndarray) -> np.ndarray:
        """What template and moments see of a patch: the patch itself for a solid body; for a
        hollow one (an outline) the patch filled by a gray opening (closing for a bright body)
        wider than the inside, so that the water showing through the body, its texture and
        glare, is replaced by the outline's own level and the body matches as a solid shape
        (a thin outline's NCC peak is as narrow as the line and falls off with a degree of
        rotation). RT-safe (one morphology pass over the window)."""
        k = self._fill_kernel
        if k is None:
            return patch
        m = self.model
        assert m is not None
        op = cv2.MORPH_OPEN if m.polarity == DARK else cv2.MORPH_CLOSE
        # the water above and below is extended first (each pass of the opening would
        # replicate its own, already spread, edge row)
        e = k.shape[0]
        big = cv2.copyMakeBorder(patch, e, e, 0, 0, cv2.BORDER_REPLICATE)
        return cv2.morphologyEx(big, op, k, borderType=cv2.BORDER_REPLICATE)[e:-e]

    # ------------------------------------------------------------------ scale
    def _probe(
        self, image: np.ndarray, cx: float, cy: float, heading: float, length: float, width: float
    ) -> tuple[float, float] | None:
        """Seen (length, width) px of the body at (cx, cy) along heading (tracker.scale), in
        a probe patch about 1.6 x the size given. RT-safe (one small patch)."""
        m = self.model
        assert m is not None
        pw, ph = probe_shape(length, width)
        patch = self._look(rotated_patch(image, cx, cy, heading, pw, ph)[0])
        # the water as a plane through the medians of the four edges (a shadow's or a
        # glare's gradient across the patch; medians: a body grown into the patch's end covers
        # less than half of that edge), so shadowed water does not count as body
        t = 2
        edges = (patch[:t], patch[-t:], patch[:, :t], patch[:, -t:])
        top, bottom, left, right = (median(e) for e in edges)
        level = 0.25 * (top + bottom + left + right)
        even = _SIZE_EVEN_LIGHT * level * max(1.0, pw / _SIZE_EVEN_LIGHT_PX)
        if max(top, bottom, left, right) - min(top, bottom, left, right) > even:
            return None  # a step (the dish rim), not a gradient: no plane fits it
        ph_, pw_ = patch.shape
        gu = np.float32((right - left) / max(pw_ - 1, 1))
        gv = np.float32((bottom - top) / max(ph_ - 1, 1))
        uu = np.arange(pw_, dtype=np.float32) - np.float32(0.5 * (pw_ - 1))
        vv = np.arange(ph_, dtype=np.float32) - np.float32(0.5 * (ph_ - 1))
        water = np.float32(level) + gu * uu[None, :] + gv * vv[:, None]
        # a pixel is body beyond contrast_fraction of the body's contrast from its water
        thr = water * np.float32(1.0 - m.polarity * self.params.contrast_fraction * m.contrast_rel)
        # s (thr - I) > 0 as a comparison, the uint8 patch promoted to float32 as before
        return seen_size(patch < thr if m.polarity == DARK else patch > thr)

    def _size_moving(self) -> bool:
        """The smoothed seen size has moved off the model's by more than _SIZE_MOVING."""
        lm, wm = self._size.model
        r_l, r_w = self._size.length_px / max(lm, 1.0), self._size.width_px / max(wm, 1.0)
        return max(r_l, 1.0 / r_l, r_w, 1.0 / r_w) > _SIZE_MOVING

    def _size_every(self) -> int:
        """Frames between two probes: fewer while the seen size is moving (a tumble, a zoom:
        followed with less lag, and while T_k, of the old size, matches less well)."""
        return _SIZE_EVERY_MOVING if self._size_moving() else _SIZE_EVERY

    def _follow_size(self, image: np.ndarray, r: TrackResult) -> None:
        """Measure the seen size on a good frame; rebuild the model when it has changed by
        more than tracker.scale.REBUILD_RATIO (a tumbling or zoomed robot). RT-safe (one
        probe patch); a rebuild is bounded (_measure_rebuild, then _build_rebuild)."""
        heading = r.heading if r.heading is not None else self._heading
        length, width = self._box_size()
        got = self._probe(image, r.center[0], r.center[1], heading, length, width)
        if got is None:
            return
        if self._size_ref_pending:
            self._size.rebuilt(*got)
            self._size_ref_pending = False
            return
        self._size.update(got)
        if self._size.rebuild_due():
            self._measure_rebuild(image, r)

    def _measure_rebuild(self, image: np.ndarray, r: TrackResult) -> None:
        """Rebuild, step 1: measure the body at the tracked pose and size (measure_body:
        the body's blob, not debris or a second body beside it). Bounded (~0.5-1 ms)."""
        m = self.model
        assert m is not None
        p = self.params
        length, width = self._box_size()
        heading = r.heading if r.heading is not None else self._heading
        box = rotated_bbox(r.center[0], r.center[1], heading, 1.3 * length + 8.0,
                           1.3 * width + 8.0)  # fmt: skip
        kind = "dark" if m.polarity == DARK else "bright"
        try:
            body = _measure_rebuilt(image, box, p, heading, kind)
            r_l = max(body.length_px / length, length / body.length_px)
            r_w = max(body.width_px / width, width / body.width_px)
            if r_w > _REBUILD_AGREE_WIDTH or r_l > _REBUILD_AGREE_LENGTH:
                # the blob is not the body the probe saw: tweezers or debris touching it
                raise TrackerInitError(f"measured size off the seen size ({r_l:.2f}, {r_w:.2f})")
        except TrackerInitError:
            # keep the model; try again once the size has moved on by another step
            self._size.rebuilt(self._size.length_px, self._size.width_px)
            self._rebuild_step = _NONE
            return
        if r.heading is None:
            # no axis seen now (end-on): the body frame keeps the track's heading
            body = replace(body, heading_rad=self._heading)
        # where the track was: the next step moves the body by the track's motion since
        self._rebuild_body = (body, r.center, self._heading)
        self._rebuild_step = _BUILD

    def _build_rebuild(self, image: np.ndarray, r: TrackResult) -> None:
        """Rebuild, step 2: a new target model (histograms, template, kernel) on this frame,
        with the body measured in step 1 moved by the track's motion since; the track's
        motion state kept. Bounded (~0.5-0.8 ms: histograms, T_0 and a probe)."""
        assert self._rebuild_body is not None
        body, (x0, y0), h0 = self._rebuild_body
        self._rebuild_body = None
        self._rebuild_step = _NONE
        body = replace(
            body, cx=body.cx + r.center[0] - x0, cy=body.cy + r.center[1] - y0,
            heading_rad=wrap_angle(body.heading_rad + self._heading - h0),
        )  # fmt: skip
        self._set_model(TargetModel(image, body, self.params))
        self._start_template(image)
        # the seen size as the probe measures it at the new model is its size reference
        ref = self._probe(image, body.cx, body.cy, body.heading_rad, body.length_px,
                          body.width_px)  # fmt: skip
        if ref is not None:
            self._size.rebuilt(*ref)
        else:
            self._size.rebuilt(self._size.length_px, self._size.width_px)


# a rebuild measures a body whose box is larger than this (px^2) on a 2x downsampled ROI:
# measure_body's cost grows with the area (~3 ms of CPU at 1.6 x the reference size, ~0.8
# ms on the half-resolution ROI), and a body that large keeps ~15 x 50 px there
_REBUILD_HALF_AREA = 4000.0


def _measure_rebuilt(
    image: np.ndarray, box: tuple[int, int, int, int], p: MSFTMParams, heading: float, kind: str
) -> BodyPose:
    """measure_body for a rebuild (no noise test: the body is being tracked): on a large
    body at half resolution (INTER_AREA), the pose and size mapped back to full-resolution
    pixels. Raises TrackerInitError. Bounded (~0.5-1 ms)."""
    x, y, w, h = box
    if w * h <= _REBUILD_HALF_AREA:
        return measure_body(image, box, p.contrast_fraction, heading, kind, p.min_contrast_gray,
                            check_noise=False)  # fmt: skip
    # the ROI measure_body would read (the box grown by a quarter of its larger side), even
    # sized and aligned so that small pixel i covers full pixels 2 i, 2 i + 1
    grow = math.ceil(0.25 * max(w, h) + 4.0)
    hgt, wid = image.shape[:2]
    x0, y0 = max((x - grow) // 2 * 2, 0), max((y - grow) // 2 * 2, 0)
    x1, y1 = min(x + w + grow, wid) // 2 * 2, min(y + h + grow, hgt) // 2 * 2
    if x1 - x0 < 8 or y1 - y0 < 8:
        raise TrackerInitError(f"rebuild box {box} lies outside the image")
    small = cv2.resize(image[y0:y1, x0:x1], ((x1 - x0) // 2, (y1 - y0) // 2),
                       interpolation=cv2.INTER_AREA)  # fmt: skip
    sbox = (0.5 * (x - x0), 0.5 * (y - y0), 0.5 * w, 0.5 * h)
    b = measure_body(small, sbox, p.contrast_fraction, heading, kind, p.min_contrast_gray,
                     check_noise=False)  # fmt: skip
    # small pixel centre i is full-resolution 2 i + 0.5
    return replace(b, cx=x0 + 2.0 * b.cx + 0.5, cy=y0 + 2.0 * b.cy + 0.5,
                   length_px=2.0 * b.length_px, width_px=2.0 * b.width_px)  # fmt: skip
