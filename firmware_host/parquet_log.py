"""The tick log as Parquet (`run --format parquet|both`): ticks.parquet and timing.parquet.

The same columns as ticks.csv and timing.csv, in the same order and with the same names;
each column's unit (TICK_UNITS, TIMING_UNITS: "-" for a count, an index or a flag) is in its
field's metadata (`unit`) and all of them in the schema's metadata (`units`, a JSON object
name -> unit), so a reader needs no other file. Types: the integer columns (tick, t_ns,
frame_seq, ...) int64, state and phase their names as strings (as in the CSV), every other
column float64 (state and phase dictionary-encoded: pandas reads them as categoricals); a
cell not measured (NaN in the record, empty in the CSV) is null.

The rows come from the RunLog as the tick log's ring spills (between ticks, never in a tick)
and are gathered in one preallocated block of ROW_GROUP_ROWS records; each full block
becomes one row group, so memory stays bounded whatever the run's length. The file's footer
is written when the run log closes: until then (and after a SIGKILL) the Parquet files are
not readable, and the CSV and records.npy are the record that survives a crash. The CSV
stays the deterministic record; pyarrow is an optional extra (`pip install -e '.[parquet]'`).
"""

from __future__ import annotations

import errno
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from firmware_host.ticklog import (
    IDX,
    INT_COLUMNS,
    N_FIELDS,
    PHASE_NAMES,
    STATE_NAMES,
    TICK_COLUMNS,
    TICK_UNITS,
    TIMING_COLUMNS,
    TIMING_UNITS,
)

# 1024 records a row group (10 s at 100 Hz): encoding both tables takes ~2.0 ms of CPU once
# per group, in one slack slot (~2 us a tick on average); a group has a fixed cost of ~1.5
# ms (per column chunk), so 512 rows took 1.6 ms and 4096 rows 5.3 ms (tools measured on a
# shared 2-core machine, thread CPU time, median)
ROW_GROUP_ROWS = 1024
PARQUET_TABLES: dict[str, tuple[tuple[str, ...], dict[str, str]]] = {
    "ticks.parquet": (TICK_COLUMNS, TICK_UNITS),
    "timing.parquet": (TIMING_COLUMNS, TIMING_UNITS),
}
_NAMES = {"state": STATE_NAMES, "phase": PHASE_NAMES}
INSTALL_HINT = "the Parquet tick log needs pyarrow: pip install -e '.[parquet]'"


def check_pyarrow() -> None:
    """Raise ImportError saying what to install when pyarrow is missing."""
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise ImportError(INSTALL_HINT) from None


def schema(columns: tuple[str, ...], units: dict[str, str]) -> Any:
    """The Parquet schema of one table: names, types, units (module docstring)."""
    import pyarrow as pa

    fields = []
    names = pa.dictionary(pa.int8(), pa.string())
    for c in columns:
        typ = names if c in _NAMES else pa.int64() if c in INT_COLUMNS else pa.float64()
        fields.append(pa.field(c, typ, nullable=True, metadata={"unit": units[c]}))
    meta = {"units": json.dumps({c: units[c] for c in columns}), "source": "swimmer-bench"}
    return pa.schema(fields, metadata=meta)


def columns_of(rows: np.ndarray, columns: tuple[str, ...]) -> list[Any]:
    """Record rows (k x N_FIELDS) as one pyarrow array per column, NaN as null."""
    import pyarrow as pa

    out = []
    for c in columns:
        v = rows[:, IDX[c]]
        nan = np.isnan(v)
        if c in _NAMES:  # the name's index into its table, the table as the dictionary
            idx = pa.array(np.nan_to_num(v, nan=0.0).astype(np.int8), mask=nan)
            out.append(pa.DictionaryArray.from_arrays(idx, pa.array(_NAMES[c], pa.string())))
        elif c in INT_COLUMNS:  # as the CSV prints them: truncated towards zero
            out.append(pa.array(np.trunc(np.nan_to_num(v, nan=0.0)).astype(np.int64), mask=nan))
        else:
            out.append(pa.array(v, type=pa.float64(), mask=nan))
    return out


