"""Every watchdog trigger, exact and deterministic: the pure Watchdog on made-up loop times,
then the whole loop on the simulated bench's virtual clock with each fault injected once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_host.run_params import SafetyParams
from firmware_host.watchdog import Watchdog
from hal import Frame, Measurement, Pose
from tests.firmware_host.fault_runs import (
    FAULTS,
    RUNNING,
    expected_safe_row,
    first_safe_row,
    run_every_fault,
    run_with_fault,
    safety_params,
    zero_currents,
)

MS = 1_000_000
IMG = np.zeros((4, 4), np.uint8)


def frame(seq: int, t_ns: int) -> Frame:
    return Frame(IMG, t_ns, seq)


def meas(t_ns: int, lost: bool) -> Measurement:
    return Measurement(t_ns, 0.0, 0.0, None, 0.0 if lost else 0.9, lost)


def test_camera_timeout_counts_from_the_last_arrival_and_trips_just_past_it():
    wd = Watchdog(SafetyParams(camera_timeout_s=0.1))
    wd.start(0, last_seq=0, last_frame_t_ns=0)
    assert wd.frame(10 * MS, frame(1, 5 * MS)) is None  # arrived at 10 ms
    assert wd.frame(110 * MS, None) is None  # exactly 100 ms quiet: not yet
    reason = wd.frame(110 * MS + 1, None)
    assert reason is not None and reason.startswith("camera timeout")
    assert wd.frame(120 * MS, frame(2, 115 * MS)) is None  # a frame resets it
    assert wd.frame(219 * MS, None) is None


def test_a_repeated_or_older_frame_is_stale_at_once():
    wd = Watchdog(SafetyParams())
    wd.start(0, last_seq=3, last_frame_t_ns=30 * MS)
    assert "stale frame" in wd.frame(40 * MS, frame(3, 30 * MS))
    assert "stale frame" in wd.frame(40 * MS, frame(4, 30 * MS))  # new seq, old capture
    assert "stale frame" in wd.frame(40 * MS, frame(2, 35 * MS))  # seq going back
    assert wd.frame(40 * MS, frame(4, 35 * MS)) is None


def test_a_frame_older_than_the_stale_limit_on_arrival_is_stale():
    wd = Watchdog(SafetyParams(stale_frame_s=0.05))
    wd.start(0)
    assert wd.frame(100 * MS, frame(0, 50 * MS)) is None  # exactly 50 ms old
    reason = wd.frame(200 * MS, frame(1, 150 * MS - 1))
    assert reason is not None and "arrived 50.0 ms after its capture" in reason


def test_tracker_lost_is_timed_from_the_first_lost_capture_and_any_track_ends_it():
    wd = Watchdog(SafetyParams(lost_timeout_s=0.1))
    assert wd.tracking(10 * MS, meas(5 * MS, lost=True)) is None  # since 5 ms
    assert wd.tracking(105 * MS, None) is None  # no frame this tick: still lost, 100 ms
    assert "tracker lost for 101 ms" in wd.tracking(106 * MS, None)
    assert wd.tracking(107 * MS, meas(100 * MS, lost=False)) is None
    assert wd.tracking(300 * MS, None) is None  # the episode ended


def test_no_progress_trips_once_the_path_has_not_advanced_for_the_timeout():
    wd = Watchdog(SafetyParams(progress_timeout_s=1.0, progress_min_mm=0.5))
    wd.start(0)
    assert wd.progress(100 * MS, 0.0) is None
    assert wd.progress(600 * MS, 0.4) is None  # +0.4 mm: not yet progress
    assert wd.progress(1000 * MS, 0.45) is None  # exactly 1 s since the start
    assert "no progress along the path for 1.00 s" in wd.progress(1000 * MS + 1, 0.45)
    assert wd.progress(1100 * MS, 0.51) is None  # +0.51 mm over the lowest: the clock restarts
    assert wd.progress(2100 * MS, 0.9) is None
    assert "(> 1.0 s; s = 0.90 mm)" in wd.progress(2100 * MS + 1, 0.9)


def test_jostling_back_and_forth_in_place_is_no_progress_but_a_restarted_path_is():
    wd = Watchdog(SafetyParams(progress_timeout_s=1.0, progress_min_mm=0.5))
    wd.start(0)
    wd.progress(0, 10.0)
    for k in range(1, 10):  # 10.0, 9.7, 10.0, 9.7 ...: never 0.5 mm over the lowest (9.7)
        assert wd.progress(k * 100 * MS, 9.7 if k % 2 else 10.1) is None
    assert wd.progress(1001 * MS, 10.1) is not None
    wd = Watchdog(SafetyParams(progress_timeout_s=1.0, progress_min_mm=0.5))
    wd.start(0)
    wd.progress(0, 80.0)  # the end of a lap ...
    wd.progress(900 * MS, 0.0)  # ... and the path begun again: only the mark falls
    assert wd.progress(950 * MS, 0.6) is None  # and the new lap's progress counts
    assert wd.progress(1900 * MS, 0.7) is None


def test_an_operator_start_restarts_the_progress_clock_and_a_new_target_ends_a_loss():
    wd = Watchdog(SafetyParams(progress_timeout_s=1.0, progress_min_mm=0.5, lost_timeout_s=0.1))
    wd.start(0)
    wd.progress(0, 5.0)
    assert wd.progress(1000 * MS + 1, 5.0) is not None  # paused a second: stalled ...
    wd.restart_progress(3000 * MS)  # ... but START after the pause begins the clock anew
    assert wd.progress(4000 * MS, 5.0) is None
    assert wd.progress(4000 * MS + 1, 5.0) is not None
    wd.tracking(10 * MS, meas(10 * MS, lost=True))
    assert wd.tracking(200 * MS, None) is not None
    wd.clear_lost()  # the operator selected the swimmer again
    assert wd.tracking(300 * MS, None) is None


def test_region_and_a_non_finite_pose_trip():
    wd = Watchdog(SafetyParams(region_radius_mm=10.0))
    assert wd.pose(Pose(0, 6.0, 8.0, 0.0)) is None  # exactly on the radius
    assert "outside the allowed region" in wd.pose(Pose(0, 6.0, 8.0001, 0.0))
    assert wd.pose(Pose(0, math.nan, 0.0, 0.0)) == "estimate is not finite"


def test_hard_limit_and_miss_streak_trip_at_their_thresholds():
    wd = Watchdog(SafetyParams(tick_hard_limit_ms=25.0, max_miss_streak=5))
    assert wd.running_time(25 * MS) is None
    assert "hard limit" in wd.running_time(25 * MS + 1)
    assert wd.misses(4) is None
    assert wd.misses(5) == "5 consecutive deadline misses"


@pytest.fixture(scope="module")
def virtual_runs(tmp_path_factory):
    """Each fault once, on the virtual clock (so every run is exactly repeatable)."""
    return run_every_fault(tmp_path_factory.mktemp("faults"), realtime=False)


@pytest.mark.parametrize("kind", list(FAULTS))
def test_each_fault_reaches_safe_in_the_tick_its_condition_holds(virtual_runs, kind):
    run = virtual_runs[kind]
    state = run.cols["state"]
    i = first_safe_row(run)
    assert i == expected_safe_row(run, safety_params(kind))
    assert i == len(state) - 1  # the run ends in that tick
    k = run.row_at(run.fired_ns)
    assert k >= 10 and (state[:i] == RUNNING).all()  # it ran normally before the fault
    assert FAULTS[kind][3] in run.result.reason
    assert run.summary["final_state"] == "SAFE"
    rows = run.csv_rows()
    assert rows[i]["state"] == "SAFE" and zero_currents(rows[i])
    assert not zero_currents(rows[i - 1])  # the coils were live up to the fault
    assert run.bench.coils.active.is_zero and not run.bench.coils.is_armed
    events = (run.run_dir / "events.log").read_text()
    assert f"RUNNING -> SAFE: {run.result.reason}" in events


def test_miss_streak_counts_consecutive_overruns_on_the_virtual_clock(virtual_runs):
    r = virtual_runs["miss streak"].result
    # 12 ms of stall in a 10 ms period: each of the 3 ticks skips one period
    assert r.deadline_misses == 3 and r.overruns == 3 and r.longest_miss_streak == 3


def test_a_fault_on_the_virtual_clock_is_exactly_repeatable(virtual_runs, tmp_path, monkeypatch):
    again = run_with_fault(tmp_path, monkeypatch, "region", realtime=False)
    first = virtual_runs["region"]
    assert (first.run_dir / "ticks.csv").read_bytes() == (again.run_dir / "ticks.csv").read_bytes()
