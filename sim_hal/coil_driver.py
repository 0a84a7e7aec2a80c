"""The simulated coil driver (hal.CoilDriver): the DAQ that turns SinusoidSets into the three
amplifier reference waveforms.

Like a DAQ with a 1 kHz update clock, it applies a command at the first physics step that
starts at or after the command's t_apply_ns, and it keeps one carrier phase accumulator
(d theta/dt = 2 pi f) so the waveforms stay continuous when f changes. The bench calls tick()
once per physics step; everything else is the hal lifecycle:
open -> arm -> write... -> safe (zero now, disarmed) -> arm again or close.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable

from hal.current_limits import CurrentLimits
from hal.messages import SinusoidSet
from hal.protocols import ZeroReport

_TWO_PI = 2.0 * math.pi
_ZERO3 = (0j, 0j, 0j)


def _nothing() -> None:
    return None


class SimCoilDriver:
    """hal.CoilDriver for the simulated bench.

    With limits (as SimBench always builds it, from the config's coil calibration), write()
    refuses what the real backends refuse, with the same CurrentLimitError and message
    (hal.current_limits): a command the bench would refuse must not pass in simulation.
    Without limits (a bare driver in a unit test) it refuses only non-finite or negative
    values."""

    def __init__(
        self,
        advance: Callable[[], None] = _nothing,
        sense: Callable[[], tuple[float, float, float]] | None = None,
        limits: CurrentLimits | None = None,
    ) -> None:
        self._advance = advance  # brings the world up to clock.now_ns() before a change
        self._sense = sense  # the coils' actual current amplitudes (the bench's coil model)
        self.limits = limits
        self.is_open = False
        self.is_armed = False
        self.last_command: SinusoidSet = SinusoidSet.zero()  # last command written (or zero)
        self.carrier_phase_rad = 0.0  # the accumulator theta, wrapped to [-pi, pi]
        self.writes = 0
        self._active: SinusoidSet = SinusoidSet.zero()
        self._active_phasors: tuple[complex, complex, complex] = _ZERO3
        self._pending: list[tuple[int, SinusoidSet, tuple[complex, complex, complex]]] = []
        self._stuck = 0  # safe() calls still to fail (fault injection)

    def inject_stuck_zero(self, n: int = 1) -> None:
        """Fault injection: the next n safe() calls cannot zero the outputs (a DAQ that
        stopped answering): the coils keep the command they follow, and safe() says so."""
        self._stuck = n

    # -- hal.CoilDriver -------------------------------------------------------------------

    def open(self) -> None:
        """Connect and configure; outputs stay at zero. Not RT-safe."""
        self.is_open = True

    def arm(self) -> None:
        """Make outputs live (still zero until the first write)."""
        if not self.is_open:
            raise RuntimeError("SimCoilDriver.arm() before open()")
        self.is_armed = True

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        """Command these currents from the first physics step at or after t_apply_ns. RT-safe.

        A later write replaces every pending command due at or after its own t_apply_ns.
        Raises CurrentLimitError (a ValueError) for a command outside the limits, as the real
        backends do; nothing is queued then."""
        if not self.is_armed:
            raise RuntimeError("SimCoilDriver.write() before arm() (or after safe()/close())")
        t_apply_ns = operator.index(t_apply_ns)
        if self.limits is not None:
            currents = self.limits.check(currents)  # rounding excess clipped, as on the bench
        else:
            f = currents.f_hz
            if not (math.isfinite(f) and f >= 0.0):
                raise ValueError(f"SimCoilDriver.write: f_hz = {f!r} (must be finite, >= 0)")
            for a, ph in zip(currents.amp_a, currents.phase_rad, strict=True):
                if not (math.isfinite(a) and a >= 0.0 and math.isfinite(ph)):
                    raise ValueError(f"SimCoilDriver.write: bad amplitude/phase {a!r}/{ph!r}")
        self._advance()
        (ax, ay, az), (px, py, pz) = currents.amp_a, currents.phase_rad
        # the envelope of amp cos(theta + phase) is amp exp(j phase)
        env = (
            ax * complex(math.cos(px), math.sin(px)),
            ay * complex(math.cos(py), math.sin(py)),
            az * complex(math.cos(pz), math.sin(pz)),
        )
        pend = self._pending
        while pend and pend[-1][0] >= t_apply_ns:
            pend.pop()
        pend.append((t_apply_ns, currents, env))
        self.last_command = currents
        self.writes += 1

    def measured_amp_a(self) -> tuple[float, float, float] | None:
        """The coils' current amplitude per axis now, A, as a current sense would read it
        (None without a sense). RT-safe."""
        if self._sense is None:
            return None
        self._advance()
        return self._sense()

    def safe(self) -> ZeroReport:
        """Zero every output now and disarm. Never raises; idempotent.

        Confirmed from the coil model: the reference this DAQ holds is zero and nothing is
        pending (the coils' sensed current, where there is a sense, is reported beside it:
        it decays with the coils' L/R after the reference goes to zero)."""
        note = ""
        try:
            self._advance()  # the old command held until now
        except Exception as e:  # safe() must never raise
            note = f"; the world did not advance: {type(e).__name__}: {e}"
        self.is_armed = False
        if self._stuck > 0:
            self._stuck -= 1
            return ZeroReport(
                False, f"simulated DAQ did not take the zero: coils follow {self._active.amp_a} A"
            )
        self._pending.clear()
        self._active = SinusoidSet.zero()
        self._active_phasors = _ZERO3
        self.last_command = self._active
        self.is_armed = False
        sensed = ""
        if self._sense is not None:
            try:
                i = max(self._sense())
                sensed = f", coils sensed {i:.3g} A and decaying"
            except Exception as e:
                note += f"; sense failed: {type(e).__name__}: {e}"
        confirmed = self._active.is_zero and not self._pending
        how = "simulated DAQ reference at zero" if confirmed else "simulated reference not zero"
        return ZeroReport(confirmed, how + sensed + note)

    def close(self) -> None:
        """safe(), then release the device."""
        self.safe()
        self.is_open = False

    # -- bench side -----------------------------------------------------------------------

    @property
    def active(self) -> SinusoidSet:
        """The command the outputs follow now."""
        return self._active

    def tick(self, t_ns: int, dt_s: float) -> tuple[tuple[complex, complex, complex], float]:
        """One physics step starting at t_ns: apply due commands, advance the carrier.

        Returns the reference envelopes (A) and f_hz that hold over the step. RT-safe."""
        pend = self._pending
        while pend and pend[0][0] <= t_ns:
            _, self._active, self._active_phasors = pend.pop(0)
        f = float(self._active.f_hz)
        if f > 0.0:
            self.carrier_phase_rad = math.remainder(
                self.carrier_phase_rad + _TWO_PI * f * dt_s, _TWO_PI
            )
        return self._active_phasors, f