class _Sink:
    """A raw binary file as pyarrow's output stream. pyarrow writes a row group in a few
    hundred small pieces (page headers, pages): they are gathered here and reach the file
    in one whole write per row group (drain), not a system call each."""

    def __init__(self, f: BinaryIO) -> None:
        self.f, self.pos, self.closed = f, 0, False
        self._buf = bytearray()

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        self._buf += view
        self.pos += len(view)
        return len(view)

    def drain(self) -> None:
        """Everything written so far to the file, as whole writes (a raw write may take
        part of the data). OSError propagates."""
        view = memoryview(self._buf)
        try:
            while view:
                k = self.f.write(view)
                if not k:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view = view[k:]
        finally:
            view.release()
        self._buf.clear()

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.f.close()


class ParquetTables:
    """ticks.parquet and timing.parquet of one run, fed whole records (append) between ticks.

    Not RT-safe: append() copies into the block (microseconds) and, once per ROW_GROUP_ROWS
    records, encodes and writes a row group (about a millisecond). OSError propagates: the
    RunLog then abandons the files (abandon)."""

    def __init__(
        self,
        run_dir: Path,
        opener: Callable[[Path], BinaryIO],
        *,
        row_group_rows: int = ROW_GROUP_ROWS,
    ) -> None:
        check_pyarrow()
        self.dir = Path(run_dir)
        self._open = opener
        self._block = np.empty((max(1, row_group_rows), N_FIELDS))
        self._k = 0
        self._writers: dict[str, Any] = {}
        self._schemas: dict[str, Any] = {}
        self._sinks: list[_Sink] = []
        self.rows_written = 0  # rows in finished row groups
        self.row_groups = 0
        self.abandoned = False

    @property
    def paths(self) -> list[Path]:
        return [self.dir / name for name in PARQUET_TABLES]

    def open(self) -> None:
        """Create the files (their schema) now, before the first tick."""
        if self._writers or self.abandoned:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        for name, (cols, units) in PARQUET_TABLES.items():
            sink = _Sink(self._open(self.dir / name))
            self._sinks.append(sink)
            out = pa.PythonFile(sink, mode="w")
            self._schemas[name] = sch = schema(cols, units)
            # dictionary encoding only where values repeat: tried on every float column it
            # took 10x the time of the whole row group's other work (6.6 ms vs 0.66 ms)
            dict_cols = [c for c in cols if c in _NAMES]
            self._writers[name] = pq.ParquetWriter(out, sch, use_dictionary=dict_cols)
            sink.drain()  # the file's magic number, if the writer wrote it already

    def append(self, rows: np.ndarray) -> None:
        """Whole records in RECORD_FIELDS order; full blocks become row groups."""
        if self.abandoned:
            return
        self.open()
        i = 0
        while i < len(rows):
            k = min(len(rows) - i, len(self._block) - self._k)
            self._block[self._k : self._k + k] = rows[i : i + k]
            self._k += k
            i += k
            if self._k == len(self._block):
                self._write_group()

    def _write_group(self) -> None:
        if self._k == 0:
            return
        import pyarrow as pa

        rows = self._block[: self._k]
        for name, (cols, _) in PARQUET_TABLES.items():
            table = pa.Table.from_arrays(columns_of(rows, cols), schema=self._schemas[name])
            self._writers[name].write_table(table, row_group_size=self._k)
        for sink in self._sinks:
            sink.drain()
        self.rows_written += self._k
        self.row_groups += 1
        self._k = 0

    def close(self) -> None:
        """The last rows as a row group, then the footers. OSError propagates."""
        if self.abandoned:
            return
        self.open()
        try:
            self._write_group()
            for w in self._writers.values():
                w.close()
            for sink in self._sinks:
                sink.drain()  # the footer
        finally:
            for s in self._sinks:
                s.close()

    def abandon(self) -> None:
        """After a write failure: close and remove the files (a Parquet file without its
        footer cannot be read). Never raises."""
        for w in self._writers.values():
            try:
                w.close()
            except Exception:  # the writer may be in any state after a failed write
                pass
        for s in self._sinks:
            try:
                s.close()
            except OSError:
                pass
        for p in self.paths:
            try:
                p.unlink(missing_ok=True)
            except OSError:
                pass
        self._writers, self._sinks, self._k = {}, [], 0
        self.abandoned = True
