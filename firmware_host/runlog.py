"""The run folder of DESIGN.md: runs/<UTC stamp>-<name>/ with config.toml, ticks.csv,
timing.csv, records.npy, events.log, summary.json and plots (with `tables` including
"parquet": ticks.parquet and timing.parquet too, firmware_host.parquet_log; without "csv": no
CSV files).

Rows are kept in memory on the hot path (firmware_host.ticklog's ring) and written here in
chunks between ticks, so a tick never formats text or touches the disk. ticks.csv is
deterministic (fixed decimals, sim time only); timing.csv holds wall-clock latencies and is
not. records.npy holds the same rows as binary records (RECORD_DTYPE, the tick columns and
the timing columns in one row): what the tools and the summary read back after the run, in
bounded chunks through a memmap, without parsing text. Its header is rewritten after every
chunk, so after a SIGKILL it still names exactly the rows on disk.

Nothing lost, nothing partial: a chunk is written to the three tables as whole rows or not at
all. On a write failure (disk full, EIO) every table is cut back to the end of the last
chunk that reached all of them, the tables are closed, one LogWriteError is kept in
`write_error` (and raised once, to the caller of write_records), and the readers (the
summary's accumulators) go on receiving every later chunk.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
import re
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from firmware_host.csvrows import format_rows, header
from firmware_host.ticklog import (
    IDX,
    PHASE_NAMES,
    RECORD_DTYPE,
    STATE_NAMES,
    TICK_COLUMNS,
    TIMING_COLUMNS,
)

__all__ = ["LogWriteError", "RunDirError", "RunLog", "TickTable", "make_run_dir", "run_name"]
__all__ += ["PHASE_NAMES", "STATE_NAMES"]  # re-exported: summary and tests read them here

RECORDS_FILE = "records.npy"
# ticks.csv's columns are the record's first fields: a slice, i.e. a view of the rows (the
# timing columns are not contiguous: those are gathered)
_TICK_IDX = slice(0, len(TICK_COLUMNS))
assert [IDX[c] for c in TICK_COLUMNS] == list(range(len(TICK_COLUMNS)))
_TIMING_IDX = [IDX[c] for c in TIMING_COLUMNS]
_UNSAFE = re.compile(r"[^A-Za-z0-9._+=-]")  # everything else (/, \, NUL, quotes, spaces) -> _


class RunDirError(Exception):
    """The run folder cannot be made: one line for the operator, no traceback."""


class LogWriteError(Exception):
    """A table could not be written (disk full, I/O error); the tables end on a whole row."""


def _reason(e: OSError) -> str:
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        return "disk full"
    text = os.strerror(e.errno) if e.errno else str(e)
    return text[:1].lower() + text[1:]


def run_name(name: str) -> str:
    """The run name as it may appear in a folder name: sanitised, never a path.

    Every character outside [A-Za-z0-9._+=-] (so `/`, `\\`, NUL, quotes, spaces, control
    characters) becomes `_`, and leading dots are dropped, so `../../x` becomes `_.._x` and
    a run folder is always a direct child of `--out`. Raises RunDirError if nothing is left."""
    clean = _UNSAFE.sub("_", name).lstrip(".")
    if not clean.strip("_"):
        raise RunDirError(f"run name {name!r} has no usable character (letters, digits, ._+=-)")
    return clean[:120]  # a file name is at most 255 bytes; the stamp and suffix need room


def make_run_dir(out_root: str | Path, name: str, now: _dt.datetime | None = None) -> Path:
    """Create runs/<UTC stamp>-<name>/ inside out_root (made if missing).

    Raises RunDirError with one line ("--out runs/x is a file", "cannot create run folder in
    /ro: read-only file system") instead of an OSError traceback."""
    now = now or _dt.datetime.now(_dt.UTC)
    root = Path(out_root)
    if root.exists() and not root.is_dir():
        raise RunDirError(f"--out {root} is a file, not a folder")
    stamp = now.strftime("%Y%m%dT%H%M%SZ")
    base = root / f"{stamp}-{run_name(name)}"
    path, n = base, 1
    try:
        root.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                path.mkdir()
                break
            except FileExistsError:
                n += 1
                path = base.with_name(f"{base.name}-{n}")
    except NotADirectoryError:
        raise RunDirError(f"--out {root}: a part of it is a file, not a folder") from None
    except OSError as e:
        raise RunDirError(f"cannot create run folder in {root}: {_reason(e)}") from None
    # belt and braces: the sanitised name cannot leave out_root, and this says so if it did
    if path.resolve().parent != root.resolve():
        raise RunDirError(f"run folder {path} would not be inside --out {root}")
    return path


class TickTable:
    """Preallocated per-tick rows of named columns (the loop's tables before the TickLog).

    Text columns (state, phase) are stored as indices into STATE_NAMES / PHASE_NAMES."""

    def __init__(self, columns: tuple[str, ...], max_rows: int) -> None:
        self.columns = columns
        self.index = {c: i for i, c in enumerate(columns)}
        self.data = np.full((max_rows, len(columns)), np.nan)
        self.n = 0

    def new_row(self) -> np.ndarray:
        """The next row (all NaN), to be filled in place. RT-safe."""
        if self.n >= len(self.data):  # grow rarely, by doubling
            self.data = np.concatenate([self.data, np.full_like(self.data, np.nan)])
        row = self.data[self.n]
        self.n += 1
        return row

    def col(self, name: str) -> np.ndarray:
        return self.data[: self.n, self.index[name]]


_NPY_DICT = f"{{'descr': {np.lib.format.dtype_to_descr(RECORD_DTYPE)!r}, 'fortran_order': False, "
# room for 10^15 rows (never reached), the whole header a multiple of 64 bytes
_NPY_LEN = -(-(10 + len(_NPY_DICT) + len("'shape': (1000000000000000,), }") + 1) // 64) * 64


def _npy_header(rows: int) -> bytes:
    """A .npy v1.0 header for `rows` records, padded to a fixed length so that it can be
    rewritten in place as the file grows (the format allows trailing spaces)."""
    body = (_NPY_DICT + f"'shape': ({rows},), }}").encode("latin1")
    body = body.ljust(_NPY_LEN - 10 - 1) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body


class _File:
    """One table file written with unbuffered whole writes; `good` is the byte offset after
    the last whole chunk."""

    def __init__(self, f: BinaryIO, path: Path) -> None:
        self.f, self.path, self.good = f, path, 0

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:  # a raw write may take part of the data (a nearly full disk)
            k = self.f.write(view)
            if not k:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            view = view[k:]

    def cut(self) -> None:
        """Back to the end of the last whole chunk; never raises (already failing)."""
        try:
            self.f.truncate(self.good)
        except (OSError, ValueError):
            pass

    def close(self) -> None:
        try:
            self.f.close()
        except OSError:
            pass


def _open_raw(path: Path) -> BinaryIO:
    return open(path, "wb", buffering=0)  # noqa: SIM115 (kept open for the run)


class RunLog:
    """Owns the open files of one run. event() is flushed at once; the tables are written
    in whole-row chunks by write_records() (or write_rows()) between ticks or at the end.

    `opener(path) -> binary file` is injectable (the tests give a file that fills up)."""

    def __init__(
        self,
        run_dir: Path,
        now_ns: Callable[[], int],
        *,
        opener: Callable[[Path], BinaryIO] | None = None,
        tables: tuple[str, ...] = ("csv",),
    ) -> None:
        self.dir = Path(run_dir)
        self._now_ns = now_ns
        self._open = opener or _open_raw
        bad = set(tables) - {"csv", "parquet"}
        if bad:
            raise ValueError(f"tick log tables {sorted(bad)}: expected csv and/or parquet")
        # ticks.csv and timing.csv, or not (records.npy is always written: the tools and the
        # summary read it back); Parquet beside them (firmware_host.parquet_log)
        self._names = (*(("ticks.csv", "timing.csv") if "csv" in tables else ()), RECORDS_FILE)
        self._parquet = None
        if "parquet" in tables:
            from firmware_host.parquet_log import ParquetTables

            self._parquet = ParquetTables(self.dir, self._open)
        self._files: dict[str, _File] = {}
        self._readers: list[Callable[[np.ndarray], None]] = []
        self.rows_written = 0  # records on disk (whole rows in every table)
        self.write_error: LogWriteError | None = None
        self.unwritten_events: deque[str] = deque(maxlen=200)  # events.log lines it refused
        self._events = None
        try:
            self._events = open(self.dir / "events.log", "w")  # noqa: SIM115
        except OSError as e:
            self.unwritten_events.append(f"events.log: {_reason(e)}")

    # ---- events ---------------------------------------------------------------------------
    def event(self, message: str) -> None:
        """One line in events.log, stamped with loop time; flushed at once (faults matter).
        Never raises: a line the disk refuses is kept in `unwritten_events` (the last 200)."""
        line = f"{self._now_ns()} {message}\n"
        if self._events is not None:
            try:
                self._events.write(line)
                self._events.flush()
                return
            except OSError:
                pass
        self.unwritten_events.append(line.rstrip("\n"))

    # ---- the tables --------------------------------------------------------------------------
    def add_reader(self, reader: Callable[[np.ndarray], None]) -> None:
        """reader(rows) receives every chunk of records passed to write_records, in order,
        once, whether or not the tables could be written (the summary's accumulators)."""
        self._readers.append(reader)

    @property
    def records_complete(self) -> bool:
        """Every record given to write_records is in records.npy."""
        return self.write_error is None

    def records_path(self) -> Path:
        return self.dir / RECORDS_FILE

    def write_records(self, rows: np.ndarray) -> None:
        """Append records (k x N_FIELDS float64, RECORD_FIELDS order) to ticks.csv, timing.csv
        and records.npy as whole rows (headers on first use, also when k == 0).

        Not RT-safe: between ticks. Raises LogWriteError once, on the first failure; later
        calls only feed the readers."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if len(rows):
            for reader in list(self._readers):
                try:
                    reader(rows)
                except Exception as e:  # a reader's bug must not cost the log its rows
                    self._readers.remove(reader)
                    self.event(f"log: reader {reader!r} dropped: {type(e).__name__}: {e}")
        if self.write_error is not None:
            return
        names = self._names
        current = names[0]
        try:
            for name in names:
                current = name
                self._ensure(name)
            if self._parquet is not None:
                current = "ticks.parquet"
                self._parquet.open()
            chunks = tuple(self._chunk(name, rows) for name in names)
            for name, data in zip(names, chunks, strict=True):
                current = name
                self._files[name].write(data)
            current = RECORDS_FILE
            f = self._files[RECORDS_FILE].f
            f.seek(0)  # the header names the rows on disk, also after a SIGKILL
            f.write(_npy_header(self.rows_written + len(rows)))
            f.seek(0, os.SEEK_END)
            if self._parquet is not None and len(rows):
                current = "ticks.parquet"
                self._parquet.append(rows)
        except OSError as e:
            self._fail(e, current, names)
            raise self._raise_once() from None
        for name, data in zip(names, chunks, strict=True):
            self._files[name].good += len(data)
        self.rows_written += len(rows)

    @staticmethod
    def _chunk(name: str, rows: np.ndarray) -> bytes | np.ndarray:
        if name == "ticks.csv":
            return format_rows(TICK_COLUMNS, rows[:, _TICK_IDX])
        if name == "timing.csv":
            return format_rows(TIMING_COLUMNS, rows[:, _TIMING_IDX])
        # records.npy: the rows' own bytes (C-contiguous), a view, not a copy of them
        return rows.reshape(-1).view(np.uint8)

    def _ensure(self, name: str, head: bytes | None = None) -> None:
        if name in self._files:
            return
        if head is None:
            head = {
                "ticks.csv": header(TICK_COLUMNS),
                "timing.csv": header(TIMING_COLUMNS),
                RECORDS_FILE: _npy_header(0),
            }[name]
        file = _File(self._open(self.dir / name), self.dir / name)
        self._files[name] = file
        file.write(head)
        file.good = len(head)

    def _fail(self, e: OSError, name: str, names: tuple[str, ...]) -> None:
        rows = self.rows_written
        self.write_error = LogWriteError(
            f"{_reason(e)} writing {self.dir / name} after {rows} rows; the tables end on "
            "that whole row and are no longer written"
        )
        for n in names:
            file = self._files.get(n)
            if file is None:
                continue
            file.cut()
            if n == RECORDS_FILE:  # the header back to the rows kept
                try:
                    file.f.seek(0)
                    file.f.write(_npy_header(self.rows_written))
                except (OSError, ValueError):
                    pass
        for file in self._files.values():
            file.close()
        self.event(f"log: {self.write_error}")
        if self._parquet is not None:
            self._parquet.abandon()
            self.event("log: ticks.parquet and timing.parquet removed (unreadable without end)")

    def _raise_once(self) -> LogWriteError:
        return self.write_error  # type: ignore[return-value]

    # ---- the rest of the folder ---------------------------------------------------------------
    def write_config(self, text: str) -> None:
        try:
            (self.dir / "config.toml").write_text(text)
        except OSError as e:
            raise LogWriteError(f"{_reason(e)} writing {self.dir / 'config.toml'}") from None

    def write_summary(self, summary: dict) -> None:
        clean = _no_nan(summary)  # NaN is not JSON: a figure that was not measured is null
        (self.dir / "summary.json").write_text(json.dumps(clean, indent=2) + "\n")

    def try_write_summary(self, summary: dict) -> bool:
        """write_summary, but False instead of an exception (the caller then prints it)."""
        try:
            self.write_summary(summary)
            return True
        except OSError:
            try:  # no half-written summary.json left behind
                (self.dir / "summary.json").unlink(missing_ok=True)
            except OSError:
                pass
            return False

    def close(self) -> None:
        """Close every file (Parquet: its last row group and footer); never raises (teardown
        must finish): a Parquet file that cannot be finished is removed and said so."""
        if self._parquet is not None and self.write_error is None:
            try:
                self._parquet.close()
            except OSError as e:
                self._parquet.abandon()
                self.event(f"log: {_reason(e)} finishing the Parquet files; removed")
        for file in self._files.values():
            file.close()
        if self._events is not None:
            try:
                self._events.close()
            except OSError:
                pass
            self._events = None


def _no_nan(v):
    if isinstance(v, dict):
        return {k: _no_nan(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_no_nan(x) for x in v]
    if isinstance(v, float) and v != v:
        return None
    return v
