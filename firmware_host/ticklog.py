"""The tick record's schema: one row per tick, every column with its unit.

A tick (firmware_host.tick) fills one record; the tick log (ticks.csv, timing.csv), the
summary, the watchdog and the operator console all read that record and nothing else.

The record is a row of RECORD_DTYPE, a numpy structured dtype of float64 fields (NaN: not
measured this tick). Integer-valued columns (tick, t_ns, frame_seq ...) are stored as float64
too: exact up to 2**53, i.e. 104 days of t_ns. state and phase are indices into STATE_NAMES
and PHASE_NAMES. Being one flat block of floats, a record is copied into the console's
shared-memory ring as it is.
"""

from __future__ import annotations

import numpy as np

STATE_NAMES = ("IDLE", "ARMED", "RUNNING", "SAFE", "STOPPED", "NOT_ZERO")
PHASE_NAMES = ("follow", "turn", "done", "manual", "hold")

# ticks.csv: deterministic (sim time only). name -> unit ("-": a count, an index or a flag)
TICK_UNITS: dict[str, str] = {
    "tick": "-", "t_ns": "ns", "state": "-", "frame_seq": "-", "frame_t_ns": "ns",
    "meas_x_mm": "mm", "meas_y_mm": "mm", "meas_heading_deg": "deg", "track_score": "-",
    "lost": "-",
    "est_x_mm": "mm", "est_y_mm": "mm", "est_heading_deg": "deg",
    "ref_x_mm": "mm", "ref_y_mm": "mm", "ref_heading_deg": "deg", "s_mm": "mm",
    "cross_track_mm": "mm", "heading_err_deg": "deg",
    "phase": "-", "b_gauss": "G", "f_hz": "Hz", "direction_deg": "deg",
    "i_x_amp": "A", "i_y_amp": "A", "i_z_amp": "A",
    "sense_x_amp": "A", "sense_y_amp": "A", "sense_z_amp": "A",
    "true_x_mm": "mm", "true_y_mm": "mm", "true_heading_deg": "deg",
    "frame_true_x_mm": "mm", "frame_true_y_mm": "mm",
}  # fmt: skip
TICK_COLUMNS: tuple[str, ...] = tuple(TICK_UNITS)

# timing.csv: wall-clock figures per tick (not deterministic). start_late: tick start after
# its deadline; stages: wall time of each; tick_cpu: the loop thread's CPU time in the tick
# (far below tick: the OS ran something else meanwhile); page_faults, ctx_switches: the loop
# thread's page faults (minor + major) and context switches (voluntary + involuntary) in the
# tick; latency: newest frame's capture -> the moment its command takes effect at the coils;
# slack: next deadline - end of the tick (< 0: overran); skipped: periods skipped after it;
# housekeeping: gc or log writing done in its slack.
TIMING_UNITS: dict[str, str] = {
    "tick": "-", "t_ns": "ns", "start_late_us": "us", "camera_us": "us", "track_us": "us",
    "estimate_us": "us", "control_us": "us", "actuate_us": "us", "tick_us": "us",
    "tick_cpu_us": "us", "page_faults": "-", "ctx_switches": "-", "latency_us": "us",
    "slack_us": "us", "skipped": "-", "housekeeping_us": "us",
}  # fmt: skip
TIMING_COLUMNS: tuple[str, ...] = tuple(TIMING_UNITS)

STAGES = ("camera", "track", "estimate", "control", "actuate", "tick")
INT_COLUMNS = frozenset({"tick", "t_ns", "frame_seq", "frame_t_ns", "lost"})

# The record: tick columns, then the timing columns not already among them.
RECORD_FIELDS: tuple[str, ...] = TICK_COLUMNS + tuple(
    c for c in TIMING_COLUMNS if c not in TICK_UNITS
)
RECORD_DTYPE = np.dtype([(name, np.float64) for name in RECORD_FIELDS])
UNITS: dict[str, str] = {**TICK_UNITS, **TIMING_UNITS}
