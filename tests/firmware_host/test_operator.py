"""The loop side of the operator console (firmware_host.operator), in process: a scripted
CommandSource gives the command of each tick (the n-th poll is the n-th tick), a list-backed
RecordSink keeps what the console would get. Virtual clock, seeded bench, no server."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_host.commands import Command, Kind
from firmware_host.safety import State
from firmware_host.ticklog import IDX, PHASE_NAMES, STATE_NAMES, TICK_COLUMNS
from servo.path_files import load_csv_path
from tests.firmware_host.loop_rig import ListSink, Script, make_rig, run
from tests.firmware_host.small_frames import SMALL_FRAMES

# The operator's commands are not about the frames' size: every run here on SMALL_FRAMES
# (the same 10 px/mm; the clicks and boxes are in that image's pixels)

GPA = 20.0  # configs/sim.toml: gauss per amp on every axis
ST = {n: float(i) for i, n in enumerate(STATE_NAMES)}
PH = {n: float(i) for i, n in enumerate(PHASE_NAMES)}


def cmd(seq: int, kind: Kind, *args: float, **kw) -> Command:
    return Command(seq, kind, tuple(float(a) for a in args), **kw)


def col(result, name: str) -> np.ndarray:
    return result.ticks.col(name)


def currents(result, i: int) -> np.ndarray:
    return np.array([col(result, f"i_{a}_amp")[i] for a in "xyz"])


def console_run(tmp_path, script: Script, seconds: float = 3.0, **kw):
    sink = ListSink()
    rig = make_rig(
        tmp_path, [f"run.duration_s={seconds}", *SMALL_FRAMES], commands=script, sink=sink, **kw
    )
    return rig, run(rig), sink


def heartbeats(until: int, base: int = 10_000):
    return lambda n: cmd(base + n, Kind.HEARTBEAT) if n < until else None


def test_estop_is_safe_with_zero_currents_in_the_record_of_the_tick_it_was_polled_in(tmp_path):
    s = Script({0: cmd(1, Kind.START), 50: cmd(2, Kind.ESTOP), 60: cmd(3, Kind.STOP)})
    rig, result, sink = console_run(tmp_path, s)
    state = col(result, "state")
    assert (state[:50] == ST["RUNNING"]).all() and (state[50:] == ST["SAFE"]).all()
    assert (currents(result, 49) > 0.1).all()
    assert (currents(result, 50) == 0.0).all() and col(result, "b_gauss")[50] == 0.0
    estop = s.ack_of(2)
    assert estop.ok and estop.tick == 50
    assert result.reason == "operator e-stop" and result.ticks.n == 61
    assert rig.bench.coils.active.is_zero and not rig.bench.coils.is_armed
    # the console saw every record and about 20 frames a second (every 5th tick at 100 Hz)
    assert len(sink.records) == result.ticks.n
    seen = np.array(sink.records)
    for c in TICK_COLUMNS:  # what the console got is what the log holds
        assert np.array_equal(seen[:, IDX[c]], col(result, c), equal_nan=True), c

    assert [r[IDX["tick"]] for r in sink.records] == list(range(result.ticks.n))
    assert [i for i, _ in sink.images] == list(range(0, result.ticks.n, 5))


def test_rearm_only_from_safe_and_start_again_only_after_it(tmp_path):
    s = Script(
        {
            0: cmd(1, Kind.START),
            10: cmd(2, Kind.REARM),
            20: cmd(3, Kind.ESTOP),
            30: cmd(4, Kind.START),
            40: cmd(5, Kind.REARM),
            45: cmd(6, Kind.START),
            80: cmd(7, Kind.STOP),
        }
    )
    _, result, _ = console_run(tmp_path, s)
    assert [s.ack_of(i).ok for i in range(1, 8)] == [True, False, True, False, True, True, True]
    assert "only from SAFE" in s.ack_of(2).message and "re-arm first" in s.ack_of(4).message
    state, b = col(result, "state"), col(result, "b_gauss")
    assert (state[:20] == ST["RUNNING"]).all() and (b[1:20] > 0).all()
    assert (state[20:40] == ST["SAFE"]).all() and (state[40:45] == ST["ARMED"]).all()
    assert (b[20:45] == 0.0).all()
    assert (state[45:80] == ST["RUNNING"]).all() and (b[46:80] > 0).all()
    assert result.state is State.STOPPED and result.ticks.n == 81


def test_manual_input_sets_the_field_direction_and_b_until_the_dead_man_is_released(tmp_path):
    s = Script(
        {
            0: cmd(1, Kind.MANUAL, 1),
            1: cmd(2, Kind.START),
            2: cmd(3, Kind.MANUAL_INPUT, 40.0, 1.0, 10.0, 1),
            30: cmd(4, Kind.MANUAL_INPUT, 30.0, -2.0, 8.0, 1),
            50: cmd(5, Kind.MANUAL_INPUT, 30.0, -2.0, 8.0, 0),
            70: cmd(6, Kind.STOP),
        },
        every=heartbeats(70),
    )
    _, result, _ = console_run(tmp_path, s)
    b, d, f = col(result, "b_gauss"), col(result, "direction_deg"), col(result, "f_hz")
    assert (col(result, "phase")[1:70] == PH["manual"]).all()
    assert (b[1:2] == 0.0).all()  # manual on, no input yet: B = 0
    assert (b[2:30] == 40.0).all() and np.allclose(d[2:30], math.degrees(1.0))
    assert (f[2:30] == 10.0).all()
    # the plane of rotation turns with the direction (currents per axis, paper Fig. 3)
    i = currents(result, 10)
    assert i == pytest.approx([40 * abs(math.cos(1.0)) / GPA, 40 * math.sin(1.0) / GPA, 2.0])
    assert (b[30:50] == 30.0).all() and np.allclose(d[30:50], math.degrees(-2.0))
    assert (b[50:70] == 0.0).all() and (col(result, "state")[50:70] == ST["RUNNING"]).all()
    assert all(a.ok for a in s.acks)


def test_heartbeat_loss_zeroes_the_field_in_the_tick_after_the_timeout(tmp_path):
    s = Script(
        {
            0: cmd(1, Kind.MANUAL, 1),
            1: cmd(2, Kind.START),
            2: cmd(3, Kind.MANUAL_INPUT, 40.0, 0.5, 11.0, 1),
            60: cmd(4, Kind.STOP),
        }
    )  # no heartbeat after tick 2: the page went away
    _, result, _ = console_run(tmp_path, s)
    b, t = col(result, "b_gauss"), col(result, "t_ns")
    quiet = t - t[2]
    first_zero = int(np.flatnonzero(quiet > 300e6)[0])  # run.console_heartbeat_ms = 300
    assert first_zero == 33  # 31 periods of 10 ms after tick 2
    assert (b[2:first_zero] == 40.0).all()
    assert (b[first_zero:60] == 0.0).all() and (currents(result, first_zero) == 0.0).all()
    assert (col(result, "state")[first_zero:60] == ST["RUNNING"]).all()


def test_a_command_outside_the_limits_is_refused_and_changes_nothing(tmp_path):
    outside = np.array([[0.0, 0.0], [60.0, 0.0]])  # the dish is 48 mm in radius
    s = Script(
        {
            0: cmd(1, Kind.MANUAL, 1),
            1: cmd(2, Kind.START),
            2: cmd(3, Kind.MANUAL_INPUT, 40.0, 0.5, 11.0, 1),
            4: cmd(4, Kind.MANUAL_INPUT, 500.0, 2.0, 11.0, 1),  # B above servo.b_max_gauss
            6: cmd(5, Kind.MANUAL_INPUT, 40.0, 2.0, 500.0, 1),  # f above servo.f_max_hz
            8: cmd(6, Kind.SET_PATH, points_mm=outside),
            10: cmd(7, Kind.SELECT_BOX, 1250.0, 1000.0, 80.0, 80.0),  # beyond the frame
            12: cmd(8, Kind.REARM),  # not SAFE
            14: cmd(9, Kind.SET_PATH, name="../../etc/passwd"),
            20: cmd(10, Kind.STOP),
        },
        every=heartbeats(20),
    )
    rig, result, _ = console_run(tmp_path, s)
    refused = [s.ack_of(i) for i in range(4, 10)]
    assert not any(a.ok for a in refused)
    assert "servo.b_max_gauss" in refused[0].message and "servo.f_max_hz" in refused[1].message
    assert "frame" in refused[3].message and "unknown path" in refused[5].message
    assert [a.tick for a in refused] == [4, 6, 8, 10, 12, 14]
    b, d = col(result, "b_gauss"), col(result, "direction_deg")
    assert (b[2:20] == 40.0).all() and np.allclose(d[2:20], math.degrees(0.5))
    assert not list(rig.run_dir.glob("path_*.csv"))
    assert (col(result, "state")[1:20] == ST["RUNNING"]).all()


def _body_box(rig, seq: int) -> tuple[float, float, float, float]:
    u0, v0, u1, v1 = rig.bench.frame_truth(seq).bbox_px
    return (u0 - 4, v0 - 4, u1 - u0 + 8, v1 - v0 + 8)  # the operator's drag, a little loose


def test_select_box_after_a_failed_acquisition_then_start_follows_the_path(tmp_path):
    script = Script({21: cmd(2, Kind.START)})
    sink = ListSink()
    rig = make_rig(tmp_path, ["run.duration_s=4", *SMALL_FRAMES], commands=script, sink=sink)
    rig.loop.acquire = lambda image: None  # the whole-frame search finds nothing

    def select_at_20(n):  # the operator drags a box on the frame the console shows
        if n == 20:
            return cmd(1, Kind.SELECT_BOX, *_body_box(rig, rig.loop.tick.last_frame.seq))
        return None

    script.every = select_at_20
    result = run(rig)
    state = col(result, "state")
    assert (state[:21] == ST["ARMED"]).all() and (col(result, "b_gauss")[:21] == 0.0).all()
    assert np.isnan(col(result, "meas_x_mm")[:20]).all()
    assert script.ack_of(1).ok and script.ack_of(2).ok
    assert (state[21:] == ST["RUNNING"]).all() and result.ticks.n == 400
    follow = slice(60, None)
    err = np.hypot(col(result, "meas_x_mm") - col(result, "true_x_mm"),
                   col(result, "meas_y_mm") - col(result, "true_y_mm"))  # fmt: skip
    assert np.nanmax(err[21:]) < 1.0  # the tracker is on the swimmer
    assert np.abs(col(result, "cross_track_mm")[follow]).max() < 1.5
    s_mm = col(result, "s_mm")
    assert s_mm[-1] - s_mm[21] > 8.0  # about 3 mm/s for 3.8 s
    assert "waiting for the operator" in (rig.run_dir / "events.log").read_text()


def test_set_path_with_points_follows_them_to_the_end(tmp_path):
    x0, y0, th0 = 20.0, 0.0, math.pi / 2  # the O path's start: the swimmer sits there
    pts = np.array(
        [[x0, y0], [x0 + 8 * math.cos(th0), y0 + 8 * math.sin(th0)], [x0 - 4.0, y0 + 12.0]]
    )
    script = Script({0: cmd(1, Kind.SET_PATH, points_mm=pts), 1: cmd(2, Kind.START)})
    sink = ListSink()
    rig = make_rig(tmp_path, ["run.duration_s=10", *SMALL_FRAMES], commands=script, sink=sink)
    script.every = lambda n: cmd(99, Kind.STOP) if rig.loop.tick.done else None
    result = run(rig)
    assert script.ack_of(1).ok and "path_1.csv" in script.ack_of(1).message
    assert np.allclose(load_csv_path(rig.run_dir / "path_1.csv").points_mm, pts)
    assert result.completed and script.ack_of(99).ok
    assert result.state is State.STOPPED and result.ticks.n < 900
    end = np.hypot(col(result, "true_x_mm")[-1] - pts[-1, 0],
                   col(result, "true_y_mm")[-1] - pts[-1, 1])  # fmt: skip
    assert end < 1.5
    running = col(result, "phase") == PH["follow"]
    assert np.abs(col(result, "cross_track_mm")[running][30:]).max() < 1.5
    assert col(result, "b_gauss")[-1] == 0.0  # the end of the path: field to zero


@pytest.mark.parametrize("tracker_has_init_at_point", [False, True])
def test_select_point_grows_a_box_around_the_click_and_tracks_from_there(
    tmp_path, tracker_has_init_at_point
):
    script = Script({11: cmd(2, Kind.START), 150: cmd(3, Kind.STOP)})
    rig = make_rig(tmp_path, ["run.duration_s=3", *SMALL_FRAMES], commands=script)
    rig.loop.acquire = lambda image: None
    tracker = rig.loop.tick.tracker
    clicks = []
    if tracker_has_init_at_point:  # the tracker engineer's MSFTM.init_at_point, stood in for

        def init_at_point(image, uv):
            clicks.append(uv)
            tracker.init(image, (uv[0] - 45.0, uv[1] - 45.0, 90.0, 90.0))

        tracker.init_at_point = init_at_point

    def click_at_10(n):
        if n != 10:
            return None
        u, v = rig.bench.frame_truth(rig.loop.tick.last_frame.seq).centre_px
        return cmd(1, Kind.SELECT_POINT, u + 2.0, v - 2.0)  # a click near the body's middle

    script.every = click_at_10
    result = run(rig)
    assert script.ack_of(1).ok and script.ack_of(2).ok, script.acks
    assert len(clicks) == (1 if tracker_has_init_at_point else 0)
    err = np.hypot(col(result, "meas_x_mm") - col(result, "true_x_mm"),
                   col(result, "meas_y_mm") - col(result, "true_y_mm"))  # fmt: skip
    assert np.nanmax(err[11:]) < 1.0
    assert (col(result, "state")[11:150] == ST["RUNNING"]).all()


def test_a_done_path_waits_at_zero_field_without_a_no_progress_trip(tmp_path):
    """A console run whose path is done stays RUNNING at B = 0 for the next path: the swimmer
    drifting then is not 'no progress' (the watchdog judges progress only while following).
    Found in the console benchmark: path O done at s = 124.67 mm, SAFE 60 s later."""
    x0, y0, th0 = 20.0, 0.0, math.pi / 2
    pts = np.array([[x0, y0], [x0 + 6 * math.cos(th0), y0 + 6 * math.sin(th0)]])
    script = Script({0: cmd(1, Kind.SET_PATH, points_mm=pts), 1: cmd(2, Kind.START)})
    rig = make_rig(
        tmp_path,
        [
            "run.duration_s=6",
            "safety.progress_timeout_s=0.5",
            "sim.disturbance.drift_mm_s=0.4",
            *SMALL_FRAMES,
        ],
        commands=script,
    )
    result = run(rig)
    done = np.flatnonzero(col(result, "phase") == PH["done"])
    assert done.size > 0 and done[0] < 0.5 * result.ticks.n  # done early, then waited
    # seconds at zero field after the path's end, far beyond the progress timeout
    t_ns = col(result, "t_ns")
    assert (t_ns[-1] - t_ns[done[0]]) / 1e9 > 2.0
    assert result.state is State.STOPPED, result.reason  # the duration ended it, not a fault
    assert (col(result, "b_gauss")[done] == 0.0).all()
