"""`run --record raw|overlay`: the run's frames recorded as the loop goes, encoded in a
recorder process (firmware_host.recorder_process): the loop process never encodes an image.

    raw      every frame, lossless, with the project's recorder (hal.backends.recording's
             FrameRecorder, as tools.record and the console's Record): rec.avi (Y800 for
             Mono8) + rec.csv (frame, camera seq, capture t_ns); replayable as a camera.
    overlay  a video for a talk: the frame with the path, the trail, the reference point, the
             tracker's box and the heading arrow drawn on (firmware_host.overlay) as
             overlay.mp4 (MPEG-4 Part 2, "mp4v"), or overlay.avi (Motion JPEG) when this
             OpenCV cannot write MP4; which one is tried at start and said; + overlay.csv.

The loop hands the recorder each new frame with the tick's record, between ticks (a
RecordSink: firmware_host.loop._publish). publish() copies the record into the record ring
and the image into a slot of the frame ring (the console's shared-memory rings,
firmware_host.console.ring), and nothing else. The recorder process, started by open() and
ended and joined by close(), reads them with the console's ring reader and encodes. On the
wall clock publish() never waits: a frame the recorder had not taken before the ring came
round to its slot again is lost, counted from the ring's own words (published - taken) as
"dropped". On the virtual clock it waits before writing a slot until the recorder has acked
room, so every frame is recorded; a recorder that dies or takes nothing for STALL_S fails
the recording (said in summary.json "recording"), never the run. --record-fps F keeps one
frame per 1/F s of capture time (default: the camera's rate, every frame).

Before a raw recording, plan() says its size per minute and refuses (ConfigError: bad
input, exit 2, nothing started) when the disk under --out cannot hold run.duration_s of it.
"""

from __future__ import annotations

import json
import math
import os
import select
import subprocess
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from firmware_host.config import ConfigError
from firmware_host.console.recorder import CODEC_RATIO, SizeEstimate, disk_free_bytes
from firmware_host.console.ring import FrameRing, RecordRing, frame_slots
from firmware_host.ticklog import IDX
from hal.backends.recording import RecordingError

