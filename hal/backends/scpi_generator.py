"""SCPI multi-channel function generator that drives the coil amplifiers' inputs.

One generator channel per axis makes the sine; the amplifier (gain A/V) turns it into coil
current: peak current a = gain * V_peak, so the generator is set to Vpp = 2 a / gain.
Commands are the SCPI-1999 forms of the Keysight 33500/33600 family (most multi-channel
generators accept them):

    *IDN?  *RST  *CLS  SYST:ERR?
    OUTP<c> ON|OFF         OUTP<c>:LOAD INF        (amplifier input is high impedance)
    OUTP<c>?               (0 / 1, or OFF / ON: how safe() confirms the zero)
    SOUR<c>:FUNC SIN       SOUR<c>:VOLT:UNIT VPP   SOUR<c>:VOLT:OFFS 0
    SOUR<c>:FREQ <Hz>      SOUR<c>:VOLT <Vpp>      SOUR<c>:PHAS <deg>
    PHAS:SYNC              (re-align all channels' phase generators)

The transport is injected: any object with write(cmd), query(cmd) -> reply and close(),
e.g. hal.backends.usbtmc.UsbtmcTransport (composed by the caller: a backend never imports
another backend).

Continuity: a generator jumps to a new amplitude or phase at once, so write() moves the
per-axis phasors P_k = a_k exp(j phase_k) towards the command by at most max_step_a per
write (all axes by one fraction, so the field plane turns rather than tears): no update
changes a coil current by more than max_step_a. A change of frequency keeps each channel's
carrier running; PHAS:SYNC then re-aligns the channels (sync_on_frequency_change), which
resets their carrier phase and is the one step this backend cannot avoid.

No dead-man: a function generator keeps generating whatever the host does, so if the PC dies
(SIGKILL, a crash, a pulled cable) its outputs stay on until someone switches them off. Every
exit path that runs at all goes through safe() (close() calls it); `doctor` says so plainly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hal.current_limits import CurrentLimits
from hal.messages import AXES, SinusoidSet
from hal.params import param
from hal.protocols import ZeroReport

_DEG = 180.0 / math.pi


class ScpiError(RuntimeError):
    """The generator reported an error (SYST:ERR?) or an unexpected identity."""


class ScpiTransport(Protocol):
    def write(self, command: str) -> None: ...

    def query(self, command: str) -> str: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class ScpiGeneratorParams:
    """[generator]: the function generator and the amplifier gains behind it."""

    channel_x: int = param(1, "-", 1, 8, "generator channel driving the x amplifier")
    channel_y: int = param(2, "-", 1, 8, "generator channel driving the y amplifier")
    channel_z: int = param(3, "-", 1, 8, "generator channel driving the z amplifier")
    gain_a_per_v_x: float = param(1.0, "A/V", 1e-3, 100.0, "x amplifier gain (coil A per V)")
    gain_a_per_v_y: float = param(1.0, "A/V", 1e-3, 100.0, "y amplifier gain (coil A per V)")
    gain_a_per_v_z: float = param(1.0, "A/V", 1e-3, 100.0, "z amplifier gain (coil A per V)")
    max_vpp: float = param(10.0, "V", 0.01, 40.0, "largest amplitude the generator can make")
    min_vpp: float = param(0.002, "V", 0.0, 1.0, "smallest amplitude it accepts (0 -> this)")
    f_min_hz: float = param(0.001, "Hz", 1e-6, 10.0, "lowest frequency it accepts")
    f_max_hz: float = param(100.0, "Hz", 0.0, 10000.0, "highest carrier frequency accepted")
    max_step_a: float = param(0.25, "A", 1e-3, 100.0, "largest current change per write")
    sync_on_frequency_change: bool = param(True, "-", doc="PHAS:SYNC after a frequency change")
    check_errors: bool = param(True, "-", doc="SYST:ERR? after every write that sent commands")
    expect_idn: str = param("", "-", doc="*IDN? must contain this ('' = any)")


class ScpiGeneratorDriver:
    """hal.CoilDriver on a multi-channel SCPI generator (see the module doc)."""

    def __init__(
        self,
        params: ScpiGeneratorParams,
        limits: CurrentLimits,
        transport_factory: Callable[[], ScpiTransport],
    ) -> None:
        p = params
        self.params = p
        self.limits = limits
        self._factory = transport_factory
        self.channels = (p.channel_x, p.channel_y, p.channel_z)
        if len(set(self.channels)) != 3:
            raise ValueError(f"generator channels {self.channels} must differ")
        self.gain_a_per_v = (p.gain_a_per_v_x, p.gain_a_per_v_y, p.gain_a_per_v_z)
        for k in range(3):
            vpp = 2.0 * limits.i_max_amp[k] / self.gain_a_per_v[k]
            if vpp > p.max_vpp:
                raise ValueError(
                    f"axis {AXES[k]}: i_max {limits.i_max_amp[k]} A needs {vpp:.3g} Vpp, "
                    f"more than the generator's {p.max_vpp} Vpp"
                )
        self._t: Any = None
        self._armed = False
        self.identity: str | None = None
        self.last_safe_error: str | None = None
        self._reset_state()

    def _reset_state(self) -> None:
        self._phasor = np.zeros(3, complex)  # what the generator is making now, A
        self._sent_f: float | None = None
        self._sent_vpp: list[float | None] = [None, None, None]
        self._sent_deg: list[float | None] = [None, None, None]

    # ---- helpers ----------------------------------------------------------------------------
    def _check(self, after: str) -> None:
        reply = self._t.query("SYST:ERR?")
        code = reply.split(",", 1)[0].strip()
        try:
            ok = int(code) == 0
        except ValueError:
            ok = False
        if not ok:
            raise ScpiError(f"generator error after {after}: {reply}")

    def _vpp(self, k: int, amp_a: float) -> float:
        return max(self.params.min_vpp, 2.0 * amp_a / self.gain_a_per_v[k])

    # ---- lifecycle ----------------------------------------------------------------------------
    def open(self) -> None:
        """Identify, reset, set every channel to a sine of the smallest amplitude, output
        off. Not RT-safe."""
        p = self.params
        self._t = self._factory()
        self.identity = self._t.query("*IDN?")
        if p.expect_idn and p.expect_idn not in self.identity:
            raise ScpiError(f"*IDN? says {self.identity!r}, expected {p.expect_idn!r}")
        self._t.write("*RST")
        self._t.write("*CLS")
        for c in self.channels:
            self._t.write(f"OUTP{c} OFF")
            self._t.write(f"OUTP{c}:LOAD INF")
            self._t.write(f"SOUR{c}:FUNC SIN")
            self._t.write(f"SOUR{c}:VOLT:UNIT VPP")
            self._t.write(f"SOUR{c}:VOLT:OFFS 0")
            self._t.write(f"SOUR{c}:VOLT {p.min_vpp:.4f}")
            self._t.write(f"SOUR{c}:PHAS 0.000")
        self._check("open")
        self._reset_state()
        self._sent_vpp = [p.min_vpp] * 3
        self._sent_deg = [0.0] * 3

    def arm(self) -> None:
        if self._t is None:
            raise RuntimeError("arm before open")
        for c in self.channels:
            self._t.write(f"OUTP{c} ON")
        self._check("arm")
        self._armed = True

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        """Send what changed, rate-limited to max_step_a per write. RT-safe (a few USB
        transfers). Raises CurrentLimitError, ScpiError or a transport error."""
        if not self._armed:
            raise RuntimeError("write while not armed")
        p = self.params
        s = self.limits.check(currents)
        if not s.is_zero and s.f_hz < p.f_min_hz:
            raise ValueError(f"f_hz {s.f_hz} below the generator's {p.f_min_hz} Hz (no DC)")
        # P <- P + min(1, step / max|dP|) * dP: one fraction for all axes
        d = s.phasors() - self._phasor
        big = float(np.max(np.abs(d)))
        if big > p.max_step_a:
            d *= p.max_step_a / big
        self._phasor = self._phasor + d
        sent = []
        f_changed = not s.is_zero and s.f_hz != self._sent_f
        if f_changed:
            for c in self.channels:
                sent.append(f"SOUR{c}:FREQ {s.f_hz:.6f}")
            self._sent_f = s.f_hz
        for k, c in enumerate(self.channels):
            z = self._phasor[k]
            vpp = round(self._vpp(k, abs(z)), 4)
            if vpp != self._sent_vpp[k]:
                sent.append(f"SOUR{c}:VOLT {vpp:.4f}")
                self._sent_vpp[k] = vpp
            if abs(z) > 0.0:  # a zero phasor has no phase: keep the old one
                deg = round(math.atan2(z.imag, z.real) * _DEG, 3)
                if deg != self._sent_deg[k]:
                    sent.append(f"SOUR{c}:PHAS {deg:.3f}")
                    self._sent_deg[k] = deg
        if f_changed and p.sync_on_frequency_change:
            sent.append("PHAS:SYNC")
        for cmd in sent:
            self._t.write(cmd)
        if sent and p.check_errors:
            self._check(sent[-1])

    @property
    def phasors_a(self) -> np.ndarray:
        """The per-axis current phasors the generator is set to make now (3,) complex, A."""
        return self._phasor.copy()

    def safe(self) -> ZeroReport:
        """Outputs off, amplitude to the minimum, then OUTP<c>? on every channel to confirm
        they are off. Never raises; idempotent."""
        self._armed = False
        if self._t is None:
            return ZeroReport(True, "generator not open: this driver never switched it on")
        errors = []
        for c in self.channels:
            for cmd in (f"OUTP{c} OFF", f"SOUR{c}:VOLT {self.params.min_vpp:.4f}"):
                try:
                    self._t.write(cmd)
                except Exception as e:
                    errors.append(f"{cmd}: {type(e).__name__}: {e}")
        self._phasor[:] = 0.0
        self._sent_vpp = [self.params.min_vpp] * 3
        on = []
        for c in self.channels:
            try:
                state = self._t.query(f"OUTP{c}?").strip().upper()
            except Exception as e:
                errors.append(f"OUTP{c}?: {type(e).__name__}: {e}")
                on.append(f"channel {c} unanswered")
                continue
            if state not in ("0", "OFF"):
                on.append(f"channel {c} says {state[:20]!r}")
        self.last_safe_error = "; ".join(errors) or None
        if on:
            return ZeroReport(
                False, "generator output not confirmed off: " + ", ".join(on) + " (no dead-man)"
            )
        return ZeroReport(True, "generator OUTP? says every channel off")

    def diagnostics(self) -> dict[str, object]:
        """Protections in plain data: a generator has none. Not RT-safe."""
        return {
            "backend": "generator",
            "identity": self.identity,
            "protections": [],
            "if_pc_dies": "none: the generator has no dead-man, its outputs stay on",
            "dead_man_ms": 0.0,
            "last_safe_error": self.last_safe_error,
        }

    def close(self) -> None:
        """safe(), then release the transport. Never raises."""
        self.safe()
        if self._t is not None:
            try:
                self._t.close()
            except Exception as e:
                self.last_safe_error = f"close: {type(e).__name__}: {e}"
            self._t = None
