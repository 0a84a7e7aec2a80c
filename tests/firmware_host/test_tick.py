"""One tick, one record (firmware_host.tick), and the life of a run around it
(firmware_host.loop): capabilities resolved once, the dead-man petted every tick, and a
teardown that finishes whatever signals arrive. Virtual clock only; signals are raised from
inside fake devices at the moment under test."""

from __future__ import annotations

import dataclasses
import math
import signal
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from firmware_host.run_params import SafetyParams
from firmware_host.safety import Safety, State
from firmware_host.tick import Tick
from firmware_host.ticklog import IDX, STATE_NAMES, TickLog
from firmware_host.watchdog import Watchdog
from hal import CameraCalibration, CoilCalibration, CoilParams, FieldCommand, Frame
from tests.firmware_host.fakes import FakeClock, RecordingCoils
from tests.firmware_host.loop_rig import (
    DeadManCoils,
    HookedCamera,
    HookedCoils,
    csv_rows,
    make_rig,
    run,
)
from tests.firmware_host.small_frames import SMALL_FRAMES
from tracker import PoseEstimator
from tracker.measurement import to_measurement
from tracker.result import TrackResult

MS = 1_000_000
CAM = CameraCalibration()
CAL = CoilCalibration.from_params(CoilParams())
SAFE = STATE_NAMES.index("SAFE")
RUNNING = STATE_NAMES.index("RUNNING")


class _NoFile:
    def write_rows(self, *_a) -> None:
        pass


class _Camera:
    def __init__(self, clock: FakeClock) -> None:
        self.clock, self.seq = clock, 0

    def read(self) -> Frame:
        self.seq += 1
        return Frame(np.zeros((8, 8), np.uint8), self.clock.now_ns() - 2 * MS, self.seq)


class _Tracker:
    result = TrackResult((700.0, 480.0), (665, 470, 70, 20), 0.2, 0.9, False, 0.9, 0.9, True, 2,
                         (700.0, 480.0))  # fmt: skip

    def update(self, image, prior=None) -> TrackResult:
        return self.result


class _Servo:
    def __init__(self) -> None:
        self.fail = False

    def step(self, pose, dt_s):
        if self.fail:
            raise RuntimeError("servo diverged")
        return SimpleNamespace(
            x_d_mm=6.0, y_d_mm=-3.0, theta_d_rad=0.2, s_mm=1.0, cross_track_mm=0.1,
            heading_error_rad=0.0, phase="follow", done=False, cmd=FieldCommand(60.0, 11.0, 0.2),
        )  # fmt: skip


def _tick():
    clock = FakeClock(100 * MS)
    coils = RecordingCoils()
    safety = Safety(coils, lambda _m: None)
    safety.arm()
    safety.run()
    wd = Watchdog(SafetyParams())
    wd.start(clock.now_ns())
    est = PoseEstimator()
    est.reset(6.0, -3.0, 0.2, clock.now_ns() - 10 * MS)
    log = TickLog(_NoFile())
    servo = _Servo()
    tick = Tick(
        clock=clock, camera=_Camera(clock), tracker=_Tracker(), estimator=est, servo=servo,
        coil_cal=CAL, camera_map=CAM, safety=safety, watchdog=wd, records=log,
        delay_ns=0,
    )  # fmt: skip
    tick.prev_deadline_ns = clock.now_ns() - 10 * MS
    return tick, clock, coils, servo, log


def test_a_tick_returns_the_record_it_logged_with_every_stage_in_it():
    tick, clock, coils, _, log = _tick()
    rec = tick.step(clock.now_ns())
    assert log.n == 1 and np.array_equal(rec, log.last(), equal_nan=True)
    m = to_measurement(_Tracker.result, CAM, 0.2, clock.now_ns() - 2 * MS)
    assert rec[IDX["meas_x_mm"]] == m.x_mm and rec[IDX["meas_y_mm"]] == m.y_mm
    assert rec[IDX["meas_heading_deg"]] == pytest.approx(math.degrees(m.heading_rad))
    assert rec[IDX["state"]] == RUNNING and rec[IDX["b_gauss"]] == 60.0
    (written, _), = coils.writes  # fmt: skip
    assert tuple(rec[IDX[c]] for c in ("i_x_amp", "i_y_amp", "i_z_amp")) == written.amp_a
    for s in ("camera", "track", "estimate", "control", "actuate", "tick", "tick_cpu"):
        assert np.isfinite(rec[IDX[f"{s}_us"]]) and rec[IDX[f"{s}_us"]] >= 0.0


