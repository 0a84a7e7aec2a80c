"""A ClosedLoop on the simulated bench's virtual clock, with hooks into its devices, and the
in-memory console doubles (a scripted CommandSource, a list-backed RecordSink)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_host import session
from firmware_host.commands import Ack, Command
from firmware_host.runlog import RunLog, make_run_dir
from servo import PathFollower, SpeedModel

CONFIG = "configs/sim.toml"


class HookedCamera:
    """The bench's camera; on_read(n) runs before the n-th read, on_close before close."""

    def __init__(self, cam, on_read: Callable[[int], None] | None = None, on_close=None):
        self.cam, self.on_read, self.on_close = cam, on_read, on_close
        self.reads = 0
        self.closed = False

    def open(self) -> None:
        self.cam.open()

    def read(self):
        if self.on_read is not None:
            self.on_read(self.reads)
        self.reads += 1
        return self.cam.read()

    def close(self) -> None:
        if self.on_close is not None:
            self.on_close()
        self.cam.close()
        self.closed = True


class HookedCoils:
    """The bench's coils (with current sense); on_close runs before close; optionally a
    hardware dead-man (DeadMan: pet, dead_man_ms) that counts its pets."""

    def __init__(self, coils, on_close=None) -> None:
        self.coils, self.on_close = coils, on_close
        self.closed = False
        self.calls: list[str] = []

    def open(self) -> None:
        self.coils.open()

    def arm(self) -> None:
        self.calls.append("arm")
        self.coils.arm()

    def write(self, currents, t_apply_ns: int) -> None:
        self.coils.write(currents, t_apply_ns)

    def safe(self):
        return self.coils.safe()

    def measured_amp_a(self):
        return self.coils.measured_amp_a()

    def close(self) -> None:
        if self.on_close is not None:
            self.on_close()
        self.coils.close()
        self.closed = True


class DeadManCoils(HookedCoils):
    def __init__(self, coils, on_close=None) -> None:
        super().__init__(coils, on_close)
        self.pets = 0

    def pet(self) -> None:
        self.pets += 1

    @property
    def dead_man_ms(self) -> float:
        return 500.0


@dataclass
class Script:
    """A CommandSource: the command listed for the n-th poll (the n-th tick) is returned
    then; every Ack is kept."""

    at: dict[int, Command] = field(default_factory=dict)
    polls: int = 0
    acks: list[Ack] = field(default_factory=list)
    every: Callable[[int], Command | None] | None = None  # a command for any other poll

    def poll(self) -> Command | None:
        n = self.polls
        self.polls += 1
        if n in self.at:
            return self.at.pop(n)
        return self.every(n) if self.every is not None else None

    def ack(self, ack: Ack) -> None:
        self.acks.append(ack)

    def ack_of(self, seq: int) -> Ack:
        (a,) = [a for a in self.acks if a.seq == seq]
        return a


class ListSink:
    """A RecordSink that keeps copies (as the shared-memory ring does)."""

    def __init__(self) -> None:
        self.records: list[np.ndarray] = []
        self.images: list[tuple[int, np.ndarray]] = []

    def publish(self, record: np.ndarray, frame_image: np.ndarray | None) -> None:
        self.records.append(record.copy())
        if frame_image is not None:
            self.images.append((len(self.records) - 1, frame_image.copy()))


@dataclass
class Rig:
    loop: object
    devices: object
    bench: object
    run_dir: Path
    log: RunLog
    path: object


def make_rig(
    out: Path,
    sets: list[str] | None = None,
    *,
    path_name: str = "O",
    wrap: Callable | None = None,
    commands=None,
    sink=None,
) -> Rig:
    """A loop ready to run(heading_hint_rad=rig.path.start_pose()[2]); wrap(devices) may
    replace devices before the loop is wired."""
    cfg = session.resolve_config(CONFIG, sets or [])
    path = session.get_path(path_name, cfg)
    dev = session.build_devices(cfg, path.start_pose())
    bench = dev.truth.__self__
    if wrap is not None:
        wrap(dev)
    run_dir = make_run_dir(out, "rig")
    log = RunLog(run_dir, dev.clock.now_ns)
    follower = PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model))
    loop = session.make_loop(cfg, dev, follower, log, commands=commands, sink=sink)
    return Rig(loop, dev, bench, run_dir, log, path)


def run(rig: Rig):
    try:
        return rig.loop.run(heading_hint_rad=rig.path.start_pose()[2])
    finally:
        rig.log.close()


def csv_rows(run_dir: Path) -> list[dict[str, str]]:
    import csv

    with open(run_dir / "ticks.csv", newline="") as f:
        return list(csv.DictReader(f))
