"""OpenCV camera backend (cv2.VideoCapture): UVC cameras and video files.

Live camera (source is a device index such as "0" or a path such as "/dev/video0"):
VideoCapture.read() blocks until the next frame, so a grabber thread reads the device and
puts each frame in a one-frame slot; read() takes the slot (newest frame or None) and never
waits. A UVC camera gives no usable capture timestamp, so Frame.t_ns is the loop-clock time
of the grab minus latency_ms (the capture-to-grab delay, measured once on the bench).

Video file (source is a file): replays a recording, with the loop and the tracker unchanged.
  paced: frame k is due at t0 + (file time of k), t0 being the loop time of the first read();
         read() returns the newest frame due (older ones are skipped, like a real camera's
         frames the loop was too slow for). On a WallClock that is real time; on a
         VirtualClock it is as fast as the machine with the file's own timing, and the same
         run every time.
  fast:  every read() returns the next frame, stamped now (the file's timing is ignored): for
         benchmarks.
File time: the recording's sidecar CSV (<video>.csv, written by hal.backends.recording:
columns frame, seq, t_ns) when there is one, so the replay has the recorded camera's own
timing and sequence numbers; else k / fps (file_fps_hz, or the file's own rate). At the end
of the file read() returns None and `finished` is True.

Decoding runs in read() on the loop thread: a gray stream is read as it is (no BGR round
trip); per 1280 x 1024 frame that is about 0.3 ms for the raw Y800 recordings and tens of ms
for FFV1 (see the report's figures), so record raw to replay at 100 Hz in real time.
"""

from __future__ import annotations

import csv
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hal.messages import Frame
from hal.params import param
from hal.protocols import Clock

_INSTALL = "the OpenCV camera backend needs OpenCV: `pip install opencv-python-headless`"
_APIS = {
    "any": "CAP_ANY",
    "v4l2": "CAP_V4L2",
    "dshow": "CAP_DSHOW",
    "msmf": "CAP_MSMF",
    "ffmpeg": "CAP_FFMPEG",
    "gstreamer": "CAP_GSTREAMER",
}
_MAX_GRAB_FAILURES = 50  # consecutive failed grabs before the device counts as gone


class OpenCVUnavailable(ImportError):
    """OpenCV is missing; str() is the one-line fix."""


class OpenCVCameraError(RuntimeError):
    """The source can not be opened, refused a setting, or stopped delivering."""


@dataclass(frozen=True)
class OpenCVCameraParams:
    """[camera.opencv]: a UVC camera or a video file through cv2.VideoCapture."""

    source: str = param("0", "-", doc="device index ('0'), device path or video file")
    api: str = param("any", "-", doc="VideoCapture backend", choices=tuple(_APIS))
    mono: bool = param(True, "-", doc="deliver Mono8 (colour converted to gray)")
    width_px: int = param(0, "px", 0, 16384, "live: requested width (0 = the device's)")
    height_px: int = param(0, "px", 0, 16384, "live: requested height (0 = the device's)")
    fps_hz: float = param(0.0, "Hz", 0.0, 1000.0, "live: requested frame rate (0 = the device's)")
    exposure: float = param(
        0.0, "backend unit", -1e6, 1e6, "live: CAP_PROP_EXPOSURE (0 = leave; V4L2: 100 us steps)"
    )
    latency_ms: float = param(0.0, "ms", 0.0, 1000.0, "live: exposure mid-point to grab")
    replay: str = param(
        "paced",
        "-",
        doc="file: at the file's rate on the loop clock, or one frame per read",
        choices=("paced", "fast"),
    )
    file_fps_hz: float = param(
        0.0, "Hz", 0.0, 100000.0, "file without a CSV: frame rate (0 = the file's own)"
    )


@dataclass
class OpenCVStats:
    delivered: int = 0
    skipped: int = 0  # live: overwritten in the slot; file: passed over in paced replay
    grab_failures: int = 0
    last_error: str | None = None


def replay_size_error(p: OpenCVCameraParams, size_px: tuple[int, int]) -> str:
    return (
        f"replay video {p.source} is {size_px[0]} x {size_px[1]} px, the config says "
        f"camera.opencv.width_px x height_px = {p.width_px} x {p.height_px}"
    )


def probe_video(p: OpenCVCameraParams) -> str | None:
    """Before any device is opened: what is wrong with the replay file p.source (it cannot
    be opened, or its frame size differs from the configured width_px x height_px), or
    None. Not RT-safe."""
    cv2 = _import_cv2()
    cap = cv2.VideoCapture(p.source, getattr(cv2, _APIS[p.api], cv2.CAP_ANY))
    try:
        if not cap.isOpened():
            return f"OpenCV can not open the replay video {p.source!r}"
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    want = (p.width_px, p.height_px)
    if any(want) and want != size:
        return replay_size_error(p, size)
    return None


def timestamps_csv(video: str | Path) -> Path:
    """Where a recording's timestamps are: the video's path with .csv."""
    return Path(video).with_suffix(".csv")


