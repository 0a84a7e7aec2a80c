"""Per-axis current limits, enforced by every coil backend before anything reaches hardware.

CoilCalibration.currents_for already scales a field down to the limits; this is the last
line of defence at the device boundary, against a bug upstream or a hand-made SinusoidSet.
A command over a limit is refused (raise -> the loop goes SAFE), never silently clipped:
a value that only exceeds a limit by float rounding (currents_for computes a * (lim / a)) is
clipped to the limit exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hal.coil_calibration import CoilCalibration
from hal.messages import AXES, SinusoidSet

# currents_for's a * (lim / a) may land a few ulp above lim; anything beyond is a real excess.
_REL_TOL = 1e-9


class CurrentLimitError(ValueError):
    """A coil command outside the limits; the message names the axis, value and limit."""


@dataclass(frozen=True)
class CurrentLimits:
    """i_max_amp: peak current per axis (x, y, z), A. f_max_hz: highest carrier frequency."""

    i_max_amp: tuple[float, float, float]
    f_max_hz: float

    def __post_init__(self) -> None:
        if len(self.i_max_amp) != 3 or not all(
            math.isfinite(i) and i >= 0.0 for i in self.i_max_amp
        ):
            raise ValueError(f"i_max_amp must be three finite values >= 0, got {self.i_max_amp}")
        if not (math.isfinite(self.f_max_hz) and self.f_max_hz >= 0.0):
            raise ValueError(f"f_max_hz must be finite and >= 0, got {self.f_max_hz}")
        # (3, 1) column for clip_samples, made once (frozen: set through object)
        object.__setattr__(self, "_lim_col", np.asarray(self.i_max_amp, dtype=float)[:, None])

    @staticmethod
    def from_calibration(cal: CoilCalibration, f_max_hz: float) -> CurrentLimits:
        return CurrentLimits(tuple(float(i) for i in cal.i_max_amp), float(f_max_hz))

    def check(self, s: SinusoidSet) -> SinusoidSet:
        """The command itself if it is within the limits (rounding excess clipped). RT-safe.

        Raises CurrentLimitError for a non-finite value, a negative amplitude or frequency, a
        frequency above f_max_hz or an amplitude above its axis limit."""
        f = s.f_hz
        if not (math.isfinite(f) and 0.0 <= f <= self.f_max_hz):
            raise CurrentLimitError(f"f_hz = {f!r} outside [0, {self.f_max_hz}] Hz")
        (ax, ay, az), (lx, ly, lz), (px, py, pz) = s.amp_a, self.i_max_amp, s.phase_rad
        # every tick's case, decided without a loop: each amplitude in [0, its limit] (False
        # for NaN; a limit is finite) and each phase finite
        if (
            0.0 <= ax <= lx
            and 0.0 <= ay <= ly
            and 0.0 <= az <= lz
            and math.isfinite(px)
            and math.isfinite(py)
            and math.isfinite(pz)
        ):
            return s
        clipped = False
        amps = list(s.amp_a)
        for k in range(3):
            a, lim, p = amps[k], self.i_max_amp[k], s.phase_rad[k]
            if not (math.isfinite(a) and a >= 0.0 and math.isfinite(p)):
                raise CurrentLimitError(f"axis {AXES[k]}: amplitude {a!r} A, phase {p!r} rad")
            if a > lim:
                if a > lim * (1.0 + _REL_TOL):
                    raise CurrentLimitError(
                        f"axis {AXES[k]}: {a:.6g} A over the limit of {lim:.6g} A"
                    )
                amps[k] = lim
                clipped = True
        if clipped:
            return SinusoidSet(f, (amps[0], amps[1], amps[2]), s.phase_rad)
        return s

    def clip_samples(self, i_amp: np.ndarray) -> None:
        """Clip a (3, n) block of instantaneous currents to +-i_max per axis, in place. RT-safe.

        A guard after waveform synthesis: the synthesis keeps |i| <= i_max by construction."""
        lim = self._lim_col
        np.clip(i_amp, -lim, lim, out=i_amp)
