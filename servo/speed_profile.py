"""The reference speed along a path: nominal on straights, slower on tight curves, down to
v_corner before a turn-in-place corner, and ramping up again after it.

Built once per path (not RT), looked up every tick (RT-safe). On a grid of spacing ds:

    v_curve(s) = min(v_nom, omega_max / kappa(s))        the heading need not turn faster
                                                         than omega_max on a curve
    kappa(s)   = |psi(s + w/2) - psi(s - w/2)| / w        mean curvature over a window w
                                                         (psi: unwrapped tangent with the
                                                         corners' jumps taken out)
    v(corner)  = v_corner, v(0) = v_start
    backward:  v_i = min(v_i, sqrt(v_{i+1}^2 + 2 a ds))  decelerate before a corner
    forward:   v_i = min(v_i, sqrt(v_{i-1}^2 + 2 a ds))  accelerate after it

so the reference slows before a corner at decel a and reaches it at v_corner.
"""

from __future__ import annotations

import math

import numpy as np

from servo.paths import Path


class SpeedProfile:
    """v_ref(s) for one path (see module docstring)."""

    def __init__(
        self,
        path: Path,
        v_nom_mm_s: float,
        corners_mm: tuple[float, ...],
        *,
        v_corner_mm_s: float,
        accel_mm_s2: float,
        turn_rate_max_rad_s: float,
        curvature_window_mm: float = 2.0,
        v_start_mm_s: float | None = None,
        grid_mm: float = 0.05,
    ) -> None:
        if not (v_nom_mm_s > 0.0 and accel_mm_s2 > 0.0 and turn_rate_max_rad_s > 0.0):
            raise ValueError("SpeedProfile: v_nom, accel and turn_rate_max must be > 0")
        big_l = path.length_mm
        n = max(2, math.ceil(big_l / grid_mm) + 1)
        s = np.linspace(0.0, big_l, n)
        ds = float(s[1] - s[0])
        self._s = s
        self._ds = ds
        self.length_mm = big_l
        self.closed = path.closed

        # unwrapped tangent angle along the path, corner jumps removed
        vs, turn = path.vertex_turns()
        corner_set = np.isin(np.round(vs, 9), np.round(np.asarray(corners_mm, float), 9))
        smooth_turn = np.where(corner_set, 0.0, turn)
        psi = np.zeros(n)
        order = np.searchsorted(s, vs, side="left")
        if path.closed:
            order[vs == 0.0] = n - 1  # the seam's turn completes the lap, at s = L
        np.add.at(psi, np.clip(order, 0, n - 1), smooth_turn)
        psi = np.cumsum(psi)
        half = max(1, round(0.5 * curvature_window_mm / ds))
        idx = np.arange(n)
        if path.closed:
            lap = psi[-1] - psi[0]

            def at(i: np.ndarray) -> np.ndarray:  # psi continued periodically (one lap turns)
                k = np.floor_divide(i, n - 1)
                return psi[np.mod(i, n - 1)] + k * lap

            dpsi = at(idx + half) - at(idx - half)
            w = 2 * half * ds
        else:
            hi = np.minimum(idx + half, n - 1)
            lo = np.maximum(idx - half, 0)
            dpsi = psi[hi] - psi[lo]
            w = np.maximum((hi - lo) * ds, ds)
        kappa = np.abs(dpsi) / w
        v = np.minimum(v_nom_mm_s, turn_rate_max_rad_s / np.maximum(kappa, 1e-12))

        v_corner = min(v_corner_mm_s, v_nom_mm_s)
        for c in corners_mm:
            i = int(round(c / ds))
            if 0 <= i < n:
                v[i] = min(v[i], v_corner)
                if path.closed and i == 0:
                    v[-1] = min(v[-1], v_corner)
        v0 = v_corner if v_start_mm_s is None else min(v_start_mm_s, v_nom_mm_s)
        v[0] = min(v[0], v0)
        two_a_ds = 2.0 * accel_mm_s2 * ds
        # backward pass: decelerate before each constraint
        for i in range(n - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + two_a_ds))
        # forward pass: accelerate after each constraint
        for i in range(1, n):
            v[i] = min(v[i], math.sqrt(v[i - 1] * v[i - 1] + two_a_ds))
        self._v = v
        self._v.setflags(write=False)
        self._v_l: list[float] = v.tolist()  # speed_at's scalar lookups (a list: no numpy scalar)
        self._i_max = len(v) - 2

    @property
    def grid_mm(self) -> np.ndarray:
        return self._s

    @property
    def speeds_mm_s(self) -> np.ndarray:
        return self._v

    def speed_at(self, s_mm: float) -> float:
        """v_ref at arc length s (clamped to the path; a closed path does not wrap: its
        profile restarts at the seam only once per lap). RT-safe."""
        x = min(max(s_mm, 0.0), self.length_mm) / self._ds
        i = min(int(x), self._i_max)
        t = x - i
        v = self._v_l
        return v[i] + t * (v[i + 1] - v[i])

    def travel_time_s(self) -> float:
        """Time to run the whole profile: the integral of ds / v(s)."""
        v = self._v
        mid = 0.5 * (v[1:] + v[:-1])
        return float(np.sum(self._ds / np.maximum(mid, 1e-9)))
