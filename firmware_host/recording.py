"""`run --record raw|overlay`: the run's frames recorded as the loop goes.

    raw      every frame, lossless, with the project's recorder (hal.backends.recording's
             FrameRecorder, as tools.record and the console's Record): rec.avi (Y800 for
             Mono8) + rec.csv (frame, camera seq, capture t_ns); replayable as a camera.
    overlay  a video for a talk: the frame with the path, the trail, the reference point, the
             tracker's box and the heading arrow drawn on (firmware_host.overlay) as
             overlay.mp4 (MPEG-4 Part 2, "mp4v"), or overlay.avi (Motion JPEG) when this
             OpenCV cannot write MP4; which one is tried at start and said; + overlay.csv.

The loop hands the recorder each new frame with the tick's record, between ticks (a
RecordSink: firmware_host.loop._publish). publish() copies the image and queues it to the
writer thread through a bounded queue: on the wall clock a full queue drops the frame
(counted, reported in summary.json "recording") and never blocks the tick; on the virtual
clock it waits, so every frame is recorded. --record-fps F keeps one frame per 1/F s of
capture time (default: the camera's rate, every frame).

Before a raw recording, plan() says its size per minute and refuses (ConfigError: bad
input, exit 2, nothing started) when the disk under --out cannot hold run.duration_s of it.
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_host.config import ConfigError
from firmware_host.console.recorder import CODEC_RATIO, SizeEstimate, disk_free_bytes
from firmware_host.ticklog import IDX
from hal.backends.recording import FrameRecorder, RecordingError
from hal.messages import Frame

MODES = ("raw", "overlay")
# (fourcc, suffix), tried in order: MP4 plays everywhere; Motion JPEG in an AVI is in every
# OpenCV build (its own encoder, no FFmpeg needed)
OVERLAY_FORMATS: tuple[tuple[str, str], ...] = (("mp4v", ".mp4"), ("MJPG", ".avi"))
QUEUE_FRAMES = 64  # frames held for the writer: 84 MB at 1280 x 1024 Mono8
_STOP = object()


@dataclass(frozen=True)
class FrameGeometry:
    width_px: int
    height_px: int
    fps_hz: float
    note: str = ""  # what was assumed, when the config does not say


def frame_geometry(cfg) -> FrameGeometry:
    """The camera's frame size and rate as the config gives them (Mono8, 1 byte a pixel)."""
    if cfg.run.backend == "sim":
        c = cfg.sim.camera
        return FrameGeometry(c.width_px, c.height_px, c.fps)
    cam = cfg.camera
    if cam.backend == "vimba":
        w, h, fps = cam.vimba.roi_width_px, cam.vimba.roi_height_px, 0.0
    else:
        w, h, fps = cam.opencv.width_px, cam.opencv.height_px, cam.opencv.fps_hz
    note = []
    if not (w and h):  # the device's own size: the paper's camera (Mako U-130B)
        w, h = 1280, 1024
        note.append("frame size assumed 1280 x 1024")
    if not fps:
        fps = cfg.run.rate_hz
        note.append(f"frame rate assumed run.rate_hz = {fps:g} Hz")
    return FrameGeometry(w, h, fps, "; ".join(note))


