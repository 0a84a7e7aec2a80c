"""The NI-DAQmx backend against a fake task that models the sample clock."""

from __future__ import annotations

import dataclasses
import inspect
import math
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hal import SinusoidSet
from hal.backends.nidaq import NiDaqCoilDriver, NiDaqParams, NiDaqUnavailable, NiDaqUnderflow
from hal.current_limits import CurrentLimitError, CurrentLimits
from sim_hal.fake_daqmx import (
    FAKE_API,
    GEN_STOPPED_TO_PREVENT_REGEN,
    FakeDaqError,
    FakeDaqFactory,
    VirtualClock,
)

FS = 10_000.0
PERIOD_NS = 10_000_000  # 100 Hz loop: 100 samples per tick
LIMITS = CurrentLimits((3.0, 3.0, 4.0), 50.0)
GAIN = (2.0, 2.0, 1.0)  # A/V


def make(ramp_ms=5.0, ahead=3, clock=None, fake=None, **kw):
    clock = clock or VirtualClock(1_000_000_000)
    p = NiDaqParams(
        sample_rate_hz=FS,
        ramp_ms=ramp_ms,
        write_ahead_ticks=ahead,
        gain_a_per_v_x=GAIN[0],
        gain_a_per_v_y=GAIN[1],
        gain_a_per_v_z=GAIN[2],
        f_max_hz=50.0,
        **kw,
    )
    fac = FakeDaqFactory(clock, GAIN, (p.shunt_ohm_x, p.shunt_ohm_y, p.shunt_ohm_z), **(fake or {}))
    drv = NiDaqCoilDriver(
        p, LIMITS, clock, PERIOD_NS, task_factory=fac, watchdog_factory=fac.watchdog
    )
    return drv, fac, clock


def amps(fac) -> np.ndarray:
    """Everything on the outputs so far, as coil current (3, n), A."""
    return fac.ao.output() * np.asarray(GAIN)[:, None]


def run_ticks(drv, clock, cmds, delay_ns=0, jitter_ns=None):
    """One write per tick at the tick's time (+ jitter), t_apply = tick + delay."""
    t_tick = clock.now_ns()
    for k, s in enumerate(cmds):
        t_tick += PERIOD_NS
        clock.sleep_until(t_tick + (0 if jitter_ns is None else int(jitter_ns[k])))
        drv.write(s, t_tick + delay_ns)
    return t_tick


def test_fake_task_uses_only_names_that_nidaqmx_has():
    from nidaqmx.task import Task
    from nidaqmx.task._out_stream import OutStream
    from nidaqmx.task._timing import Timing
    from nidaqmx.task.collections import AIChannelCollection, AOChannelCollection

    for name, cls in ((FAKE_API.task, Task), (FAKE_API.timing, Timing)):
        assert [n for n in name if not hasattr(cls, n)] == []
    assert [n for n in FAKE_API.out_stream if not hasattr(OutStream, n)] == []
    from nidaqmx.system.watchdog import WatchdogTask
    from nidaqmx.task.channels import AOChannel

    assert [n for n in FAKE_API.watchdog if not hasattr(WatchdogTask, n)] == []
    assert hasattr(AOChannel, "ao_idle_output_behavior") and hasattr(AOChannelCollection, "all")
    ao = inspect.signature(AOChannelCollection.add_ao_voltage_chan).parameters
    ai = inspect.signature(AIChannelCollection.add_ai_voltage_chan).parameters
    assert {"min_val", "max_val"} <= set(ao) and {"min_val", "max_val"} <= set(ai)
    clk = inspect.signature(Timing.cfg_samp_clk_timing).parameters
    assert {"rate", "sample_mode", "samps_per_chan"} <= set(clk)
    assert {"data", "auto_start", "timeout"} <= set(inspect.signature(Task.write).parameters)


def test_missing_nidaqmx_package_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "nidaqmx", None)
    drv = NiDaqCoilDriver(NiDaqParams(), CurrentLimits((1.0,) * 3, 50.0), VirtualClock(), PERIOD_NS)
    with pytest.raises(NiDaqUnavailable, match="pip install nidaqmx"):
        drv.open()


