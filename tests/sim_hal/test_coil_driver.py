import math

import pytest

from hal import CameraCalibration, CoilCalibration, CoilDriver, FieldCommand, SinusoidSet
from hal.current_limits import CurrentLimitError, CurrentLimits
from hal.protocols import ZeroReport
from sim_hal import SimBench, SimCoilDriver, SimParams

from .helpers import COIL_CAL, make_bench

CAM_CAL = CameraCalibration()

S = SinusoidSet(11.0, (1.0, 2.0, 3.0), (0.0, math.pi, -0.5 * math.pi))


def test_lifecycle_write_before_arm_raises_and_safe_disarms():
    d = SimCoilDriver()
    assert isinstance(d, CoilDriver)
    with pytest.raises(RuntimeError):
        d.write(S, 0)
    with pytest.raises(RuntimeError):
        d.arm()  # before open
    d.open()
    with pytest.raises(RuntimeError):
        d.write(S, 0)  # open but not armed
    d.arm()
    d.write(S, 0)
    assert d.last_command == S
    d.safe()
    assert d.last_command.is_zero and not d.is_armed
    with pytest.raises(RuntimeError):
        d.write(S, 0)  # a fault needs an explicit re-arm
    d.arm()
    d.write(S, 0)
    d.close()
    assert not d.is_open and d.last_command.is_zero
    with pytest.raises(RuntimeError):
        d.write(S, 0)


def test_safe_never_raises_even_unopened_twice_or_with_a_failing_world():
    d = SimCoilDriver()
    assert d.safe() == d.safe() == ZeroReport(True, "simulated DAQ reference at zero")

    def broken():
        raise OSError("world on fire")

    d = SimCoilDriver(advance=broken)
    d.open()
    rep = d.safe()
    d.close()
    assert d.last_command.is_zero
    assert rep.confirmed and "world did not advance: OSError: world on fire" in rep.how