def pick_overlay_format(
    folder: str | Path, formats: tuple[tuple[str, str], ...] = OVERLAY_FORMATS
) -> tuple[str, str, str]:
    """The first (fourcc, suffix) this OpenCV writes: a 4-frame 64 x 64 clip in `folder`,
    kept only long enough to see it has bytes. Returns (fourcc, suffix, note); the note
    says when the first choice failed. Raises RecordingError when none works."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    failed = []
    for fourcc, suffix in formats:
        probe = folder / f".probe-{fourcc}{suffix}"
        w = cv2.VideoWriter(str(probe), cv2.VideoWriter_fourcc(*fourcc), 10.0, (64, 64))
        ok = w.isOpened()
        if ok:
            for i in range(4):
                w.write(np.full((64, 64, 3), 60 * i, np.uint8))
        w.release()
        ok = ok and probe.is_file() and probe.stat().st_size > 0
        probe.unlink(missing_ok=True)
        if ok:
            note = f"{', '.join(failed)} not available in this OpenCV: " if failed else ""
            return fourcc, suffix, note + f"{fourcc} {suffix}"
        failed.append(f"{fourcc} {suffix}")
    raise RecordingError(f"OpenCV can write none of {', '.join(failed)}")


class OverlayWriter:
    """The overlay video on a writer thread: draws (firmware_host.overlay) and encodes each
    queued (image, record), and one CSV row per frame written (frame, seq, t_ns)."""

    def __init__(self, stem: Path, fps_hz: float, fourcc: str, suffix: str, painter) -> None:
        self.video_path = stem.with_suffix(suffix)
        self.csv_path = stem.with_suffix(".csv")
        self.fps_hz, self.fourcc, self.painter = fps_hz, fourcc, painter
        self.written = self.not_recorded = 0
        self.last_error: str | None = None
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_FRAMES)
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._csv: Any = None

    def open(self) -> None:
        """The CSV, and the writer thread (the video opens at the first frame). Not RT-safe."""
        self._csv = open(self.csv_path, "w", newline="")
        self._csv.write("frame,seq,t_ns\n")
        self._thread = threading.Thread(target=self._run, name="overlay-writer", daemon=True)
        self._thread.start()

    def put(self, item: tuple[np.ndarray, np.ndarray], block: bool) -> bool:
        try:
            self._queue.put(item, block=block)
            return True
        except queue.Full:
            self.not_recorded += 1
            return False

    def close(self) -> None:
        """What is queued is written, then both files closed. Not RT-safe."""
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

    def _run(self) -> None:
        import cv2

        while (item := self._queue.get()) is not _STOP:
            image, rec = item
            try:
                out = self.painter.draw(image, rec)
                if self._writer is None:
                    h, w = out.shape[:2]
                    code = cv2.VideoWriter_fourcc(*self.fourcc)
                    self._writer = cv2.VideoWriter(str(self.video_path), code, self.fps_hz, (w, h))
                    if not self._writer.isOpened():
                        raise RecordingError(f"OpenCV can not write {self.fourcc} here")
                self._writer.write(out)
                seq, t_ns = int(rec[IDX["frame_seq"]]), int(rec[IDX["frame_t_ns"]])
                self._csv.write(f"{self.written},{seq},{t_ns}\n")
                self.written += 1
            except Exception as e:  # keep the frames that can be written
                self.not_recorded += 1
                self.last_error = f"{type(e).__name__}: {e}"


class RunRecorder:
    """The RecordSink of `run --record` (plan, open, publish per tick, close)."""

    def __init__(
        self,
        mode: str,
        cfg,
        path,
        record_fps_hz: float | None = None,
        *,
        free_bytes: Callable[[Path], int] | None = None,
    ) -> None:
        if mode not in MODES:
            raise ConfigError(f"--record {mode!r}: one of {', '.join(MODES)}")
        self.mode = mode
        self.cfg, self.path = cfg, path
        self.geometry = frame_geometry(cfg)
        fps = self.geometry.fps_hz if record_fps_hz is None else record_fps_hz
        if not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
            raise ConfigError(f"--record-fps {fps!r}: expected 0 < F <= 1000 frames/s")
        self.fps_hz = min(fps, self.geometry.fps_hz)  # never more frames than the camera's
        # the virtual clock keeps no deadline: wait for the writer, record every frame
        self.block = cfg.run.backend == "sim" and not cfg.run.realtime
        self.free_bytes = free_bytes  # None: the disk's own (disk_free_bytes)
        self.fourcc, self.suffix, self.format_note = "Y800", ".avi", ""
        self._writer: FrameRecorder | OverlayWriter | None = None
        self._t0_ns: int | None = None
        self._slot = -1
        self.offered = 0  # frames the loop handed over that the record rate keeps
        self.dropped = 0  # of those, not queued: the writer was behind (wall clock only)
        self._closed: dict | None = None

    # ---- before the run ------------------------------------------------------------------
    def estimate(self, out_root: str | Path) -> SizeEstimate:
        """A raw recording's size: frame bytes x frames/s x 60 (Y800 stores them as they
        are), and what run.duration_s of it needs against the free space under out_root."""
        g = self.geometry
        per_min = g.width_px * g.height_px * self.fps_hz * 60.0 * CODEC_RATIO["raw"]
        dur_s = self.cfg.run.duration_s
        free = int((self.free_bytes or disk_free_bytes)(Path(out_root)))
        return SizeEstimate(per_min, per_min * dur_s / 60.0, free, dur_s)

    def plan(self, out_root: str | Path) -> str:
        """Checks before anything starts; the line to print. Raises ConfigError (exit 2)
        when the disk cannot hold a raw recording of run.duration_s, or when OpenCV can
        write no overlay format."""
        g = self.geometry
        what = f"{g.width_px} x {g.height_px} Mono8 at {self.fps_hz:g} frames/s"
        assumed = f" ({g.note})" if g.note else ""
        if self.mode == "raw":
            est = self.estimate(out_root)
            if not est.fits:
                raise ConfigError(
                    f"--record raw refused: {what}{assumed} is {est.text()} under {out_root} "
                    f"(run.duration_s = {est.max_s:g} s; a shorter --duration, a lower "
                    "--record-fps or another --out)"
                )
            return f"record raw: {what}{assumed}: {est.text()}"
        try:
            self.fourcc, self.suffix, self.format_note = pick_overlay_format(out_root)
        except (RecordingError, ImportError) as e:
            raise ConfigError(f"--record overlay: {e}") from None
        except OSError as e:  # --out cannot be made or written
            raise ConfigError(f"--record overlay: cannot write in --out {out_root}: {e}") from None
        return f"record overlay: {what}{assumed}: {self.format_note}"

    def open(self, run_dir: Path) -> None:
        """The files in the run folder and the writer thread. Not RT-safe."""
        stem = Path(run_dir) / ("rec" if self.mode == "raw" else "overlay")
        if self.mode == "raw":
            self._writer = FrameRecorder(stem, self.fps_hz, "raw", QUEUE_FRAMES)
        else:
            from firmware_host.overlay import OverlayPainter

            painter = OverlayPainter(self.path, self.cfg.camera_map)
            w = OverlayWriter(stem, self.fps_hz, self.fourcc, self.suffix, painter)
            self._writer = w
        self._writer.open()

    # ---- between ticks -------------------------------------------------------------------
    def publish(self, record: np.ndarray, frame_image: np.ndarray | None) -> None:
        """A tick's record and its new frame (None: none this tick). RT-safe on the wall
        clock (a copy of the frame and a non-blocking put; a full queue drops it, counted);
        on the virtual clock it waits for the writer."""
        w = self._writer
        if frame_image is None or w is None:
            return
        t, seq = record[IDX["frame_t_ns"]], record[IDX["frame_seq"]]
        if not (math.isfinite(t) and math.isfinite(seq)):  # the frame is not this tick's
            return
        t_ns = int(t)
        if self._t0_ns is None:
            self._t0_ns = t_ns
        # one frame per 1/F s of capture time (the 1e-6: a frame exactly on the grid counts)
        slot = math.floor((t_ns - self._t0_ns) * self.fps_hz / 1e9 + 1e-6)
        if slot <= self._slot:
            return
        self._slot = slot
        self.offered += 1
        image = np.array(frame_image, copy=True)  # the camera may reuse its buffer
        if isinstance(w, FrameRecorder):
            ok = w.put(Frame(image, t_ns, int(seq)), block=self.block)
        else:
            ok = w.put((image, record.copy()), block=self.block)
        if not ok:
            self.dropped += 1

    # ---- after the run -------------------------------------------------------------------
    def close(self) -> dict:
        """Writes what is queued and closes the files (idempotent); summary.json's
        "recording": mode, file, fps, frames written, dropped, and the format's note."""
        if self._closed is not None:
            return self._closed
        w, self._writer = self._writer, None
        if w is None:
            return {"mode": self.mode, "file": None, "frames": 0, "dropped": 0}
        if isinstance(w, FrameRecorder):
            st = w.close()
            written, failed, err = st.written, st.not_recorded, st.last_error
            # FrameRecorder counts a full queue too: only the frames it failed to write
            failed -= self.dropped
        else:
            w.close()
            written, failed, err = w.written, w.not_recorded - self.dropped, w.last_error
        self._closed = {
            "mode": self.mode,
            "file": w.video_path.name,
            "csv": w.csv_path.name,
            "fps": self.fps_hz,
            "format": self.format_note or f"{self.fourcc} {self.suffix}",
            "frames": written,
            "dropped": self.dropped,  # the writer was behind: never on the virtual clock
            "failed": failed,  # queued but not written (an encoder error)
            "error": err,
        }
        return self._closed


def summary_line(rec: dict) -> str:
    """'recording: overlay.mp4: 3134 frames at 100 frames/s, 0 dropped'."""
    text = f"recording: {rec['file']}: {rec['frames']} frames"
    if rec.get("fps"):
        text += f" at {rec['fps']:g} frames/s"
    text += f", {rec['dropped']} dropped"
    if rec.get("failed"):
        text += f", {rec['failed']} not written ({rec.get('error')})"
    return text
