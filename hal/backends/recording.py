"""Recording: any camera's frames, with their timestamps, to a lossless video plus a CSV.

    <stem>.avi   the images, lossless: raw Y800 (Mono8, about 0.5 ms per 1280 x 1024 frame
                 to write, 1.3 MB per frame) or FFV1 (about 45 % smaller, about 20 ms per
                 frame: keeps up with roughly 40 fps on one core). Colour frames: FFV1.
    <stem>.csv   one row per frame written: frame (index in the video), seq (the camera's
                 sequence number: gaps are frames the camera dropped), t_ns (capture time on
                 the loop clock).

hal.backends.opencv_camera replays the pair (same frames, seq and t_ns). Frames are encoded
on a writer thread so the loop only enqueues; a full queue drops the frame from the
recording (counted in stats.not_recorded), never blocks the loop.

RecordingCamera wraps any hal.Camera: read() passes every frame through and records it.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.messages import Frame
from hal.protocols import Camera

CSV_HEADER = "frame,seq,t_ns\n"
CODECS = {"raw": "Y800", "ffv1": "FFV1"}
_INSTALL = "recording needs OpenCV: `pip install opencv-python-headless`"
_STOP = object()


class RecordingError(RuntimeError):
    pass


@dataclass
class RecordingStats:
    written: int = 0
    not_recorded: int = 0  # the writer fell behind (queue full) or a frame did not fit
    last_error: str | None = None


class FrameRecorder:
    """Writes frames to <stem>.avi + <stem>.csv on a writer thread.

    fps_hz is only the rate written in the video's header (players use it); replay timing
    comes from the CSV. queue_frames bounds the memory held for frames not yet written."""

    def __init__(
        self, stem: str | Path, fps_hz: float, codec: str = "raw", queue_frames: int = 64
    ) -> None:
        if codec not in CODECS:
            raise ValueError(f"codec {codec!r}: one of {', '.join(CODECS)}")
        if not fps_hz > 0.0:
            raise ValueError(f"fps_hz must be > 0, got {fps_hz}")
        stem = Path(stem)
        self.video_path = stem.with_suffix(".avi")
        self.csv_path = stem.with_suffix(".csv")
        self.fps_hz = fps_hz
        self.codec = codec
        self.stats = RecordingStats()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_frames)
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._csv: Any = None
        self._shape: tuple[int, ...] | None = None

    def open(self) -> None:
        """Create the files and start the writer thread. Not RT-safe."""
        try:
            import cv2
        except ImportError as e:
            raise RecordingError(_INSTALL) from e
        self._cv2 = cv2
        self.video_path.parent.mkdir(parents=True, exist_ok=True)
        self._csv = open(self.csv_path, "w", newline="")
        self._csv.write(CSV_HEADER)
        self._thread = threading.Thread(target=self._run, name="frame-recorder", daemon=True)
        self._thread.start()

    def put(self, frame: Frame, block: bool = False) -> bool:
        """Queue a frame for writing; False (counted) if the writer is behind. RT-safe.

        block=True waits for room instead (not RT-safe): on a virtual clock, where no
        deadline is kept, every frame is recorded."""
        try:
            self._queue.put(self._item(frame), block=block)
            return True
        except queue.Full:
            self.stats.not_recorded += 1
            return False

    def _item(self, frame: Frame) -> Any:
        """What the writer thread gets for this frame (a subclass may add to it). RT-safe."""
        return frame

    def close(self) -> RecordingStats:
        """Write what is queued, then close both files. Not RT-safe."""
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
            self._thread = None
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._csv is not None:
            self._csv.close()
            self._csv = None
        return self.stats

    def _start_video(self, image: Any) -> None:
        cv2 = self._cv2
        h, w = image.shape[:2]
        color = image.ndim == 3
        # Y800 is gray only; colour frames go to FFV1, which is lossless for BGR too.
        fourcc = CODECS["ffv1"] if color else CODECS[self.codec]
        self._writer = cv2.VideoWriter(
            str(self.video_path),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*fourcc),
            self.fps_hz,
            (w, h),
            isColor=color,
        )
        if not self._writer.isOpened():
            raise RecordingError(f"OpenCV can not write {fourcc} to {self.video_path}")
        self._shape = image.shape

    def _run(self) -> None:
        """The writer thread: encode frames in order, one CSV row per frame written."""
        while (item := self._queue.get()) is not _STOP:
            try:
                self._write_one(item)
            except Exception as e:  # keep recording the frames that fit
                self.stats.not_recorded += 1
                self.stats.last_error = f"{type(e).__name__}: {e}"

    def _write_one(self, f: Frame) -> None:
        """Encode one queued item (a frame here) and its CSV row; raise to count it lost."""
        if self._writer is None:
            self._start_video(f.image)
        if f.image.shape != self._shape:
            raise RecordingError(f"frame {f.seq} is {f.image.shape}, the recording {self._shape}")
        self._writer.write(f.image)
        self._written(f)

    def _written(self, f: Frame) -> None:
        self._csv.write(f"{self.stats.written},{f.seq},{f.t_ns}\n")
        self.stats.written += 1


class RecordingCamera:
    """hal.Camera that records every frame the wrapped camera delivers."""

    def __init__(self, camera: Camera, recorder: FrameRecorder) -> None:
        self.camera = camera
        self.recorder = recorder

    def open(self) -> None:
        self.recorder.open()
        self.camera.open()

    def read(self) -> Frame | None:
        """The wrapped camera's read(), each frame also queued for the recording. RT-safe."""
        f = self.camera.read()
        if f is not None:
            self.recorder.put(f)
        return f

    def close(self) -> None:
        try:
            self.camera.close()
        finally:
            self.recorder.close()
