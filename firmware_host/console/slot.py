"""The command slot and the ack ring: operator commands from the console server to the loop,
and the loop's answers back, in shared memory (docs/console_protocol.md).

The slot holds one command at a time. The server writes every field, then publishes the
command's sequence number (`posted`); the loop, once per tick, sees posted != taken, reads the
fields and sets `taken`. The server writes again only once taken == posted, so the loop never
reads a half-written command and neither side waits for the other. (At most one command per
tick gets through: the server queues the rest, E-STOP first.)

Acks go the other way through a small ring (seqlock per entry, as ring.py), so the server,
reading every few ms, misses none even when several ticks answered in between.

Sizes are fixed: up to 8 float64 args, a name of up to 31 bytes, up to 4096 points_mm (k, 2)
float64, an ack message of up to 200 bytes (UTF-8, cut at a character boundary).
"""

from __future__ import annotations

import numpy as np

from firmware_host.commands import Ack, Command, Kind
from firmware_host.console import shm

MAX_ARGS = 8
MAX_NAME_BYTES = 31
MAX_POINTS = 4096
MAX_MESSAGE_BYTES = 200
ACK_SLOTS = 32

_MAGIC = 0x5357494D434D4431  # "SWIMCMD1"
# command header words
_MAGIC_W, _POSTED, _TAKEN, _KIND, _N_ARGS, _N_POINTS, _T_NS, _NAME_LEN = range(8)
_CMD_WORDS = 8
_ARGS_OFF = _CMD_WORDS * 8
_NAME_OFF = _ARGS_OFF + MAX_ARGS * 8
_POINTS_OFF = _NAME_OFF + 32
_ACK_HDR_OFF = _POINTS_OFF + MAX_POINTS * 2 * 8
# ack entry words: seq word, seq, ok, tick (as tick + 1: -1 fits), message length
_ACK_WORDS = 5
_ACK_ENTRY = _ACK_WORDS * 8 + 208  # message area padded to a multiple of 8
_ACKS_OFF = _ACK_HDR_OFF + 8
SIZE = _ACKS_OFF + ACK_SLOTS * _ACK_ENTRY


def _words(buf, off: int, n: int) -> memoryview:
    return buf[off : off + n * 8].cast("Q")