def test_an_exception_in_a_stage_is_safe_and_zero_in_that_ticks_own_record():
    tick, clock, coils, servo, log = _tick()
    tick.step(clock.now_ns())
    clock.work(10 * MS)
    servo.fail = True
    rec = tick.step(clock.now_ns())
    assert rec[IDX["state"]] == SAFE
    assert tick.safety.reason == "exception in control: RuntimeError: servo diverged"
    assert all(rec[IDX[c]] == 0.0 for c in ("b_gauss", "i_x_amp", "i_y_amp", "i_z_amp"))
    assert len(coils.writes) == 1 and coils.calls[-1] == "safe"
    # the stages that ended are timed; the one that raised and those after it are not
    assert all(np.isfinite(rec[IDX[f"{s}_us"]]) for s in ("camera", "track", "estimate", "tick"))
    assert np.isnan(rec[IDX["control_us"]]) and np.isnan(rec[IDX["actuate_us"]])


def test_a_dead_man_driver_is_petted_once_per_tick(tmp_path):
    made = {}

    def wrap(dev):
        made["coils"] = dev.coils = DeadManCoils(dev.coils)

    rig = make_rig(tmp_path, ["run.duration_s=0.3"], wrap=wrap)
    result = run(rig)
    assert result.state is State.STOPPED and result.ticks.n == 30
    assert made["coils"].pets == result.ticks.n


def test_a_virtual_clock_run_keeps_opencv_on_the_loop_thread_and_gives_its_threads_back(
    tmp_path,
):
    seen = []

    def wrap(dev):
        dev.camera = HookedCamera(dev.camera, on_read=lambda n: seen.append(cv2.getNumThreads()))

    before = cv2.getNumThreads()
    cv2.setNumThreads(2)  # a pool to give back, whatever this machine's default
    try:
        result = run(make_rig(tmp_path, ["run.duration_s=0.2", *SMALL_FRAMES], wrap=wrap))
        assert result.state is State.STOPPED and len(seen) > result.ticks.n >= 20
        assert set(seen) == {1}  # every read, start-up's included
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)


def test_the_sense_columns_come_from_a_current_sense_driver_only(tmp_path):
    class Plain:  # no measured_amp_a: not a CurrentSense
        def __init__(self, c):
            self.open, self.arm, self.write, self.safe, self.close = (
                c.open, c.arm, c.write, c.safe, c.close,
            )  # fmt: skip

    def plain(dev):
        dev.coils = Plain(dev.coils)

    sensed = run(make_rig(tmp_path, ["run.duration_s=0.2"]))
    bare = run(make_rig(tmp_path, ["run.duration_s=0.2"], wrap=plain))
    assert np.isfinite(sensed.ticks.col("sense_x_amp")[2:]).all()
    assert np.isnan(bare.ticks.col("sense_x_amp")).all()
    assert np.array_equal(bare.ticks.col("i_x_amp"), sensed.ticks.col("i_x_amp"))


def test_a_second_sigint_during_teardown_keeps_the_safe_row_and_closes_everything(tmp_path):
    made = {}
    before = signal.getsignal(signal.SIGINT)

    def wrap(dev):
        def at_tick_40(_n):
            if made["rig"].loop.records.n == 40 and not made.get("sent"):
                made["sent"] = True
                signal.raise_signal(signal.SIGINT)  # the operator's first Ctrl-C

        made["cam"] = dev.camera = HookedCamera(dev.camera, on_read=at_tick_40)
        # the second Ctrl-C, while the coils are being closed
        made["coils"] = dev.coils = HookedCoils(
            dev.coils, on_close=lambda: signal.raise_signal(signal.SIGINT)
        )

    rig = make_rig(tmp_path, ["run.duration_s=2"], wrap=lambda d: wrap(d))
    made["rig"] = rig
    result = run(rig)  # no KeyboardInterrupt: the teardown only noted the second signal
    assert result.state is State.SAFE and result.reason == "signal SIGINT"
    assert result.signal == "SIGINT"
    assert made["coils"].closed and made["cam"].closed
    rows = csv_rows(rig.run_dir)
    assert len(rows) == result.ticks.n == 40  # the signal came in the 40th tick
    last = rows[-1]
    assert last["state"] == "SAFE"
    assert all(float(last[c]) == 0.0 for c in ("i_x_amp", "i_y_amp", "i_z_amp"))
    assert rows[-2]["state"] == "RUNNING" and float(rows[-2]["b_gauss"]) > 0.0
    assert "RUNNING -> SAFE: signal SIGINT" in (rig.run_dir / "events.log").read_text()
    assert signal.getsignal(signal.SIGINT) is before


