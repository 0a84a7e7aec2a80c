"""A fake nidaqmx.Task that models the sample clock on a virtual clock.

Only the part of the nidaqmx API that the NI backend uses, with the same names (a test checks
them against the installed nidaqmx). The device consumes one sample per 1/fs of clock time
from the moment start() is called; when it needs a sample that was never written, the
generation stops with DAQmx's regeneration error, which the next write() or stop() raises.
Everything the device ever put on its outputs is kept, so a test can read the waveform.

The backend's stream writer and reader are nidaqmx's own (AnalogMultiChannelWriter/Reader):
they call `task._interpreter.write_analog_f64` / `read_analog_f64` on the task's handle, so
the fake tasks carry a small interpreter that routes those two calls to the device model.
An on-demand write with the streaming buffer size still set fails as DAQmx does (-200217).

Here in sim_hal (moved from the tests) so that tools.fault_campaign can drive the real
NiDaqCoilDriver on it. sim_hal never imports a driver package: nidaqmx's enum members (the
backend passes its own) are compared by name, and the model's own settings are those names.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

GEN_STOPPED_TO_PREVENT_REGEN = -200290
NOT_ENOUGH_SPACE = -200292
BUF_SIZE_ON_DEMAND = -200217
PROPERTY_NOT_SUPPORTED = -200452


def _is(value, name: str) -> bool:
    """A nidaqmx enum member (or this model's own setting, its name) is the member `name`."""
    return getattr(value, "name", value) == name


class FakeDaqError(Exception):
    def __init__(self, code: int, msg: str) -> None:
        super().__init__(f"{msg} (DAQmx error {code})")
        self.error_code = code


class VirtualClock:
    """A Clock the test moves; sleep_until jumps."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns

    def now_ns(self) -> int:
        return self.t_ns

    def sleep_until(self, t_ns: int) -> None:
        self.t_ns = max(self.t_ns, t_ns)

    def advance(self, dt_ns: int) -> None:
        self.t_ns += dt_ns


class _AllChannels:
    def __init__(self, supports_idle: bool) -> None:
        self._supports_idle = supports_idle
        self._idle = None

    @property
    def ao_idle_output_behavior(self):
        return self._idle

    @ao_idle_output_behavior.setter
    def ao_idle_output_behavior(self, value):
        if not self._supports_idle:
            raise FakeDaqError(PROPERTY_NOT_SUPPORTED, "specified property is not supported")
        self._idle = value


class _Channels:
    def __init__(self, supports_idle: bool = True) -> None:
        self.names: list[str] = []
        self.ranges: list[tuple[float, float]] = []
        self.all = _AllChannels(supports_idle)

    def add_ao_voltage_chan(self, physical_channel, min_val=-10.0, max_val=10.0):
        self.names.append(physical_channel)
        self.ranges.append((min_val, max_val))

    def add_ai_voltage_chan(self, physical_channel, min_val=-5.0, max_val=5.0):
        self.names.append(physical_channel)
        self.ranges.append((min_val, max_val))


class _Timing:
    def __init__(self, coerce=None) -> None:
        self.samp_timing_type = "ON_DEMAND"  # DAQmx's default: no sample clock
        self.rate = 0.0
        self.samps_per_chan = 0
        self._coerce = coerce  # rate asked -> rate the timebase makes

    def cfg_samp_clk_timing(self, rate, sample_mode="FINITE", samps_per_chan=1000):
        if not _is(sample_mode, "CONTINUOUS"):
            raise FakeDaqError(-1, "the fake only models continuous generation")
        self.samp_timing_type = "SAMPLE_CLOCK"
        self.rate = float(self._coerce(rate) if self._coerce else rate)
        self.samps_per_chan = int(samps_per_chan)

    @property
    def samp_clk_rate(self) -> float:
        return self.rate


class _Interpreter:
    """The two interpreter calls nidaqmx's stream writer and reader make."""

    def __init__(self, task) -> None:
        self.task = task

    def write_analog_f64(self, handle, num_samps, auto_start, timeout, layout, data):
        assert handle is self.task._handle and data.shape[1] == num_samps
        assert data.flags.c_contiguous
        return self.task.write(data, auto_start=auto_start, timeout=timeout)

    def read_analog_f64(self, handle, num_samps, timeout, fill_mode, data):
        assert handle is self.task._handle and data.flags.c_contiguous
        return data, self.task._read_into(data, num_samps)


class FakeWatchdog:
    """nidaqmx.system.WatchdogTask on the virtual clock: expires watchdog timeout after the
    last start/reset_timer, setting its AO expiration states on the AO task's outputs."""

    def __init__(self, clock: VirtualClock, device: str, timeout_s: float, ao=None) -> None:
        self.clock, self.device, self.timeout_s, self.ao = clock, device, timeout_s, ao
        self.states: list = []
        self.running = self.closed = False
        self.resets = 0
        self._last_ns = 0

    def cfg_watchdog_ao_expir_states(self, expiration_states):
        self.states = list(expiration_states)
        return self.states

    def start(self):
        self.running, self._last_ns = True, self.clock.now_ns()

    def reset_timer(self):
        if self.expired:
            raise FakeDaqError(-201087, "watchdog timer expired")
        self.resets += 1
        self._last_ns = self.clock.now_ns()

    @property
    def expired(self) -> bool:
        return self.running and self.clock.now_ns() - self._last_ns >= self.timeout_s * 1e9

    def stop(self):
        self.running = False

    def close(self):
        self.expired_at_close = self.expired
        self.running, self.closed = False, True


class FakeAoTask:
    def __init__(self, clock: VirtualClock, supports_idle=True, coerce=None) -> None:
        self.clock = clock
        self.ao_channels = _Channels(supports_idle)
        self.timing = _Timing(coerce)
        self._handle = object()
        self._interpreter = _Interpreter(self)
        task = self

        class _OutStream:
            regen_mode = "ALLOW_REGENERATION"
            _task = task
            _buf_size = 0  # 0: not set (DAQmx chooses)

            @property
            def output_buf_size(self) -> int:
                return self._buf_size

            @output_buf_size.setter
            def output_buf_size(self, n: int) -> None:
                self._buf_size = int(n)

            @output_buf_size.deleter
            def output_buf_size(self) -> None:
                self._buf_size = 0

            @property
            def total_samp_per_chan_generated(self) -> int:
                return task._generated()

        self.out_stream = _OutStream()
        self.running = False
        self.closed = False
        self.error: FakeDaqError | None = None
        self.fail_next_write: FakeDaqError | None = None
        self.fail_static_write: FakeDaqError | None = None  # every on-demand write fails
        self._buf: list[np.ndarray] = []  # samples written since start, (3, n) blocks
        self._written = 0
        self._t0_ns = 0
        self._stopped_at = 0
        self.runs: list[np.ndarray] = []  # each finished run's generated samples, V
        self.statics: list[np.ndarray] = []  # on-demand values written, V
        self.trace: list[np.ndarray] = []  # everything on the outputs, in order, (3, n) V
        self.starts = 0

    # ---- the device model ---------------------------------------------------------------
    def _generated(self) -> int:
        if not self.running:
            return self._stopped_at
        n = math.floor((self.clock.now_ns() - self._t0_ns) * self.timing.rate * 1e-9)
        if n > self._written and self.error is None:
            self.error = FakeDaqError(
                GEN_STOPPED_TO_PREVENT_REGEN,
                "generation stopped to prevent the regeneration of old samples",
            )
        return min(n, self._written)

    def volts(self) -> np.ndarray:
        """The samples generated so far in this run, (3, n) V."""
        g = self._generated()
        if not self._buf:
            return np.zeros((3, 0))
        return np.concatenate(self._buf, axis=1)[:, :g]

    def output(self) -> np.ndarray:
        """Everything the outputs carried, in order, (3, n) V (the current run included)."""
        parts = [*self.trace, self.volts()] if self.running else list(self.trace)
        return np.concatenate(parts, axis=1) if parts else np.zeros((3, 0))

    # ---- nidaqmx.Task API ------------------------------------------------------------------
    def write(self, data, auto_start=False, timeout=10.0):
        if self.closed:
            raise FakeDaqError(-200088, "task closed")
        if self.fail_next_write is not None:
            e, self.fail_next_write = self.fail_next_write, None
            raise e
        if _is(self.timing.samp_timing_type, "ON_DEMAND"):
            if self.out_stream.output_buf_size:
                raise FakeDaqError(BUF_SIZE_ON_DEMAND, "buffer size set for on-demand timing")
            if self.fail_static_write is not None:
                raise self.fail_static_write
            v = np.asarray(data, dtype=float)
            if v.shape != (len(self.ao_channels.names),) or not auto_start:
                raise FakeDaqError(-1, f"on-demand write of shape {v.shape}")
            self.statics.append(v)
            self.trace.append(v[:, None])
            return 1
        self._generated()
        if self.error is not None:
            raise self.error
        v = np.array(data, dtype=float)
        if v.ndim != 2 or v.shape[0] != len(self.ao_channels.names):
            raise FakeDaqError(-1, f"write of shape {v.shape}")
        lo, hi = self.ao_channels.ranges[0]
        if v.min(initial=0.0) < lo or v.max(initial=0.0) > hi:
            raise FakeDaqError(-200561, "sample outside the AO range")
        space = self.out_stream.output_buf_size - (self._written - self._generated())
        if v.shape[1] > space:
            raise FakeDaqError(NOT_ENOUGH_SPACE, f"{v.shape[1]} samples, room for {space}")
        self._buf.append(v)
        self._written += v.shape[1]
        return v.shape[1]

    def start(self):
        if not _is(self.timing.samp_timing_type, "SAMPLE_CLOCK"):
            raise FakeDaqError(-1, "start without a sample clock")
        if not _is(self.out_stream.regen_mode, "DONT_ALLOW_REGENERATION"):
            raise FakeDaqError(-1, "the backend must disallow regeneration")
        self.running = True
        self.starts += 1
        self._t0_ns = self.clock.now_ns()

    def stop(self):
        if self.running:
            v = self.volts()
            self.runs.append(v)
            self.trace.append(v)
            self._stopped_at = v.shape[1]
        self.running = False
        self._buf, self._written = [], 0
        e, self.error = self.error, None
        if e is not None:
            raise e

    def close(self):
        self.running = False
        self.closed = True


class FakeAiTask:
    """Reads the shunt voltages of the coil currents that the AO task produced."""

    def __init__(self, ao: FakeAoTask, amp_per_volt: np.ndarray, shunt_ohm: np.ndarray):
        self.ao = ao
        self.ai_channels = _Channels()
        self.timing = _Timing(ao.timing._coerce)
        self._handle = object()
        self._interpreter = _Interpreter(self)
        self.in_stream = SimpleNamespace(_task=self)
        self.k = (amp_per_volt * shunt_ohm)[:, None]  # AO volts -> shunt volts
        self.running = False
        self.closed = False
        self._read = 0

    def start(self):
        self.running = True
        self._read = 0

    def read(self, number_of_samples_per_channel=None, timeout=10.0):
        v = self.ao.volts()
        new = v[:, self._read :] * self.k
        self._read = v.shape[1]
        return new.tolist()

    def _calculate_num_samps_per_chan(self, n):  # nidaqmx.Task's, for an explicit count
        assert n > 0, "the backend reads an explicit count, never READ_ALL_AVAILABLE"
        return n

    def _read_into(self, data, n):
        """The next n samples per channel into data (3, >= n); more than were acquired is
        DAQmx's timeout error."""
        v = self.ao.volts()
        if self._read + n > v.shape[1]:
            raise FakeDaqError(-200284, f"{n} samples asked, {v.shape[1] - self._read} there")
        data[:, :n] = v[:, self._read : self._read + n] * self.k
        self._read += n
        return n

    def stop(self):
        self.running = False

    def close(self):
        self.closed = True


class FakeDaqFactory:
    """task_factory for the backend: the first call makes the AO task, the next the AI task."""

    def __init__(
        self,
        clock: VirtualClock,
        gain_a_per_v=(1.0, 1.0, 1.0),
        shunt_ohm=(0.1,) * 3,
        supports_idle=True,
        watchdog=True,
        coerce=None,
    ):
        self.clock = clock
        self.gain = np.asarray(gain_a_per_v, dtype=float)
        self.shunt = np.asarray(shunt_ohm, dtype=float)
        self.supports_idle, self.has_watchdog, self.coerce = supports_idle, watchdog, coerce
        self.ao: FakeAoTask | None = None
        self.ai: FakeAiTask | None = None
        self.wdt: FakeWatchdog | None = None

    def watchdog(self, device: str, timeout_s: float) -> FakeWatchdog:
        """watchdog_factory for the backend (a chassis without one raises as DAQmx does)."""
        if not self.has_watchdog:
            raise FakeDaqError(-200220, f"device {device} has no watchdog timer")
        self.wdt = FakeWatchdog(self.clock, device, timeout_s, self.ao)
        return self.wdt

    def __call__(self):
        if self.ao is None:
            self.ao = FakeAoTask(self.clock, self.supports_idle, self.coerce)
            return self.ao
        self.ai = FakeAiTask(self.ao, self.gain, self.shunt)
        return self.ai


FAKE_API = SimpleNamespace(
    task=("ao_channels", "ai_channels", "timing", "out_stream", "write", "start", "stop",
          "close", "read"),
    timing=("cfg_samp_clk_timing", "samp_timing_type", "samp_clk_rate"),
    out_stream=("regen_mode", "output_buf_size", "total_samp_per_chan_generated"),
    watchdog=("cfg_watchdog_ao_expir_states", "start", "reset_timer", "stop", "close"),
)  # fmt: skip
