"""Kalman pose estimator: smooths tracker measurements, bridges lost frames and extrapolates
the pose to the moment a command takes effect (latency compensation).

State x = [x_mm, y_mm, vx_mm_s, vy_mm_s, heading_rad, turn_rate_rad_s]: constant velocity in
the plane, constant turn rate for the heading (both linear, so a plain Kalman filter). The
heading is an angle: its residual is wrapped to [-pi, pi) and the state heading re-wrapped.

F, Q, H, R and the initial P are block diagonal over (x, vx), (y, vy), (heading, turn_rate),
so the filter is run as three exact 2-state filters in scalar math (tracker.kalman.RatePair):
a few microseconds per update where filterpy's KalmanFilter on the 6 x 6 matrices took
~140 us (1.3 ms p99). filterpy stays the reference: tests/tracker/test_estimator.py checks
the same state and covariance over 10,000 steps. `x`, `P`, `F`, `Q`, `H`, `R` and the
innovation `y` with its variance `S` are there to inspect and log under filterpy's names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from hal import Measurement, Pose, wrap_angle
from hal.params import param
from tracker.kalman import RatePair

_NS = 1e-9
_IX, _IY, _IVX, _IVY, _IH, _IW = range(6)
# the (level, rate) pairs of the state, in the order of the measurement z = [x, y, heading]
_PAIRS = ((_IX, _IVX), (_IY, _IVY), (_IH, _IW))


@dataclass(frozen=True)
class EstimatorParams:
    """[estimator] in the config."""

    accel_noise_mm_s2: float = param(
        20.0, "mm/s^2", 1e-6, 1e5, "process noise: white acceleration sigma in the plane"
    )
    turn_accel_noise_rad_s2: float = param(
        2.0, "rad/s^2", 1e-6, 1e4, "process noise: white turn acceleration sigma"
    )
    pos_noise_mm: float = param(0.05, "mm", 1e-6, 100.0, "measurement noise sigma, x and y")
    heading_noise_rad: float = param(0.03, "rad", 1e-6, math.pi, "measurement noise, heading")
    init_pos_sd_mm: float = param(1.0, "mm", 1e-6, 1e4, "initial sigma of x, y")
    init_vel_sd_mm_s: float = param(10.0, "mm/s", 1e-6, 1e4, "initial sigma of vx, vy")
    init_heading_sd_rad: float = param(0.2, "rad", 1e-6, math.pi, "initial heading sigma")
    init_turn_sd_rad_s: float = param(1.0, "rad/s", 1e-6, 1e3, "initial turn-rate sigma")
    max_dt_s: float = param(
        1.0, "s", 1e-4, 60.0, "longest single prediction step (longer gaps are split)"
    )


def transition(dt_s: float) -> np.ndarray:
    """F(dt): constant velocity (x, y) and constant turn rate (heading). Not RT-safe
    (allocates; for inspection and the reference filter, the loop uses RatePair)."""
    f = np.eye(6)
    # x += vx dt; y += vy dt; heading += turn_rate dt
    f[_IX, _IVX] = f[_IY, _IVY] = f[_IH, _IW] = dt_s
    return f


def process_noise(dt_s: float, accel_var: float, turn_accel_var: float) -> np.ndarray:
    """Q(dt): piecewise-white acceleration per (level, rate) pair, filterpy's
    Q_discrete_white_noise(dim=2) on each block. Not RT-safe (allocates)."""
    q = np.zeros((6, 6))
    blk = np.array([[0.25 * dt_s**4, 0.5 * dt_s**3], [0.5 * dt_s**3, dt_s**2]])
    for (i, j), var in zip(_PAIRS, (accel_var, accel_var, turn_accel_var), strict=True):
        q[np.ix_((i, j), (i, j))] = var * blk
    return q


class PoseEstimator:
    """Kalman filter over [x, y, vx, vy, heading, turn_rate]; time in int ns."""

    def __init__(self, params: EstimatorParams | None = None, **kwargs: float) -> None:
        if params is not None and kwargs:
            raise TypeError("pass either an EstimatorParams or keyword parameters")
        self.params = params if params is not None else EstimatorParams(**kwargs)
        p = self.params
        qa, qw = p.accel_noise_mm_s2**2, p.turn_accel_noise_rad_s2**2
        ra, rh = p.pos_noise_mm**2, p.heading_noise_rad**2
        self._fx, self._fy, self._fh = RatePair(qa, ra), RatePair(qa, ra), RatePair(qw, rh)
        self._pairs = (self._fx, self._fy, self._fh)
        # H and R of the full filter, for inspection and the reference (constant)
        self.H = np.zeros((3, 6))
        self.H[0, _IX] = self.H[1, _IY] = self.H[2, _IH] = 1.0
        self.R = np.diag([ra, ra, rh])
        self.t_ns: int | None = None

    @classmethod
    def from_params(cls, p: EstimatorParams) -> PoseEstimator:
        return cls(**{f.name: getattr(p, f.name) for f in fields(p)})

    def reset(self, x_mm: float, y_mm: float, heading_rad: float, t_ns: int) -> Pose:
        """Start at rest at this pose; the velocities are unknown (init sigmas)."""
        p = self.params
        pos2, vel2 = p.init_pos_sd_mm**2, p.init_vel_sd_mm_s**2
        self._fx.reset(x_mm, 0.0, pos2, vel2)
        self._fy.reset(y_mm, 0.0, pos2, vel2)
        self._fh.reset(wrap_angle(heading_rad), 0.0, p.init_heading_sd_rad**2,
                       p.init_turn_sd_rad_s**2)  # fmt: skip
        self.t_ns = int(t_ns)
        return self.pose()

    def _require(self) -> int:
        if self.t_ns is None:
            raise RuntimeError("reset() before predict() or update()")
        return self.t_ns

    def predict(self, t_ns: int) -> Pose:
        """Advance the filter to t_ns (no-op for t_ns not after the filter time). RT-safe."""
        t0 = self._require()
        remaining = (int(t_ns) - t0) * _NS
        fx, fy, fh = self._pairs
        while remaining > 0.0:
            dt = min(remaining, self.params.max_dt_s)
            # x = F x ; P = F P F' + Q, pair by pair
            fx.predict(dt)
            fy.predict(dt)
            fh.predict(dt)
            fh.a = wrap_angle(fh.a)
            remaining -= dt
        self.t_ns = max(t0, int(t_ns))
        return self.pose()

    def update(self, meas: Measurement) -> Pose:
        """Predict to meas.t_ns, then correct with (x, y, heading), or (x, y) when the heading
        is None. A lost measurement only predicts. RT-safe."""
        self.predict(meas.t_ns)
        if meas.lost:
            for f in self._pairs:
                f.y = f.s = 0.0
            return self.pose()
        # y = z - H x, S = H P H' + R, K = P H' S^-1, x = x + K y, P = (I - K H) P
        self._fx.update(meas.x_mm)
        self._fy.update(meas.y_mm)
        if meas.heading_rad is not None:
            fh = self._fh
            # the wrapped residual: the heading measured across +-pi is a small correction
            fh.update_residual(wrap_angle(meas.heading_rad - fh.a))
            fh.a = wrap_angle(fh.a)
        else:
            self._fh.y = self._fh.s = 0.0
        return self.pose()

    def predict_ahead(self, t_ns: int) -> Pose:
        """The pose extrapolated to t_ns (x = F x) without changing the filter. RT-safe."""
        t0 = self._require()
        dt = max(int(t_ns) - t0, 0) * _NS
        fx, fy, fh = self._pairs
        return Pose(
            t_ns=max(t0, int(t_ns)),
            x_mm=fx.a + dt * fx.b,
            y_mm=fy.a + dt * fy.b,
            heading_rad=wrap_angle(fh.a + dt * fh.b),
            vx_mm_s=fx.b,
            vy_mm_s=fy.b,
            turn_rate_rad_s=fh.b,
        )

    def pose(self) -> Pose:
        """Current estimate as a hal.Pose. RT-safe."""
        t = self._require()
        fx, fy, fh = self._pairs
        return Pose(t, fx.a, fy.a, wrap_angle(fh.a), fx.b, fy.b, fh.b)

    # ---- inspection (not RT-safe: each builds a new array) ---------------------------------
    @property
    def x(self) -> np.ndarray:
        """The state x (6,), order [x, y, vx, vy, heading, turn_rate]."""
        x = np.empty(6)
        for (i, j), f in zip(_PAIRS, self._pairs, strict=True):
            x[i], x[j] = f.a, f.b
        return x

    @property
    def P(self) -> np.ndarray:  # noqa: N802 (the textbook's name)
        """The covariance P (6 x 6), state order as x."""
        p = np.zeros((6, 6))
        for (i, j), f in zip(_PAIRS, self._pairs, strict=True):
            p[i, i], p[i, j], p[j, i], p[j, j] = f.paa, f.pab, f.pab, f.pbb
        return p

    @property
    def covariance(self) -> np.ndarray:
        """P (6 x 6), state order [x, y, vx, vy, heading, turn_rate]."""
        return self.P

    def F(self, dt_s: float) -> np.ndarray:  # noqa: N802
        """The transition F(dt) (6 x 6)."""
        return transition(dt_s)

    def Q(self, dt_s: float) -> np.ndarray:  # noqa: N802
        """The process noise Q(dt) (6 x 6)."""
        p = self.params
        return process_noise(dt_s, p.accel_noise_mm_s2**2, p.turn_accel_noise_rad_s2**2)

    @property
    def innovation(self) -> np.ndarray:
        """y = z - H x of the last update, [x_mm, y_mm, heading_rad] (0 where nothing was
        measured: a lost frame, a frame without heading, a predict)."""
        return np.array([f.y for f in self._pairs])

    @property
    def innovation_var(self) -> np.ndarray:
        """diag(S) = diag(H P H' + R) of the last update (0 where nothing was measured)."""
        return np.array([f.s for f in self._pairs])