class CommandSlot:
    """The shared block. `create()` in the loop process, `attach(name)` in the server's; the
    loop side is `.source()` (a commands.CommandSource), the server side `.post()` and
    `.acks_since()`."""

    def __init__(self, block, owner: bool) -> None:
        self._shm = block
        self._owner = owner
        buf = block.buf
        self._hdr = _words(buf, 0, _CMD_WORDS)
        self._args = np.ndarray(MAX_ARGS, np.float64, buffer=buf, offset=_ARGS_OFF)
        self._name = buf[_NAME_OFF : _NAME_OFF + 32]
        self._points = np.ndarray((MAX_POINTS, 2), np.float64, buffer=buf, offset=_POINTS_OFF)
        self._ack_count = _words(buf, _ACK_HDR_OFF, 1)
        self._acks = [_words(buf, _ACKS_OFF + j * _ACK_ENTRY, _ACK_WORDS) for j in range(ACK_SLOTS)]
        self._ack_msg = [
            buf[_ACKS_OFF + j * _ACK_ENTRY + _ACK_WORDS * 8 : _ACKS_OFF + (j + 1) * _ACK_ENTRY]
            for j in range(ACK_SLOTS)
        ]
        self._taken = int(self._hdr[_TAKEN])  # loop side's own copy
        self._acks_written = int(self._ack_count[0])
        self.acks_dropped = 0  # server side: acks overwritten before they were read

    @classmethod
    def create(cls) -> CommandSlot:
        block = shm.create(SIZE, "swimmer-cmd")
        hdr = _words(block.buf, 0, _CMD_WORDS)
        hdr[_MAGIC_W] = _MAGIC
        hdr.release()
        return cls(block, owner=True)

    @classmethod
    def attach(cls, name: str) -> CommandSlot:
        block = shm.attach(name)
        hdr = _words(block.buf, 0, _CMD_WORDS)
        magic = int(hdr[_MAGIC_W])
        hdr.release()
        if magic != _MAGIC or block.size < SIZE:
            shm.release(block, unlink=False)
            raise ValueError(f"command slot {name}: not a command slot (magic {magic:#x})")
        return cls(block, owner=False)

    @property
    def name(self) -> str:
        return self._shm.name

    # ---- server side ------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """The loop has not taken the last command yet."""
        return self._hdr[_POSTED] != self._hdr[_TAKEN]

    def post(self, cmd: Command) -> bool:
        """Put a command in the slot; False if the loop has not taken the previous one yet
        (nothing written). Raises ValueError for a command that does not fit the slot."""
        if cmd.seq <= 0:
            raise ValueError(f"command seq must be > 0, got {cmd.seq}")
        if len(cmd.args) > MAX_ARGS:
            raise ValueError(f"at most {MAX_ARGS} args, got {len(cmd.args)}")
        name = cmd.name.encode()
        if len(name) > MAX_NAME_BYTES:
            raise ValueError(f"name of at most {MAX_NAME_BYTES} bytes, got {len(name)}")
        pts = None if cmd.points_mm is None else np.asarray(cmd.points_mm, np.float64)
        if pts is not None and (pts.ndim != 2 or pts.shape[1] != 2 or len(pts) > MAX_POINTS):
            raise ValueError(f"points_mm must be (k <= {MAX_POINTS}, 2), got {pts.shape}")
        if self.busy:
            return False
        h = self._hdr
        h[_KIND] = int(cmd.kind)
        h[_N_ARGS] = len(cmd.args)
        self._args[: len(cmd.args)] = cmd.args
        self._name[: len(name)] = name
        h[_NAME_LEN] = len(name)
        if pts is None:
            h[_N_POINTS] = 0
        else:
            self._points[: len(pts)] = pts
            h[_N_POINTS] = len(pts) + 1  # 0: no points; k + 1: k points
        h[_T_NS] = max(0, int(cmd.t_ns))
        h[_POSTED] = cmd.seq  # last: the loop may read the command from now on
        return True

    def acks_since(self, next_n: int) -> tuple[list[Ack], int]:
        """Acks written since ack number next_n (oldest first) and the number to ask next."""
        c = int(self._ack_count[0])
        start = max(next_n, c - ACK_SLOTS + 1)
        self.acks_dropped += max(0, start - next_n)
        out = []
        for n in range(start, c):
            j = n % ACK_SLOTS
            e = self._acks[j]
            want = 2 * n + 2
            if e[0] != want:
                self.acks_dropped += 1
                continue
            seq, ok, tick1, ln = int(e[1]), bool(e[2]), int(e[3]), int(e[4])
            msg = bytes(self._ack_msg[j][: min(ln, MAX_MESSAGE_BYTES)])
            if e[0] != want:
                self.acks_dropped += 1
                continue
            out.append(Ack(seq, ok, msg.decode(errors="replace"), tick1 - 1))
        return out, c

    # ---- loop side --------------------------------------------------------------------------
    def poll(self) -> Command | None:
        """The command posted since the last poll, or None. RT-safe: without a command it
        reads one word; with one it builds the Command (a few small objects)."""
        posted = self._hdr[_POSTED]
        if posted == self._taken:
            return None
        h = self._hdr
        n_args, n_pts, ln = int(h[_N_ARGS]), int(h[_N_POINTS]), int(h[_NAME_LEN])
        try:
            kind = Kind(int(h[_KIND]))
        except ValueError:
            kind = None
        cmd = None
        if kind is not None:
            cmd = Command(
                seq=int(posted),
                kind=kind,
                args=tuple(float(a) for a in self._args[:n_args]),
                name=bytes(self._name[:ln]).decode(errors="replace"),
                points_mm=self._points[: n_pts - 1].copy() if n_pts else None,
                t_ns=int(h[_T_NS]),
            )
        self._taken = int(posted)
        h[_TAKEN] = posted  # the server may write the next one
        if cmd is None:
            self.ack(Ack(int(posted), False, f"unknown command kind {int(h[_KIND])}", -1))
        return cmd

    def ack(self, ack: Ack) -> None:
        """Answer a command. RT-safe: word stores and a copy of the (short) message."""
        n = self._acks_written
        j = n % ACK_SLOTS
        e = self._acks[j]
        msg = ack.message.encode()[:MAX_MESSAGE_BYTES]
        msg = msg.decode(errors="ignore").encode()  # never cut a character in two
        e[0] = 2 * n + 1
        e[1], e[2], e[3], e[4] = ack.seq, 1 if ack.ok else 0, max(ack.tick + 1, 0), len(msg)
        self._ack_msg[j][: len(msg)] = msg
        e[0] = 2 * n + 2
        self._acks_written = n + 1
        self._ack_count[0] = n + 1

    def close(self) -> None:
        block, self._shm = self._shm, None
        if block is None:
            return
        for v in [self._hdr, self._name, self._ack_count, *self._acks, *self._ack_msg]:
            v.release()
        self._args = self._points = None
        shm.release(block, unlink=self._owner)


class ShmCommandSource:
    """commands.CommandSource for the loop: the slot's loop side."""

    def __init__(self, slot: CommandSlot) -> None:
        self.slot = slot

    def poll(self) -> Command | None:
        return self.slot.poll()

    def ack(self, ack: Ack) -> None:
        self.slot.ack(ack)
