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

# Index of each field in a record row (a 1-D float64 view): rec[IDX["b_gauss"]] = ...
IDX: dict[str, int] = {name: i for i, name in enumerate(RECORD_FIELDS)}
N_FIELDS = len(RECORD_FIELDS)


class TableView:
    """One file's columns (ticks.csv or timing.csv) of a TickLog, read after or during the run:
    `.columns`, `.n` and `.col(name)` as the summary, the plots and the tools read them."""

    def __init__(self, log: TickLog, columns: tuple[str, ...]) -> None:
        self._log = log
        self.columns = columns
        self.index = {c: i for i, c in enumerate(columns)}

    @property
    def n(self) -> int:
        return self._log.n

    def col(self, name: str) -> np.ndarray:
        return self._log.col(name)


class TickLog:
    """The run's tick records: the tick fills one row per tick (new_record), the loop writes
    whole rows to ticks.csv / timing.csv between ticks (spill) and at the end (close).

    Storage today: one float64 array of rows, grown by doubling (issue 11 bounds it). A row is
    written to disk only once the next one exists (the loop may still amend the newest row:
    its slack and housekeeping come after the tick)."""

    def __init__(self, run_log, rows_hint: int = 1024) -> None:
        self._run_log = run_log  # firmware_host.runlog.RunLog: owns the files
        self.data = np.full((max(2, rows_hint), N_FIELDS), np.nan)
        self.n = 0
        self._written = 0
        self.ticks = TableView(self, TICK_COLUMNS)
        self.timing = TableView(self, TIMING_COLUMNS)

    def new_record(self) -> np.ndarray:
        """The next record (all NaN), a row view to fill in place. RT-safe (grows rarely)."""
        if self.n >= len(self.data):
            self.data = np.concatenate([self.data, np.full_like(self.data, np.nan)])
        row = self.data[self.n]
        self.n += 1
        return row

    def last(self) -> np.ndarray:
        return self.data[self.n - 1]

    def col(self, name: str) -> np.ndarray:
        return self.data[: self.n, IDX[name]]

    def pending(self) -> int:
        """Finished rows not yet on disk (the newest row is not finished)."""
        return max(0, self.n - 1 - self._written)

    def spill(self, max_rows: int) -> None:
        """Write up to max_rows finished rows to ticks.csv and timing.csv. Between ticks only."""
        end = min(self.n - 1, self._written + max_rows)
        self._write_to(end)

    def close(self) -> None:
        """Write every row (headers too, if none was written yet)."""
        self._write_to(self.n)

    def _write_to(self, end: int) -> None:
        if end < self._written:
            return
        rows = self.data[self._written : end]
        self._run_log.write_rows("ticks.csv", TICK_COLUMNS, rows[:, [IDX[c] for c in TICK_COLUMNS]])
        self._run_log.write_rows(
            "timing.csv", TIMING_COLUMNS, rows[:, [IDX[c] for c in TIMING_COLUMNS]]
        )
        self._written = end
