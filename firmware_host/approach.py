"""The approach: from where the swimmer was put down to the path (summary.json "approach").

A lab puts the swimmer down near the path, not on it (sim.start_offset_mm on the simulated
bench). The servo first brings it to the path; the path's own figures (rmsd_mm, heading
error) start at the first tick the swimmer is within the arrival tolerance of the path
(servo.arrival_tolerance_mm, the same "close enough" the follower uses at the path's end).
Before that tick is the approach: its time (the first running tick to that one), the
distance the swimmer swam (along its own track) and how far from the path it started.

A swimmer put down on the path is on it at the first tick: the approach is 0 s, 0 mm, and
the path's figures are those of every running tick, as before the approach was counted.

Fed in order with the running ticks of each chunk of records (firmware_host.summary's
RunAccumulator); keeps a few numbers, never the rows. Not RT-safe (the log's spill).
"""

from __future__ import annotations

import math

import numpy as np


class Approach:
    """The approach of one position source (the simulator's truth, or the estimate)."""

    __slots__ = ("d0_mm", "last_xy", "swum_mm", "t0_ns", "t_reach_ns", "tolerance_mm")

    def __init__(self, tolerance_mm: float) -> None:
        self.tolerance_mm = float(tolerance_mm)
        self.t0_ns: float | None = None  # the first running tick
        self.t_reach_ns: float | None = None  # the first tick within tolerance of the path
        self.d0_mm = math.nan
        self.swum_mm = 0.0
        self.last_xy: tuple[float, float] | None = None

    @property
    def reached(self) -> bool:
        return self.t_reach_ns is not None

    def feed(self, t_ns: np.ndarray, x_mm: np.ndarray, y_mm: np.ndarray, d_mm: np.ndarray):
        """The running ticks of one chunk with a finite position (time, position, distance
        to the path). Returns the index of the first of them on the path (0 once reached
        before this chunk), or None while the swimmer is still approaching."""
        if self.reached:
            return 0
        if not len(t_ns):
            return None
        if self.t0_ns is None:
            self.t0_ns, self.d0_mm = float(t_ns[0]), float(d_mm[0])
        within = np.flatnonzero(d_mm <= self.tolerance_mm)
        k = int(within[0]) if within.size else None
        end = len(t_ns) if k is None else k + 1
        xs, ys = x_mm[:end], y_mm[:end]
        if self.last_xy is not None:  # the step from the previous chunk's last tick
            xs = np.concatenate([[self.last_xy[0]], xs])
            ys = np.concatenate([[self.last_xy[1]], ys])
        self.swum_mm += float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))
        self.last_xy = (float(xs[-1]), float(ys[-1]))
        if k is not None:
            self.t_reach_ns = float(t_ns[k])
        return k

    def figures(self) -> dict:
        """summary.json's "approach": reached, time_s (null if never), distance_mm (swum),
        start_distance_mm (from the path at the first running tick), tolerance_mm."""
        time_s = None
        if self.reached and self.t0_ns is not None:
            time_s = round((self.t_reach_ns - self.t0_ns) / 1e9, 3)
        return {
            "reached": self.reached,
            "time_s": time_s,
            "distance_mm": round(self.swum_mm, 3),
            "start_distance_mm": round(self.d0_mm, 3),
            "tolerance_mm": self.tolerance_mm,
        }
