"""The simulated camera rendering in its own process, as a real camera is its own device.

ProcessCamera is a drop-in for SimCamera (hal.Camera plus the bench-side add_capture /
capture_time_ns / frame_truth). The world stays one lazily advanced simulation in the loop's
process: the bench still snapshots it at every capture instant. What moves out is the
expensive part, rendering a 1280 x 1024 frame: each capture that can still be delivered is
sent to a child process (camera_process.serve), which renders it with the same
renderer and noise slice into a ring of frame buffers in shared memory and reports back. So
a frame is byte-identical to SimCamera's, and the loop's camera stage costs what a real
camera's read costs: a poll and the physics catch-up. The frame's image is a read-only view
of its slot in the ring, not a copy, as a camera driver hands out its DMA buffer: copying
1.3 MB per frame cost the camera stage ~0.1-0.3 ms and, by pushing the tracker's own working
set out of the CPU caches, made the next tracker update ~40 % slower (tools/bench_hotpath.py,
"fresh copy" against "hot").

read() gives the newest frame whose capture time + latency <= now *and* whose render is done
(on a wall clock a render that is late is like a frame arriving late: the previous frame, or
None). With wait_for_render (for a virtual clock, where no time passes while waiting) read()
blocks until the due frame is rendered.

Buffer reuse is safe by construction: a slot is rewritten only for a capture n_slots frames
later, and captures older than the kept window are never delivered. So a delivered image
stays as it was for n_slots - latency_frames - 1 frame periods after it arrives (7 with the
defaults): ample for the tick that tracks it; whoever keeps a frame longer copies it.
"""

from __future__ import annotations

import mmap
import os
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from hal.messages import Frame
from hal.protocols import Clock
from sim_hal.camera import Capture, CaptureBook, render_capture
from sim_hal.params import SimCameraParams
from sim_hal.render import SwimmerRenderer
from sim_hal.truth import TrueState

_START_TIMEOUT_S = 60.0
_CHILD = "import sys; from sim_hal.camera_process import serve; serve(*sys.argv[1:])"


def _nothing() -> None:
    return None


def _shm_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()