def read_timestamps(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(seq, t_ns) int64 arrays from a recording's CSV (columns frame, seq, t_ns)."""
    seq, t_ns = [], []
    with open(path, newline="") as f:
        rows = csv.DictReader(f)
        missing = {"frame", "seq", "t_ns"} - set(rows.fieldnames or ())
        if missing:
            raise OpenCVCameraError(f"{path}: no column {', '.join(sorted(missing))}")
        for i, row in enumerate(rows):
            if int(row["frame"]) != i:
                raise OpenCVCameraError(f"{path}: row {i + 2} is frame {row['frame']}, not {i}")
            seq.append(int(row["seq"]))
            t_ns.append(int(row["t_ns"]))
    return np.asarray(seq, dtype=np.int64), np.asarray(t_ns, dtype=np.int64)


def _import_cv2() -> Any:
    try:
        import cv2
    except ImportError as e:
        raise OpenCVUnavailable(_INSTALL) from e
    return cv2


def check_driver() -> str | None:
    """None if OpenCV imports, else the one-line message saying what to install."""
    try:
        _import_cv2()
    except OpenCVUnavailable as e:
        return str(e)
    return None


def is_device(source: str) -> bool:
    """A device index or a /dev path, not a file."""
    return source.strip().isdigit() or source.startswith("/dev/")


class OpenCVCamera:
    """hal.Camera on cv2.VideoCapture: a live UVC camera, or a video file replayed."""

    def __init__(self, params: OpenCVCameraParams, clock: Clock) -> None:
        self.params = params
        self.clock = clock
        self.stats = OpenCVStats()
        self.finished = False  # file: every frame was delivered (or the file ended early)
        self.size_px: tuple[int, int] = (0, 0)  # (width, height) of the frames
        self.fps_hz = 0.0  # the file's or the device's frame rate
        self.frame_count = 0  # file: frames in the recording
        self._cv2: Any = None
        self._cap: Any = None
        self._live = False
        # file replay
        self._seq = np.zeros(0, dtype=np.int64)
        self._rel_ns = np.zeros(0, dtype=np.int64)
        self._t0_ns: int | None = None
        self._next = 0  # index of the next frame the decoder gives
        # live
        self._lock = threading.Lock()
        self._slot: Frame | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: str | None = None

    @property
    def frames_delivered(self) -> int:
        """Frames read() returned so far (a replay's end says how many)."""
        return self.stats.delivered

    # ---- hal.Camera -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the device (and start the grabber thread) or the file. Not RT-safe."""
        cv2 = self._cv2 = _import_cv2()
        p = self.params
        api = getattr(cv2, _APIS[p.api], cv2.CAP_ANY)
        self._live = is_device(p.source)
        if self._live:
            src: int | str = int(p.source) if p.source.strip().isdigit() else p.source
        else:
            if not Path(p.source).is_file():
                raise OpenCVCameraError(
                    f"camera.opencv.source = {p.source!r}: no such file (or use a device "
                    f"index such as '0')"
                )
            src = p.source
        cap = cv2.VideoCapture(src, api)
        if not cap.isOpened():
            raise OpenCVCameraError(f"OpenCV can not open {p.source!r} (api {p.api})")
        self._cap = cap
        try:
            if self._live:
                self._open_live(cv2, cap)
            else:
                self._open_file(cv2, cap)
        except Exception:
            cap.release()
            self._cap = None
            raise

    def read(self) -> Frame | None:
        """Newest frame, or None when there is none new. RT-safe for a live camera (a lock
        and a swap); a file frame is decoded here (see the module docstring for the cost)."""
        if self._live:
            with self._lock:
                f, self._slot = self._slot, None
            if f is None and self._error is not None:
                raise OpenCVCameraError(self._error)
        else:
            f = self._read_file()
        if f is not None:
            self.stats.delivered += 1
        return f

    def close(self) -> None:
        """Stop the grabber and release the source. Never raises; idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._cap is not None:
            try:
                self._cap.release()
            except Exception as e:  # shutdown goes on; the error is kept for the log
                self.stats.last_error = f"release: {type(e).__name__}: {e}"
            self._cap = None

    # ---- video file -------------------------------------------------------------------------
    def _open_file(self, cv2: Any, cap: Any) -> None:
        p = self.params
        self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        w, h = cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
        self.size_px = (int(w), int(h))
        want = (p.width_px, p.height_px)
        if any(want) and want != self.size_px:
            raise OpenCVCameraError(replay_size_error(p, self.size_px))
        if p.mono and self._gray_stream(cv2):
            # The stream is gray already: skip the BGR round trip (0.3 ms instead of 2 ms per
            # 1280 x 1024 frame for a Y800 recording).
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        csv_path = timestamps_csv(p.source)
        if csv_path.is_file():
            self._seq, t_ns = read_timestamps(csv_path)
            self._rel_ns = t_ns - t_ns[0] if len(t_ns) else t_ns
            if len(t_ns) > 1:
                self.fps_hz = (len(t_ns) - 1) / ((t_ns[-1] - t_ns[0]) * 1e-9)
            if np.any(np.diff(self._rel_ns) < 0):
                raise OpenCVCameraError(f"{csv_path}: t_ns goes backwards")
        else:
            self.fps_hz = p.file_fps_hz or float(cap.get(cv2.CAP_PROP_FPS))
            if not self.fps_hz > 0.0:
                raise OpenCVCameraError(
                    f"{p.source}: the file gives no frame rate; set camera.opencv.file_fps_hz"
                )
            n = self.frame_count
            if n <= 0:
                raise OpenCVCameraError(f"{p.source}: the file gives no frame count")
            self._seq = np.arange(n, dtype=np.int64)
            # t_k = k / fps, in integer ns
            self._rel_ns = np.rint(np.arange(n) * (1e9 / self.fps_hz)).astype(np.int64)

    def _gray_stream(self, cv2: Any) -> bool:
        """Does the file decode to H x W uint8 without OpenCV's conversion? (A second capture
        probes the first frame, so the replay's own capture stays at frame 0.)"""
        probe = cv2.VideoCapture(self.params.source, getattr(cv2, _APIS[self.params.api]))
        try:
            probe.set(cv2.CAP_PROP_CONVERT_RGB, 0)
            ok, img = probe.read()
        finally:
            probe.release()
        w, h = self.size_px
        return bool(ok) and img.dtype == np.uint8 and img.shape == (h, w)

    def _cut_short(self) -> None:
        """The decoder gave up before the last frame the file (or its CSV) promises: a
        truncated or corrupt recording, said as such (not as a camera timeout later)."""
        self.finished = True
        n, k = len(self._rel_ns), self._next
        raise OpenCVCameraError(
            f"replay ended at frame {k} of {n}: frame {k} unreadable "
            f"({self.params.source} is truncated or corrupt)"
        )

    def _decode(self) -> np.ndarray | None:
        ok, img = self._cap.read()
        if not ok:
            return None
        self._next += 1
        return self._to_mono(img)

    def _to_mono(self, img: np.ndarray) -> np.ndarray:
        if self.params.mono and img.ndim == 3:
            return self._cv2.cvtColor(img, self._cv2.COLOR_BGR2GRAY)
        return img

    def _read_file(self) -> Frame | None:
        if self.finished:
            return None
        n = len(self._rel_ns)
        now = self.clock.now_ns()
        if self.params.replay == "fast":
            k, t_ns = self._next, now
        else:
            if self._t0_ns is None:
                self._t0_ns = now
            k = int(np.searchsorted(self._rel_ns, now - self._t0_ns, side="right")) - 1
            if k < self._next:
                return None  # the newest due frame was delivered already
            t_ns = self._t0_ns + int(self._rel_ns[k])
        if k >= n:
            self.finished = True
            return None
        while self._next < k:  # frames the loop was too slow for
            if not self._cap.grab():
                self._cut_short()
            self._next += 1
            self.stats.skipped += 1
        img = self._decode()
        if img is None:
            self._cut_short()
        if self._next >= n:
            self.finished = True
        return Frame(img, t_ns, int(self._seq[k]))

    # ---- live camera ----------------------------------------------------------------------------
    def _open_live(self, cv2: Any, cap: Any) -> None:
        p = self.params
        for prop, value in (
            (cv2.CAP_PROP_FRAME_WIDTH, p.width_px),
            (cv2.CAP_PROP_FRAME_HEIGHT, p.height_px),
            (cv2.CAP_PROP_FPS, p.fps_hz),
            (cv2.CAP_PROP_EXPOSURE, p.exposure),
        ):
            if value:
                cap.set(prop, float(value))
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if (p.width_px and w != p.width_px) or (p.height_px and h != p.height_px):
            raise OpenCVCameraError(
                f"camera.opencv.width_px x height_px = {p.width_px} x {p.height_px}: "
                f"the camera gives {w} x {h}"
            )
        self.size_px = (w, h)
        self.fps_hz = float(cap.get(cv2.CAP_PROP_FPS))
        self._stop.clear()
        self._thread = threading.Thread(target=self._grab_loop, name="opencv-grab", daemon=True)
        self._thread.start()

    def _grab_loop(self) -> None:
        """The grabber thread: grab, stamp, retrieve, put in the slot."""
        latency_ns = round(self.params.latency_ms * 1e6)
        seq = 0
        failures = 0
        cap = self._cap
        while not self._stop.is_set():
            ok = cap.grab()
            t_ns = self.clock.now_ns() - latency_ns
            img = None
            if ok:
                ok, img = cap.retrieve()
            if not ok or img is None:
                failures += 1
                self.stats.grab_failures += 1
                if failures >= _MAX_GRAB_FAILURES:
                    self._error = f"camera {self.params.source!r} stopped delivering frames"
                    return
                continue
            failures = 0
            f = Frame(self._to_mono(img), t_ns, seq)
            seq += 1
            with self._lock:
                if self._slot is not None:
                    self.stats.skipped += 1
                self._slot = f
