"""What the operator console may ask of the loop, and what the loop answers.

The console server is another process (DESIGN.md, "Processes around the loop"); it reaches
the loop only through one command slot, polled once per tick, and reads the loop only
through the record ring. This module is the vocabulary both sides share; the transport
(shared memory) is firmware_host.console, the loop side that applies a command is
firmware_host.operator.

Every command carries a sequence number; the loop answers each with an Ack of the same
number, ok or not, with a message an operator can read. A command that fails validation
(amplitude beyond [servo] limits, a path outside the dish, a box outside the frame) is
answered ok=False and changes nothing.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Kind(enum.IntEnum):
    ESTOP = 1  # coils to zero now: SAFE, reason "operator e-stop"
    REARM = 2  # SAFE -> ARMED (outputs live, at zero); only by this explicit command
    START = 3  # ARMED -> RUNNING: follow the chosen path (or manual, if manual is on)
    PAUSE = 4  # RUNNING: field to zero, hold (phase "hold"); START resumes
    STOP = 5  # end the run normally: STOPPED
    SELECT_BOX = 6  # args (u_px, v_px, w_px, h_px): (re)initialise the tracker on this box
    SELECT_POINT = 7  # args (u_px, v_px): the tracker grows a box from the local contrast
    SET_PATH = 8  # name ("O", "N", "line", "square", "figure8") or points_mm (k, 2)
    MANUAL = 9  # args (on,): 1 = manual steering, 0 = back to the path follower
    MANUAL_INPUT = 10  # args (b_gauss, direction_rad, f_hz, dead_man_held)
    HEARTBEAT = 11  # the page is alive; in manual mode, missing heartbeats zero the field
    RECORD = 12  # args (on,): start / stop the lossless recorder


@dataclass(frozen=True, slots=True)
class Command:
    seq: int  # > 0, increasing per client; the Ack carries it back
    kind: Kind
    args: tuple[float, ...] = ()
    name: str = ""  # SET_PATH by name
    points_mm: np.ndarray | None = None  # SET_PATH drawn or uploaded: (k, 2) world mm
    t_ns: int = 0  # when the server received it (loop clock on the same host), for latency


@dataclass(frozen=True, slots=True)
class Ack:
    seq: int
    ok: bool
    message: str  # "e-stop: coils at zero" / "B 80 G above servo.b_max_gauss 60 G"
    tick: int = -1  # the tick that applied it (or refused it)


class CommandSource(Protocol):
    """Where the loop gets operator commands. Polled once per tick; never blocks. RT-safe."""

    def poll(self) -> Command | None: ...

    def ack(self, ack: Ack) -> None: ...


class RecordSink(Protocol):
    """Where the loop publishes each tick's record (a row of ticklog.RECORD_DTYPE) and, every
    Nth tick, the frame it tracked. Called in slack time only; never blocks."""

    def publish(self, record: np.ndarray, frame_image: np.ndarray | None) -> None: ...
