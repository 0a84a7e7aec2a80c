"""A replay's normal end stops the run (STOPPED, "replay ended after N frames"); a replay cut
short stays a fault (SAFE, "replay ended at frame N of M: frame N unreadable")."""

from __future__ import annotations

import numpy as np

from firmware_host import exit_codes
from firmware_host.devices import Capabilities, FiniteCamera
from firmware_host.safety import State
from firmware_host.ticklog import STATE_NAMES
from hal.backends.opencv_camera import OpenCVCameraError

from .loop_rig import csv_rows, make_rig, run

ST = {n: float(i) for i, n in enumerate(STATE_NAMES)}
N_FRAMES = 60  # start-up reads a few of them; the rest are ticks


class ReplayedCamera:
    """The bench's camera as a replay of n frames (the FiniteCamera of OpenCVCamera): finished
    once the n-th is read, or, cut, the read after the n-th raises as a truncated file does."""

    def __init__(self, cam, n: int, cut: bool = False) -> None:
        self.cam, self.n, self.cut = cam, n, cut
        self.finished = False
        self.frames_delivered = 0

    def open(self) -> None:
        self.cam.open()

    def read(self):
        if self.finished:
            return None
        if self.cut and self.frames_delivered == self.n:
            self.finished = True  # as OpenCVCamera._cut_short: finished, then it raises
            raise OpenCVCameraError(f"replay ended at frame {self.n} of 100: frame {self.n} "
                                    "unreadable (rec.avi is truncated or corrupt)")  # fmt: skip
        f = self.cam.read()
        if f is not None:
            self.frames_delivered += 1
            self.finished = not self.cut and self.frames_delivered >= self.n
        return f

    def close(self) -> None:
        self.cam.close()


def _replay_rig(tmp_path, cut: bool):
    cams = []

    def wrap(dev):
        dev.camera = ReplayedCamera(dev.camera, N_FRAMES, cut)
        cams.append(dev.camera)

    rig = make_rig(tmp_path, ["run.duration_s=5.0"], wrap=wrap)
    return rig, cams[0]


def test_only_a_camera_with_an_end_gets_the_replay_hook(tmp_path):
    rig = make_rig(tmp_path, ["run.duration_s=0.1"])
    assert rig.loop.caps.finite_camera is None  # the simulated camera never ends
    assert Capabilities.of(rig.devices).finite_camera is None
    assert isinstance(ReplayedCamera(None, 1), FiniteCamera)
    rig.log.close()


def test_a_replay_that_ends_normally_stops_the_run_in_the_tick_of_its_last_frame(tmp_path):
    rig, cam = _replay_rig(tmp_path, cut=False)
    assert rig.loop.caps.finite_camera is cam  # resolved once, at wiring
    res = run(rig)
    assert cam.frames_delivered == N_FRAMES
    assert res.state is State.STOPPED
    assert rig.loop.tick.stop_reason == f"replay ended after {N_FRAMES} frames"
    assert not res.completed  # the path was not done: the recording ended first
    assert exit_codes.for_run(res.state.value, reason=res.reason) is exit_codes.ExitCode.COMPLETED
    st = res.ticks.col("state")
    seq = res.ticks.col("frame_seq")
    # the last record is the tick that read the last frame: STOPPED, zero currents
    assert st[-1] == ST["STOPPED"] and (st[:-1] == ST["RUNNING"]).all()
    assert np.nanmax(seq) == seq[-1]
    for a in "xyz":
        assert res.ticks.col(f"i_{a}_amp")[-1] == 0.0
    assert res.ticks.col("b_gauss")[-2] > 0.0  # the tick before still drove the coils
    assert rig.bench.coils.active.is_zero and not rig.bench.coils.is_armed
    rows = csv_rows(rig.run_dir)
    assert len(rows) == res.ticks.n and rows[-1]["state"] == "STOPPED"
    events = (rig.run_dir / "events.log").read_text()
    assert f"RUNNING -> STOPPED: replay ended after {N_FRAMES} frames" in events
    assert "camera timeout" not in events


def test_a_replay_cut_short_stays_a_fault(tmp_path):
    rig, cam = _replay_rig(tmp_path, cut=True)
    res = run(rig)
    assert res.state is State.SAFE
    assert res.reason.startswith(
        f"camera error: OpenCVCameraError: replay ended at frame {N_FRAMES}"
    )
    assert "unreadable" in res.reason
    assert exit_codes.for_run(res.state.value, reason=res.reason) is exit_codes.ExitCode.FAULT
    st = res.ticks.col("state")
    assert st[-1] == ST["SAFE"] and (st[:-1] == ST["RUNNING"]).all()
    events = (rig.run_dir / "events.log").read_text()
    assert "STOPPED" not in events