def test_bad_sinusoids_are_refused():
    d = SimCoilDriver()
    d.open()
    d.arm()
    for bad in (
        SinusoidSet(math.nan, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        SinusoidSet(-1.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        SinusoidSet(11.0, (-1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        SinusoidSet(11.0, (1.0, math.inf, 0.0), (0.0, 0.0, 0.0)),
    ):
        with pytest.raises(ValueError):
            d.write(bad, 0)
    with pytest.raises(TypeError):
        d.write(S, 1.5)


def test_command_applies_from_the_first_step_at_or_after_t_apply():
    d = SimCoilDriver()
    d.open()
    d.arm()
    d.write(S, 2_500_000)
    seen = [d.tick(t, 1e-3)[1] for t in range(0, 5_000_000, 1_000_000)]
    assert seen == [0.0, 0.0, 0.0, 11.0, 11.0]
    env, _ = d.tick(5_000_000, 1e-3)
    assert env[1] == pytest.approx(-2.0 + 0j) and env[2] == pytest.approx(-3j)


def test_a_later_write_replaces_pending_commands_due_after_it():
    d = SimCoilDriver()
    d.open()
    d.arm()
    late = SinusoidSet(20.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    d.write(late, 5_000_000)
    d.write(S, 3_000_000)  # replaces the command due at 5 ms
    assert d.tick(3_000_000, 1e-3)[1] == 11.0
    assert d.tick(6_000_000, 1e-3)[1] == 11.0


def test_carrier_phase_accumulates_two_pi_f_dt_across_frequency_changes():
    d = SimCoilDriver()
    d.open()
    d.arm()
    d.write(S, 0)
    for t in range(100):
        d.tick(t * 1_000_000, 1e-3)
    d.write(SinusoidSet(7.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 100_000_000)
    for t in range(100, 150):
        d.tick(t * 1_000_000, 1e-3)
    want = 2 * math.pi * (11.0 * 0.1 + 7.0 * 0.05)
    assert math.remainder(d.carrier_phase_rad - want, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_safe_on_the_bench_lets_the_currents_decay_and_the_swimmer_stop():
    b = make_bench()
    b.coils.write(COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.6)), 0)
    b.clock.advance(200_000_000)
    on = b.truth()
    assert min(on.i_amp) > 0.0 and on.b_gauss > 50.0 and on.speed_mm_s > 1.0
    rep = b.coils.safe()
    assert b.coils.last_command.is_zero
    assert rep.confirmed and rep.how.startswith("simulated DAQ reference at zero, coils sensed")
    b.clock.advance(20_000_000)  # tens of loop time constants
    off = b.truth()
    assert max(off.i_amp) < 1e-6 and off.b_gauss < 1e-4 and off.speed_mm_s == 0.0


def test_the_sense_reads_the_coils_actual_current_on_the_bench_and_none_without_one():
    assert SimCoilDriver().measured_amp_a() is None
    b = make_bench()
    assert b.coils.measured_amp_a() == (0.0, 0.0, 0.0)
    cmd = COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.6))
    b.coils.write(cmd, 0)
    b.clock.advance(1_000_000)  # 1 ms: the amplifiers are still slewing
    rising = b.coils.measured_amp_a()
    assert rising == b.truth().i_amp  # the world was brought up to now first
    b.clock.advance(200_000_000)
    settled = b.coils.measured_amp_a()
    for r, m, c in zip(rising, settled, cmd.amp_a, strict=True):
        assert r < m  # the current rose over the 200 ms
        assert m == pytest.approx(c, rel=0.01)  # and follows the command once settled


def test_an_injected_stuck_zero_keeps_the_coils_on_and_is_reported_unconfirmed():
    b = make_bench()
    cmd = COIL_CAL.currents_for(FieldCommand(60.0, 11.0, 0.6))
    b.coils.write(cmd, 0)
    b.clock.advance(200_000_000)
    b.coils.inject_stuck_zero(1)
    rep = b.coils.safe()
    assert not rep.confirmed and "did not take the zero" in rep.how
    b.clock.advance(20_000_000)
    assert min(b.truth().i_amp) > 0.0  # honest: the coils really are still on
    assert not b.coils.is_armed
    assert b.coils.safe().confirmed  # the retry zeroes them
    b.clock.advance(20_000_000)
    assert max(b.truth().i_amp) < 1e-6


def _armed_bench_driver(**sim):
    b = make_bench(SimParams(**sim))
    return b, b.coils


def test_bench_driver_refuses_a_current_over_its_axis_limit_like_the_real_backends():
    b, d = _armed_bench_driver()
    limits = CurrentLimits.from_calibration(COIL_CAL, SimParams().f_max_hz)
    assert d.limits == limits  # the config's coil calibration, as a real backend gets it
    ok = SinusoidSet(11.0, (5.0, 1.0, 0.0), (0.0, 0.0, 0.0))
    d.write(ok, 0)
    over = SinusoidSet(11.0, (1.0, 5.5, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(CurrentLimitError) as e:
        d.write(over, 10_000_000)
    # the message every real backend gives: it comes from the same check
    with pytest.raises(CurrentLimitError) as real:
        limits.check(over)
    assert str(e.value) == str(real.value) == "axis y: 5.5 A over the limit of 5 A"
    assert d.last_command == ok and d.writes == 1  # nothing queued
    b.clock.advance(20_000_000)
    b.truth()
    assert d.active == ok


def test_bench_driver_refuses_a_frequency_over_f_max_and_clips_rounding_only():
    b, d = _armed_bench_driver(f_max_hz=40.0)
    with pytest.raises(CurrentLimitError, match=r"f_hz = 41.0 outside \[0, 40.0\] Hz"):
        d.write(SinusoidSet(41.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    assert d.writes == 0
    a = 5.0 * (1.0 + 1e-12)  # currents_for's a * (lim / a) rounding: clipped to the limit
    d.write(SinusoidSet(11.0, (a, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    assert d.last_command.amp_a == (5.0, 0.0, 0.0)


def test_bench_driver_limits_follow_the_coil_calibration():
    cal = CoilCalibration(gauss_per_amp=(20.0, 20.0, 20.0), i_max_amp=(5.0, 2.0, 3.0))
    b = SimBench(SimParams(), cal, CAM_CAL, (0.0, 0.0, 0.0))
    b.coils.open()
    b.coils.arm()
    assert b.coils.limits.i_max_amp == (5.0, 2.0, 3.0)
    with pytest.raises(CurrentLimitError, match="axis z: 3.1 A over the limit of 3 A"):
        b.coils.write(SinusoidSet(11.0, (0.0, 0.0, 3.1), (0.0, 0.0, 0.0)), 0)
    # the loop's own synthesis stays within them: currents_for scales down to the limits
    b.coils.write(cal.currents_for(FieldCommand(200.0, 11.0, 0.3)), 0)