def test_missing_daqmx_runtime_says_what_to_install():
    from nidaqmx.errors import DaqNotFoundError

    def factory():
        raise DaqNotFoundError("Could not find an installation of NI-DAQmx.")

    drv = NiDaqCoilDriver(
        NiDaqParams(), CurrentLimits((1.0,) * 3, 50.0), VirtualClock(), PERIOD_NS, factory
    )
    with pytest.raises(NiDaqUnavailable) as e:
        drv.open()
    assert "NI-DAQmx runtime" in str(e.value) and "\n" not in str(e.value)


def test_gain_that_would_exceed_the_ao_range_is_refused_at_construction():
    p = NiDaqParams(gain_a_per_v_z=0.1, ao_max_v=10.0)  # 4 A needs 40 V
    with pytest.raises(ValueError, match="axis z"):
        NiDaqCoilDriver(p, LIMITS, VirtualClock(), PERIOD_NS)


def test_open_adds_three_channels_and_holds_a_static_zero():
    drv, fac, _ = make()
    drv.open()
    assert fac.ao.ao_channels.names == ["cDAQ1Mod1/ao0", "cDAQ1Mod1/ao1", "cDAQ1Mod1/ao2"]
    assert fac.ao.ao_channels.ranges == [(-10.0, 10.0)] * 3
    assert len(fac.ao.statics) == 1 and not fac.ao.statics[0].any()
    assert not fac.ao.running


def test_write_before_arm_raises():
    drv, _, clock = make()
    drv.open()
    with pytest.raises(RuntimeError, match="not armed"):
        drv.write(SinusoidSet(10.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), clock.now_ns())


def test_constant_command_is_one_sinusoid_across_jittered_segments():
    drv, fac, clock = make(ramp_ms=5.0)
    drv.open()
    drv.arm()
    s = SinusoidSet(11.0, (2.0, 1.0, 3.0), (0.0, math.pi, -0.5 * math.pi))
    rng = np.random.default_rng(3)
    run_ticks(drv, clock, [s] * 60, jitter_ns=rng.integers(0, 2_000_000, 60))
    i = fac.ao.volts() * np.asarray(GAIN)[:, None]
    # The carrier starts at the first ramp sample (theta = 0 there: the zero prefill has
    # f = 0); from the ramp's end on, one sinusoid cos(2 pi f m / fs + phase) across all
    # 60 segments, whatever their length.
    first = np.flatnonzero(np.abs(i).sum(axis=0) > 0)[0]
    m = np.arange(i.shape[1]) - first
    expect = np.asarray(s.amp_a)[:, None] * np.cos(
        2 * math.pi * 11.0 / FS * m[None, :] + np.asarray(s.phase_rad)[:, None]
    )
    assert first >= 300 and i.shape[1] - first > 5000
    np.testing.assert_allclose(i[:, first + 50 :], expect[:, first + 50 :], atol=1e-9)
    assert drv.stats.writes == 60 and drv.stats.min_backlog_samples >= 100