class ProcessCamera(CaptureBook):
    """hal.Camera for the simulated bench, rendering in a child process."""

    def __init__(
        self,
        renderer: SwimmerRenderer,
        clock: Clock,
        params: SimCameraParams,
        rng: np.random.Generator,
        advance: Callable[[], None] = _nothing,
        *,
        wait_for_render: bool = False,
        extra_slots: int = 8,
        rt_priority: int | None = 40,
    ) -> None:
        self.n_slots = params.latency_frames + extra_slots
        # Captures kept: fewer than the slots, so a kept capture's slot is never rewritten.
        super().__init__(renderer, clock, params, rng, advance, self.n_slots - 2)
        self.wait_for_render = wait_for_render
        self.rt_priority = rt_priority
        self.realtime_note = ""  # what the OS granted the render process
        self._shape = (params.height_px, params.width_px)
        self._rendered: dict[int, tuple[tuple[float, float], tuple[float, ...]]] = {}
        self._sent_seq = -1
        self._outstanding = 0
        self._proc: subprocess.Popen | None = None
        self._req: Connection | None = None
        self._done: Connection | None = None
        self._map: mmap.mmap | None = None
        self._buf: np.ndarray | None = None
        self.late_renders = 0  # frames not rendered yet when due (wall clock)
        self._failed: RuntimeError | None = None  # what collect() found between ticks
        self._late_seq = -1
        self.render_ns: deque[int] = deque(maxlen=100_000)  # the child's time per render

    def add_capture(
        self,
        seq: int,
        state: TrueState,
        vx_mm_s: float,
        vy_mm_s: float,
        turn_rate_rad_s: float,
        field_scale: float,
    ) -> None:
        """Bench side: the world at capture seq. Sends it to be rendered. RT-safe."""
        cap = self._new_capture(seq, state, vx_mm_s, vy_mm_s, turn_rate_rad_s, field_scale)
        if self.is_open and self._failed is None:
            try:
                self._dispatch(cap, self.clock.now_ns())
            except OSError as e:  # the child is gone: a camera fault at the next read, not
                # an error of whoever moved the world (a coil write, the loop's wait)
                self._failed = RuntimeError(f"camera process ended unexpectedly ({e})")

    def _dispatch(self, cap: Capture, now_ns: int) -> None:
        # A capture whose successor is already due is never delivered: do not render it.
        if cap.state.t_ns + self.period_ns + self.latency_ns <= now_ns or cap.seq <= self._sent_seq:
            return
        if self._outstanding >= self.n_slots - 2 and not self.wait_for_render:
            return  # the child is far behind: drop the frame, as a camera would
        args = cap.render_args()
        self._req.send((cap.seq, cap.seq % self.n_slots, args))
        self._sent_seq = cap.seq
        self._outstanding += 1

    # -- hal.Camera -----------------------------------------------------------------------

    def open(self) -> None:
        """Start the render process and wait until it is ready. Not RT-safe (~0.5 s)."""
        if self.is_open:
            return
        h, w = self._shape
        size = self.n_slots * h * w
        fd, path = tempfile.mkstemp(prefix="sim-camera-", dir=_shm_dir())
        try:
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._buf = np.frombuffer(self._map, dtype=np.uint8).reshape(self.n_slots, h, w)
        self._buf.fill(0)  # fault the pages in here, not in the first reads of a run
        self._buf.flags.writeable = False  # the child writes the slots; frames are views
        r_req, w_req = os.pipe()
        r_done, w_done = os.pipe()
        root = str(Path(__file__).resolve().parents[1])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(r_req), str(w_done), path],
                pass_fds=(r_req, w_done),
                env=env,
                stdin=subprocess.DEVNULL,
            )
        finally:
            os.close(r_req)
            os.close(w_done)
        self._req = Connection(w_req, readable=False)
        self._done = Connection(r_done, writable=False)
        try:
            self._req.send((self.renderer, self._shape, self.n_slots, self.rt_priority))
            if not self._done.poll(_START_TIMEOUT_S):
                raise RuntimeError("camera process did not start")
            msg = self._done.recv()
            if msg[0] != "ready":
                raise RuntimeError(f"camera process failed to start: {msg}")
            self.realtime_note = msg[1]
        except BaseException:
            self.close()
            raise
        finally:
            os.unlink(path)  # both sides have it mapped; nothing is left behind on a crash
        self.is_open = True
        now = self.clock.now_ns()
        for cap in self._captures:
            self._dispatch(cap, now)

    def close(self) -> None:
        """Stop the render process and release the buffers. Idempotent."""
        self.is_open = False
        proc, self._proc = self._proc, None
        if self._req is not None:
            try:
                self._req.send(None)
            except OSError:
                pass
            self._req.close()
            self._req = None
        if proc is not None:
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._done is not None:
            self._done.close()
            self._done = None
        self._buf = None
        if self._map is not None:
            try:
                self._map.close()
            except BufferError:  # a frame's view is still held: unmapped when it goes
                pass
            self._map = None

    def _receive(self, block: bool) -> None:
        """Take in the child's reports (all that are waiting; one at least if block)."""
        done = self._done
        while block or done.poll():
            block = False
            try:
                msg = done.recv()
            except EOFError:
                raise RuntimeError("camera process ended unexpectedly") from None
            if msg[0] == "error":
                raise RuntimeError(f"camera process failed: {msg[1]}")
            seq, centre, bbox, render_ns = msg
            self._rendered[seq] = (centre, bbox)
            self._outstanding -= 1
            self.render_ns.append(render_ns)

    def collect(self) -> None:
        """Take in the render process's answers that came so far, without waiting (between
        ticks: read() then has fewer to take). RT-safe."""
        if not self.is_open or self._failed is not None:
            return
        try:
            self._receive(block=False)
        except RuntimeError as e:  # the process failed: read() says so, a fault in the tick
            self._failed = e

    def read(self) -> Frame | None:
        """Newest frame ready and rendered by now, or None if none is new. RT-safe.

        Costs the physics catch-up and a poll; the image is a read-only view of the frame's
        slot in the shared ring (valid for the frames the module doc says)."""
        if not self.is_open:
            raise RuntimeError("ProcessCamera.read() before open()")
        if self._failed is not None:
            raise self._failed
        self._advance()
        self._receive(block=False)
        ready_ns = self.clock.now_ns() - self.latency_ns
        due = self._due(ready_ns)
        if due is None:
            return None
        if due.seq not in self._rendered:
            if self.wait_for_render and due.seq <= self._sent_seq:
                while due.seq not in self._rendered:
                    self._receive(block=True)
            else:
                if due.seq != self._late_seq:
                    self._late_seq = due.seq
                    self.late_renders += 1
                due = self._newest_rendered(ready_ns)
                if due is None:
                    return None
        centre, bbox = self._rendered.pop(due.seq)
        for s in [s for s in self._rendered if s < due.seq]:  # overtaken: never delivered
            del self._rendered[s]
        return self._deliver(due, self._buf[due.seq % self.n_slots], centre, bbox)

    def _newest_rendered(self, ready_ns: int) -> Capture | None:
        for c in reversed(self._captures):
            if c.seq <= self._last_seq:
                return None
            if c.state.t_ns <= ready_ns and c.seq in self._rendered:
                return c
        return None

    def __del__(self) -> None:
        if self._proc is not None:
            try:
                self.close()
            except Exception:  # at interpreter exit, best effort only
                pass


def serve(req_fd: str, done_fd: str, path: str) -> None:
    """The child process: render what is asked into the shared ring, report centre and bbox."""
    import cv2  # the child's own imports, once

    req = Connection(int(req_fd), writable=False)
    done = Connection(int(done_fd), readable=False)

    cv2.setNumThreads(1)  # one core's worth: the loop's core is the loop's
    renderer, (h, w), n_slots, priority = req.recv()
    note = _realtime(priority)
    with open(path, "r+b") as f:
        m = mmap.mmap(f.fileno(), n_slots * h * w)
    buf = np.frombuffer(m, dtype=np.uint8).reshape(n_slots, h, w)
    buf[:] = renderer.scene.background_u8  # touch every page now, not during a run
    done.send(("ready", note))
    try:
        while (msg := req.recv()) is not None:
            seq, slot, a = msg
            t0 = time.perf_counter_ns()
            out = render_capture(renderer, a, out=buf[slot])  # straight into its slot
            done.send((seq, out.centre_px, out.bbox_px, time.perf_counter_ns() - t0))
    except EOFError:  # the parent went away
        pass
    except Exception as e:
        done.send(("error", f"{type(e).__name__}: {e}"))


def _realtime(priority: int | None) -> str:
    """A camera is its own device: it should not wait behind ordinary processes. Below the
    loop's priority (it must never delay a tick), where the OS allows."""
    if priority is None:
        return "render process: ordinary scheduling (not requested)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"render process: SCHED_FIFO priority {priority} granted"
    except (OSError, AttributeError) as e:
        return f"render process: SCHED_FIFO priority {priority} refused ({type(e).__name__})"
