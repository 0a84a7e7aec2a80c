"""The NI backend's zero and its protections against a dead host, on the fake task model:
the static zero confirmed by DAQmx's write result, the buffer size reset before on-demand
timing, AO idle 0 V and the chassis watchdog (optional by hardware), the coerced rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hal import SinusoidSet
from hal.protocols import DeadMan, Diagnostics, ZeroReport
from sim_hal.fake_daqmx import BUF_SIZE_ON_DEMAND, FakeDaqError
from tests.hal.backends.test_nidaq import FS, GAIN, PERIOD_NS, make, run_ticks

S = SinusoidSet(11.0, (2.0, 1.0, 3.0), (0.0, 1.0, 2.0))


def test_safe_after_streaming_confirms_the_static_zero_by_daqmx_write_result():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    assert fac.ao.out_stream.output_buf_size == drv.buffer_samples  # streaming buffer set
    run_ticks(drv, clock, [S] * 10)
    rep = drv.safe()
    assert rep == ZeroReport(True, "DAQmx wrote the static 0 V on every AO channel")
    # the buffer size went before on-demand timing: else DAQmx refuses the write (-200217)
    assert fac.ao.out_stream.output_buf_size == 0 and not fac.ao.statics[-1].any()
    assert drv.safe().confirmed  # idempotent


def test_without_the_buffer_reset_the_fake_refuses_the_on_demand_write_as_daqmx_does():
    drv, fac, clock = make()
    drv.open()
    fac.ao.out_stream.output_buf_size = 1000
    from nidaqmx.constants import SampleTimingType

    fac.ao.timing.samp_timing_type = SampleTimingType.ON_DEMAND
    with pytest.raises(FakeDaqError, match=str(BUF_SIZE_ON_DEMAND)):
        fac.ao.write([0.0, 0.0, 0.0], auto_start=True)


def test_a_failed_static_zero_is_reported_unconfirmed_and_the_watchdog_left_to_expire():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    run_ticks(drv, clock, [S] * 5)
    fac.ao.fail_static_write = FakeDaqError(-200088, "task aborted")
    rep = drv.safe()
    assert not rep.confirmed
    assert "static 0 V write failed" in rep.how and "expire to 0 V within 100 ms" in rep.how
    assert fac.wdt.running  # not stopped: unpetted, it sets the AO to 0 V by itself
    wdt = fac.wdt
    drv.close()  # clearing the watchdog would cancel that: close waits for the expiry first
    assert wdt.closed and wdt.expired_at_close


def test_open_asks_for_ao_idle_zero_volts_and_the_chassis_watchdog_at_zero_volts():
    drv, fac, clock = make()
    drv.open()
    from nidaqmx.constants import AOIdleOutputBehavior, WatchdogAOExpirState

    assert fac.ao.ao_channels.all.ao_idle_output_behavior is AOIdleOutputBehavior.ZERO_VOLTS
    assert fac.wdt.device == "cDAQ1" and fac.wdt.timeout_s == pytest.approx(0.1)
    assert [(e.physical_channel, e.expiration_state, e.output_type) for e in fac.wdt.states] == [
        (ch, 0.0, WatchdogAOExpirState.VOLTAGE)
        for ch in ("cDAQ1Mod1/ao0", "cDAQ1Mod1/ao1", "cDAQ1Mod1/ao2")
    ]
    assert not fac.wdt.running  # started only when the outputs go live
    assert isinstance(drv, DeadMan) and isinstance(drv, Diagnostics)
    assert drv.dead_man_ms == 100.0
    assert drv.diagnostics()["protections"] == "AO idle 0 V: yes; chassis watchdog 100 ms: yes"


def test_hardware_without_either_protection_says_the_outputs_hold():
    drv, fac, clock = make(fake={"supports_idle": False, "watchdog": False})
    drv.open()
    d = drv.diagnostics()
    assert d["protections"] == "none: if the PC dies the outputs hold their last value"
    assert drv.dead_man_ms == 0.0
    drv.arm()
    drv.pet()  # nothing to pet: no error
    run_ticks(drv, clock, [S] * 3)
    assert drv.safe().confirmed


def test_watchdog_runs_while_armed_is_reset_by_the_ticks_and_stops_at_a_confirmed_zero():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    assert fac.wdt.running
    for _ in range(50):  # 0.5 s of 10 ms ticks, the loop's order: write, then pet
        clock.advance(PERIOD_NS)
        drv.write(S, clock.now_ns())
        drv.pet()
        assert not fac.wdt.expired
    assert fac.wdt.resets == 16  # on the first tick 25 ms (a quarter) after the last: 30 ms
    assert drv.safe().confirmed and not fac.wdt.running


def test_a_host_that_stops_ticking_lets_the_watchdog_expire_within_its_timeout():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    run_ticks(drv, clock, [S] * 5)
    drv.pet()
    t_dead = clock.now_ns()  # the host dies here
    t_reset = fac.wdt._last_ns
    assert t_dead - t_reset < 25_000_000 + PERIOD_NS  # reset no longer ago than that
    clock.sleep_until(t_reset + 99_000_000)
    assert not fac.wdt.expired
    clock.advance(1_000_000)
    assert fac.wdt.expired  # 100 ms after the last reset: AO to 0 V by the chassis
    with pytest.raises(FakeDaqError, match="expired"):
        drv.pet()


def test_pet_alone_keeps_the_watchdog_alive_on_ticks_without_a_write():
    drv, fac, clock = make()
    drv.open()
    drv.arm()
    for _ in range(30):
        clock.advance(PERIOD_NS)
        drv.pet()
        assert not fac.wdt.expired
    assert fac.wdt.resets == 6  # every 50 ms: half the timeout


def test_the_coerced_sample_rate_is_read_back_and_used_for_the_phase():
    fs_used = 9_995.0  # what a timebase divider might make of 10 kHz
    drv, fac, clock = make(ramp_ms=1.0, fake={"coerce": lambda rate: fs_used})
    drv.open()
    drv.arm()
    assert drv.fs_hz == fs_used and drv.diagnostics()["sample_rate_hz"] == fs_used
    s = SinusoidSet(11.0, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    clock.advance(PERIOD_NS)
    drv.write(s, clock.now_ns())
    run_ticks(drv, clock, [s] * 40)
    run = fac.ao.volts() * np.asarray(GAIN)[:, None]
    # after the ramp, x = 2 cos(theta0 + 2 pi f n / fs_used): one sinusoid at the device rate
    x = run[0, 400:3000]
    n = np.arange(400, 3000)
    w = 2 * math.pi * 11.0 / fs_used
    a, b = np.linalg.lstsq(np.c_[np.cos(w * n), np.sin(w * n)], x, rcond=None)[0]
    assert math.hypot(a, b) == pytest.approx(2.0, abs=1e-9)
    fit = a * np.cos(w * n) + b * np.sin(w * n)
    assert np.max(np.abs(fit - x)) < 1e-9
    assert FS != fs_used
