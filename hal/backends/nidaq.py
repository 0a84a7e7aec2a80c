"""NI-DAQmx coil backend: three analog outputs stream the coil-current waveform.

The PC synthesises the sinusoids itself (the amplifiers, e.g. HEA-1050, are voltage-in,
current-out with gain A/V), so the waveform is exactly what SinusoidSet says:

    i_k[n] = Re(P_k[n] * exp(j theta[n])),   theta[n+1] = theta[n] + 2 pi f / fs

with P_k = amp_k * exp(j phase_k) the axis phasor (hal.messages.SinusoidSet). The carrier
phase theta is carried from one segment to the next, so a change of f never makes a jump.
A new command does not jump either: the phasors move linearly from where they are to the
new values over `ramp_ms`, all three axes together (the rotation plane turns, it does not
tear). Hence the slew bound per sample, axis k (see slew_bound_amp()):

    |i_k[n+1] - i_k[n]| <= |dP_k| + |P_k| |exp(j dtheta) - 1|
                        <= 2 i_max_k / N_ramp + 2 i_max_k sin(pi f_max / fs)

Streaming: continuous generation, regeneration disallowed (an old sample is never replayed;
running dry is an error, not a silent repeat). Each write() reads how many samples the
device has generated, maps t_apply_ns onto the sample index, and tops the buffer up to
`write_ahead_ticks` ticks ahead. A command whose start is already in the buffer starts at
the first free sample (counted in stats.late_applies); set run.actuation_delay_ms to at least
the write-ahead so every command starts exactly at t_apply_ns. stats.min_backlog_samples is
the measured margin against underflow: size write_ahead_ticks from it.

Stop (safe()): ramp to zero, flush a tick of zeros, wait on the clock until the device has
played them, stop; then a static (on-demand) zero is written whatever happened before, so
the outputs are at zero even after an underflow or a DAQmx error. The streaming buffer size
is reset before the switch to on-demand timing (DAQmx refuses an on-demand write with it
set: -200217). DAQmx's write result for that zero is what confirms it (ZeroReport).

If the PC dies (hal.protocols.DeadMan), two DAQmx features take the outputs to 0 V where the
hardware has them, both optional by capability and reported by diagnostics() and `doctor`:
the AO idle output behaviour (0 V whenever no generation is in progress, e.g. after the
buffer ran dry or the task was cleared) and the cDAQ chassis watchdog timer task, whose AO
expiration states are 0 V and which write() resets every watchdog_ms / 4 of loop time (and
pet() on a tick without a write). Without either, the outputs hold their last sample.

Hot path (issue 10): the samples go through nidaqmx's AnalogMultiChannelWriter from one
preallocated buffer, the sense through AnalogMultiChannelReader into another, array-shape
verification off (it re-reads the channel list every call): per tick one read of the
generated-sample count, one write, one sense read (the AI task is started before the AO
task, so at least as many AI samples as the AO generated are there: no availability query),
and the watchdog reset when due. The sample rate is read back after the clock is configured
(DAQmx coerces it to what its timebase can divide) and that rate is used for the phase.

Optional coil-current sense: three AI channels across shunt resistors, read every write;
measured_amp_a() is the amplitude per axis over whole carrier periods, for the run log.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from hal.current_limits import CurrentLimits
from hal.messages import AXES, SinusoidSet
from hal.params import param
from hal.protocols import Clock, ZeroReport

_INSTALL = (
    "the NI backend needs `pip install nidaqmx` and the NI-DAQmx runtime "
    "(`python -m nidaqmx installdriver`, or NI's installer)"
)
_TWO_PI = 2.0 * math.pi


class NiDaqUnavailable(ImportError):
    """nidaqmx or the NI-DAQmx runtime is missing; str() is the one-line fix."""


class NiDaqUnderflow(RuntimeError):
    """The AO buffer ran dry: the loop did not write in time."""


_NO_PROTECTION = "none: if the PC dies the outputs hold their last value"


@dataclass(frozen=True)
class NiDaqParams:
    """[nidaq]: the CompactDAQ AO module that drives the three amplifiers."""

    ao_x: str = param("cDAQ1Mod1/ao0", "-", doc="physical AO channel of the x-axis amplifier")
    ao_y: str = param("cDAQ1Mod1/ao1", "-", doc="physical AO channel of the y-axis amplifier")
    ao_z: str = param("cDAQ1Mod1/ao2", "-", doc="physical AO channel of the z-axis amplifier")
    ao_max_v: float = param(10.0, "V", 0.1, 10.0, "AO range is +-ao_max_v")
    sample_rate_hz: float = param(10000.0, "Hz", 1000.0, 1.0e6, "AO sample clock")
    gain_a_per_v_x: float = param(1.0, "A/V", 1e-3, 100.0, "x amplifier gain (coil A per V)")
    gain_a_per_v_y: float = param(1.0, "A/V", 1e-3, 100.0, "y amplifier gain (coil A per V)")
    gain_a_per_v_z: float = param(1.0, "A/V", 1e-3, 100.0, "z amplifier gain (coil A per V)")
    write_ahead_ticks: int = param(3, "ticks", 1, 50, "samples queued ahead of the device")
    ramp_ms: float = param(10.0, "ms", 0.1, 1000.0, "time to ramp from one command to the next")
    f_max_hz: float = param(100.0, "Hz", 0.0, 1000.0, "highest carrier frequency accepted")
    stop_timeout_s: float = param(1.0, "s", 0.01, 10.0, "longest wait for the ramp-down to play")
    ai_x: str = param("", "-", doc="AI channel across the x shunt ('' = no current sense)")
    ai_y: str = param("", "-", doc="AI channel across the y shunt ('' = no current sense)")
    ai_z: str = param("", "-", doc="AI channel across the z shunt ('' = no current sense)")
    ai_max_v: float = param(1.0, "V", 0.01, 10.0, "AI range is +-ai_max_v")
    shunt_ohm_x: float = param(0.1, "ohm", 1e-4, 1e4, "x current-sense shunt")
    shunt_ohm_y: float = param(0.1, "ohm", 1e-4, 1e4, "y current-sense shunt")
    shunt_ohm_z: float = param(0.1, "ohm", 1e-4, 1e4, "z current-sense shunt")
    sense_window_s: float = param(0.2, "s", 0.01, 10.0, "current-sense averaging window")
    ao_idle_zero: bool = param(True, "-", doc="AO idle output 0 V where the module supports it")
    watchdog_ms: float = param(
        100.0,
        "ms",
        0.0,
        10000.0,
        "chassis watchdog: AO to 0 V this long after the last pet (0 off)",
    )
    chassis: str = param("", "-", doc="watchdog chassis ('' = ao_x's device without 'ModN')")


@dataclass
class NiDaqStats:
    writes: int = 0
    late_applies: int = 0  # commands that started after their t_apply_ns
    min_backlog_samples: int = -1  # smallest queue seen at a write (-1: no write yet)
    samples_written: int = 0
    pets: int = 0  # chassis watchdog resets
    last_safe_error: str | None = None  # what went wrong making the outputs safe since arm()


@dataclass
class NiDaqProtections:
    """What takes the outputs to zero without the host, as found on the hardware."""

    ao_idle_zero: bool = False
    ao_idle_note: str = "not asked for"
    watchdog_ms: float = 0.0  # 0: no chassis watchdog
    watchdog_note: str = "not asked for"

    def text(self) -> str:
        """'AO idle 0 V: yes; chassis watchdog 100 ms: yes', or the plain 'none: ...'."""
        if not self.ao_idle_zero and not self.watchdog_ms:
            return _NO_PROTECTION
        parts = ["AO idle 0 V: " + ("yes" if self.ao_idle_zero else f"no ({self.ao_idle_note})")]
        if self.watchdog_ms:
            parts.append(f"chassis watchdog {self.watchdog_ms:g} ms: yes")
        else:
            parts.append(f"chassis watchdog: no ({self.watchdog_note})")
        return "; ".join(parts)


def chassis_of(p: NiDaqParams) -> str:
    """The cDAQ chassis whose watchdog guards the AO module ('cDAQ1Mod1/ao0' -> 'cDAQ1')."""
    if p.chassis:
        return p.chassis
    dev = p.ao_x.split("/")[0]
    i = dev.rfind("Mod")
    return dev[:i] if i > 0 else dev


def _short(e: Exception) -> str:
    text = f"{type(e).__name__}: {e}"
    return text if len(text) <= 120 else text[:120] + "..."


def set_idle_zero(task: Any, consts: Any) -> tuple[bool, str]:
    """Ask the AO channels for 0 V when idle; (supported, why not). Not RT-safe."""
    try:
        task.ao_channels.all.ao_idle_output_behavior = consts.AOIdleOutputBehavior.ZERO_VOLTS
    except Exception as e:  # DAQmx -200452 and friends: the module has no such property
        return False, f"not supported by this module: {_short(e)}"
    return True, ""


def make_watchdog(p: NiDaqParams, factory: Callable[[str, float], Any]) -> tuple[Any, str]:
    """The chassis watchdog timer task with AO expiration states at 0 V, not started;
    (task or None, why not). Not RT-safe."""
    if p.watchdog_ms <= 0.0:
        return None, "nidaq.watchdog_ms = 0"
    chassis = chassis_of(p)
    wdt = None
    try:
        from nidaqmx.constants import WatchdogAOExpirState
        from nidaqmx.types import AOExpirationState

        wdt = factory(chassis, p.watchdog_ms * 1e-3)
        wdt.cfg_watchdog_ao_expir_states(
            [
                AOExpirationState(ch, 0.0, WatchdogAOExpirState.VOLTAGE)
                for ch in (p.ao_x, p.ao_y, p.ao_z)
            ]
        )
    except Exception as e:  # not a cDAQ chassis, or a module without AO expiration states
        if wdt is not None:
            try:
                wdt.close()
            except Exception:
                pass
        return None, f"{chassis}: {_short(e)}"
    return wdt, ""


def _default_watchdog(chassis: str, timeout_s: float) -> Any:
    from nidaqmx.system.watchdog import WatchdogTask

    return WatchdogTask(chassis, timeout=timeout_s)


def probe_protections(
    p: NiDaqParams,
    task_factory: Callable[[], Any] | None = None,
    watchdog_factory: Callable[[str, float], Any] | None = None,
) -> NiDaqProtections:
    """Which of AO idle 0 V and the chassis watchdog this hardware has (for `doctor`): an AO
    task with the three channels and a watchdog task are made, asked, and cleared; nothing
    is started, no output goes live. Not RT-safe; raises when even the AO task fails."""
    import nidaqmx
    import nidaqmx.constants

    task = (task_factory or nidaqmx.Task)()
    pr = NiDaqProtections()
    try:
        for ch in (p.ao_x, p.ao_y, p.ao_z):
            task.ao_channels.add_ao_voltage_chan(ch, min_val=-p.ao_max_v, max_val=p.ao_max_v)
        if p.ao_idle_zero:
            pr.ao_idle_zero, pr.ao_idle_note = set_idle_zero(task, nidaqmx.constants)
        else:
            pr.ao_idle_note = "nidaq.ao_idle_zero = false"
        wdt, pr.watchdog_note = make_watchdog(p, watchdog_factory or _default_watchdog)
        if wdt is not None:
            pr.watchdog_ms = p.watchdog_ms
            wdt.close()
    finally:
        task.close()
    return pr


def check_driver() -> str | None:
    """None if nidaqmx imports, else the one-line message saying what to install."""
    try:
        import nidaqmx  # noqa: F401
    except ImportError:
        return _INSTALL
    return None


class NiDaqCoilDriver:
    """hal.CoilDriver on three NI-DAQmx AO channels (one task), optional AI current sense.

    task_factory() makes a nidaqmx.Task-shaped object (default: nidaqmx.Task); it is called
    once for the AO task and once more for the AI task when sense channels are configured.
    period_ns is the loop period: a tick's worth of samples is fs * period.
    """

    def __init__(
        self,
        params: NiDaqParams,
        limits: CurrentLimits,
        clock: Clock,
        period_ns: int,
        task_factory: Callable[[], Any] | None = None,
        watchdog_factory: Callable[[str, float], Any] | None = None,
    ) -> None:
        p = params
        self.params = p
        self.limits = limits
        self.clock = clock
        self._factory = task_factory
        self._wdt_factory = watchdog_factory or _default_watchdog
        self._period_ns = period_ns
        self.fs_hz = float(p.sample_rate_hz)
        self.gain_a_per_v = np.array([p.gain_a_per_v_x, p.gain_a_per_v_y, p.gain_a_per_v_z])
        for k in range(3):
            v = limits.i_max_amp[k] / self.gain_a_per_v[k]
            if v > p.ao_max_v:
                raise ValueError(
                    f"axis {AXES[k]}: i_max {limits.i_max_amp[k]} A needs {v:.3g} V, "
                    f"more than the AO range of +-{p.ao_max_v} V"
                )
        if limits.f_max_hz * 10.0 > self.fs_hz:
            raise ValueError(
                f"sample_rate_hz {self.fs_hz} gives under 10 samples per period at "
                f"f_max {limits.f_max_hz} Hz"
            )
        ai = (p.ai_x, p.ai_y, p.ai_z)
        if any(ai) and not all(ai):
            raise ValueError("current sense needs all of ai_x, ai_y, ai_z (or none)")
        self.sense = all(ai)
        self._set_rate(self.fs_hz)
        self._v_per_a = (1.0 / self.gain_a_per_v)[:, None]
        self._write_timeout_s = max(0.001, period_ns * 1e-9)
        self._writer: Any = None
        self._reader: Any = None
        self._wdt: Any = None
        self._wdt_running = False
        self._pet_ns = 0
        self._pet_every_ns = round(p.watchdog_ms * 1e6 / 4.0)  # a quarter of the timeout
        self.protections = NiDaqProtections()
        self.ai_fs_hz = self.fs_hz
        self._ai_read = 0  # AI samples per channel read since the AI task started
        self._consts: Any = None
        self._task: Any = None
        self._ai_task: Any = None
        self._armed = False
        self._queue_open = False  # synthesised samples may go to the device
        self._busy = False  # inside write(): a signal-handler safe() must not re-enter _fill
        self._reset_waveform()
        self._shunt = np.array([p.shunt_ohm_x, p.shunt_ohm_y, p.shunt_ohm_z])[:, None]
        self._sense_ring = np.zeros((3, max(1, round(p.sense_window_s * self.fs_hz))))
        self._sense_n = 0  # samples ever put into the ring
        self._ai_flat = np.zeros(3 * self._sense_ring.shape[1])  # the reader's buffer
        self.stats = NiDaqStats()

    def _set_rate(self, fs_hz: float) -> None:
        """Every sample count follows the rate the device really uses. Not RT-safe."""
        p = self.params
        self.fs_hz = fs_hz
        self.samples_per_tick = max(1, round(fs_hz * self._period_ns * 1e-9))
        self.ahead_samples = p.write_ahead_ticks * self.samples_per_tick
        self.ramp_samples = max(1, round(p.ramp_ms * 1e-3 * fs_hz))
        # Room for the queue, one late tick and the whole ramp-down plus its flush.
        self.buffer_samples = 2 * self.ahead_samples + self.ramp_samples + 2 * self.samples_per_tick
        self._j = np.arange(1, self.buffer_samples + 1, dtype=float)
        self._v_flat = np.zeros(3 * self.buffer_samples)  # the writer's buffer, volts

    # ---- waveform state -------------------------------------------------------------------
    def _reset_waveform(self) -> None:
        self._theta = 0.0  # carrier phase of the next sample, rad
        self._dtheta = 0.0  # carrier phase step per sample, rad
        self._f_hz = 0.0
        self._p_from = np.zeros(3, complex)
        self._p_to = np.zeros(3, complex)
        self._p_cur = np.zeros(3, complex)  # phasor of the last synthesised sample
        self._ramp_pos = self.ramp_samples  # no ramp in progress
        self._pending: deque[tuple[int, SinusoidSet]] = deque()
        self._n_written = 0

    def _start_command(self, s: SinusoidSet) -> None:
        """Begin ramping from where the phasors are now towards s. RT-safe."""
        self._p_from = self._p_cur.copy()
        self._p_to = s.phasors()
        self._ramp_pos = 0
        self._f_hz = s.f_hz
        # theta[n+1] = theta[n] + 2 pi f / fs
        self._dtheta = _TWO_PI * s.f_hz / self.fs_hz

    def _synth(self, m: int) -> np.ndarray:
        """The next m samples of coil current (3, m), A; advances theta and the ramp. RT-safe."""
        j = self._j[:m]
        theta = self._theta + self._dtheta * (j - 1.0)
        carrier = np.exp(1j * theta)
        if self._ramp_pos >= self.ramp_samples:
            phasor = self._p_to[:, None]
        else:
            # P[n] = P_from + (P_to - P_from) * min(1, n / N_ramp)
            r = np.minimum((self._ramp_pos + j) / self.ramp_samples, 1.0)
            phasor = self._p_from[:, None] + (self._p_to - self._p_from)[:, None] * r
            self._ramp_pos = min(self.ramp_samples, self._ramp_pos + m)
        z = phasor * carrier
        self._p_cur = z[:, -1] / carrier[-1]
        self._theta = (self._theta + self._dtheta * m) % _TWO_PI
        return z.real

    def _fill(self, n_end: int) -> None:
        """Synthesise samples n_written .. n_end-1, switching commands on time, and queue them
        on the device. RT-safe."""
        n = self._n_written
        parts = []
        while n < n_end:
            while self._pending and self._pending[0][0] <= n:
                self._start_command(self._pending.popleft()[1])
            stop = min(n_end, self._pending[0][0]) if self._pending else n_end
            parts.append(self._synth(stop - n))
            n = stop
        i_amp = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        self.limits.clip_samples(i_amp)
        m = n_end - self._n_written
        volts = self._v_flat[: 3 * m].reshape(3, m)  # C-contiguous, as the writer needs
        np.multiply(i_amp, self._v_per_a, out=volts)
        if not self._queue_open:  # safe() ran meanwhile (from a signal handler)
            raise RuntimeError("outputs were made safe during the write")
        self._writer.write_many_sample(volts, timeout=self._write_timeout_s)
        self.stats.samples_written += n_end - self._n_written
        self._n_written = n_end

    # ---- lifecycle ------------------------------------------------------------------------
    def _import(self) -> None:
        try:
            import nidaqmx
            import nidaqmx.constants
        except ImportError as e:
            raise NiDaqUnavailable(_INSTALL) from e
        import nidaqmx.stream_readers
        import nidaqmx.stream_writers

        self._consts = nidaqmx.constants
        self._stream = SimpleNamespace(
            AnalogMultiChannelWriter=nidaqmx.stream_writers.AnalogMultiChannelWriter,
            AnalogMultiChannelReader=nidaqmx.stream_readers.AnalogMultiChannelReader,
        )
        if self._factory is None:
            self._factory = nidaqmx.Task

    def _new_task(self) -> Any:
        try:
            return self._factory()
        except Exception as e:
            if type(e).__name__ == "DaqNotFoundError":  # nidaqmx without the runtime
                raise NiDaqUnavailable(_INSTALL) from e
            raise

    def open(self) -> None:
        """Create the tasks and set the outputs to a static zero. Not RT-safe."""
        self._import()
        p = self.params
        self._task = self._new_task()
        for ch in (p.ao_x, p.ao_y, p.ao_z):
            self._task.ao_channels.add_ao_voltage_chan(ch, min_val=-p.ao_max_v, max_val=p.ao_max_v)
        pr = self.protections = NiDaqProtections()
        if p.ao_idle_zero:
            pr.ao_idle_zero, pr.ao_idle_note = set_idle_zero(self._task, self._consts)
        else:
            pr.ao_idle_note = "nidaq.ao_idle_zero = false"
        zero = self._static_zero()
        if not zero.confirmed:
            raise RuntimeError(f"the static zero at open was not confirmed: {zero.how}")
        self._wdt, pr.watchdog_note = make_watchdog(p, self._wdt_factory)
        pr.watchdog_ms = p.watchdog_ms if self._wdt is not None else 0.0
        if self.sense:
            self._ai_task = self._new_task()
            for ch in (p.ai_x, p.ai_y, p.ai_z):
                self._ai_task.ai_channels.add_ai_voltage_chan(
                    ch, min_val=-p.ai_max_v, max_val=p.ai_max_v
                )
            self._ai_task.timing.cfg_samp_clk_timing(
                self.fs_hz,
                sample_mode=self._consts.AcquisitionType.CONTINUOUS,
                samps_per_chan=self._sense_ring.shape[1] + self.buffer_samples,
            )

    def _static_zero(self) -> ZeroReport:
        """On-demand zero on every AO channel (the task must not be running); confirmed by
        DAQmx's write result (one sample per channel written)."""
        t = self._task
        # The streaming buffer size must go before on-demand timing, else DAQmx refuses the
        # write (-200217) and the outputs keep the last streamed sample (issue 11).
        del t.out_stream.output_buf_size
        t.timing.samp_timing_type = self._consts.SampleTimingType.ON_DEMAND
        n = t.write([0.0, 0.0, 0.0], auto_start=True, timeout=self.params.stop_timeout_s)
        t.stop()
        if n != 1:
            return ZeroReport(False, f"DAQmx wrote {n} samples of the static 0 V, not 1")
        return ZeroReport(True, "DAQmx wrote the static 0 V on every AO channel")

    def arm(self) -> None:
        """Start streaming zeros with the queue full; write() then shapes the waveform."""
        if self._task is None:
            raise RuntimeError("arm before open")
        c = self._consts
        t = self._task
        p = self.params
        t.timing.cfg_samp_clk_timing(
            p.sample_rate_hz,
            sample_mode=c.AcquisitionType.CONTINUOUS,
            samps_per_chan=self.buffer_samples,
        )
        # DAQmx coerces the rate to one its timebase divides: the phase must use that one.
        self._set_rate(float(t.timing.samp_clk_rate))
        t.out_stream.regen_mode = c.RegenerationMode.DONT_ALLOW_REGENERATION
        t.out_stream.output_buf_size = self.buffer_samples
        self._writer = self._stream.AnalogMultiChannelWriter(t.out_stream, auto_start=False)
        self._writer.verify_array_shape = False  # it would re-read the channels every write
        self._reset_waveform()
        self.stats.last_safe_error = None
        self._queue_open = True
        self._fill(self.ahead_samples)
        if self._ai_task is not None:
            # AI first: it then always has at least the samples the AO has generated.
            self._sense_n = self._ai_read = 0
            self.ai_fs_hz = float(self._ai_task.timing.samp_clk_rate)
            self._reader = self._stream.AnalogMultiChannelReader(self._ai_task.in_stream)
            self._reader.verify_array_shape = False
            self._ai_task.start()
        t.start()
        if self._wdt is not None:
            if self._wdt_running:  # left running by a safe() that could not confirm the zero
                self._wdt.stop()
            self._wdt.start()
            self._wdt_running = True
            self._pet_ns = self.clock.now_ns()
        self._armed = True

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        """Queue currents to start at t_apply_ns and top the buffer up. RT-safe.

        Raises CurrentLimitError, NiDaqUnderflow, or whatever DAQmx raises."""
        if not self._armed:
            raise RuntimeError("write while not armed")
        self._busy = True
        try:
            self._write(self.limits.check(currents), t_apply_ns)
        finally:
            self._busy = False

    def _write(self, s: SinusoidSet, t_apply_ns: int) -> None:
        now_ns = self.clock.now_ns()
        g = self._task.out_stream.total_samp_per_chan_generated
        backlog = self._n_written - g
        if backlog <= 0:
            raise NiDaqUnderflow(
                f"AO buffer ran dry: device generated {g} samples, {self._n_written} written"
            )
        st = self.stats
        st.writes += 1
        if st.min_backlog_samples < 0 or backlog < st.min_backlog_samples:
            st.min_backlog_samples = backlog
        n_apply = g + round((t_apply_ns - now_ns) * 1e-9 * self.fs_hz)
        if n_apply - g > self.buffer_samples - self.ahead_samples:
            raise ValueError(
                f"t_apply is {(t_apply_ns - now_ns) * 1e-6:.1f} ms ahead, beyond the AO buffer "
                f"({self.buffer_samples / self.fs_hz * 1e3:.1f} ms): lower actuation_delay_ms"
            )
        if n_apply < self._n_written:
            st.late_applies += 1
            n_apply = self._n_written
        # A newer command replaces any queued one that would start at or after it.
        while self._pending and self._pending[-1][0] >= n_apply:
            self._pending.pop()
        self._pending.append((n_apply, s))
        n_end = g + self.ahead_samples
        if n_end > self._n_written:
            self._fill(n_end)
        # One optional DAQmx call per tick: the watchdog reset when due, else the sense read
        # (which catches up on the next tick): at most 3 calls whatever the order of pet().
        if self._wdt_running and now_ns - self._pet_ns >= self._pet_every_ns:
            self._reset_watchdog(now_ns)
        elif self._ai_task is not None:
            self._read_sense(g)

    def _reset_watchdog(self, now_ns: int) -> None:
        self._wdt.reset_timer()
        self._pet_ns = now_ns
        self.stats.pets += 1

    def pet(self) -> None:
        """DeadMan: the host is alive. write() resets the chassis watchdog every
        watchdog_ms / 4 of loop time; pet() does it only when no write did for watchdog_ms / 2
        (a tick without a write), so the DAQmx calls per tick stay at 3. RT-safe; raises what
        DAQmx raises (an expired watchdog)."""
        if not self._wdt_running or not self._armed:
            return
        now_ns = self.clock.now_ns()
        if now_ns - self._pet_ns >= 2 * self._pet_every_ns:
            self._reset_watchdog(now_ns)

    @property
    def dead_man_ms(self) -> float:
        """The chassis watchdog's timeout, ms (0: no watchdog on this hardware)."""
        return self.protections.watchdog_ms

    def diagnostics(self) -> dict[str, object]:
        """Protections and counters in plain data. Not RT-safe."""
        pr, st = self.protections, self.stats
        return {
            "backend": "nidaq",
            "protections": pr.text(),
            "ao_idle_zero": pr.ao_idle_zero,
            "chassis_watchdog_ms": pr.watchdog_ms,
            "if_pc_dies": pr.text(),
            "dead_man_ms": pr.watchdog_ms,
            "sample_rate_hz": self.fs_hz,
            "writes": st.writes,
            "late_applies": st.late_applies,
            "min_backlog_samples": st.min_backlog_samples,
            "pets": st.pets,
            "last_safe_error": st.last_safe_error,
        }

    def safe(self) -> ZeroReport:
        """Ramp to zero, let it play, stop, then a static zero confirmed by DAQmx's write
        result. Never raises; idempotent."""
        was_armed, self._armed = self._armed, False
        if self._task is None:
            return ZeroReport(True, "NI task not open: this driver never drove the outputs")
        errors = []
        self._queue_open = not self._busy
        if self._busy:  # called from a signal handler in the middle of write(): no ramp
            errors.append("safe() during write(): stopped without the ramp")
        elif was_armed:
            try:
                self._ramp_down()
            except Exception as e:  # an underflowed or failed task: go straight to static zero
                errors.append(f"ramp-down: {type(e).__name__}: {e}")
        for task in (self._task, self._ai_task):
            if task is not None:
                try:
                    task.stop()
                except Exception as e:
                    errors.append(f"stop: {type(e).__name__}: {e}")
        try:
            report = self._static_zero()
        except Exception as e:
            errors.append(f"static zero: {type(e).__name__}: {e}")
            report = ZeroReport(False, f"static 0 V write failed: {_short(e)}")
        self._queue_open = False
        self._pending.clear()
        if self._wdt_running:
            if report.confirmed:
                try:
                    self._wdt.stop()
                    self._wdt_running = False
                except Exception as e:
                    errors.append(f"watchdog stop: {type(e).__name__}: {e}")
            else:  # left running unpetted: it expires and sets the AO to 0 V by itself
                report = ZeroReport(
                    False,
                    f"{report.how}; the chassis watchdog is left to expire to 0 V within "
                    f"{self.protections.watchdog_ms:g} ms",
                )
        elif not report.confirmed and self.protections.ao_idle_zero:
            report = ZeroReport(False, f"{report.how}; AO idle output is 0 V once stopped")
        if errors:
            self.stats.last_safe_error = "; ".join(errors)
        return report

    def _ramp_down(self) -> None:
        """Ramp from the last queued sample to zero, flush zeros, wait until they played."""
        self._pending.clear()
        self._start_command(SinusoidSet(self._f_hz, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        n_zero = self._n_written + self.ramp_samples  # first sample that is exactly zero
        self._fill(n_zero + self.samples_per_tick)
        deadline_ns = self.clock.now_ns() + round(self.params.stop_timeout_s * 1e9)
        while True:
            g = self._task.out_stream.total_samp_per_chan_generated
            if g > n_zero:
                return
            now_ns = self.clock.now_ns()
            if now_ns >= deadline_ns:
                raise TimeoutError(f"ramp-down not played within {self.params.stop_timeout_s} s")
            wait_ns = round((n_zero + 1 - g) / self.fs_hz * 1e9)
            self.clock.sleep_until(min(deadline_ns, now_ns + max(wait_ns, 100_000)))

    def close(self) -> None:
        """safe(), then release the tasks. Never raises. When the zero was not confirmed the
        chassis watchdog is still running: clearing it would cancel its expiry to 0 V, so
        close() first waits (on the clock) until it has expired."""
        self.safe()
        if self._wdt_running:
            try:
                self.clock.sleep_until(self._pet_ns + round(self.params.watchdog_ms * 1e6) + 10**7)
            except Exception as e:
                self.stats.last_safe_error = f"watchdog wait: {type(e).__name__}: {e}"
        for task in (self._task, self._ai_task, self._wdt):
            if task is not None:
                try:
                    task.close()
                except Exception as e:
                    self.stats.last_safe_error = f"close: {type(e).__name__}: {e}"
        self._task = self._ai_task = self._wdt = None
        self._wdt_running = False

    # ---- current sense ----------------------------------------------------------------------
    def _read_sense(self, g: int) -> None:
        """Read the AI samples (V across the shunts) that match the g AO samples generated
        into the ring, as A: one DAQmx call, no availability query (the AI started first, so
        they are there). RT-safe."""
        ring = self._sense_ring
        due = math.floor(g * self.ai_fs_hz / self.fs_hz) - self._ai_read
        n = min(due, ring.shape[1])  # a longer backlog is read over the next ticks
        if n <= 0:
            return
        v = self._ai_flat[: 3 * n].reshape(3, n)
        got = self._reader.read_many_sample(v, number_of_samples_per_channel=n, timeout=0.0)
        self._ai_read += got
        i_amp = v[:, :got] / self._shunt
        # a ring indexed by the running sample count
        idx = (self._sense_n + np.arange(got)) % ring.shape[1]
        ring[:, idx] = i_amp
        self._sense_n += got

    def measured_amp_a(self) -> tuple[float, float, float] | None:
        """Sensed amplitude per axis, A: sqrt(2) * RMS over the newest whole carrier periods
        (mean |i| at f = 0). None without sense channels or before a full period is in."""
        if self._ai_task is None:
            return None
        ring = self._sense_ring
        have = min(self._sense_n, ring.shape[1])
        if self._f_hz > 0.0:
            per = self.ai_fs_hz / self._f_hz
            n = int(math.floor(have / per) * per) if have >= per else 0
        else:
            n = have
        if n < 1:
            return None
        idx = (self._sense_n - n + np.arange(n)) % ring.shape[1]
        x = ring[:, idx]
        if self._f_hz > 0.0:
            a = np.sqrt(2.0 * np.mean(x * x, axis=1))
        else:
            a = np.mean(np.abs(x), axis=1)
        return (float(a[0]), float(a[1]), float(a[2]))

    # ---- figures -------------------------------------------------------------------------------
    def slew_bound_amp(self) -> np.ndarray:
        """Largest current step between consecutive samples per axis (3,), A (module doc)."""
        i_max = np.asarray(self.limits.i_max_amp)
        return i_max * (
            2.0 / self.ramp_samples + 2.0 * math.sin(math.pi * self.limits.f_max_hz / self.fs_hz)
        )
