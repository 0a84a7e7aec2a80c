"""Coil calibration: field <-> current for three Helmholtz pairs.

Each axis k has a coil constant c_k (G/A: field at the centre per ampere) and a current
limit i_max_k (A). The rotating field of DESIGN.md,
    B(t) = B * [cos(wt) * (cos phi, sin phi, 0) + sin(wt) * (0, 0, 1)],
needs per-axis currents
    i_x = (B cos phi / c_x) cos(wt),  i_y = (B sin phi / c_y) cos(wt),  i_z = (B / c_z) sin(wt),
written as amplitude >= 0 with phase 0 or pi (x, y) and -pi/2 (z, since sin = cos(. - pi/2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hal.messages import FieldCommand, SinusoidSet
from hal.params import param

_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class CoilParams:
    """[coils] in the config."""

    gauss_per_amp_x: float = param(20.0, "G/A", 0.01, 1000.0, "x-pair coil constant")
    gauss_per_amp_y: float = param(20.0, "G/A", 0.01, 1000.0, "y-pair coil constant")
    gauss_per_amp_z: float = param(20.0, "G/A", 0.01, 1000.0, "z-pair coil constant")
    i_max_amp_x: float = param(5.0, "A", 0.0, 50.0, "x-pair current limit (peak)")
    i_max_amp_y: float = param(5.0, "A", 0.0, 50.0, "y-pair current limit (peak)")
    i_max_amp_z: float = param(5.0, "A", 0.0, 50.0, "z-pair current limit (peak)")


@dataclass(frozen=True)
class CoilCalibration:
    gauss_per_amp: tuple[float, float, float]
    i_max_amp: tuple[float, float, float]

    @staticmethod
    def from_params(p: CoilParams) -> CoilCalibration:
        return CoilCalibration(
            (p.gauss_per_amp_x, p.gauss_per_amp_y, p.gauss_per_amp_z),
            (p.i_max_amp_x, p.i_max_amp_y, p.i_max_amp_z),
        )

    def currents_for(self, cmd: FieldCommand) -> SinusoidSet:
        """Per-axis sinusoids for a field command. RT-safe.

        If any axis would exceed its limit, the whole field is scaled down by one factor, so
        the rotation plane (the steering direction) is kept and only the magnitude drops.
        """
        b = max(0.0, cmd.b_gauss)
        if b == 0.0 or cmd.f_hz <= 0.0:
            return SinusoidSet.zero()
        cx, cy, cz = self.gauss_per_amp
        bx = b * math.cos(cmd.direction_rad)
        by = b * math.sin(cmd.direction_rad)
        ax, ay, az = abs(bx) / cx, abs(by) / cy, b / cz
        lx, ly, lz = self.i_max_amp
        scale = 1.0  # the smallest lim / a over the axes above their limit (unrolled: per tick)
        if ax > lx:
            scale = min(scale, lx / ax)
        if ay > ly:
            scale = min(scale, ly / ay)
        if az > lz:
            scale = min(scale, lz / az)
        return SinusoidSet(
            cmd.f_hz,
            (ax * scale, ay * scale, az * scale),
            (0.0 if bx >= 0.0 else math.pi, 0.0 if by >= 0.0 else math.pi, -_HALF_PI),
        )

    def field_at(self, currents: SinusoidSet, theta_rad: float) -> np.ndarray:
        """Instantaneous field vector (3,) in G at carrier phase theta_rad."""
        return np.asarray(self.gauss_per_amp) * currents.currents_at(theta_rad)

    def field_phasors(self, currents: SinusoidSet) -> np.ndarray:
        """Complex field phasors (3,) G: B_k(t) = Re(P_k exp(j theta))."""
        return np.asarray(self.gauss_per_amp) * currents.phasors()
