"""The record ring and the frame ring: the loop's tick records and every Nth frame, in shared
memory, for the console server process (docs/console_protocol.md).

One writer (the loop, in its slack time), any number of readers (the server). Both rings are
seqlocks: each slot has a sequence word, odd while the writer is copying into it and
2*n + 2 once record n is complete; the ring's write counter is published after the slot.
A reader copies the slot out and re-reads the word: a record overwritten or being written
meanwhile (the writer lapped the reader) is detected and dropped, never delivered torn.
The writer never waits for a reader; a reader never blocks the writer.

Memory order: the writer's stores are 8-byte aligned words and memcpy'd blocks issued in
program order; on x86-64 (the bench PCs) stores are seen in that order by other cores and
loads are not reordered with loads, which is what the seqlock needs. (On a weakly ordered
CPU the check still catches most tears, not all: the bench is x86-64.)

Sizes are fixed at creation: K records of ticklog.RECORD_DTYPE (N_FIELDS float64) and F
frames of at most the configured image's bytes. F is sized so the server can fall behind by
a fraction of a second at the camera's rate while it records every frame (frame_slots()).
Nothing is pickled; the loop side copies floats and bytes into preallocated views and
allocates no buffers per call.

One reader of the frame ring may ack (FrameRing.ack): it publishes how far it has read and
how many frames it copied out, in two header words. A writer that must not lose a frame
(`run --record` on the virtual clock) waits for room() before writing; every writer can count
the frames that reader missed (published - taken) from the ring's own words.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_host.console import shm
from firmware_host.ticklog import IDX, N_FIELDS

_HDR_WORDS = 8  # magic, n_slots, width (fields or bytes), write count, reader's ack, spare
_MAGIC_RECORDS = 0x5357494D52454331  # "SWIMREC1"
_MAGIC_FRAMES = 0x5357494D46524D31  # "SWIMFRM1"
_H_MAGIC, _H_SLOTS, _H_WIDTH, _H_COUNT = 0, 1, 2, 3
_H_READ, _H_TAKEN = 4, 5  # frame ring: the acking reader's next index, frames it copied out
_F_WORDS = 8  # per frame slot: seq word, frame_seq, t_ns, tick, h, w, channels, nbytes
_F_SEQ, _F_FRAME_SEQ, _F_T_NS, _F_TICK, _F_H, _F_W, _F_C, _F_NBYTES = range(8)


def _u64(buf, offset_words: int, n: int) -> memoryview:
    return buf[offset_words * 8 : (offset_words + n) * 8].cast("Q")


FRAME_RING_DEPTH_S = 0.32  # how far (s) the recorder may fall behind before a frame is lost
MIN_FRAME_SLOTS = 4


def frame_slots(rate_hz: float) -> int:
    """Frame-ring slots for recording every frame at rate_hz: FRAME_RING_DEPTH_S of frames
    (32 at 100 Hz: 42 MB of shared memory at 1280 x 1024 Mono8), at least MIN_FRAME_SLOTS."""
    return max(MIN_FRAME_SLOTS, math.ceil(rate_hz * FRAME_RING_DEPTH_S))


class RecordRing:
    """K tick records in shared memory. `create()` in the loop process (the writer),
    `attach(name)` in the server process (a reader)."""

    def __init__(self, block, owner: bool) -> None:
        self._shm = block
        self._owner = owner
        buf = block.buf
        self._hdr = _u64(buf, 0, _HDR_WORDS)
        self.n_slots = int(self._hdr[_H_SLOTS])
        k = self.n_slots
        self._seq = _u64(buf, _HDR_WORDS, k)
        off = (_HDR_WORDS + k) * 8
        self._data = np.ndarray((k, N_FIELDS), np.float64, buffer=buf, offset=off)
        self._count = int(self._hdr[_H_COUNT])  # writer's own copy: never read back
        self.dropped = 0  # reader: records overwritten or torn while being read

    @classmethod
    def create(cls, n_slots: int = 256) -> RecordRing:
        """A new ring (the loop process owns it and unlinks it in close()). Not RT-safe."""
        if n_slots < 2:
            raise ValueError(f"record ring: need at least 2 slots, got {n_slots}")
        block = shm.create((_HDR_WORDS + n_slots + n_slots * N_FIELDS) * 8, "swimmer-rec")
        hdr = _u64(block.buf, 0, _HDR_WORDS)
        hdr[_H_MAGIC], hdr[_H_SLOTS], hdr[_H_WIDTH] = _MAGIC_RECORDS, n_slots, N_FIELDS
        hdr.release()
        return cls(block, owner=True)

    @classmethod
    def attach(cls, name: str) -> RecordRing:
        block = shm.attach(name)
        hdr = _u64(block.buf, 0, _HDR_WORDS)
        magic, width = int(hdr[_H_MAGIC]), int(hdr[_H_WIDTH])
        hdr.release()
        if magic != _MAGIC_RECORDS or width != N_FIELDS:
            shm.release(block, unlink=False)
            raise ValueError(
                f"record ring {name}: not a ring of this record schema "
                f"(magic {magic:#x}, {width} fields; this code has {N_FIELDS})"
            )
        return cls(block, owner=False)

    @property
    def name(self) -> str:
        return self._shm.name

    # ---- writer (the loop) ------------------------------------------------------------------
    def write(self, record: np.ndarray) -> None:
        """Publish one record (N_FIELDS float64, or a RECORD_DTYPE row). RT-safe: two word
        stores and one copy of ~400 bytes into the ring; never waits."""
        n = self._count
        i = n % self.n_slots
        self._seq[i] = 2 * n + 1  # odd: a reader of this slot now drops what it copies
        np.copyto(self._data[i], record if record.dtype.names is None else _floats(record))
        self._seq[i] = 2 * n + 2
        self._count = n + 1
        self._hdr[_H_COUNT] = n + 1  # last: a reader sees record n only once it is complete

    # ---- reader (the server) ----------------------------------------------------------------
    @property
    def count(self) -> int:
        """Records published so far."""
        return int(self._hdr[_H_COUNT])

    def _read(self, n: int, out: np.ndarray) -> bool:
        i = n % self.n_slots
        want = 2 * n + 2
        if self._seq[i] != want:
            return False
        np.copyto(out, self._data[i])
        return self._seq[i] == want  # rewritten while copying: torn, drop it

    def latest(self) -> tuple[int, np.ndarray] | None:
        """(index, a copy of the newest complete record), or None if none was published."""
        out = np.empty(N_FIELDS, np.float64)
        for _ in range(4):  # the writer lapping us four times running: give up this round
            c = self.count
            if c == 0:
                return None
            if self._read(c - 1, out):
                return c - 1, out
            self.dropped += 1
        return None

    def read_since(self, next_n: int) -> tuple[np.ndarray, int]:
        """Every complete record with index >= next_n still in the ring, oldest first, and
        the index to ask for next time. Records overwritten before they were read (or torn
        while being read) are dropped and counted in `dropped`."""
        c = self.count
        start = max(next_n, c - self.n_slots + 1)  # the oldest slot may be mid-write
        self.dropped += max(0, start - next_n)
        out = np.empty((max(0, c - start), N_FIELDS), np.float64)
        kept = 0
        for n in range(start, c):
            if self._read(n, out[kept]):
                kept += 1
            else:
                self.dropped += 1
        return out[:kept], c

    def close(self) -> None:
        """Release the mapping; the creator also unlinks the block. Idempotent."""
        block, self._shm = self._shm, None
        if block is None:
            return
        for v in (self._hdr, self._seq):
            v.release()
        self._data = None
        shm.release(block, unlink=self._owner)


def _floats(record: np.ndarray) -> np.ndarray:
    """A RECORD_DTYPE row as its N_FIELDS float64 (a view: no copy)."""
    return record.reshape(1).view(np.float64)


@dataclass(frozen=True, slots=True)
class FrameCopy:
    """A frame read out of the ring (the server's own copy)."""

    index: int  # frames published before this one
    frame_seq: int
    t_ns: int
    tick: int
    image: np.ndarray


class FrameRing:
    """F frames in shared memory, each of at most `capacity` bytes (H x W or H x W x 3 uint8,
    the configured camera image)."""

    def __init__(self, block, owner: bool) -> None:
        self._shm = block
        self._owner = owner
        buf = block.buf
        self._hdr = _u64(buf, 0, _HDR_WORDS)
        self.n_slots = int(self._hdr[_H_SLOTS])
        self.capacity = int(self._hdr[_H_WIDTH])
        f = self.n_slots
        self._meta = [_u64(buf, _HDR_WORDS + j * _F_WORDS, _F_WORDS) for j in range(f)]
        off = (_HDR_WORDS + f * _F_WORDS) * 8
        self._data = np.ndarray((f, self.capacity), np.uint8, buffer=buf, offset=off)
        self._count = int(self._hdr[_H_COUNT])
        self.dropped = 0  # writer: frames too big for a slot; reader: frames torn

    @classmethod
    def create(cls, shape: tuple[int, ...], n_slots: int = 4) -> FrameRing:
        """A ring for frames of `shape` (H, W) or (H, W, 3) uint8. Not RT-safe."""
        if n_slots < 2:
            raise ValueError(f"frame ring: need at least 2 slots, got {n_slots}")
        capacity = int(np.prod(shape))
        size = (_HDR_WORDS + n_slots * _F_WORDS) * 8 + n_slots * capacity
        block = shm.create(size, "swimmer-frm")
        hdr = _u64(block.buf, 0, _HDR_WORDS)
        hdr[_H_MAGIC], hdr[_H_SLOTS], hdr[_H_WIDTH] = _MAGIC_FRAMES, n_slots, capacity
        hdr.release()
        return cls(block, owner=True)

    @classmethod
    def attach(cls, name: str) -> FrameRing:
        block = shm.attach(name)
        hdr = _u64(block.buf, 0, _HDR_WORDS)
        magic = int(hdr[_H_MAGIC])
        hdr.release()
        if magic != _MAGIC_FRAMES:
            shm.release(block, unlink=False)
            raise ValueError(f"frame ring {name}: not a frame ring (magic {magic:#x})")
        return cls(block, owner=False)

    @property
    def name(self) -> str:
        return self._shm.name

    # ---- writer (the loop) ------------------------------------------------------------------
    def write(self, image: np.ndarray, frame_seq: int, t_ns: int, tick: int) -> bool:
        """Publish one uint8 frame; False (and counted in `dropped`) if it does not fit.
        RT-safe: one copy of the image (~0.1 ms for 1280 x 1024) and word stores."""
        nbytes = image.nbytes
        if image.dtype != np.uint8 or nbytes > self.capacity or image.ndim not in (2, 3):
            self.dropped += 1
            return False
        n = self._count
        m = self._meta[n % self.n_slots]
        m[_F_SEQ] = 2 * n + 1
        h, w = image.shape[0], image.shape[1]
        c = image.shape[2] if image.ndim == 3 else 1
        m[_F_FRAME_SEQ], m[_F_T_NS], m[_F_TICK] = max(frame_seq, 0), max(t_ns, 0), max(tick, 0)
        m[_F_H], m[_F_W], m[_F_C], m[_F_NBYTES] = h, w, c, nbytes
        dst = self._data[n % self.n_slots, :nbytes]
        np.copyto(dst.reshape(image.shape), image)
        m[_F_SEQ] = 2 * n + 2
        self._count = n + 1
        self._hdr[_H_COUNT] = n + 1
        return True

    def room(self) -> int:
        """Frames the writer may publish before the acking reader loses one (its read_since
        skips the oldest slot, which may be mid-write: one slot is kept free). RT-safe: two
        word loads."""
        return self.n_slots - 1 - (self._count - int(self._hdr[_H_READ]))

    @property
    def taken(self) -> int:
        """Frames the acking reader copied out so far (as it last acked)."""
        return int(self._hdr[_H_TAKEN])

    # ---- reader (the server) ----------------------------------------------------------------
    @property
    def count(self) -> int:
        return int(self._hdr[_H_COUNT])

    def ack(self, next_n: int, taken: int) -> None:
        """The reader's progress for the writer: every slot before index next_n is free, and
        `taken` frames were copied out in all. One reader acks (the recorder)."""
        self._hdr[_H_TAKEN] = taken
        self._hdr[_H_READ] = next_n  # last: room() never counts a slot not yet free

    def latest(self, after: int = 0) -> FrameCopy | None:
        """A copy of the newest complete frame if more than `after` frames were published
        (pass the last FrameCopy.index + 1), else None. A torn copy is dropped."""
        c = self.count
        if c <= after or c == 0:
            return None
        f = self._read(c - 1)
        if f is None:
            self.dropped += 1
        return f

    def read_since(self, next_n: int) -> tuple[list[FrameCopy], int]:
        """A copy of every complete frame with index >= next_n still in the ring, oldest
        first, and the index to ask for next time (the recorder reads every frame this way;
        the live view takes latest()). A frame missing from the list (index gap) was
        overwritten or torn before it was read: the reader fell behind. Not RT-safe."""
        c = self.count
        start = max(next_n, c - self.n_slots + 1)  # the oldest slot may be mid-write
        out = []
        for n in range(start, c):
            f = self._read(n)
            if f is not None:
                out.append(f)
        return out, c

    def _read(self, n: int) -> FrameCopy | None:
        m = self._meta[n % self.n_slots]
        want = 2 * n + 2
        if m[_F_SEQ] != want:
            return None
        h, w, ch, nbytes = int(m[_F_H]), int(m[_F_W]), int(m[_F_C]), int(m[_F_NBYTES])
        fseq, t_ns, tick = int(m[_F_FRAME_SEQ]), int(m[_F_T_NS]), int(m[_F_TICK])
        img = self._data[n % self.n_slots, :nbytes].copy()
        if m[_F_SEQ] != want or nbytes != h * w * ch:
            return None
        shape = (h, w) if ch == 1 else (h, w, ch)
        return FrameCopy(n, fseq, t_ns, tick, img.reshape(shape))

    def close(self) -> None:
        block, self._shm = self._shm, None
        if block is None:
            return
        self._hdr.release()
        for m in self._meta:
            m.release()
        self._data = None
        shm.release(block, unlink=self._owner)


class ShmRecordSink:
    """commands.RecordSink over the two rings: every record, and a frame when at least
    `frame_every` ticks have passed since the last one copied (about 20 frames/s: at
    100 Hz, frame_every = 5; the console passes 1 and the loop chooses, every tracked frame
    while recording). publish() is RT-safe and never blocks."""

    def __init__(self, records: RecordRing, frames: FrameRing, frame_every: int) -> None:
        self.records = records
        self.frames = frames
        self.frame_every = max(1, int(frame_every))
        self._since_frame = self.frame_every  # the first frame offered is copied

    def publish(self, record: np.ndarray, frame_image: np.ndarray | None) -> None:
        self.records.write(record)
        self._since_frame += 1
        if frame_image is None or self._since_frame < self.frame_every:
            return
        r = record if record.dtype.names is None else _floats(record)
        fs, ft, tk = r[IDX["frame_seq"]], r[IDX["frame_t_ns"]], r[IDX["tick"]]
        self.frames.write(
            frame_image,
            int(fs) if fs == fs else 0,  # NaN (not measured) -> 0
            int(ft) if ft == ft else 0,
            int(tk) if tk == tk else 0,
        )
        self._since_frame = 0
