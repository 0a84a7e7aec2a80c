"""The simulated camera (hal.Camera): a free-running sensor at fps with a fixed latency.

Frame seq k is captured at t = k * period (the exposure mid-point; period = 1/fps rounded to
ns). The bench snapshots the world at every capture instant (add_capture); the image is
rendered only when read() delivers it, from that snapshot and a noise slice drawn at capture,
so a frame's pixels do not depend on when, or whether, earlier frames were read.

read() returns the newest frame whose capture time + latency <= clock.now_ns(), or None if
that frame was already delivered; frames overtaken in between are dropped (seq gaps).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hal.messages import Frame
from hal.protocols import Clock
from sim_hal.params import SimCameraParams
from sim_hal.render import Rendered, SwimmerRenderer
from sim_hal.truth import FrameTruth, TrueState

_TRUTH_KEPT = 256  # recent delivered frames whose truth frame_truth() can still give
_TWO_PI = 2.0 * math.pi


def _nothing() -> None:
    return None


@dataclass(frozen=True, slots=True)
class Capture:
    """The world at one capture instant, as the renderer needs it."""

    seq: int
    state: TrueState
    vx_mm_s: float
    vy_mm_s: float
    turn_rate_rad_s: float
    field_scale: float
    noise_offset: int

    def render_args(self) -> tuple:
        """The renderer's arguments for this capture (a plain tuple: it crosses a pipe)."""
        st = self.state
        return (
            st.x_mm,
            st.y_mm,
            st.heading_rad,
            st.field_phase_rad,
            st.t_ns * 1e-9,
            self.field_scale,
            self.vx_mm_s,
            self.vy_mm_s,
            self.turn_rate_rad_s,
            _TWO_PI * st.f_hz,
            self.noise_offset,
        )


def render_capture(
    renderer: SwimmerRenderer, args: tuple, out: np.ndarray | None = None
) -> Rendered:
    """Render from Capture.render_args() (into out when given, see SwimmerRenderer.render).
    RT-safe."""
    x, y, heading, phase, t_s, scale, vx, vy, turn, bend_rate, noise = args
    return renderer.render(
        x,
        y,
        heading,
        phase,
        t_s,
        field_scale=scale,
        vx_mm_s=vx,
        vy_mm_s=vy,
        turn_rate_rad_s=turn,
        bend_rate_rad_s=bend_rate,
        noise_offset=noise,
        out=out,
    )


class CaptureBook:
    """What every simulated camera keeps: the captures the bench snapshots, which one is due
    at a given time, and the truth of the frames it delivered. The cameras differ only in
    where the pixels are rendered."""

    def __init__(
        self,
        renderer: SwimmerRenderer,
        clock: Clock,
        params: SimCameraParams,
        rng: np.random.Generator,
        advance: Callable[[], None],
        captures_kept: int,
    ) -> None:
        self.renderer = renderer
        self.clock = clock
        self.period_ns = round(1e9 / params.fps)
        self.latency_ns = params.latency_frames * self.period_ns
        self._rng = rng
        self._advance = advance
        self._captures: deque[Capture] = deque(maxlen=captures_kept)
        self._truths: deque[FrameTruth] = deque(maxlen=_TRUTH_KEPT)
        self._last_seq = -1
        self.is_open = False
        self.frames_delivered = 0
        self.last_truth: FrameTruth | None = None

    def capture_time_ns(self, seq: int) -> int:
        return seq * self.period_ns

    def _new_capture(
        self,
        seq: int,
        state: TrueState,
        vx_mm_s: float,
        vy_mm_s: float,
        turn_rate_rad_s: float,
        field_scale: float,
    ) -> Capture:
        """Keep the world at capture seq, with its noise slice drawn now. RT-safe."""
        off = self.renderer.draw_noise_offset(self._rng)
        cap = Capture(seq, state, vx_mm_s, vy_mm_s, turn_rate_rad_s, field_scale, off)
        self._captures.append(cap)
        return cap

    def _due(self, ready_ns: int) -> Capture | None:
        """The newest capture ready by ready_ns, if it was not delivered yet."""
        for c in reversed(self._captures):
            if c.state.t_ns <= ready_ns:
                return None if c.seq <= self._last_seq else c
        return None

    def _deliver(self, cap: Capture, image: np.ndarray, centre_px, bbox_px) -> Frame:
        self._last_seq = cap.seq
        self.frames_delivered += 1
        truth = FrameTruth(cap.seq, cap.state, centre_px, bbox_px)
        self._truths.append(truth)
        self.last_truth = truth
        return Frame(image, cap.state.t_ns, cap.seq)

    def frame_truth(self, seq: int) -> FrameTruth | None:
        """The truth of a recently delivered frame (the last 256), else None."""
        for t in reversed(self._truths):
            if t.seq == seq:
                return t
        return None


class SimCamera(CaptureBook):
    """hal.Camera for the simulated bench, rendering in the caller's process."""

    def __init__(
        self,
        renderer: SwimmerRenderer,
        clock: Clock,
        params: SimCameraParams,
        rng: np.random.Generator,
        advance: Callable[[], None] = _nothing,
    ) -> None:
        # Newer-than-ready captures are at most latency_frames + 1; keep a little more.
        super().__init__(renderer, clock, params, rng, advance, params.latency_frames + 4)

    def add_capture(
        self,
        seq: int,
        state: TrueState,
        vx_mm_s: float,
        vy_mm_s: float,
        turn_rate_rad_s: float,
        field_scale: float,
    ) -> None:
        """Bench side: the world at capture seq (state.t_ns = its capture time). RT-safe."""
        self._new_capture(seq, state, vx_mm_s, vy_mm_s, turn_rate_rad_s, field_scale)

    # -- hal.Camera -----------------------------------------------------------------------

    def open(self) -> None:
        """Start delivering frames (the sensor free-runs from loop time 0). Not RT-safe."""
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def read(self) -> Frame | None:
        """Newest frame ready by now, or None if it was already delivered. RT-safe.

        Costs one render (~1 ms at 1280 x 1024) when a frame is delivered."""
        if not self.is_open:
            raise RuntimeError("SimCamera.read() before open()")
        self._advance()
        cap = self._due(self.clock.now_ns() - self.latency_ns)
        if cap is None:
            return None
        out = render_capture(self.renderer, cap.render_args())
        return self._deliver(cap, out.image, out.centre_px, out.bbox_px)