def test_frequency_change_keeps_the_carrier_phase_continuous():
    drv, fac, clock = make(ramp_ms=5.0)
    drv.open()
    drv.arm()
    a = SinusoidSet(5.0, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    b = SinusoidSet(20.0, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    run_ticks(drv, clock, [a] * 20 + [b] * 20)
    i = fac.ao.volts()[0] * GAIN[0]
    first = np.flatnonzero(i)[0]
    # theta[n+1] = theta[n] + 2 pi f[n] / fs, with f switching once at the second command
    d = np.abs(np.diff(i[first + 50 :]))
    assert d.max() <= 2.0 * 2 * math.pi * 20.0 / FS + 1e-12  # never more than a slope step
    switch = first + 50 + np.flatnonzero(np.diff(np.sign(np.diff(i[first + 50 :]))))  # extrema
    gaps = np.diff(switch)
    assert gaps.max() > 900 and gaps.min() < 300  # 5 Hz half-periods then 20 Hz ones


def test_command_starts_exactly_at_the_sample_of_t_apply():
    drv, fac, clock = make(ramp_ms=1.0, ahead=2)
    drv.open()
    drv.arm()
    t_arm = clock.now_ns()
    zero = SinusoidSet.zero()
    s = SinusoidSet(0.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # DC, so the step is easy to see
    delay_ns = 3 * PERIOD_NS  # beyond the 2-tick write-ahead: every command lands on time
    t_last = run_ticks(drv, clock, [zero] * 5 + [s] * 10, delay_ns=delay_ns)
    i = fac.ao.volts()[0] * GAIN[0]
    t_cmd = t_last - 9 * PERIOD_NS + delay_ns  # t_apply of the first non-zero write
    n_apply = round((t_cmd - t_arm) * 1e-9 * FS)
    assert i[n_apply - 1] == 0.0 and 0.0 < i[n_apply] < 1.0 and i[n_apply + 10] == 1.0
    assert drv.stats.late_applies == 0


def test_a_command_too_late_for_the_queue_starts_at_the_first_free_sample():
    drv, _, clock = make(ahead=3)
    drv.open()
    drv.arm()
    run_ticks(drv, clock, [SinusoidSet(10.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))] * 4, delay_ns=0)
    assert drv.stats.late_applies == 4


def test_t_apply_beyond_the_buffer_is_refused():
    drv, _, clock = make(ahead=2)
    drv.open()
    drv.arm()
    clock.advance(PERIOD_NS)
    with pytest.raises(ValueError, match="actuation_delay_ms"):
        drv.write(SinusoidSet.zero(), clock.now_ns() + 1_000_000_000)


def test_stalled_loop_underflows_raises_and_safe_still_zeroes_the_outputs():
    drv, fac, clock = make(ahead=2)
    drv.open()
    drv.arm()
    s = SinusoidSet(10.0, (2.0, 2.0, 2.0), (0.0, 1.0, 2.0))
    run_ticks(drv, clock, [s] * 10)
    clock.advance(5 * PERIOD_NS)  # the loop stalls for longer than the write-ahead
    with pytest.raises(NiDaqUnderflow, match="ran dry"):
        drv.write(s, clock.now_ns())
    drv.safe()
    assert "ramp-down" in drv.stats.last_safe_error
    assert not fac.ao.running and not fac.ao.statics[-1].any()
    assert not np.asarray(amps(fac))[:, -1].any()


def test_daqmx_error_on_write_is_raised_to_the_loop():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    fac.ao.fail_next_write = FakeDaqError(GEN_STOPPED_TO_PREVENT_REGEN, "device error")
    clock.advance(PERIOD_NS)
    with pytest.raises(FakeDaqError, match="200290"):
        drv.write(SinusoidSet(10.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), clock.now_ns())


def test_over_limit_command_is_refused_before_any_sample_is_queued():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    written = drv.stats.samples_written
    clock.advance(PERIOD_NS)
    with pytest.raises(CurrentLimitError, match="axis y"):
        drv.write(SinusoidSet(10.0, (1.0, 3.5, 0.0), (0.0, 0.0, 0.0)), clock.now_ns())
    with pytest.raises(CurrentLimitError, match="f_hz"):
        drv.write(SinusoidSet(60.0, (1.0, 1.0, 0.0), (0.0, 0.0, 0.0)), clock.now_ns())
    assert drv.stats.samples_written == written and len(fac.ao._buf) == 1


def test_safe_ramps_to_zero_waits_until_played_and_is_idempotent():
    drv, fac, clock = make(ramp_ms=10.0)
    drv.open()
    drv.arm()
    s = SinusoidSet(11.0, (3.0, 2.0, 4.0), (0.3, 2.0, -1.2))
    run_ticks(drv, clock, [s] * 30)
    t_before = clock.now_ns()
    drv.safe()
    i = amps(fac)
    assert drv.stats.last_safe_error is None
    assert clock.now_ns() > t_before  # it waited (on the clock) for the ramp to play
    run = fac.ao.runs[-1] * np.asarray(GAIN)[:, None]
    assert not fac.ao.running and not run[:, -1].any() and not i[:, -1].any()
    # The 10 ms (100 samples) before the first zero are the linear ramp of the phasors to
    # zero: |i[z0 - m]| <= amp * m / 100; before the ramp, full amplitude.
    z0 = np.flatnonzero(np.abs(run).sum(axis=0) > 0)[-1] + 1
    m = np.arange(1, 101)
    envelope = np.asarray(s.amp_a)[:, None] * m[None, :] / 100
    assert (np.abs(run[:, z0 - m]) <= envelope + 1e-12).all()
    assert (np.abs(run[:, z0 - 1100 : z0 - 100]).max(axis=1) > 0.99 * np.asarray(s.amp_a)).all()
    assert (np.abs(np.diff(i, axis=1)) <= drv.slew_bound_amp()[:, None] + 1e-12).all()
    n = i.shape[1]
    drv.safe()
    drv.close()
    assert amps(fac).shape[1] == n + 2 and not amps(fac)[:, n:].any()  # two more static zeros
    assert fac.ao.closed


def test_write_after_safe_needs_a_rearm_and_the_rearm_streams_again():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    s = SinusoidSet(10.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    run_ticks(drv, clock, [s] * 3)
    drv.safe()
    with pytest.raises(RuntimeError, match="not armed"):
        drv.write(s, clock.now_ns())
    drv.arm()
    run_ticks(drv, clock, [s] * 10)
    assert fac.ao.starts == 2 and np.abs(fac.ao.volts()).max() > 0.4


def test_current_sense_reports_the_commanded_amplitude():
    drv, fac, clock = make(ai_x="cDAQ1Mod2/ai0", ai_y="cDAQ1Mod2/ai1", ai_z="cDAQ1Mod2/ai2")
    drv.open()
    assert fac.ai.ai_channels.names == ["cDAQ1Mod2/ai0", "cDAQ1Mod2/ai1", "cDAQ1Mod2/ai2"]
    drv.arm()
    assert drv.measured_amp_a() is None  # nothing sensed yet
    s = SinusoidSet(10.0, (2.5, 1.0, 0.5), (0.0, 1.0, 2.0))
    run_ticks(drv, clock, [s] * 50)
    np.testing.assert_allclose(drv.measured_amp_a(), s.amp_a, rtol=1e-3)


def test_partial_sense_channels_are_a_config_error():
    p = dataclasses.replace(NiDaqParams(), ai_x="cDAQ1Mod2/ai0")
    with pytest.raises(ValueError, match="ai_x, ai_y, ai_z"):
        NiDaqCoilDriver(p, LIMITS, VirtualClock(), PERIOD_NS)


phasor = st.tuples(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi))
command = st.tuples(st.floats(0.0, 50.0), phasor, phasor, phasor, st.integers(1, 4))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cmds=st.lists(command, min_size=1, max_size=25),
    ramp_ms=st.sampled_from([0.5, 2.0, 10.0]),
    delay_ticks=st.integers(0, 3),
    seed=st.integers(0, 2**16),
)
def test_no_current_step_between_samples_exceeds_the_slew_bound(cmds, ramp_ms, delay_ticks, seed):
    drv, fac, clock = make(ramp_ms=ramp_ms, ahead=3)
    drv.open()
    drv.arm()
    rng = np.random.default_rng(seed)
    seq = []
    for f, *ph, hold in cmds:
        a = tuple(lim * r for lim, (r, _) in zip(LIMITS.i_max_amp, ph, strict=True))
        seq += [SinusoidSet(f, a, tuple(p for _, p in ph))] * hold
    jitter = rng.integers(0, PERIOD_NS // 2, len(seq))
    run_ticks(drv, clock, seq, delay_ns=delay_ticks * PERIOD_NS, jitter_ns=jitter)
    drv.safe()
    i = amps(fac)
    step = np.abs(np.diff(i, axis=1)).max(axis=1)
    assert (step <= drv.slew_bound_amp() + 1e-12).all(), (step, drv.slew_bound_amp())
    assert (np.abs(i).max(axis=1) <= np.asarray(LIMITS.i_max_amp) + 1e-12).all()
    assert not i[:, -1].any() and drv.stats.last_safe_error is None
