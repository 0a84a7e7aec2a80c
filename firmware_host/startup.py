"""From open devices to the first tick (firmware_host.loop.ClosedLoop.run).

    acquire_swimmer   wait for the first frame, find the swimmer in the whole image (the
                      tracker's own search window comes later), seed the filter
    settle            poll until fresh frames arrive, tracking each one: the acquisition took
                      a while, and the first tick should see a fresh frame
    lock_to_camera    sync = camera: the camera's frame period and when its frames arrive

Any failure is a StartupError: the run then ends SAFE before the coils were ever driven.
None of this is on the hot path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hal import Camera, Clock, Frame, Measurement
from tracker.heading import resolve_heading

_WAIT_NS = 2_000_000_000  # each step gives up after 2 s
_POLL_NS = 100_000  # how finely frame arrivals are timed
_SYNC_FRAMES = 6  # frames timed at lock (the first may have waited: not used for timing)
_DEG = 180.0 / math.pi


class StartupError(RuntimeError):
    pass


@dataclass
class StartUp:
    clock: Clock
    camera: Camera
    acquire: Callable  # image -> bbox (u, v, w, h) or None: the whole-frame search
    tracker: object
    est: object
    cam_map: object
    log: object  # firmware_host.runlog.RunLog
    track: Callable[[Frame, np.ndarray], Measurement]  # the tick's tracking, into a row
    stale_ns: int  # a frame older than this on arrival is not fresh
    n_columns: int  # of a tick row (track() writes into a scratch one)

    def acquire_swimmer(self, heading_hint_rad: float, poll_ns: int) -> Frame:
        """The first frame, with the swimmer found in it and the filter seeded from it."""
        clock = self.clock
        t_end = clock.now_ns() + _WAIT_NS
        frame = None
        while frame is None and clock.now_ns() < t_end:
            clock.sleep_until(clock.now_ns() + poll_ns)
            frame = self.camera.read()
        if frame is None:
            raise StartupError("no camera frame within 2 s")
        bbox = self.acquire(frame.image)
        if bbox is None:
            raise StartupError("swimmer not found in the first frame")
        self.tracker.init(frame.image, bbox)
        r = self.tracker.update(frame.image)
        x_mm, y_mm = self.cam_map.to_mm(*r.center)
        heading = heading_hint_rad
        if r.heading is not None:
            # The body is symmetric end to end: take the branch nearest the path's start.
            heading = resolve_heading(self.cam_map.heading_to_mm(r.heading, r.center), heading)
        self.est.reset(x_mm, y_mm, heading, frame.t_ns)
        self.log.event(
            f"acquired swimmer at ({x_mm:.2f}, {y_mm:.2f}) mm, "
            f"heading {heading * _DEG:.1f} deg, bbox {tuple(round(v) for v in bbox)}"
        )
        return frame

    def settle(self, n_frames: int) -> list[tuple[int, Frame]]:
        """Poll the camera every 0.1 ms until n_frames fresh frames (no older on arrival
        than the stale-frame limit) have arrived, tracking every new frame. Returns (arrival
        time, frame) for the fresh ones; the last is the newest frame tracked."""
        clock, cam = self.clock, self.camera
        t_end = clock.now_ns() + _WAIT_NS
        scratch = np.full(self.n_columns, np.nan)
        got: list[tuple[int, Frame]] = []
        while len(got) < n_frames and clock.now_ns() < t_end:
            clock.sleep_until(clock.now_ns() + _POLL_NS)
            f = cam.read()
            if f is not None:
                now = clock.now_ns()
                self.est.update(self.track(f, scratch))
                if now - f.t_ns <= self.stale_ns:
                    got.append((now, f))
        if len(got) < n_frames:
            raise StartupError(f"fewer than {n_frames} fresh camera frames in 2 s")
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
