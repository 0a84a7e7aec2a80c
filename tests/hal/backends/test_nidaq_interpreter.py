"""The NI backend through nidaqmx's real Python layer (Task, channels, timing, streams, stream
writer/reader, WatchdogTask) over a mocked DAQmx interpreter (tests/hal/backends/
mock_interpreter.py), as nidaqmx's own unit tests do: what reaches the C library per tick,
and the calls that make the zero hold."""

from __future__ import annotations

import numpy as np
import pytest

from hal import SinusoidSet
from hal.backends.nidaq import NiDaqCoilDriver, NiDaqParams
from hal.current_limits import CurrentLimits
from sim_hal.fake_daqmx import VirtualClock

PERIOD_NS = 10_000_000  # 100 Hz
S = SinusoidSet(11.0, (1.0, 0.5, 0.2), (0.0, 1.0, 2.0))
SENSE = {"ai_x": "cDAQ1Mod2/ai0", "ai_y": "cDAQ1Mod2/ai1", "ai_z": "cDAQ1Mod2/ai2"}


def mocked_daqmx(**kw):
    """tests.hal.backends.mock_interpreter.mocked_daqmx, imported when a test runs: nidaqmx
    (~0.2 s of CPU) is then not loaded by every xdist worker's collection"""
    from tests.hal.backends.mock_interpreter import mocked_daqmx as mocked

    return mocked(**kw)


def _run(daq, ticks=60, pet_first=False, **kw):
    """Open, arm and tick at 100 Hz; the interpreter calls of each tick."""
    clock = VirtualClock(1_000_000_000)
    drv = NiDaqCoilDriver(NiDaqParams(**kw), CurrentLimits((3.0, 3.0, 3.0), 50.0), clock, PERIOD_NS)
    drv.open()
    drv.arm()
    per_tick = []
    for _ in range(ticks):
        clock.advance(PERIOD_NS)
        daq.generated += 100  # 10 kHz
        daq.reset()
        if pet_first:
            drv.pet()
        drv.write(S, clock.now_ns() + 30_000_000)
        if not pet_first:
            drv.pet()
        per_tick.append([c[0] for c in daq.calls])
    return drv, per_tick


@pytest.mark.parametrize("sense", [False, True])
@pytest.mark.parametrize("watchdog_ms", [0.0, 100.0])
@pytest.mark.parametrize("pet_first", [False, True])
def test_at_most_three_interpreter_calls_per_tick(sense, watchdog_ms, pet_first):
    """Issue 10's target (the code before made 5 per tick, 10 with current sense)."""
    with mocked_daqmx() as daq:
        drv, per_tick = _run(
            daq, watchdog_ms=watchdog_ms, pet_first=pet_first, **(SENSE if sense else {})
        )
        counts = [len(c) for c in per_tick]
        assert max(counts) <= 3, per_tick[counts.index(max(counts))]
        names = set().union(*map(set, per_tick))
        want = {"get_write_attribute_uint64", "write_analog_f64"}
        want |= {"read_analog_f64"} if sense else set()
        want |= {"control_watchdog_task"} if watchdog_ms else set()
        assert names == want
        if sense:  # the sense, deferred on watchdog ticks, still reads every sample
            assert drv._ai_read >= daq.generated - 100 * 2
        drv.close()


def test_the_static_zero_resets_the_buffer_size_before_on_demand_timing():
    with mocked_daqmx() as daq:
        drv, _ = _run(daq, ticks=5)
        daq.reset()
        rep = drv.safe()
        names = [c[0] for c in daq.calls]
        assert rep.confirmed, rep.how
        i_reset = names.index("reset_buffer_attribute")
        i_on_demand = names.index("set_timing_attribute_int32")
        assert i_reset < i_on_demand < len(names) - 1 - names[::-1].index("write_analog_f64")
        assert not daq.writes[-1].any()  # the last write is the static 0 V
        drv.close()


def test_a_failed_static_zero_through_nidaqmx_is_not_confirmed():
    from nidaqmx.errors import DaqError

    with mocked_daqmx() as daq:
        drv, _ = _run(daq, ticks=5)
        daq.fail_static_write = DaqError("the device was removed", -201003)
        rep = drv.safe()
        assert not rep.confirmed and "-201003" in rep.how and "watchdog" in rep.how
        drv.close()


def test_the_chassis_watchdog_and_idle_behaviour_go_through_nidaqmx():
    from nidaqmx.constants import AOIdleOutputBehavior, WatchdogAOExpirState

    with mocked_daqmx() as daq:
        drv, _ = _run(daq, ticks=3)
        i = daq.interp
        i.create_watchdog_timer_task_ex.assert_called_once_with("cDAQ1", "", 0.1)
        (h, chans, states, types), _ = i.cfg_watchdog_ao_expir_states.call_args
        from nidaqmx.utils import unflatten_channel_string

        assert unflatten_channel_string(chans) == [f"cDAQ1Mod1/ao{k}" for k in range(3)]
        assert list(states) == [0.0, 0.0, 0.0]
        assert list(types) == [WatchdogAOExpirState.VOLTAGE.value] * 3
        idle = [c for c in i.set_chan_attribute_int32.call_args_list if c.args[2] == 0x2240]
        assert idle and idle[0].args[3] == AOIdleOutputBehavior.ZERO_VOLTS.value
        assert drv.diagnostics()["protections"] == "AO idle 0 V: yes; chassis watchdog 100 ms: yes"
        drv.close()


def test_the_rate_daqmx_coerced_to_is_the_rate_of_the_waveform():
    with mocked_daqmx(coerce_rate_hz=9_995.0) as daq:
        drv, _ = _run(daq, ticks=3)
        assert drv.fs_hz == 9_995.0
        assert drv._dtheta == pytest.approx(2 * np.pi * 11.0 / 9_995.0, rel=1e-15)
        drv.close()