def test_a_signal_in_the_teardown_of_a_completed_run_does_not_cut_it_short(tmp_path):
    made = {}

    def wrap(dev):
        made["cam"] = dev.camera = HookedCamera(
            dev.camera, on_close=lambda: signal.raise_signal(signal.SIGINT)
        )

    rig = make_rig(tmp_path, ["run.duration_s=0.5"], wrap=wrap)
    result = run(rig)
    assert result.state is State.STOPPED and result.signal == "SIGINT"
    assert made["cam"].closed
    assert len(csv_rows(rig.run_dir)) == result.ticks.n == 50


def test_sigint_during_start_up_ends_safe_before_anything_is_driven(tmp_path):
    made = {}

    def wrap(dev):
        def first_read(n):
            if n == 0:
                signal.raise_signal(signal.SIGINT)

        made["cam"] = dev.camera = HookedCamera(dev.camera, on_read=first_read)
        made["coils"] = dev.coils = HookedCoils(dev.coils)

    rig = make_rig(tmp_path, ["run.duration_s=1"], wrap=wrap)
    result = run(rig)
    assert result.state is State.SAFE and result.reason == "signal SIGINT"
    assert "arm" not in made["coils"].calls and made["coils"].closed and made["cam"].closed
    assert result.ticks.n == 0
    assert (rig.run_dir / "ticks.csv").read_text().count("\n") == 1  # the header only


# ---- the tracker's box in the record (the console's live view) -------------------------------

BOX = ("box_u_px", "box_v_px", "box_w_px", "box_h_px")


def test_the_record_carries_the_trackers_box_and_nan_when_there_is_none():
    tick, clock, _, _, _ = _tick()
    rec = tick.step(clock.now_ns())
    assert tuple(rec[IDX[c]] for c in BOX) == _Tracker.result.bbox == (665, 470, 70, 20)
    clock.work(10 * MS)
    tick.camera.read = lambda: None  # no new frame this tick: no box
    rec = tick.step(clock.now_ns())
    assert all(math.isnan(rec[IDX[c]]) for c in BOX)
    tick.targeted = False  # acquisition failed: a frame, but nothing tracked
    tick.camera = _Camera(clock)
    clock.work(10 * MS)
    rec = tick.step(clock.now_ns())
    assert not math.isnan(rec[IDX["frame_seq"]]) and all(math.isnan(rec[IDX[c]]) for c in BOX)


def test_ticks_csv_ends_with_the_box_columns_around_the_tracked_swimmer(tmp_path):
    rig = make_rig(tmp_path, ["run.duration_s=0.3"])
    run(rig)
    rows = csv_rows(rig.run_dir)
    header = list(rows[0])
    assert header[-4:] == list(BOX)
    tracked = [r for r in rows if r["meas_x_mm"] not in ("", "nan")]
    assert len(tracked) > 10
    cam = rig.loop.cam_map
    for r in tracked:
        u, v, w, h = (float(r[c]) for c in BOX)
        assert w > 0 and h > 0 and u == int(u) and v == int(v)
        x_px, y_px = cam.to_px(float(r["meas_x_mm"]), float(r["meas_y_mm"]))
        assert u <= x_px <= u + w and v <= y_px <= v + h  # the box holds the measured body


def test_the_wait_before_a_deadline_rehearses_the_tracker_on_the_wall_clock_only(tmp_path):
    rig = make_rig(tmp_path / "on", [*SMALL_FRAMES, "timing.rehearse=true"])
    loop, tick = rig.loop, rig.loop.tick
    seen: list[object] = []
    tick.tracker = SimpleNamespace(rehearse=lambda image: seen.append(("rehearse", image)))
    image = np.zeros((8, 8), np.uint8)
    # the virtual clock has no waits to lend: only what the devices asked for (none here)
    assert loop._idle_work(False) is loop.caps.idle is None
    idle = loop._idle_work(True)
    idle()  # no frame yet: nothing to rehearse on
    tick.last_frame = Frame(image, 0, 1)
    idle()
    assert seen == [("rehearse", image)]
    tick.targeted = False  # nothing tracked (an acquisition that failed): nothing rehearsed
    idle()
    assert len(seen) == 1
    # the simulated world's catch-up first, then the rehearsal, in the same wait
    tick.targeted = True
    loop.caps = dataclasses.replace(loop.caps, idle=lambda: seen.append("world"))
    loop._idle_work(True)()
    assert seen[1:] == ["world", ("rehearse", image)]
    off = make_rig(tmp_path / "off", SMALL_FRAMES).loop  # the default: no rehearsal
    assert off._idle_work(True) is off.caps.idle
