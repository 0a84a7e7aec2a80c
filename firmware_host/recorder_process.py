"""The recorder process of `run --record raw|overlay`: reads the run's frame and record rings
and encodes, so the loop process never encodes an image (DESIGN.md, processes around the loop).

    python -m firmware_host.recorder_process -     (the spec: one JSON line on stdin)

firmware_host.recording (the loop's side) creates the two rings, starts this process and
copies each recorded frame, after its tick's record, into them. Here the console's own ring
reader (firmware_host.console.recorder.ConsoleRecorder) pumps every frame out of the frame
ring into the writer: the project's lossless FrameRecorder (raw: rec.avi + rec.csv) or
OverlayWriter (the marks drawn from the frame's record: overlay.mp4 / .avi + overlay.csv).
With block=True a writer that is behind holds the pump, never drops: the ring is the one
place a frame is lost (the loop counts those from the ring's words), and the loop on the
virtual clock waits for the pump's ack, so there none is.

Protocol with the loop process: after the writer opened, one line {"ready": true} (or
{"error": ...} and exit 1) on stdout; after each pump that took a frame, a byte on the
wake pipe (spec wake_fd; the loop waits on it for room, and sees its end when this process
dies); stdin's end (the loop closed it, or the loop process is gone) means the run is over:
the ring is drained, the files closed, and one line {"written", "failed", "lost", "error"}
printed. SIGINT is ignored (Ctrl-C is the loop's) and SIGTERM drains and ends the same way.
Not RT-safe: its own process, never the loop's.
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_host.console.recorder import ConsoleRecorder
from firmware_host.console.ring import FrameRing, RecordRing
from firmware_host.ticklog import IDX, N_FIELDS
from hal.backends.recording import FrameRecorder, RecordingError
from hal.messages import Frame

PUMP_PERIOD_S = 0.005  # the ring is read this often: 0.5 frame at 100 frames/s
QUEUE_FRAMES = 64  # frames held for the encoder thread (84 MB at 1280 x 1024 Mono8)


@dataclass
class RecorderSpec:
    """What the loop tells this process (JSON on stdin)."""

    mode: str  # raw | overlay
    frames: str  # the frame ring's shared-memory name
    records: str  # the record ring's
    stem: str  # the files' path without suffix (run folder / rec or overlay)
    fps_hz: float
    wake_fd: int
    fourcc: str = "Y800"
    suffix: str = ".avi"
    path_px: list = field(default_factory=list)  # overlay: the path as image points
    camera_map: dict = field(default_factory=dict)  # overlay: CameraCalibration's fields


class OverlayWriter(FrameRecorder):
    """The overlay video: a FrameRecorder (same queue, thread, CSV and close) whose items are
    the frame and its tick's record out of the record ring (the loop writes the record
    first), drawn (firmware_host.overlay) and encoded in the writer thread."""

    def __init__(self, stem: Path, fps_hz: float, fourcc: str, suffix: str, painter, records):
        super().__init__(stem, fps_hz, "raw", QUEUE_FRAMES)
        self.video_path = stem.with_suffix(suffix)
        self.fourcc, self.painter = fourcc, painter
        self.records: RecordRing = records
        self._by_seq: dict[int, np.ndarray] = {}  # records read, their frame not yet
        self._next_rec = 0

    def record_of(self, seq: int) -> np.ndarray:
        """The record of the tick that tracked frame `seq` (NaN, drawn without marks, if the
        record ring no longer holds it: the recorder fell far behind)."""
        got, self._next_rec = self.records.read_since(self._next_rec)
        for r in got:
            self._by_seq[int(r[IDX["frame_seq"]])] = r
        rec = self._by_seq.pop(seq, None)
        for old in [s for s in self._by_seq if s < seq]:  # their frames were lost
            del self._by_seq[old]
        return rec if rec is not None else np.full(N_FIELDS, np.nan)

    def _item(self, frame: Frame) -> tuple[Frame, np.ndarray]:
        return frame, self.record_of(frame.seq)

    def _write_one(self, item: tuple[Frame, np.ndarray]) -> None:
        frame, rec = item
        out = self.painter.draw(frame.image, rec)
        if self._writer is None:
            h, w = out.shape[:2]
            code = self._cv2.VideoWriter_fourcc(*self.fourcc)
            self._writer = self._cv2.VideoWriter(str(self.video_path), code, self.fps_hz, (w, h))
            if not self._writer.isOpened():
                raise RecordingError(f"OpenCV can not write {self.fourcc} here")
        self._writer.write(out)
        self._written(frame)


def make_writer(spec: RecorderSpec, records: RecordRing):
    """The raw recorder or the overlay writer the spec asks for."""
    stem = Path(spec.stem)
    if spec.mode == "raw":
        return FrameRecorder(stem, spec.fps_hz, "raw", QUEUE_FRAMES)
    from firmware_host.overlay import OverlayPainter
    from hal import CameraCalibration

    pts = np.array(spec.path_px, dtype=np.int32).reshape(-1, 1, 2)
    painter = OverlayPainter(pts, CameraCalibration(**spec.camera_map))
    return OverlayWriter(stem, spec.fps_hz, spec.fourcc, spec.suffix, painter, records)


def _say(out, **what) -> None:
    out.write(json.dumps(what) + "\n")
    out.flush()


def serve(spec: RecorderSpec, stdin_fd: int, out) -> int:
    """Pump the rings into the writer until stdin ends (or SIGTERM), then drain, close and
    report. Returns the exit code."""
    frames = FrameRing.attach(spec.frames)
    records = RecordRing.attach(spec.records)
    os.set_blocking(spec.wake_fd, False)  # a full pipe: the loop is not waiting, skip
    ending = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: ending.set())
    try:
        stem = Path(spec.stem)  # max_s 0: the run's duration bounds it, not the recorder
        rec = ConsoleRecorder(frames, stem.parent, spec.fps_hz, 0.0, frames.capacity, block=True)
        ok, why = rec.begin(make_writer(spec, records), from_index=0)  # every frame
        if not ok:
            _say(out, error=why)
            return 1
        rec.started(0)
        _say(out, ready=True)
        sel = selectors.DefaultSelector()
        sel.register(stdin_fd, selectors.EVENT_READ)
        woken_at = 0  # frames taken when the loop was last woken (started() took some)
        while not ending.is_set():
            rec.pump()
            if rec.taken != woken_at:  # after the ack: a loop waiting for room sees it
                _wake(spec.wake_fd)
                woken_at = rec.taken
            if sel.select(timeout=PUMP_PERIOD_S) and not os.read(stdin_fd, 4096):
                break  # the loop closed stdin (or is gone): the run is over
        rec.pump()  # what the loop published last
        rec.stop()
        st = rec.closed_stats
        _say(out, written=st.written, failed=st.not_recorded, lost=rec.lost, error=st.last_error)
        return 0
    finally:
        frames.close()
        records.close()


def _wake(fd: int) -> None:
    try:
        os.write(fd, b".")
    except (BlockingIOError, BrokenPipeError):
        pass  # the loop is not waiting (a full pipe) or is gone


def _read_spec(fd: int) -> RecorderSpec:
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        buf += chunk
    return RecorderSpec(**json.loads(buf))


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
    stdin_fd = sys.stdin.fileno()
    spec = _read_spec(stdin_fd)
    try:
        return serve(spec, stdin_fd, sys.stdout)
    except Exception as e:  # said to the loop, which reports the recording as failed
        _say(sys.stdout, error=f"{type(e).__name__}: {e}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
