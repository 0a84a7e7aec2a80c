"""nidaqmx's own Python layer over a mocked DAQmx interpreter, as nidaqmx's unit tests do.

`nidaqmx.Task()` asks `nidaqmx.utils._select_interpreter` for its interpreter; patched here
to return an autospec of `LibraryInterpreter` (every method the real C interpreter has, with
its signature checked), so the backend runs through nidaqmx's real Task, channels, timing,
streams, stream writers/readers and WatchdogTask, and every call that would reach the
NI-DAQmx C library is recorded. Attribute reads answer what a cDAQ would: channel types by
task, the coerced sample rate (`coerce_rate_hz`), the generated-sample count (`generated`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from unittest import mock

import numpy as np
from nidaqmx._library_interpreter import LibraryInterpreter
from nidaqmx.constants import ChannelType, SampleTimingType, UsageTypeAI, UsageTypeAO
from nidaqmx.errors import DaqError

BUF_SIZE_ON_DEMAND = -200217

_CHAN_TYPE, _AO_OUTPUT_TYPE, _AI_MEAS_TYPE = 0x187F, 0x1108, 0x695
_SAMP_CLK_RATE, _SAMP_TIMING_TYPE, _OUTPUT_BUF_SIZE = 0x1344, 0x1347, 0x186D


_INTERP: list = []  # the one autospec of LibraryInterpreter, made on first use
_IN_USE: list = []  # [True] inside mocked_daqmx


def _fresh_interpreter():
    """An autospec of LibraryInterpreter (every call's signature checked) with no calls, no
    return values and no side effects. Made once per process and reset for each MockDaq:
    create_autospec walks its ~400 methods (~0.1-0.2 s of CPU), reset_mock takes ms. One
    MockDaq at a time (mocked_daqmx is never nested)."""
    if not _INTERP:
        _INTERP.append(mock.create_autospec(LibraryInterpreter, instance=True))
    i = _INTERP[0]
    i.reset_mock(return_value=True, side_effect=True)
    return i


class MockDaq:
    """State behind the mocked interpreter; `calls` are its method calls since reset()."""

    def __init__(self, coerce_rate_hz: float | None = None) -> None:
        self.coerce_rate_hz = coerce_rate_hz  # None: the rate asked for is the rate used
        self.generated = 0  # AO samples per channel generated so far
        self.ai_available = 0  # AI samples per channel acquired and not yet read
        self.rate_hz: dict[str, float] = {}
        self.writes: list[np.ndarray] = []
        self.fail_static_write: Exception | None = None
        self.buf_size: dict[str, int] = {}  # output_buf_size as set (absent: DAQmx's own)
        self.on_demand: dict[str, bool] = {}
        self._next = 0
        self.interp = _fresh_interpreter()
        i = self.interp
        i.driver_version = (24, 5)
        i.create_task.side_effect = self._create_task
        i.get_chan_attribute_int32.side_effect = self._chan_int32
        i.get_task_attribute_string.side_effect = lambda h, a: f"{h}0,{h}1,{h}2"
        i.get_task_attribute_uint32.return_value = 3
        i.get_read_attribute_uint32.side_effect = lambda h, a: self.ai_available
        i.get_write_attribute_uint64.side_effect = lambda h, a: self.generated
        i.get_timing_attribute_double.side_effect = self._timing_double
        i.set_timing_attribute_double.side_effect = self._set_timing_double
        i.cfg_samp_clk_timing.side_effect = self._cfg_clock
        i.write_analog_f64.side_effect = self._write
        i.read_analog_f64.side_effect = self._read
        i.create_watchdog_timer_task_ex.return_value = ("wdt", True)
        i.set_buffer_attribute_uint32.side_effect = self._set_buf
        i.reset_buffer_attribute.side_effect = lambda h, a: self.buf_size.pop(h, None)
        i.set_timing_attribute_int32.side_effect = self._set_timing_int32

    def _set_buf(self, h, attr, value):
        if attr == _OUTPUT_BUF_SIZE:
            self.buf_size[h] = value

    def _set_timing_int32(self, h, attr, value):
        if attr == _SAMP_TIMING_TYPE:
            self.on_demand[h] = value == SampleTimingType.ON_DEMAND.value

    def _create_task(self, name):
        self._next += 1
        return (("ao", "ai")[min(self._next, 2) - 1], True)

    def _chan_int32(self, h, ch, attr):
        if attr == _CHAN_TYPE:
            return (ChannelType.ANALOG_OUTPUT if h == "ao" else ChannelType.ANALOG_INPUT).value
        if attr == _AO_OUTPUT_TYPE:
            return UsageTypeAO.VOLTAGE.value
        if attr == _AI_MEAS_TYPE:
            return UsageTypeAI.VOLTAGE.value
        return 0

    def _cfg_clock(self, h, rate, source, active_edge, sample_mode, samps_per_chan):
        self.rate_hz[h] = self.coerce_rate_hz or rate
        self.on_demand[h] = False

    def _set_timing_double(self, h, attr, value):
        if attr == _SAMP_CLK_RATE:
            self.rate_hz[h] = self.coerce_rate_hz or value

    def _timing_double(self, h, attr):
        return self.rate_hz.get(h, 0.0)

    def _write(self, h, n, auto_start, timeout, layout, data):
        if self.on_demand.get(h, True):
            if self.buf_size.get(h):  # what the issue saw on the mocked run
                raise DaqError("buffer size set for on-demand timing", BUF_SIZE_ON_DEMAND)
            if self.fail_static_write is not None:
                raise self.fail_static_write
        self.writes.append(np.array(data, copy=True))
        return n

    def _read(self, h, n, timeout, fill_mode, data):
        n = self.ai_available if n == -1 else n
        if data.ndim == 1:  # Task.read's own flat buffer
            data[: 3 * n] = 0.0
        else:
            data[:, :n] = 0.0
        self.ai_available -= n
        return data, n

    @property
    def calls(self) -> list:
        return self.interp.method_calls

    def reset(self) -> None:
        self.interp.method_calls.clear()
        self.interp.mock_calls.clear()


@contextmanager
def mocked_daqmx(coerce_rate_hz: float | None = None) -> Iterator[MockDaq]:
    """with mocked_daqmx() as daq: nidaqmx.Task() and WatchdogTask run on daq.interp."""
    if _IN_USE:
        raise RuntimeError("mocked_daqmx is not reentrant: its interpreter is shared")
    _IN_USE.append(True)
    try:
        daq = MockDaq(coerce_rate_hz)
        with mock.patch("nidaqmx.utils._select_interpreter", return_value=daq.interp):
            yield daq
    finally:
        _IN_USE.clear()
