"""Line-of-sight guidance with cross-track correction: the desired heading theta_d.

From the closest point s on the path (tangent gamma, signed cross-track error e):

    e_f     = low-pass(e, tau)                     (the tracked centre wobbles side to side at
                                                    the field frequency; theta_d must not)
    theta_d = gamma + atan(-(e_f + e_i) / lookahead)

i.e. the swimmer aims at a point `lookahead` mm ahead on the path's tangent line. e_i is an
integral of e_f (integral LOS, Borhaug, Pavlov & Pettersen 2008): a constant side drift (the
dish's current, the swimmer's own crabbing) would otherwise leave a steady cross-track error
e = lookahead * tan(crab angle). The integral is frozen while |e| >= lookahead (far from the
path plain LOS converges by itself) and clamped to +-integral_limit_mm.

Sign: e > 0 when the swimmer is to the right of the direction of travel as seen in the
image (the side of the normal n = (-sin gamma, cos gamma) in the y-down world frame).
"""

from __future__ import annotations

import math

from hal.messages import wrap_angle
from servo.paths import Path
from servo.pid import PID


def cross_track_mm(path: Path, s_mm: float, x_mm: float, y_mm: float) -> float:
    """Signed offset (mm) of (x, y) from the path's tangent line at s. RT-safe."""
    return cross_track_and_tangent(path, s_mm, x_mm, y_mm)[0]


def cross_track_and_tangent(
    path: Path, s_mm: float, x_mm: float, y_mm: float
) -> tuple[float, float]:
    """(cross-track error mm, tangent gamma rad) at s: one lookup of the path. RT-safe."""
    qx, qy, g = path.pose_at(s_mm)
    # e = (p - q) . n,  n = (-sin gamma, cos gamma)
    return -(x_mm - qx) * math.sin(g) + (y_mm - qy) * math.cos(g), g


def los_heading_rad(tangent_rad: float, cross_track_mm: float, lookahead_mm: float) -> float:
    """theta_d = gamma + atan(-e / lookahead), wrapped to [-pi, pi). RT-safe."""
    return wrap_angle(tangent_rad + math.atan(-cross_track_mm / lookahead_mm))


class LineOfSight:
    """Integral line-of-sight guidance: state is the filtered cross-track error and its
    integral."""

    __slots__ = ("lookahead_mm", "tau_s", "_pi", "_e_f")

    def __init__(
        self,
        lookahead_mm: float,
        ki_per_s: float = 0.0,
        integral_limit_mm: float = 0.0,
        tau_s: float = 0.0,
    ):
        if not (math.isfinite(lookahead_mm) and lookahead_mm > 0.0):
            raise ValueError(f"lookahead_mm = {lookahead_mm!r} must be > 0")
        if not (math.isfinite(tau_s) and tau_s >= 0.0):
            raise ValueError(f"tau_s = {tau_s!r} must be >= 0")
        self.lookahead_mm = float(lookahead_mm)
        self.tau_s = float(tau_s)
        # e_eff = e + e_i: a PI with kp = 1 whose integral is e_i (mm)
        self._pi = PID(1.0, ki_per_s, 0.0, integral_limit=integral_limit_mm)
        self._e_f: float | None = None

    def reset(self, keep_filter: bool = False) -> None:
        """Forget the integral (a new segment's drift is a different one); keep_filter keeps
        the filtered cross-track error, so theta_d stays continuous."""
        self._pi.reset()
        if not keep_filter:
            self._e_f = None

    @property
    def integral_mm(self) -> float:
        return self._pi.integral

    @property
    def filtered_mm(self) -> float:
        """The low-passed cross-track error (0 before the first step)."""
        return 0.0 if self._e_f is None else self._e_f

    def heading_rad(
        self, tangent_rad: float, cross_track_mm: float, dt_s: float, integrate: bool = True
    ) -> float:
        """Desired heading for this step (updates the filter, and the integral unless
        integrate is False). RT-safe."""
        e_f = self._e_f
        if e_f is None:
            e_f = cross_track_mm
        else:
            # first-order low pass: e_f += dt / (tau + dt) * (e - e_f)
            e_f += dt_s / (self.tau_s + dt_s) * (cross_track_mm - e_f)
        self._e_f = e_f
        integrate = integrate and abs(e_f) < self.lookahead_mm
        e_eff = self._pi.update(e_f, dt_s, integrate=integrate)
        return los_heading_rad(tangent_rad, e_eff, self.lookahead_mm)
