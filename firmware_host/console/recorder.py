"""The console's Record: every frame the loop publishes while RECORD is on, written by the
server process with the project's lossless FrameRecorder (hal.backends.recording) into the
run folder as rec-<n>.avi + rec-<n>.csv (frame, seq, t_ns: a seq gap is a lost frame).

The loop never writes video (DESIGN.md): once it applies RECORD on it hands every tracked
frame to the frame ring (firmware_host.loop._publish); this reader copies them out of the
ring and queues them to FrameRecorder's writer thread. The order of one recording:

    prepare()      before the command goes to the loop: the size check, then the files open
    started(tick)  the loop's ack: frames of this tick and later belong to the recording
    pump()         every few ms: frames out of the ring into the recorder
    stop(tick)     the loop's ack of RECORD off: frames before that tick, then close

A frame overwritten in the ring before pump() read it (the server fell behind by more than
the ring's depth) or refused by the recorder's full queue is counted (`lost`) and said in
the ack of RECORD off; it shows in the CSV as a gap in seq (a lost frame is known by the
jump in ring index before the next frame read; one lost just before RECORD off, with no
frame of the recording after it, is not counted). Not RT-safe: server side only.

`run --record` (firmware_host.recorder_process) reads the ring with this same class in its
own process: begin() with its writer (lossless rec.avi, or the overlay video), started(0),
pump() until the loop ends, stop(); with block=True a full writer queue holds pump() (the
ring, not the queue, is then where a late frame is lost), and every pump() acks how far it
read (FrameRing.ack) so the loop on the virtual clock can wait for room.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from firmware_host.console.ring import FrameRing
from hal.backends.recording import FrameRecorder
from hal.messages import Frame

# Bytes written per image byte. Y800 (raw Mono8) stores the pixels as they are; FFV1 (the
# colour frames' codec) is about 45 % smaller on camera images (hal.backends.recording).
CODEC_RATIO = {"raw": 1.0, "ffv1": 0.55}


def disk_free_bytes(path: Path) -> int:
    """Free bytes on the file system holding `path` (its nearest existing parent)."""
    p = Path(path).resolve()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


@dataclass(frozen=True)
class SizeEstimate:
    bytes_per_min: float
    needed_bytes: float  # for max_s seconds
    free_bytes: int
    max_s: float

    @property
    def fits(self) -> bool:
        return self.needed_bytes <= self.free_bytes

    def text(self) -> str:
        return (
            f"{_size(self.bytes_per_min)}/min, {self.max_s:g} s need {_size(self.needed_bytes)},"
            f" {_size(self.free_bytes)} free"
        )


class ConsoleRecorder:
    """The server's end of RECORD over the frame ring. One recording at a time."""

    def __init__(
        self,
        frames: FrameRing,
        run_dir: str | Path,
        fps_hz: float,
        max_s: float,
        image_px: int,
        free_bytes: Callable[[Path], int] = disk_free_bytes,
        *,
        block: bool = False,
    ) -> None:
        self.frames = frames
        self.block = block  # put() waits for the writer's queue instead of dropping
        self.run_dir = Path(run_dir)
        self.fps_hz = fps_hz
        self.max_s = max_s
        self.channels = max(1, frames.capacity // max(1, image_px))
        # FrameRecorder writes colour frames as FFV1 whatever it is asked; Mono8 as raw Y800
        # (0.5 ms a frame: keeps up at 100 fps where FFV1, ~20 ms a frame, does not)
        self.codec = "raw" if self.channels == 1 else "ffv1"
        self.free_bytes = free_bytes
        self.rec: FrameRecorder | None = None
        self.n = 0  # recordings started in this run
        self.on_tick: int | None = None  # None: prepared, the loop has not acked yet
        self.lost = 0  # frames of this recording overwritten in the ring before read
        self.taken = 0  # frames of this recording copied out of the ring (acked)
        self.closed_stats = None  # the writer's RecordingStats once stop() closed it
        self.first_t_ns: int | None = None
        self.last_t_ns: int | None = None
        self._next = 0  # the next frame-ring index to read
        self._seen = 0  # one past the last frame read: a jump in index is a frame lost

    @property
    def active(self) -> bool:
        return self.rec is not None

    @property
    def name(self) -> str:
        return f"rec-{self.n}"

    def estimate(self) -> SizeEstimate:
        """Size per minute: frame bytes x frames/s x the codec's ratio; and the free space."""
        per_min = self.frames.capacity * self.fps_hz * 60.0 * CODEC_RATIO[self.codec]
        need = per_min * self.max_s / 60.0
        return SizeEstimate(per_min, need, int(self.free_bytes(self.run_dir)), self.max_s)

    def prepare(self) -> tuple[bool, str]:
        """Before RECORD on goes to the loop: refuse if the disk can not hold max_s seconds,
        else open rec-<n>.avi / .csv. (ok, message)."""
        if self.rec is not None:
            return False, f"already recording {self.name}"
        est = self.estimate()
        if not est.fits:
            return False, f"record refused: {est.text()} under {self.run_dir}"
        self.n += 1
        ok, why = self.begin(FrameRecorder(self.run_dir / self.name, self.fps_hz, self.codec))
        return ok, f"{self.name}.avi: {est.text()}" if ok else why

    def begin(self, rec, from_index: int | None = None) -> tuple[bool, str]:
        """Open `rec` (a FrameRecorder, or a writer with its open / put / close / stats) and
        take the frames published from now on (from ring index `from_index` when given: the
        run's recorder takes every frame, some published before it started). (ok, why not)."""
        try:
            rec.open()
        except Exception as e:  # no OpenCV, a folder not writable: refused, said in words
            rec.close()
            return False, f"record refused: {type(e).__name__}: {e}"
        self.rec, self.on_tick, self.lost, self.taken = rec, None, 0, 0
        self.first_t_ns = self.last_t_ns = None
        start = self.frames.count if from_index is None else from_index
        self._next = self._seen = start  # a frame published from now may count
        return True, ""

    def started(self, tick: int) -> None:
        """The loop applied RECORD on before the stages of `tick` (every frame of an earlier
        tick is in the ring by now: read at once, they are told apart by their tick)."""
        self.on_tick = tick
        self.pump()

    def abort(self) -> None:
        """The loop refused RECORD on: remove the empty files."""
        rec, self.rec = self.rec, None
        if rec is not None:
            rec.close()
            for p in (rec.video_path, rec.csv_path):
                p.unlink(missing_ok=True)

    def pump(self, before_tick: int | None = None) -> bool:
        """Frames out of the ring into the recorder (those of ticks >= the start tick and,
        when given, < before_tick). True once max_s seconds are recorded."""
        if self.rec is None or self.on_tick is None:
            return False
        got, self._next = self.frames.read_since(self._next)
        mine = []
        for f in got:
            gap, self._seen = f.index - self._seen, f.index + 1
            if f.tick < self.on_tick or (before_tick is not None and f.tick >= before_tick):
                continue  # not this recording's frame (the live view's, or after off)
            # overwritten unread: one frame a tick, so those of ticks on_tick .. f.tick - 1
            self.lost += min(gap, f.tick - self.on_tick)
            mine.append(f)
        self.taken += len(mine)
        self.frames.ack(self._next, self.taken)  # copied out: their slots are free
        for f in mine:
            if self.rec.put(Frame(f.image, f.t_ns, f.frame_seq), block=self.block):
                self.first_t_ns = f.t_ns if self.first_t_ns is None else self.first_t_ns
                self.last_t_ns = f.t_ns
        return self.recorded_ns() >= round(self.max_s * 1e9)

    def recorded_ns(self) -> int:
        """The recording's length: first to last frame, and the last frame's period."""
        if self.first_t_ns is None or self.last_t_ns is None:
            return 0
        return self.last_t_ns - self.first_t_ns + round(1e9 / self.fps_hz)

    def stop(self, tick: int | None = None) -> str:
        """The loop applied RECORD off before `tick` (None: the server is closing): the
        frames before it are written, the files closed. The summary, in words."""
        if self.rec is None:
            return "not recording"
        self.pump(before_tick=tick)
        rec, self.rec = self.rec, None
        stats = self.closed_stats = rec.close()
        lost = self.lost + stats.not_recorded
        text = f"{rec.video_path.name}: {stats.written} frames, {lost} lost"
        if stats.last_error:
            text += f" ({stats.last_error})"
        self.on_tick = None
        return text

    def stats(self) -> dict:
        rec = self.rec
        return {
            "recording": rec is not None,
            "record_name": self.name if rec is not None else None,
            "record_written": rec.stats.written if rec is not None else 0,
            "record_lost": self.lost + (rec.stats.not_recorded if rec is not None else 0),
        }


def _size(n_bytes: float) -> str:
    for unit, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= k:
            return f"{n_bytes / k:.1f} {unit}"
    return f"{n_bytes:.0f} B"
