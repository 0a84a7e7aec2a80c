"""The pose filter on filterpy's KalmanFilter: the reference the loop's estimator is held to.

The same model as tracker.estimator (state [x, y, vx, vy, heading, turn_rate], F, Q, H, R,
wrapped heading residual) on filterpy's 6 x 6 matrices with its Joseph-form update. This was
the loop's estimator until its ~140 us update (1.3 ms p99) went over the estimate budget;
tests/tracker/test_estimator.py checks that tracker.estimator reproduces it, and
tools/bench_hotpath.py times both. Not used by the loop; not RT-safe.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from hal import Measurement, wrap_angle
from tracker.estimator import EstimatorParams, process_noise, transition

_IH = 4


class FilterpyPoseFilter:
    """filterpy KalmanFilter with the pose estimator's model; time in s from the caller."""

    def __init__(self, p: EstimatorParams, x_mm: float, y_mm: float, heading_rad: float) -> None:
        self.p = p
        kf = self.kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.zeros((3, 6))
        kf.H[0, 0] = kf.H[1, 1] = kf.H[2, _IH] = 1.0
        kf.R = np.diag([p.pos_noise_mm**2, p.pos_noise_mm**2, p.heading_noise_rad**2])
        kf.x = np.array([[x_mm], [y_mm], [0.0], [0.0], [wrap_angle(heading_rad)], [0.0]])
        kf.P = np.diag([p.init_pos_sd_mm**2, p.init_pos_sd_mm**2, p.init_vel_sd_mm_s**2,
                        p.init_vel_sd_mm_s**2, p.init_heading_sd_rad**2,
                        p.init_turn_sd_rad_s**2])  # fmt: skip

    def predict(self, dt_total_s: float) -> None:
        """Advance by dt_total_s in steps of at most max_dt_s."""
        p, kf = self.p, self.kf
        remaining = dt_total_s
        while remaining > 0.0:
            dt = min(remaining, p.max_dt_s)
            # x = F x ; P = F P F' + Q
            q = process_noise(dt, p.accel_noise_mm_s2**2, p.turn_accel_noise_rad_s2**2)
            kf.predict(F=transition(dt), Q=q)
            kf.x[_IH, 0] = wrap_angle(float(kf.x[_IH, 0]))
            remaining -= dt

    def update(self, meas: Measurement) -> np.ndarray:
        """Correct with meas (already predicted to its time); the innovation y (3,)."""
        kf = self.kf
        if meas.lost:
            return np.zeros(3)
        if meas.heading_rad is None:
            kf.update(np.array([[meas.x_mm], [meas.y_mm]]), R=kf.R[:2, :2], H=kf.H[:2])
            y = np.array([kf.y[0, 0], kf.y[1, 0], 0.0])
        else:
            # move z's heading next to the state's so that y = z - Hx is the wrapped residual
            h = float(kf.x[_IH, 0])
            zh = h + wrap_angle(meas.heading_rad - h)
            kf.update(np.array([[meas.x_mm], [meas.y_mm], [zh]]))
            y = kf.y[:, 0].copy()
        kf.x[_IH, 0] = wrap_angle(float(kf.x[_IH, 0]))
        return y
