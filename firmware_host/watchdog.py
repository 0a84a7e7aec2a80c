"""The watchdog: every condition that ends a run SAFE, checked each tick on loop time.

Pure: it reads no clock and touches no device. The loop feeds it the tick's deadline, the
frame (or None), the measurement, the pose and how long the tick ran, and a non-None return
is the reason to trip (firmware_host.safety.Safety.trip zeroes the coils, then logs it).
Conditions ([safety] in the config):

    camera timeout   no new frame for longer than camera_timeout_s (since the last arrival)
    stale frame      a frame that is not newer than the last one (seq or capture time), or
                     that was captured longer than stale_frame_s before it arrived
    tracker lost     lost since the capture of the first lost frame, for longer than
                     lost_timeout_s (any tracked frame ends the episode)
    region           the pose outside region_radius_mm of the dish centre, or not finite
    no progress      the swimmer's progress along the path (the servo's s) has not gained
                     progress_min_mm over its lowest value since the last gain for longer
                     than progress_timeout_s: stuck, or turning at a corner without end
    hard limit       a tick still running tick_hard_limit_ms after its deadline
    miss streak      max_miss_streak consecutive ticks that overran their period

Backend errors, exceptions and signals trip directly in the loop, not here.
"""

from __future__ import annotations

import math

from firmware_host.run_params import SafetyParams
from hal import Frame, Measurement, Pose


class Watchdog:
    def __init__(self, params: SafetyParams) -> None:
        self.p = params
        self.camera_timeout_ns = round(params.camera_timeout_s * 1e9)
        self.stale_ns = round(params.stale_frame_s * 1e9)
        self.lost_timeout_ns = round(params.lost_timeout_s * 1e9)
        self.hard_limit_ns = round(params.tick_hard_limit_ms * 1e6)
        self.region_r2_mm2 = params.region_radius_mm**2
        self.progress_timeout_ns = round(params.progress_timeout_s * 1e9)
        self.start(0)

    def start(self, t_ns: int, last_seq: int = -1, last_frame_t_ns: int | None = None) -> None:
        """Begin watching at loop time t_ns; the last frame seen before (start-up) if any."""
        self._arrival_ns = int(t_ns)
        self._seq = int(last_seq)
        self._frame_t_ns = last_frame_t_ns
        self._lost_since_ns: int | None = None
        self._progress_ns = int(t_ns)  # when the progress last gained progress_min_mm
        self._s_low_mm = math.inf  # the lowest progress since then

    def restart_progress(self, t_ns: int) -> None:
        """The path begins (again) at t_ns: an operator's START, a new path. RT-safe."""
        self._progress_ns = int(t_ns)
        self._s_low_mm = math.inf

    def clear_lost(self) -> None:
        """A new target was selected: any loss episode of the old one ends. RT-safe."""
        self._lost_since_ns = None

    def frame(self, now_ns: int, frame: Frame | None) -> str | None:
        """A tick's camera result (None: no new frame). RT-safe."""
        if frame is None:
            quiet = now_ns - self._arrival_ns
            if quiet > self.camera_timeout_ns:
                return f"camera timeout: no new frame for {quiet / 1e6:.1f} ms"
            return None
        if frame.seq <= self._seq or (
            self._frame_t_ns is not None and frame.t_ns <= self._frame_t_ns
        ):
            return (
                f"stale frame: seq {frame.seq} captured at {frame.t_ns} ns is not newer than "
                f"seq {self._seq} at {self._frame_t_ns} ns"
            )
        age = now_ns - frame.t_ns
        if age > self.stale_ns:
            return f"stale frame: seq {frame.seq} arrived {age / 1e6:.1f} ms after its capture"
        self._arrival_ns = now_ns
        self._seq = frame.seq
        self._frame_t_ns = frame.t_ns
        return None

    def tracking(self, now_ns: int, meas: Measurement | None) -> str | None:
        """The tracker's verdict on this tick's frame (None: no frame this tick). RT-safe."""
        if meas is not None:
            if not meas.lost:
                self._lost_since_ns = None
                return None
            if self._lost_since_ns is None:
                self._lost_since_ns = meas.t_ns
        if self._lost_since_ns is not None:
            lost = now_ns - self._lost_since_ns
            if lost > self.lost_timeout_ns:
                return f"tracker lost for {lost / 1e6:.0f} ms (> {self.p.lost_timeout_s} s)"
        return None

    def pose(self, pose: Pose) -> str | None:
        """The pose the controller is about to act on. RT-safe."""
        x, y = pose.x_mm, pose.y_mm
        if not (math.isfinite(x) and math.isfinite(y)):
            return "estimate is not finite"
        if x * x + y * y > self.region_r2_mm2:
            return (
                f"swimmer outside the allowed region: ({x:.1f}, {y:.1f}) mm, "
                f"radius {self.p.region_radius_mm} mm"
            )
        return None

    def progress(self, now_ns: int, s_mm: float) -> str | None:
        """The servo's progress along the path this tick. A gain of progress_min_mm over the
        lowest value since the last gain restarts the clock; falling back (noise, a drift, a
        path begun again) only lowers that mark, so a swimmer jostled back and forth in place
        still trips. RT-safe."""
        if s_mm > self._s_low_mm + self.p.progress_min_mm:
            self._progress_ns = now_ns
            self._s_low_mm = s_mm
        elif s_mm < self._s_low_mm:
            self._s_low_mm = s_mm
        idle = now_ns - self._progress_ns
        if idle > self.progress_timeout_ns:
            return (
                f"no progress along the path for {idle / 1e9:.2f} s (> "
                f"{self.p.progress_timeout_s} s; s = {s_mm:.2f} mm)"
            )
        return None

    def running_time(self, since_deadline_ns: int) -> str | None:
        """A tick still running this long after its deadline. RT-safe."""
        if since_deadline_ns > self.hard_limit_ns:
            return (
                f"tick over the hard limit: {since_deadline_ns / 1e6:.2f} ms after its deadline "
                f"(> {self.p.tick_hard_limit_ms} ms)"
            )
        return None

    def misses(self, streak: int) -> str | None:
        """Consecutive overrunning ticks so far. RT-safe."""
        if streak >= self.p.max_miss_streak:
            return f"{streak} consecutive deadline misses"
        return None
