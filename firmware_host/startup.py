"""From open devices to the first tick (firmware_host.loop.ClosedLoop.run).

    acquire_swimmer   wait for the first frame, find the swimmer in the whole image (the
                      tracker's own search window comes later), seed the filter
    settle            poll until fresh frames arrive, tracking each one: the acquisition took
                      a while, and the first tick should see a fresh frame
    first_deadline    when the ticks begin and at what period: at once (sync = fixed), or
                      locked to the camera's frames (sync = camera)

Any failure is a StartupError: the run then ends SAFE before the coils were ever driven (with
an operator console, a swimmer not found is not the end: the operator selects it by hand,
firmware_host.operator). None of this is on the hot path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from firmware_host.scheduler import CameraPhaseLock
from firmware_host.tick import track_frame
from hal import Camera, Clock, Frame, Measurement
from tracker.measurement import to_measurement

_WAIT_NS = 2_000_000_000  # each step gives up after 2 s
_POLL_NS = 100_000  # how finely frame arrivals are timed
_SYNC_FRAMES = 6  # frames timed at lock (the first may have waited: not used for timing)
_DEG = 180.0 / math.pi


class StartupError(RuntimeError):
    pass


class AcquisitionFailed(StartupError):
    """Frames arrive, but the whole-frame search did not find the swimmer."""


def init_target(
    tracker, est, cam_map, frame: Frame, bbox, heading_hint_rad: float, point=None
) -> Measurement:
    """(Re)initialise the tracker on the body inside bbox (u, v, w, h) px of frame, or, when
    point (u, v) is given and the tracker can (`init_at_point`), around that point; then seed
    the filter there. The heading is the image's axis on the branch nearest the hint (the
    body is symmetric end to end). Not RT-safe."""
    if point is not None:
        tracker.init_at_point(frame.image, point)
    else:
        tracker.init(frame.image, bbox)
    m = to_measurement(tracker.update(frame.image), cam_map, heading_hint_rad, frame.t_ns)
    heading = heading_hint_rad if m.heading_rad is None else m.heading_rad
    est.reset(m.x_mm, m.y_mm, heading, frame.t_ns)
    return m


@dataclass(frozen=True)
class FirstDeadline:
    period_ns: int  # the tick period (sync = camera: the camera's frame period)
    t0_ns: int | None  # the first deadline (None: at once)
    lock: CameraPhaseLock | None  # sync = camera: keeps the ticks on the frames
    arrival_ns: int  # when the newest frame arrived
    frame: Frame  # the newest frame (tracked when a swimmer is targeted)


@dataclass
class StartUp:
    clock: Clock
    camera: Camera
    acquire: Callable  # image -> bbox (u, v, w, h) or None: the whole-frame search
    tracker: object
    est: object
    cam_map: object
    log: object  # firmware_host.runlog.RunLog
    stale_ns: int  # a frame older than this on arrival is not fresh
    cancelled: Callable[[], bool] = lambda: False  # a signal came: give up at once
    targeted: bool = False  # the swimmer was found: settle() tracks every frame

    def _check(self) -> None:
        if self.cancelled():
            raise StartupError("cancelled by a signal")

    def acquire_swimmer(self, heading_hint_rad: float, poll_ns: int) -> Frame:
        """The first frame, with the swimmer found in it and the filter seeded from it."""
        clock = self.clock
        t_end = clock.now_ns() + _WAIT_NS
        frame = None
        while frame is None and clock.now_ns() < t_end:
            self._check()
            clock.sleep_until(clock.now_ns() + poll_ns)
            frame = self.camera.read()
        self._check()
        if frame is None:
            raise StartupError("no camera frame within 2 s")
        bbox = self.acquire(frame.image)
        if bbox is None:
            raise AcquisitionFailed("swimmer not found in the first frame")
        m = init_target(self.tracker, self.est, self.cam_map, frame, bbox, heading_hint_rad)
        self.targeted = True
        heading = heading_hint_rad if m.heading_rad is None else m.heading_rad
        self.log.event(
            f"acquired swimmer at ({m.x_mm:.2f}, {m.y_mm:.2f}) mm, "
            f"heading {heading * _DEG:.1f} deg, bbox {tuple(round(v) for v in bbox)}"
        )
        return frame

    def settle(self, n_frames: int) -> list[tuple[int, Frame]]:
        """Poll the camera every 0.1 ms until n_frames fresh frames (no older on arrival
        than the stale-frame limit) have arrived, tracking every new frame. Returns (arrival
        time, frame) for the fresh ones; the last is the newest frame tracked."""
        clock, cam = self.clock, self.camera
        t_end = clock.now_ns() + _WAIT_NS
        got: list[tuple[int, Frame]] = []
        ages_ns: list[int] = []  # every frame's age on arrival: said when start-up gives up
        while len(got) < n_frames and clock.now_ns() < t_end:
            self._check()
            clock.sleep_until(clock.now_ns() + _POLL_NS)
            f = cam.read()
            if f is not None:
                now = clock.now_ns()
                if self.targeted:
                    self.est.update(track_frame(self.tracker, self.est, self.cam_map, f)[1])
                ages_ns.append(now - f.t_ns)
                if now - f.t_ns <= self.stale_ns:
                    got.append((now, f))
        if len(got) < n_frames:
            raise StartupError(_too_few_fresh(n_frames, len(got), ages_ns, self.stale_ns))
        return got

    def lock_to_camera(self) -> tuple[int, int, Frame]:
        """sync = camera: (the camera's frame period, when its newest frame was due to arrive,
        that frame). A frame can arrive late (the first one may have waited, a camera can
        stall), never early, so the delay from capture to arrival is the least seen over
        several frames."""
        got = self.settle(_SYNC_FRAMES)
        (_, f1), (_, f2) = got[1], got[-1]
        period = round((f2.t_ns - f1.t_ns) / max(1, f2.seq - f1.seq))
        if not 5_000_000 <= period <= 50_000_000:
            raise StartupError(
                f"camera sync: the camera's period {period / 1e6:.3f} ms is outside the "
                "loop's 20-200 Hz"
            )
        delay = min(a - f.t_ns for a, f in got[1:])
        return period, f2.t_ns + delay, f2

    def first_deadline(self, sync: str, period_ns: int, sync_offset_ns: int) -> FirstDeadline:
        """sync = fixed: the ticks begin at once at period_ns, after one fresh frame.
        sync = camera: at the camera's period, each tick sync_offset_ns after a frame is due
        to arrive (one period later than the newest; later still if that moment has passed)."""
        if sync != "camera":
            ((arrival_ns, frame),) = self.settle(1)
            return FirstDeadline(period_ns, None, None, arrival_ns, frame)
        period, arrival_ns, frame = self.lock_to_camera()
        t0 = arrival_ns + period + sync_offset_ns
        now = self.clock.now_ns()
        if t0 <= now:  # the last frame came late: lock onto a later one
            t0 += ((now - t0) // period + 1) * period
        lock = CameraPhaseLock(period, t0 - (frame.t_ns + period))
        self.log.event(
            f"camera sync: period {period} ns ({1e9 / period:.3f} Hz), "
            f"ticks {(t0 - frame.t_ns - period) / 1e6:.3f} ms after each capture"
        )
        return FirstDeadline(period, t0, lock, arrival_ns, frame)


def _too_few_fresh(n_frames: int, n_fresh: int, ages_ns: list[int], stale_ns: int) -> str:
    """Why start-up gave up on the camera, in words a user can act on: no frames at all, or
    frames that all arrived older than safety.stale_frame_s (a camera whose latency exceeds
    the limit never starts: found by the robustness sweep, 3 frames of latency at 50 fps)."""
    msg = f"fewer than {n_frames} fresh camera frames in 2 s"
    if not ages_ns:
        return msg + " (no frame arrived)"
    age_ms = sorted(ages_ns)[len(ages_ns) // 2] / 1e6
    return (
        f"{msg} ({len(ages_ns)} arrived, {n_fresh} fresh; median age on arrival "
        f"{age_ms:.1f} ms against safety.stale_frame_s = {stale_ns / 1e6:.1f} ms: if the "
        "camera's latency is above that limit, raise safety.stale_frame_s)"
    )
