"""The fast physics sub-step (sim_hal.swimmer / coil_model / bench) is 42c857a's, exactly.

reference_physics.py keeps that commit's integrator. Both run side by side here for 12 s of
physics (12,000 steps) under one command schedule that turns the swimmer (jumps of up to
170 deg, reversals through +-pi), saturates the amplifiers' voltage on every command step
and in steady state (z axis, 15 V), clips the x amplifier at its 3 A current limit, drops the
field below min_field_gauss and to f = 0, and pushes the swimmer against the dish wall. They
must agree to the last bit: the rewrite reorders no floating-point operation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from hal import CameraCalibration, FieldCommand, SinusoidSet
from hal.messages import wrap_angle
from sim_hal import AmplifierParams, SimBench, SimCameraParams, SimParams

from .helpers import COIL_CAL
from .reference_physics import RefWorld

STEP_NS = 1_000_000
TICK_STEPS = 10  # a command every 10 ms, as the loop writes them
TICKS = 1200  # 12 s


def _params() -> SimParams:
    p = SimParams(seed=11)
    return replace(
        p,
        amplifier_x=AmplifierParams(i_limit_amp=3.0),  # under the 5 A the driver allows
        amplifier_z=AmplifierParams(v_max_v=15.0),  # saturates in steady state at 60 Hz
        # a small camera: the scene is built but never rendered here
        camera=SimCameraParams(width_px=64, height_px=64),
        disturbance=replace(p.disturbance, drift_mm_s=0.5, drift_dir_deg=10.0),
        dish_radius_mm=14.0,  # the drift and the swims reach the wall
    )


def _command(k: int, rng: np.random.Generator) -> SinusoidSet:
    """The schedule: a new (B, f, direction) every 20 ticks, hand-made and random parts."""
    seg = k // 20
    if seg % 7 == 3:
        return SinusoidSet.zero()  # coils off: the currents decay, the swimmer drifts
    b = float(rng.choice([0.5, 20.0, 60.0, 80.0, 200.0]))  # 0.5 G < min_field_gauss
    f = float(rng.choice([0.0, 5.0, 11.0, 33.0, 60.0]))
    if seg % 3 == 0:  # about the back direction: the heading crosses +-pi
        heading = math.pi - 0.2 + 0.4 * rng.random()
    else:  # jumps of up to 170 deg
        heading = (seg * 2.9 + 0.3 * rng.standard_normal()) % (2.0 * math.pi) - math.pi
    return COIL_CAL.currents_for(FieldCommand(b, f, heading))


def test_the_fast_substep_is_bit_for_bit_the_reference_integrator():
    p = _params()
    start = (2.0, -3.0, 3.0)
    bench = SimBench(p, COIL_CAL, CameraCalibration(), start)
    bench.coils.open()
    bench.coils.arm()
    ref = RefWorld(p, COIL_CAL, start)
    rng = np.random.default_rng(5)
    seen = {"saturated": 0, "clipped": 0, "undriven": 0, "wall": 0, "wrap": 0}
    worst = 0.0
    for k in range(TICKS):
        if k % 20 == 0:
            cmd = _command(k, rng)
            t_apply = k * TICK_STEPS * STEP_NS
            bench.coils.write(cmd, t_apply)
            ref.coils.write(cmd, t_apply)
        for _ in range(TICK_STEPS):
            bench.clock.advance(STEP_NS)
            got = bench.truth()
            ref.step()
            s, r = bench.swimmer.state, ref.swimmer
            new = (
                s.x_mm, s.y_mm, s.heading_rad, s.drift_x_mm_s, s.drift_y_mm_s, s.speed_mm_s,
                s.vx_mm_s, s.vy_mm_s, s.turn_rate_rad_s, got.b_gauss, got.direction_rad,
                got.field_phase_rad, *bench.coil_model.currents_a,
                *(ax.voltage_v for ax in bench.coil_model.axes),
            )  # fmt: skip
            old = (
                r.x_mm, r.y_mm, r.heading_rad, r.drift_x_mm_s, r.drift_y_mm_s, r.speed_mm_s,
                r.vx_mm_s, r.vy_mm_s, r.turn_rate_rad_s, ref.field[0], ref.field[1],
                wrap_angle(ref.field[2]),  # as truth() gives it
                *(ax.current_a for ax in ref.axes), *(ax.voltage_v for ax in ref.axes),
            )  # fmt: skip
            assert got.t_ns == ref.t_ns
            if new != old:
                worst = max(worst, max(abs(a - b) for a, b in zip(new, old, strict=True)))
            seen["saturated"] += any(ax.saturated for ax in bench.coil_model.axes)
            seen["clipped"] += bench.coils.active.amp_a[0] > 3.0  # the x amplifier limits it
            seen["undriven"] += s.speed_mm_s == 0.0
            seen["wall"] += math.hypot(s.x_mm, s.y_mm) >= bench.swimmer.wall_radius_mm - 1e-9
            seen["wrap"] += abs(s.heading_rad) > 3.0
    assert worst == 0.0, f"the fast sub-step drifted from the reference by up to {worst:.3g}"
    # the run exercised what it claims to (in steps of 1 ms out of 12,000)
    assert all(n > 100 for n in seen.values()), seen
