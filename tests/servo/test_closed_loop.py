"""The follower against the simulated swimmer of plant.py (model 25 % optimistic, heading lag
0.3 s, +4 deg/s own turning, 2 deg/sqrt(s) heading noise, 0.2 mm/s drift at 30 deg, one step
of measurement delay, 0.05 mm / 1 deg measurement noise), stepped at 100 Hz. Errors are
measured on the true state."""

import functools
import math
from dataclasses import replace

import pytest

from servo import ServoParams, SpeedModel

from .plant import NOMINAL, STRESSED, run

cached_run = functools.cache(run)


@pytest.mark.parametrize("plant", [NOMINAL, STRESSED], ids=["nominal", "stressed"])
@pytest.mark.parametrize("name", ["O", "N"])
def test_path_is_completed_within_half_a_millimetre_and_3_deg(name, plant):
    r = cached_run(name, plant, 0)
    assert r.completed
    assert r.rms_distance_mm < 0.5, r
    assert r.heading_rms_deg < 3.0, r
    assert r.end_distance_mm <= ServoParams().arrival_tolerance_mm + 0.1
    # the reference moves at the model's nominal speed (~4 mm/s): no dawdling
    assert r.time_s < 1.3 * {"O": 2 * math.pi * 20.0, "N": 130.0}[name] / 4.0


def test_n_turns_in_place_at_both_corners():
    r = cached_run("N", NOMINAL, 0)
    assert r.phases == ("follow", "turn", "follow", "turn", "follow", "done")
    assert 0.0 < r.turn_time_s < 4.0


def test_o_is_one_lap_without_turns():
    r = cached_run("O", NOMINAL, 0)
    assert r.phases == ("follow", "done")


@pytest.mark.parametrize("plant", [NOMINAL, STRESSED], ids=["nominal", "stressed"])
def test_speed_integral_learns_how_much_slower_the_swimmer_is_than_the_model(plant):
    # v_true = k * v_model(B) and v_model ~ B^2: holding the nominal speed needs B = 60 / sqrt(k)
    r = cached_run("O", plant, 0)
    assert r.b_mean_gauss == pytest.approx(60.0 / math.sqrt(plant.speed_factor), abs=1.0)
    no_i = cached_run("O", plant, 0, replace(ServoParams(), position_ki_per_s2=0.0))
    assert r.along_rms_mm < 0.5 * no_i.along_rms_mm


def test_heading_integral_cancels_the_swimmers_own_turning():
    r = cached_run("N", STRESSED, 0)
    no_i = cached_run("N", STRESSED, 0, replace(ServoParams(), heading_ki_per_s=0.0))
    # without the integral a steady error of about bias * lag / (1 + kp) is left
    assert abs(r.heading_mean_deg) < 0.3
    assert abs(no_i.heading_mean_deg) > 0.8


def test_cross_track_integral_cancels_the_side_drift():
    r = cached_run("O", STRESSED, 0)
    no_i = cached_run("O", STRESSED, 0, replace(ServoParams(), cross_track_ki_per_s=0.0))
    assert r.rms_distance_mm < 0.5 * no_i.rms_distance_mm


def test_start_off_the_path_joins_it_and_completes():
    r = cached_run("O", NOMINAL, 1, pose0=(22.0, 0.0, math.radians(120.0)))
    assert r.completed
    assert r.max_distance_mm == pytest.approx(2.0, abs=0.1)  # the start offset, never more
    assert r.rms_distance_mm < 0.5


def test_same_seed_same_run_and_other_seeds_differ():
    a = cached_run("N", NOMINAL, 0)  # made once for the tests above as well
    assert run("N", NOMINAL, 0) == a
    assert run("N", NOMINAL, 1) != a


@pytest.mark.parametrize("name", ["square", "figure8", "line"])
def test_the_other_named_paths_are_followed_as_well(name):
    r = cached_run(name, NOMINAL, 0)
    assert r.completed
    assert r.rms_distance_mm < 0.5, r
    assert r.heading_rms_deg < 3.0, r
    if name == "square":
        assert r.phases.count("turn") == 4


def test_fixed_mode_swims_at_the_true_speed_of_the_held_field():
    # the characterization swim: no position loop, so the time tells the swimmer's speed
    prm = replace(ServoParams(), mode="fixed", b_nominal_gauss=70.0, f_hz=20.0)
    still = replace(NOMINAL, drift_mm_s=0.0)
    r = cached_run("line", still, 0, prm)
    assert r.completed and r.phases == ("follow", "done")
    v_true = still.speed_factor * SpeedModel().speed_mm_s(70.0, 20.0)
    ramp_s = 70.0 / prm.b_rate_limit_gauss_s  # B slews up from zero
    swum_mm = 40.0 - prm.arrival_tolerance_mm
    # v ~ B^2: the linear ramp of duration T covers v T / 3, so it costs 2 T / 3
    assert r.time_s == pytest.approx(swum_mm / v_true + 2.0 * ramp_s / 3.0, rel=0.01)
    assert r.b_mean_gauss == pytest.approx(70.0)


def test_scheduled_frequency_keeps_the_pace_when_b_max_is_not_enough():
    # 40 % slower than the model and B capped at 65 G: at 11 Hz the swimmer can do only
    # 0.6 * v(65 G) = 2.8 mm/s of the 4 mm/s wanted; raising f makes up the rest
    capped = replace(ServoParams(), b_max_gauss=65.0)
    fixed = cached_run("O", STRESSED, 0, capped)
    sched = cached_run("O", STRESSED, 0, replace(capped, f_schedule=True, f_max_hz=25.0))
    assert fixed.completed and sched.completed
    assert sched.time_s < 0.8 * fixed.time_s
    assert sched.time_s < 1.1 * 2 * math.pi * 20.0 / 4.0
    assert sched.rms_distance_mm < 0.5