MODES = ("raw", "overlay")
# (fourcc, suffix), tried in order: MP4 plays everywhere; Motion JPEG in an AVI is in every
# OpenCV build (its own encoder, no FFmpeg needed)
OVERLAY_FORMATS: tuple[tuple[str, str], ...] = (("mp4v", ".mp4"), ("MJPG", ".avi"))
START_S = 30.0  # the recorder process's start (imports, files opened): then it has failed
STALL_S = 30.0  # virtual clock: the loop waits this long for one frame's room, then fails
CLOSE_S = 60.0  # the drain at the end (at most a ring and a writer queue of frames)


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
        self._proc: subprocess.Popen | None = None
        self._proc_code: int | None = None  # the recorder process's exit code, once joined
        self._wake_r: int | None = None  # the recorder's byte after each pump; EOF: it ended
        self.records: RecordRing | None = None
        self.frames: FrameRing | None = None
        self._stem: Path | None = None
        self._t0_ns: int | None = None
        self._slot = -1
        self.offered = 0  # frames the loop handed over that the record rate keeps
        self.not_sent = 0  # of those, not put in the ring: the recording had failed
        self.failure: str | None = None  # why the recording failed (the run goes on)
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
        """The rings, and the recorder process started on them. On the wall clock it returns
        once the recorder has opened its files (raises RecordingError with its reason if it
        could not); on the virtual clock at once. Not RT-safe."""
        g = self.geometry
        shape = (g.height_px, g.width_px)
        if self.cfg.run.backend != "sim":
            shape = (*shape, 3)  # a real camera may deliver colour: room for it, as the console
        n_frames = frame_slots(self.fps_hz)
        # one record per recorded frame, written just before it: the ring outlasts the frames
        self.records = RecordRing.create(max(16, 2 * n_frames))
        self.frames = FrameRing.create(shape, n_slots=n_frames)
        self._stem = Path(run_dir) / ("rec" if self.mode == "raw" else "overlay")
        self._wake_r, wake_w = os.pipe()
        spec = {
            "mode": self.mode,
            "frames": self.frames.name,
            "records": self.records.name,
            "stem": str(self._stem),
            "fps_hz": self.fps_hz,
            "wake_fd": wake_w,
            "fourcc": self.fourcc,
            "suffix": self.suffix,
        }
        if self.mode == "overlay":
            from firmware_host.overlay import path_px

            cam = self.cfg.camera_map
            spec["path_px"] = path_px(self.path, cam).reshape(-1, 2).tolist()
            spec["camera_map"] = asdict(cam)
        root = str(Path(__file__).resolve().parents[1])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "firmware_host.recorder_process", "-"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                pass_fds=(wake_w,),
                env=env,
            )
        finally:
            os.close(wake_w)  # the child's copy only: its end is the pipe's end
        try:
            self._proc.stdin.write(json.dumps(spec).encode() + b"\n")
            self._proc.stdin.flush()
        except BrokenPipeError:
            pass  # it ended at once: said by its (missing) ready line
        if self.block:
            # the virtual clock: no frame is lost while it starts (the loop waits for room,
            # and the recorder reads the ring from its first frame), so the loop's own
            # start-up goes on meanwhile; a recorder that cannot open its files says why at
            # close() and the recording has failed
            return
        said = _line(self._proc.stdout, START_S)
        if not said.get("ready"):
            why = said.get("error") or f"recorder process did not start in {START_S:g} s"
            self._end_process()
            raise RecordingError(why)

    # ---- between ticks -------------------------------------------------------------------
    def publish(self, record: np.ndarray, frame_image: np.ndarray | None) -> None:
        """A tick's record and its new frame (None: none this tick). RT-safe on the wall
        clock: the record and the image copied into the rings, never a wait. On the virtual
        clock it first waits for the recorder to ack room in the frame ring (not RT-safe)."""
        frames = self.frames
        if frame_image is None or frames is None:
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
        if self.failure is not None or (self.block and not self._wait_for_room()):
            self.not_sent += 1
            return
        self.records.write(record)  # first: the recorder finds it when the frame arrives
        tick = record[IDX["tick"]]
        frames.write(frame_image, int(seq), t_ns, int(tick) if math.isfinite(tick) else 0)

    def _wait_for_room(self) -> bool:
        """Virtual clock: until the frame ring has a slot the recorder has read."""
        return self.frames.room() > 0 or self._wait_until(self._has_room)

    def _has_room(self) -> bool:
        return self.frames.room() > 0

    def _wait_until(self, done: Callable[[], bool]) -> bool:
        """Wait until done(), woken by the recorder's byte after each pump that took frames.
        False (and the recording failed) when the recorder ended or took nothing for
        STALL_S. Not RT-safe."""
        while not done():
            ready, _, _ = select.select([self._wake_r], [], [], STALL_S)
            if not ready:
                self.failure = f"the recorder process took no frame for {STALL_S:g} s"
                return False
            if not os.read(self._wake_r, 4096):  # its end of the pipe closed: it is gone
                code = self._proc.wait() if self._proc is not None else None
                self.failure = f"the recorder process ended (exit code {code}) during the run"
                return False
        return True

    # ---- after the run -------------------------------------------------------------------
    def close(self) -> dict:
        """The recorder process drains the rings, closes the files and is joined (killed
        after CLOSE_S); the rings are unlinked. Idempotent; never raises. summary.json's
        "recording": mode, file, fps, frames written, dropped, not written, and the format."""
        if self._closed is not None:
            return self._closed
        frames, self.frames = self.frames, None
        if frames is None:
            self._end_process()
            self._closed = {"mode": self.mode, "file": None, "frames": 0, "dropped": 0}
            return self._closed
        said = self._end_process()
        if self._proc_code not in (0, None) and self.failure is None:
            self.failure = f"the recorder process ended with exit code {self._proc_code}"
        if "written" not in said and self.failure is None:
            self.failure = said.get("error") or "the recorder process gave no report"
        # the ring's words: what the loop published, what the recorder copied out
        dropped = frames.count - frames.taken
        not_written = said.get("failed", 0) + frames.dropped + self.not_sent
        frames.close()
        self.records.close()
        self.records = None
        self._closed = {
            "mode": self.mode,
            "file": self._stem.with_suffix(self.suffix).name,
            "csv": self._stem.with_suffix(".csv").name,
            "fps": self.fps_hz,
            "format": self.format_note or f"{self.fourcc} {self.suffix}",
            "frames": said.get("written", _csv_rows(self._stem.with_suffix(".csv"))),
            "dropped": dropped,  # the recorder was behind: never on the virtual clock
            "failed": not_written,  # kept by the record rate but not written
            "error": self.failure or said.get("error"),
        }
        return self._closed

    def _end_process(self) -> dict:
        """stdin closed (the recorder's cue to drain and end), its report read, the process
        joined; killed if it has not ended in CLOSE_S. Its report ({} if none)."""
        proc, self._proc = self._proc, None
        said: dict = {}
        if proc is not None:
            try:
                proc.stdin.close()
            except BrokenPipeError:
                pass
            try:  # its report is one short line: it waits in the pipe, never blocks it
                proc.wait(timeout=CLOSE_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                hung = f"the recorder process hung: killed after {CLOSE_S:g} s"
                self.failure = self.failure or hung
            for line in proc.stdout.read().splitlines():  # the ready line (virtual clock)
                said.update(_parse(line))  # and the report
            proc.stdout.close()
            self._proc_code = proc.returncode
        if self._wake_r is not None:
            os.close(self._wake_r)
            self._wake_r = None
        return said


def _line(stream, timeout_s: float) -> dict:
    """One JSON line from the recorder process ({} if none came in timeout_s or it ended)."""
    ready, _, _ = select.select([stream], [], [], timeout_s)
    return _parse(stream.readline()) if ready else {}


def _parse(line: bytes) -> dict:
    try:
        return json.loads(line) if line.strip() else {}
    except ValueError:
        return {"error": f"the recorder process said {line[:80]!r}"}


def _csv_rows(path: Path) -> int:
    """Frames a recording's CSV lists (one row each, after the header): what was written
    when the recorder process could not say."""
    try:
        with open(path, "rb") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


def summary_line(rec: dict) -> str:
    """'recording: overlay.mp4: 3134 frames at 100 frames/s, 0 dropped'."""
    text = f"recording: {rec['file']}: {rec['frames']} frames"
    if rec.get("fps"):
        text += f" at {rec['fps']:g} frames/s"
    text += f", {rec['dropped']} dropped"
    if rec.get("failed"):
        text += f", {rec['failed']} not written ({rec.get('error')})"
    return text
