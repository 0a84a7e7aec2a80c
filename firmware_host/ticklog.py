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
    "box_u_px": "px", "box_v_px": "px", "box_w_px": "px", "box_h_px": "px",
}  # fmt: skip
TICK_COLUMNS: tuple[str, ...] = tuple(TICK_UNITS)

# timing.csv: wall-clock figures per tick (not deterministic). start_late: tick start after
# its deadline; stages: wall time of each; tick_cpu: the loop thread's CPU time in the tick
# (far below tick: the OS ran something else meanwhile); page_faults, ctx_switches: the loop
# thread's page faults (minor + major) and context switches (voluntary + involuntary) in the
# tick; runq_wait: how long the loop thread was runnable but not running (the OS gave its CPU
# to another) from the start of its wait for the deadline to the end of the tick (NaN: on the
# virtual clock, or a kernel that does not say); latency: newest frame's capture -> the moment
# its command takes effect at the coils; slack: next deadline - end of the tick (< 0:
# overran); skipped: periods skipped after it; housekeeping: gc or log writing done in its
# slack.
TIMING_UNITS: dict[str, str] = {
    "tick": "-", "t_ns": "ns", "start_late_us": "us", "camera_us": "us", "track_us": "us",
    "estimate_us": "us", "control_us": "us", "actuate_us": "us", "tick_us": "us",
    "tick_cpu_us": "us", "page_faults": "-", "ctx_switches": "-", "runq_wait_us": "us",
    "latency_us": "us", "slack_us": "us", "skipped": "-", "housekeeping_us": "us",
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


# The ring: 4096 records of N_FIELDS float64 (53: 1.7 MB) whatever the run's duration (20 s
# at 200 Hz).
RING_ROWS = 4096
# When the ring is full because spill() has had no slack to run (4096 ticks without one: the
# loop is overrunning every deadline), new_record() writes the oldest RING_ROWS // 8 rows
# itself, in the tick: memory stays bounded and the tick pays ~ms once per 512 ticks.
FORCED_SPILL_ROWS = RING_ROWS // 8
READ_CHUNK_ROWS = 16384  # rows per chunk when the log is read back (7 MB)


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
        if name not in self.index:
            raise KeyError(name)
        return self._log.col(name)

    def chunks(self, rows: int = READ_CHUNK_ROWS):
        """Every record (all fields, not only this file's) in bounded chunks: TickLog.chunks."""
        return self._log.chunks(rows)

    def rows_lost(self) -> int:
        return self._log.rows_lost()


class TickLog:
    """The run's tick records: the tick fills one row per tick (new_record), the loop writes
    whole rows to the run folder between ticks (spill) and at the end (close).

    Storage: a preallocated ring of RING_ROWS records; memory does not grow with the run.
    spill() hands finished rows to the RunLog (ticks.csv, timing.csv, records.npy and the
    summary's accumulators). A row is written only once the next one exists (the loop may
    still amend the newest row: its slack and housekeeping come after the tick). Rows not yet
    written are lost on SIGKILL: at most the ring's pending rows, which the loop keeps below
    timing.log_chunk_rows + 1 whenever it has slack (README "Safety").

    After the run, col(name) is a view of the ring while the run fits in it, else a column
    of records.npy through a read-only memmap (paged in by the OS, not loaded)."""

    def __init__(self, run_log, *, ring_rows: int = RING_ROWS) -> None:
        self._run_log = run_log  # firmware_host.runlog.RunLog: owns the files
        self._ring = np.full((max(16, ring_rows), N_FIELDS), np.nan)
        self._r = len(self._ring)
        self.n = 0
        self._written = 0  # rows handed to the RunLog (on disk unless its write_error is set)
        self._error: Exception | None = None  # a LogWriteError from a forced spill, to raise
        self._closed = False
        self._mm = None
        self.forced_spills = 0  # spills new_record had to do itself (no slack for a ring)
        self.ticks = TableView(self, TICK_COLUMNS)
        self.timing = TableView(self, TIMING_COLUMNS)

    # ---- the hot path ------------------------------------------------------------------------
    def new_record(self) -> np.ndarray:
        """The next record (all NaN), a row view to fill in place.

        RT-safe: no allocation; if the ring is full (no slack for RING_ROWS ticks), writes
        FORCED_SPILL_ROWS rows first (never raises: a write failure is raised by spill())."""
        if self.n - self._written >= self._r:
            self.forced_spills += 1
            try:
                self._write_to(self._written + min(FORCED_SPILL_ROWS, self._r - 1))
            except Exception as e:  # LogWriteError: the tick must go on; spill() raises it
                self._error = self._error or e
        row = self._ring[self.n % self._r]
        row.fill(np.nan)
        self.n += 1
        return row

    def append_rows(self, rows: np.ndarray) -> None:
        """Append finished records in bulk (k x N_FIELDS: a replay, a tool, a test), writing
        the oldest rows when the ring fills, as new_record does. Not RT-safe."""
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, N_FIELDS)
        i = 0
        while i < len(rows):
            free = self._r - (self.n - self._written)
            if free <= 0:
                self._write_to(self.n)  # every row before them is finished
                continue
            k = min(free, len(rows) - i, self._r - self.n % self._r)
            a = self.n % self._r
            self._ring[a : a + k] = rows[i : i + k]
            self.n += k
            i += k

    def last(self) -> np.ndarray:
        return self._ring[(self.n - 1) % self._r]

    # ---- between ticks and at the end -------------------------------------------------------
    def start(self) -> None:
        """Create the tables and write their headers now, before the first tick, so that no
        file is opened later (optional: the first spill or close() does it otherwise)."""
        self._run_log.write_records(self._ring[:0])

    def pending(self) -> int:
        """Finished rows not yet on disk (the newest row is not finished)."""
        return max(0, self.n - 1 - self._written)

    def spill(self, max_rows: int) -> None:
        """Write up to max_rows finished rows (whole rows). Between ticks only: not RT-safe.

        Raises LogWriteError once if the disk refused rows (the run may go on; the rows still
        reach the summary's accumulators)."""
        self._write_to(min(self.n - 1, self._written + max_rows))
        if self._error is not None:
            e, self._error = self._error, None
            raise e

    def close(self) -> None:
        """Write every row (headers too, if none was written yet). Never raises: a write
        failure is in the RunLog's write_error."""
        try:
            self._write_to(self.n, headers=True)
        except Exception:  # LogWriteError: kept by the RunLog, teardown goes on
            self._error = None
        self._closed = True

    def _write_to(self, end: int, headers: bool = False) -> None:
        if end <= self._written:
            if headers and self._written == 0:
                self._run_log.write_records(self._ring[:0])
            return
        a, b = self._written % self._r, (end - 1) % self._r + 1
        pieces = [self._ring[a:b]] if a < b else [self._ring[a:], self._ring[:b]]
        for rows in pieces:
            self._written += len(rows)  # counted first: a failure must not write them twice
            self._run_log.write_records(rows)

    # ---- reading back --------------------------------------------------------------------------
    def _in_ring(self) -> bool:
        return self.n <= self._r  # row i still in slot i

    def _records(self) -> np.ndarray | None:
        """records.npy as a (rows x N_FIELDS) read-only memmap, or None if not on disk."""
        rl = self._run_log
        k = getattr(rl, "rows_written", 0)
        if not k:
            return None
        if self._mm is None or len(self._mm) < k:
            try:
                mm = np.load(rl.records_path(), mmap_mode="r")
            except (OSError, ValueError):  # not on disk (an injected file), or unreadable
                return None
            self._mm = mm.view(np.float64).reshape(len(mm), N_FIELDS)
        return self._mm[: rl.rows_written]

    def col(self, name: str) -> np.ndarray:
        """Column `name` of every row so far (read-only after the run).

        A view of the ring while the run fits in it; after close(), a column of records.npy
        (memmap). Otherwise (during a long run, or after a write failure) a new array of n
        floats, NaN for rows the disk refused."""
        j = IDX[name]
        if self._in_ring():
            return self._ring[: self.n, j]
        mm = self._records()
        if self._closed and mm is not None and len(mm) == self.n:
            return mm[:, j]
        out = np.full(self.n, np.nan)
        on_disk = len(mm) if mm is not None else 0
        out[:on_disk] = mm[:, j] if mm is not None else out[:0]
        first = max(on_disk, self.n - self._r)  # rows still in the ring
        for i0 in range(first, self.n, READ_CHUNK_ROWS):
            i1 = min(self.n, i0 + READ_CHUNK_ROWS)
            idx = np.arange(i0, i1) % self._r
            out[i0:i1] = self._ring[idx, j]
        return out

    def rows_lost(self) -> int:
        """Rows that are neither on disk nor in the ring (after a write failure)."""
        if self._in_ring():
            return 0
        mm = self._records()
        on_disk = len(mm) if mm is not None else 0
        return max(0, (self.n - self._r) - on_disk)

    def chunks(self, rows: int = READ_CHUNK_ROWS):
        """Every record in order, in chunks of at most `rows` (copies, bounded memory):
        from the ring, or records.npy then the ring. Raises LookupError if rows were lost."""
        if self._in_ring():
            for i0 in range(0, self.n, rows):
                yield self._ring[i0 : min(self.n, i0 + rows)].copy()
            return
        lost = self.rows_lost()
        if lost:
            raise LookupError(f"{lost} rows of the tick log were not written")
        mm = self._records()
        on_disk = len(mm) if mm is not None else 0
        for i0 in range(0, on_disk, rows):
            yield np.array(mm[i0 : min(on_disk, i0 + rows)])
        for i0 in range(on_disk, self.n, rows):
            i1 = min(self.n, i0 + rows)
            yield self._ring[np.arange(i0, i1) % self._r]
