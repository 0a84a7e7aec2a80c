import math
from dataclasses import replace

import pytest

from hal import FieldCommand
from sim_hal import SimParams, VirtualClock, WallClock, eq7_speed_mm_s

from .helpers import COIL_CAL, make_bench, quiet_params

MS = 1_000_000


def loop_gain(f_hz: float, bandwidth_hz: float = 300.0) -> float:
    return 1.0 / math.hypot(1.0, f_hz / bandwidth_hz)


def test_commanded_field_drives_the_swimmer_at_eq7_of_the_field_it_gets():
    p = quiet_params(heading_bias_deg_s=0.0)
    b = make_bench(p, pose=(0.0, 0.0, 0.5))
    assert isinstance(b.clock, VirtualClock)
    b.coils.write(COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.5)), 0)
    b.clock.sleep_until(1_000 * MS)
    t1 = b.truth()
    b.clock.sleep_until(3_000 * MS)
    t2 = b.truth()
    assert t2.t_ns == 3_000 * MS
    assert t2.b_gauss == pytest.approx(60.0 * loop_gain(11.0), rel=1e-9)
    assert t2.direction_rad == pytest.approx(0.5, abs=1e-12)
    assert t2.f_hz == 11.0
    assert t2.i_amp == pytest.approx(
        tuple(
            a * loop_gain(11.0) for a in COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.5)).amp_a
        )
    )
    v = eq7_speed_mm_s(t2.b_gauss, 11.0, p.swimmer)
    assert t2.speed_mm_s == pytest.approx(v, rel=1e-12)
    d = math.hypot(t2.x_mm - t1.x_mm, t2.y_mm - t1.y_mm)
    assert d == pytest.approx(2.0 * v, rel=1e-9)
    assert math.atan2(t2.y_mm - t1.y_mm, t2.x_mm - t1.x_mm) == pytest.approx(0.5, abs=1e-9)


def test_a_command_takes_effect_on_the_physics_grid_at_or_after_t_apply():
    b = make_bench(quiet_params())
    b.coils.write(COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.0)), 2_500_000)
    b.clock.sleep_until(3 * MS)
    assert b.truth().b_gauss == 0.0  # the step starting at 2 ms ran without it
    b.clock.sleep_until(4 * MS)
    assert b.truth().b_gauss > 0.0  # the step starting at 3 ms had it


def test_the_world_advances_lazily_in_whole_physics_steps():
    b = make_bench()
    b.clock.sleep_until(7_400_000)
    assert b.physics_time_ns == 0  # nobody looked
    assert b.truth().t_ns == 7 * MS == b.physics_time_ns


def test_the_dish_wall_keeps_the_swimmer_inside_on_the_bench():
    p = replace(
        SimParams(), disturbance=replace(SimParams().disturbance, drift_mm_s=1.0, drift_dir_deg=0.0)
    )
    b = make_bench(p, pose=(30.0, 0.0, 0.0))
    b.coils.write(COIL_CAL.currents_for(FieldCommand(80.0, 30.0, 0.2)), 0)
    wall = p.dish_radius_mm - 0.5 * p.swimmer.body_length_mm
    r = []
    for _ in range(200):
        b.clock.advance(50 * MS)
        t = b.truth()
        r.append(math.hypot(t.x_mm, t.y_mm))
    assert max(r) <= wall + 1e-9
    assert max(r) > wall - 0.01  # it was pushed against the wall


def test_components_draw_from_separate_generators():
    """A camera that draws more randomness (noise bank, per-frame offsets) leaves the swimmer
    exactly where it would have been."""

    def trajectory(p):
        b = make_bench(p, pose=(0.0, 0.0, 0.0))
        b.coils.write(COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 1.0)), 0)
        out = []
        for _ in range(50):
            b.clock.advance(20 * MS)
            b.camera.read()
            out.append(b.truth())
        return out

    base = SimParams(seed=3)
    other_cam = replace(base, camera=replace(base.camera, noise_sigma=0.0, fps=250.0))
    assert trajectory(base) == trajectory(other_cam)
    assert trajectory(base) != trajectory(replace(base, seed=4))


def test_realtime_bench_runs_on_the_wall_clock():
    b = make_bench(realtime=True)
    assert isinstance(b.clock, WallClock)
    t = b.truth()
    assert 0 <= t.t_ns <= b.clock.now_ns()


def _world(idle_at_ns: tuple[int, ...]) -> tuple[list, list]:
    """Commands, frames and truth over 0.3 s, with bench.idle() at the times given."""
    b = make_bench(quiet_params(), pose=(1.0, -2.0, 0.3))
    idles = list(idle_at_ns)
    frames, truths = [], []
    for k in range(30):  # ticks at 100 Hz: read, then write with a 2.5 ms actuation delay
        t = k * 10 * MS
        for t_idle in [i for i in idles if i < t]:
            b.clock.sleep_until(t_idle)
            b.idle()
            idles.remove(t_idle)
        b.clock.sleep_until(t)
        f = b.camera.read()
        if f is not None:
            frames.append((f.seq, f.t_ns, f.image.tobytes()))
        cmd = FieldCommand(40.0 + k, 9.0 + 0.1 * k, 0.2 * k)
        b.coils.write(COIL_CAL.currents_for(cmd), t + 2_500_000)
        truths.append(b.truth())
    return frames, truths


def test_idle_catch_up_between_ticks_leaves_the_world_as_it_was():
    # the wall clock lends the loop's waits to bench.idle(): physics and captures made there
    # must be the ones a tick's own read would have made, frame for frame, bit for bit
    lazy = _world(())
    eager = _world(tuple(k * 10 * MS - d for k in range(1, 30) for d in (7_300_000, 900_000)))
    assert eager[1] == lazy[1]
    assert eager[0] == lazy[0] and len(lazy[0]) >= 25
