"""The Kalman filter of one (level, rate) pair in scalar math: the pose estimator's arithmetic.

The pose filter (tracker.estimator) has the state [x, y, vx, vy, heading, turn_rate] and
F, Q, H, R and the initial P all block diagonal over the pairs (x, vx), (y, vy),
(heading, turn_rate), with one measured component per pair. A block-diagonal P then stays
block diagonal through every predict and update, so the 6-state filter with 3 measurements
is exactly three 2-state filters with one scalar measurement each. This module is one such
filter in plain floats: the same equations as filterpy's KalmanFilter (kept as the reference
in tests/tracker/test_estimator.py), written out for the 2 x 2 case. An update costs a few
microseconds in CPython instead of filterpy's ~140 us of small-matrix numpy calls
(tools/bench_hotpath.py measures both).

Per pair, with level a and rate b:

    x = [a, b]'     F = [[1, dt], [0, 1]]     H = [1, 0]
    P = [[paa, pab], [pab, pbb]]              Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]

(Q is filterpy's Q_discrete_white_noise(dim=2, dt, var=q): piecewise-white acceleration.)
"""

from __future__ import annotations

__all__ = ["RatePair"]


class RatePair:
    """One (level, rate) Kalman filter; the innovation y and its variance S of the last
    update are kept for logging (0 and 0 after a predict-only step). RT-safe throughout."""

    __slots__ = ("a", "b", "paa", "pab", "pbb", "q", "r", "y", "s")

    def __init__(self, q: float, r: float) -> None:
        self.q = float(q)  # process noise: white rate-derivative variance
        self.r = float(r)  # measurement noise variance R
        self.a = self.b = 0.0
        self.paa = self.pab = self.pbb = 0.0
        self.y = self.s = 0.0

    def reset(self, a: float, b: float, var_a: float, var_b: float) -> None:
        """x = [a, b]', P = diag(var_a, var_b)."""
        self.a, self.b = float(a), float(b)
        self.paa, self.pab, self.pbb = float(var_a), 0.0, float(var_b)
        self.y = self.s = 0.0

    def predict(self, dt_s: float) -> None:
        """One step of dt_s: x = F x; P = F P F' + Q."""
        dt = dt_s
        dt2 = dt * dt
        q = self.q
        # x = F x
        self.a += dt * self.b
        # P = F P F' + Q, expanded: (F P)[0] = [paa + dt pab, pab + dt pbb], (F P)[1] = P[1]
        pab_dt = self.pab + dt * self.pbb
        self.paa = (self.paa + dt * self.pab) + dt * pab_dt + q * 0.25 * dt2 * dt2
        self.pab = pab_dt + q * 0.5 * dt2 * dt
        self.pbb = self.pbb + q * dt2
        self.y = self.s = 0.0

    def update_residual(self, y: float) -> None:
        """Correct with the residual y = z - H x (the caller may wrap it, as for an angle)."""
        paa, pab = self.paa, self.pab
        # S = H P H' + R
        s = paa + self.r
        # K = P H' S^-1
        ka, kb = paa / s, pab / s
        # x = x + K y
        self.a += ka * y
        self.b += kb * y
        # P = (I - K H) P  (symmetric by construction: pab is stored once)
        self.paa = paa - ka * paa
        self.pab = pab - ka * pab
        self.pbb = self.pbb - kb * pab
        self.y, self.s = y, s

    def update(self, z: float) -> None:
        """Correct with the measurement z of the level: y = z - H x."""
        self.update_residual(z - self.a)
