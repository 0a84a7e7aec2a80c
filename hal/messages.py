"""The hardware vocabulary: what flows between stages of one tick.

Units are in the names (DESIGN.md). Loop time is integer nanoseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXES = ("x", "y", "z")


@dataclass(frozen=True, slots=True)
class Frame:
    """One camera image.

    image: H x W uint8 (Mono8) or H x W x 3 uint8 (BGR).
    t_ns:  capture time on the loop clock (exposure mid-point), ns.
    seq:   frame sequence number from the camera, 0-based; gaps are dropped frames.
    """

    image: np.ndarray
    t_ns: int
    seq: int


@dataclass(frozen=True, slots=True)
class FieldCommand:
    """The rotating field the servo asks for.

    b_gauss:       field magnitude, G (1 G = 0.1 mT).
    f_hz:          rotation frequency, Hz.
    direction_rad: horizontal direction phi of the rotation plane, rad, world frame
                   (x right, y down in the image, angle from +x towards +y).

    The field rotates in the vertical plane of phi (DESIGN.md, paper Fig. 3):
        B(t) = B * [cos(2 pi f t) * (cos phi, sin phi, 0) + sin(2 pi f t) * (0, 0, 1)]
    """

    b_gauss: float
    f_hz: float
    direction_rad: float

    @staticmethod
    def zero() -> FieldCommand:
        return FieldCommand(0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class SinusoidSet:
    """Three per-axis coil-current sinusoids sharing one frequency.

    Axis k carries  i_k(theta) = amp_a[k] * cos(theta + phase_rad[k]),  where theta is the
    carrier phase that the coil driver accumulates (d theta / dt = 2 pi f_hz). Carrying the
    phase in the driver, not in absolute time, keeps the waveform continuous when f changes.
    Amplitudes are >= 0 A; a negative field component is a phase of pi.
    """

    f_hz: float
    amp_a: tuple[float, float, float]
    phase_rad: tuple[float, float, float]

    @staticmethod
    def zero() -> SinusoidSet:
        return SinusoidSet(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    @property
    def is_zero(self) -> bool:
        return all(a == 0.0 for a in self.amp_a)

    def currents_at(self, theta_rad: float) -> np.ndarray:
        """Instantaneous currents (3,) in A at carrier phase theta_rad. RT-safe."""
        a = np.asarray(self.amp_a)
        p = np.asarray(self.phase_rad)
        return a * np.cos(theta_rad + p)

    def peak_a(self) -> float:
        return max(self.amp_a)

    def phasors(self) -> np.ndarray:
        """Complex phasors (3,) amp * exp(j phase), A."""
        return np.asarray(self.amp_a) * np.exp(1j * np.asarray(self.phase_rad))


_TWO_PI = 2.0 * math.pi


def wrap_angle(a_rad: float) -> float:
    """Wrap an angle to [-pi, pi). RT-safe."""
    w = (a_rad + math.pi) % _TWO_PI - math.pi
    # just below -pi, (a + pi) % 2 pi is 2 pi - eps, which rounds to 2 pi: the result pi
    # would be outside the range; -pi is the same angle
    return -math.pi if w >= math.pi else w


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the tracker saw in one frame, in world millimetres (after the camera map).

    heading_rad is None when the image gave no heading; lost is True when neither similarity
    measure was trustworthy (then x_mm, y_mm are the tracker's best guess, not a measurement).
    """

    t_ns: int
    x_mm: float
    y_mm: float
    heading_rad: float | None
    score: float
    lost: bool


@dataclass(frozen=True, slots=True)
class Pose:
    """The estimator's smoothed pose at t_ns (world frame, mm, rad)."""

    t_ns: int
    x_mm: float
    y_mm: float
    heading_rad: float
    vx_mm_s: float = 0.0
    vy_mm_s: float = 0.0
    turn_rate_rad_s: float = 0.0
