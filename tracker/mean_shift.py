"""Mean-shift localisation (paper eq. 11) and the plain mean-shift tracker (the baseline of
Table I). MSFTM (tracker.msftm) adds template matching on top of the same machinery.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import cv2
import numpy as np

from hal import wrap_angle
from tracker.colour import Projector, choose_projection
from tracker.geometry import border_level, roi_gray, rotated_bbox, rotated_patch
from tracker.heading import DarkBlob, dark_moments, darkness
from tracker.histogram import bhattacharyya, bin_lut, weighted_model
from tracker.params import MSFTMParams
from tracker.redetect import appearance_peaks, frame_level, likelihood
from tracker.result import TrackResult
from tracker.select import box_at_point
from tracker.target import BodyPose, TargetModel, check_bbox, check_image, measure_body

_EPS = 1e-12
# re-acquisition verifies at most this many whole-frame candidates per frame
_MAX_CANDIDATES = 3
# blend of the last frame's motion into the tracker's own velocity (when no prior is given)
_VELOCITY_BLEND = 0.5


@dataclass(frozen=True, slots=True)
class MeanShiftFix:
    """Where mean shift converged: X_k (px), rho (eq. 10), iterations, raw water level."""

    x: float
    y: float
    rho: float
    iterations: int
    level: float


def mean_shift(
    image: np.ndarray, start: tuple[float, float], model: TargetModel, p: MSFTMParams
) -> MeanShiftFix:
    """Iterate eq. (11) from start until the shift is below shift_tolerance_px.

    With the Epanechnikov kernel g = -k' is 1 inside the kernel, so each step moves Y to the
    w_i-weighted mean of the pixels inside the circle of radius h. All work is on one ROI of
    half-size h + reach_px around start. RT-safe."""
    half, reach = model.half, math.ceil(p.reach_px)
    sx, sy = round(start[0]), round(start[1])
    s = half + reach
    roi, ox, oy = roi_gray(image, sx - s, sy - s, sx + s + 1, sy + s + 1)
    if roi.size == 0:
        return MeanShiftFix(float(start[0]), float(start[1]), 0.0, 0, model.water_level)
    # local water level on the kernel square's border -> gain back to the init gray scale
    lh = model.level_half
    lv = roi[max(sy - lh - oy, 0) : sy + lh + 1 - oy, max(sx - lh - ox, 0) : sx + lh + 1 - ox]
    level = border_level(lv) if lv.size else model.water_level
    gain = model.water_level / max(level, 1.0) if p.normalize_illumination else 1.0
    b_roi = cv2.LUT(roi, bin_lut(model.bins, gain))
    # Y in ROI coordinates
    yx, yy = float(start[0]) - ox, float(start[1]) - oy
    x_lo, x_hi = max(sx - ox - reach, 0), min(sx - ox + reach, roi.shape[1] - 1)
    y_lo, y_hi = max(sy - oy - reach, 0), min(sy - oy + reach, roi.shape[0] - 1)
    inv_h2 = np.float32(1.0 / (model.h * model.h))
    one = np.float32(1.0)
    off = model.offsets
    n_off = off.size
    bins = model.bins
    # the model's scratch (one allocation per model, not per update): w_i lookup bin index
    # -> sqrt(Q'_u / P_u(Y)), padded to the 256 entries cv2.LUT takes; the kernel weights;
    # the GEMM's right-hand side [X_j - Y, 1]
    ratio_lut = model.ratio_lut
    kbuf = model.kernel_buffer
    dbuf = model.shift_buffer
    qw, v = model.qw, model.v
    tol2 = p.shift_tolerance_px * p.shift_tolerance_px
    # P_u(Y) of the last step; rho (eq. 10) is computed once, of the step the loop ends on
    pu_last = None
    it = 0
    roi_h, roi_w = roi.shape
    f32, max_it = np.float32, p.max_iterations
    while it < max_it:
        it += 1
        ix, iy = round(yx), round(yy)
        c0, r0 = max(ix - half, 0), max(iy - half, 0)
        c1, r1 = min(ix + half + 1, roi_w), min(iy + half + 1, roi_h)
        if c1 <= c0 or r1 <= r0:
            # the kernel lies off the ROI (a seed off the frame's edge): nothing to weigh
            break
        b = b_roi[r0:r1, c0:c1]
        # X_i - Y for the window's columns and rows
        dx = off[c0 - ix + half : n_off - (ix + half + 1 - c1)] + f32(ix - yx)
        dy = off[r0 - iy + half : n_off - (iy + half + 1 - r1)] + f32(iy - yy)
        # k(||(Y - X_i) / h||^2) = max(1 - dx^2 / h^2 - dy^2 / h^2, 0), Epanechnikov (separable
        # up to the clip, so one broadcast pass into the model's buffer)
        k = kbuf[: r1 - r0, : c1 - c0]
        np.subtract((one - dx * dx * inv_h2)[None, :], (dy * dy * inv_h2)[:, None], out=k)
        np.maximum(k, 0.0, out=k)
        # P_u(Y), eq. (9)
        pu = np.bincount(b.ravel(), weights=k.ravel(), minlength=bins)
        total = pu.sum()
        if total <= _EPS:
            break
        pu /= total
        pu_last = pu
        # w_i = sqrt(Q'_u / P_u(Y)) at b(X_i), eq. (11); g = 1 inside the kernel, 0 outside
        ratio_lut[:bins] = np.sqrt(qw / np.maximum(pu, _EPS))
        _, g = cv2.threshold(k, 0.0, 1.0, cv2.THRESH_BINARY)
        w = cv2.multiply(cv2.LUT(b, ratio_lut), g)
        # column 0: sum_j w_ij (X_j - Y)_x, column 1: sum_j w_ij, per row i (one small GEMM)
        d2 = dbuf[: c1 - c0]
        d2[:, 0] = dx
        sums = w @ d2
        sw = float(sums[:, 1].sum())
        if sw <= _EPS:
            break
        # X_k - Y = sum g w_i (X_i - Y) / sum g w_i
        mx = float(sums[:, 0].sum()) / sw
        my = float(sums[:, 1] @ dy) / sw
        yx = min(max(yx + mx, x_lo), x_hi)
        yy = min(max(yy + my, y_lo), y_hi)
        if mx * mx + my * my < tol2:
            break
    # P'(Y) = sum_u sqrt(P'_u(Y) Q'_u), eq. (10), on the background-weighted models
    rho = 0.0 if pu_last is None else bhattacharyya(weighted_model(pu_last, v), qw)
    return MeanShiftFix(float(yx + ox), float(yy + oy), rho, it, float(level))


class MeanShift:
    """Plain mean-shift tracker (paper's baseline): position from eq. (11) alone; the heading
    from the dark-pixel moments of the heading-normalized window around it.

    Same API as MSFTM: init(image, bbox), update(image, prior) -> TrackResult."""

    def __init__(self, **params: object) -> None:
        self.params = MSFTMParams(**params)  # type: ignore[arg-type]
        self.model: TargetModel | None = None
        self._center = (0.0, 0.0)
        self._heading = 0.0
        self._turn = 0.0
        self._low = 0
        self._lost = False
        self._along = 0.0
        self._velocity = (0.0, 0.0)
        self._frame_level0 = 1.0
        self._likelihood: np.ndarray | None = None
        # BGR frames: the gray projection chosen at init (None: Mono8, used as it is)
        self.projector: Projector | None = None
        self._roi_half = 0

    @classmethod
    def from_params(cls, p: MSFTMParams) -> MeanShift:
        return cls(**{f.name: getattr(p, f.name) for f in fields(p)})

    # ------------------------------------------------------------------ init
    def init(
        self,
        image: np.ndarray,
        bbox: tuple[float, float, float, float],
        heading_rad: float | None = None,
    ) -> TrackResult:
        """Build the target model from the body inside bbox (x, y, w, h) px.

        heading_rad (image frame) only picks the direction of the symmetric body; without it
        the heading starts in (-pi/2, pi/2]. A BGR frame is tracked in the gray projection
        that separates the body in bbox best from the water (tracker.colour), chosen here.
        Not RT-safe (allocates the models)."""
        p = self.params
        image = self._mono_for_init(image, bbox)
        body = measure_body(
            image, bbox, p.contrast_fraction, heading_rad, p.polarity, p.min_contrast_gray
        )
        self._start(image, body)
        m = self.model
        assert m is not None
        return self._result(
            (body.cx, body.cy), (body.cx, body.cy), body.heading_rad, 1.0, 1.0, 1.0, True, 0
        )

    def init_at_point(
        self,
        image: np.ndarray,
        point: tuple[float, float],
        heading_rad: float | None = None,
    ) -> TrackResult:
        """init on the body an operator clicked at (or a few px beside), point (u, v) px:
        the box is grown from the local contrast around it (tracker.select), either
        polarity. Raises TrackerInitError saying why. Not RT-safe."""
        p = self.params
        gray = image
        if check_image(image).ndim == 3:
            # the projection for the click: of a box of about the expected size around it
            # (init chooses again on the grown box)
            s = max(p.body_length_px, p.body_width_px)
            u, v = (float(a) for a in point)
            gray = choose_projection(image, (u - 0.5 * s, v - 0.5 * s, s, s))[0].apply(image)
        box = box_at_point(
            gray, point, size_px=max(p.body_length_px, p.body_width_px),
            contrast_fraction=p.contrast_fraction, polarity=p.polarity,
            min_contrast_gray=p.min_contrast_gray,
        )  # fmt: skip
        return self.init(image, box, heading_rad)

    def _mono_for_init(
        self, image: np.ndarray, bbox: tuple[float, float, float, float]
    ) -> np.ndarray:
        """The frame init measures on: a Mono8 frame itself; a BGR one in its best projection
        for the box, which the updates then keep using (self.projector)."""
        image = check_image(image)
        if image.ndim == 2:
            self.projector = None
            return image
        projection, _ = choose_projection(image, check_bbox(bbox, image))
        self.projector = Projector(projection, image.shape[:2])
        return self.projector.project_all(image)

    def _start(self, image: np.ndarray, body: BodyPose) -> None:
        self._set_model(TargetModel(image, body, self.params))
        self._frame_level0 = frame_level(image)
        self._center = (body.cx, body.cy)
        self._heading = body.heading_rad
        self._turn = 0.0
        self._low = 0
        self._lost = False
        self._along = 0.0
        self._velocity = (0.0, 0.0)

    def _set_model(self, model: TargetModel) -> None:
        """Track with this target model from now on (init, or a rebuild at a new size)."""
        self.model = m = model
        p = self.params
        # what one update reads around its seed: the mean-shift ROI, then a search window
        # (its half diagonal) up to the reach and the search margin away
        self._roi_half = (
            m.half + math.ceil(p.reach_px) + math.ceil(0.5 * math.hypot(m.window_w, m.window_h))
            + p.search_margin_px + 4
        )  # fmt: skip
        self._likelihood = None

    # ---------------------------------------------------------------- update
    def update(
        self,
        image: np.ndarray,
        prior: tuple[float, float] | None = None,
        prior_heading_rad: float | None = None,
    ) -> TrackResult:
        """Track the target into this frame. prior: predicted centre (x, y) px seeding mean
        shift (else the last position); prior_heading_rad: predicted heading (image frame,
        else the last heading plus the last turn). RT-safe while tracking; a lost tracker
        searches the whole frame (find_swimmer), which is not."""
        if self.model is None:
            raise RuntimeError("init() before update()")
        proj = self.projector if image.ndim == 3 else None
        if self._lost:
            return self._reacquire(proj.project_all(image) if proj is not None else image)
        if prior is not None:
            start = (float(prior[0]), float(prior[1]))
        else:
            # no prediction given: constant velocity from the last frames
            start = (self._center[0] + self._velocity[0], self._center[1] + self._velocity[1])
        pred = prior_heading_rad if prior_heading_rad is not None else self._heading + self._turn
        image = self._seen(image, start)  # what _track and _commit read
        r = self._track(image, start, pred)
        low = self._is_low(r)
        self._low = self._low + 1 if low else 0
        if self._low >= self.params.lost_frames:
            self._lost = True
            return self._as_lost(r)
        if not low:
            # a doubtful frame is reported but does not move the track
            r = self._direction(r)
            self._commit(image, r)
        return r

    def rehearse(self, image: np.ndarray) -> None:
        """An update's localisation (mean shift, and MSFTM's template match) on image at the
        track's current place and heading, its result dropped and the track unchanged: the
        code and data the next update runs on are warm in the caches when it comes. The loop
        lends it the wait before a deadline (timing.rehearse). RT-safe; nothing while lost."""
        if self.model is None or self._lost:
            return
        self._track(self._seen(image, self._center), self._center, self._heading)

    def _seen(self, image: np.ndarray, start: tuple[float, float]) -> np.ndarray:
        """What a localisation from start reads: a colour frame in the tracker's projection,
        only around start (the colour path's per-frame cost); any other frame as it is."""
        if image.ndim == 3 and self.projector is not None:
            return self.projector.project_roi(image, start[0], start[1], self._roi_half)
        return image

    def _direction(self, r: TrackResult) -> TrackResult:
        """Resolve the end-to-end ambiguity from the motion: the swimmer swims forwards, so
        a body that keeps moving backwards along its heading has the heading the wrong way
        round. s <- decay s + (X - X_prev) . (cos h, sin h); flip when s < -flip_px. RT-safe."""
        p = self.params
        if not p.direction_from_motion or r.heading is None:
            return r
        h = r.heading
        dx, dy = r.center[0] - self._center[0], r.center[1] - self._center[1]
        self._along = p.direction_decay * self._along + dx * math.cos(h) + dy * math.sin(h)
        if self._along >= -p.direction_flip_px:
            return r
        self._along = -self._along
        self._flip_direction()
        return replace(r, heading=wrap_angle(h + math.pi))

    def _flip_direction(self) -> None:
        """Turn the track's notion of front and back around (the heading by pi)."""
        self._heading = wrap_angle(self._heading + math.pi)

    def _commit(self, image: np.ndarray, r: TrackResult) -> None:
        # v <- (1 - a) v + a (X_k - X_{k-1}), px per frame
        a = _VELOCITY_BLEND
        vx, vy = self._velocity
        dx, dy = r.center[0] - self._center[0], r.center[1] - self._center[1]
        self._velocity = ((1.0 - a) * vx + a * dx, (1.0 - a) * vy + a * dy)
        self._center = r.center
        if r.heading is not None:
            self._turn = wrap_angle(r.heading - self._heading)
            self._heading = r.heading

    def _is_low(self, r: TrackResult) -> bool:
        return r.bhattacharyya < self.params.lost_bhattacharyya

    def _is_found(self, r: TrackResult) -> bool:
        """A re-detected place is the target: its similarity is not low."""
        return not self._is_low(r)

    def _as_lost(self, r: TrackResult) -> TrackResult:
        return TrackResult(
            self._center, r.bbox, None, 0.0, True, r.bhattacharyya, r.ncc, False,
            r.iterations, r.ms_center,
        )  # fmt: skip

    def _reacquire(self, image: np.ndarray) -> TrackResult:
        """Whole-frame search; a candidate is taken back only if both similarity measures of
        a normal update at it are good. Not RT-safe."""
        m = self.model
        assert m is not None
        p = self.params
        best: TrackResult | None = None
        if self._likelihood is None:
            self._likelihood = likelihood(m)
        gain = self._frame_level0 / max(frame_level(image), 1.0)
        peaks = appearance_peaks(
            image, m, self._likelihood, gain, p.acquire_downsample, _MAX_CANDIDATES
        )
        for cx, cy in peaks:
            # the heading there (of the two directions of the symmetric body, the one nearest
            # the last heading); two passes, the first centres the window on the body's axis
            pred = self._heading_at(image, cx, cy)
            r = self._track(image, (cx, cy), pred)
            if r.heading is not None:
                r = self._track(image, r.center, r.heading)
            if self._is_found(r) and (best is None or r.score > best.score):
                best = r
        if best is None:
            none = self._result(self._center, self._center, None, 0.0, 0.0, math.nan, False, 0)
            return self._as_lost(none)
        self._lost = False
        self._low = 0
        self._along = 0.0
        self._velocity = (0.0, 0.0)
        self._center = best.center  # no velocity across the gap
        if best.heading is not None:
            self._heading = best.heading  # no turn rate across the gap
        self._commit(image, best)
        return best

    def _heading_at(self, image: np.ndarray, cx: float, cy: float) -> float:
        """Heading to start a re-detected target with: the axis of the body-like pixels around
        (cx, cy), on the branch nearest the last heading (the last heading without one)."""
        m = self.model
        assert m is not None
        side = m.window_w
        window, _ = rotated_patch(image, cx, cy, self._heading, side, side)
        blob = self._blob(window, m.water_level)
        return self._heading if blob is None else wrap_angle(self._heading + blob.axis_rad)

    def _track(self, image: np.ndarray, start: tuple[float, float], pred: float) -> TrackResult:
        m = self.model
        assert m is not None
        fix = mean_shift(image, start, m, self.params)
        window, _ = rotated_patch(image, fix.x, fix.y, pred, m.window_w, m.window_h)
        blob = self._blob(window, fix.level)
        heading = self._heading_from(blob, pred)
        return self._result(
            (fix.x, fix.y), (fix.x, fix.y), heading, fix.rho, fix.rho, math.nan, False,
            fix.iterations,
        )  # fmt: skip

    def _blob(
        self, patch: np.ndarray, level: float, mask: np.ndarray | None = None
    ) -> DarkBlob | None:
        m = self.model
        assert m is not None
        d = darkness(patch, m.body_threshold(level, self.params.contrast_fraction), m.polarity)
        if mask is not None:
            d *= mask
        blob = dark_moments(d, min_mass=10.0)
        if blob is None or blob.elongation < self.params.min_elongation:
            return None
        return blob

    @staticmethod
    def _heading_from(blob: DarkBlob | None, pred: float) -> float | None:
        # the window is rotated by pred, so the blob axis is the residual; |residual| < pi/2
        # keeps the direction continuous (the 180-degree ambiguity of a symmetric body)
        return None if blob is None else wrap_angle(pred + blob.axis_rad)

    def _box_size(self) -> tuple[float, float]:
        """(length, width) px of the box reported around the body: the model's."""
        m = self.model
        assert m is not None
        return m.body.length_px, m.body.width_px

    def _result(
        self,
        center: tuple[float, float],
        ms_center: tuple[float, float],
        heading: float | None,
        score: float,
        rho: float,
        ncc: float,
        accepted: bool,
        iterations: int,
    ) -> TrackResult:
        m = self.model
        assert m is not None
        a = heading if heading is not None else self._heading
        bbox = rotated_bbox(center[0], center[1], a, *self._box_size())
        return TrackResult(
            center, bbox, heading, min(max(score, 0.0), 1.0), False, rho, ncc, accepted,
            iterations, ms_center,
        )  # fmt: skip


__all__ = ["MeanShift", "MeanShiftFix", "mean_shift"]
