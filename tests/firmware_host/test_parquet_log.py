"""The tick log as Parquet (run --format parquet|both): the same columns, names and units as
the CSV, row groups written as the ring spills, a full disk, pyarrow missing."""

from __future__ import annotations

import json
import sys

import numpy as np
import pyarrow.parquet as pq  # the dev extra installs it: make test writes Parquet
import pytest

from firmware_host import run_options
from firmware_host.cli import _parser, main
from firmware_host.parquet_log import INSTALL_HINT, ROW_GROUP_ROWS, ParquetTables
from firmware_host.runlog import LogWriteError, RunLog
from firmware_host.ticklog import (
    IDX,
    INT_COLUMNS,
    PHASE_NAMES,
    STATE_NAMES,
    TICK_COLUMNS,
    TIMING_COLUMNS,
    UNITS,
    TickLog,
)

from .test_runlog import Disk, records, reference_csv


def write_log(tmp_path, rows, tables, opener=None, chunk=32):
    """rows through a TickLog as a run writes them: spilled in chunks between ticks."""
    log = RunLog(tmp_path, lambda: 0, tables=tables, opener=opener)
    tl = TickLog(log, ring_rows=256)
    tl.start()
    errors, seen_groups = [], []
    for row in rows:
        tl.new_record()[:] = row
        if tl.pending() >= chunk:
            try:
                tl.spill(chunk)
            except LogWriteError as e:
                errors.append(e)
            if log._parquet is not None:
                seen_groups.append(log._parquet.row_groups)
    tl.close()
    log.close()
    return log, errors, seen_groups


def expected(rows: np.ndarray, c: str) -> list:
    v = rows[:, IDX[c]]
    if c == "state":
        return [None if x != x else STATE_NAMES[int(x)] for x in v]
    if c == "phase":
        return [None if x != x else PHASE_NAMES[int(x)] for x in v]
    if c in INT_COLUMNS:
        return [None if x != x else int(x) for x in v]
    return [None if x != x else float(x) for x in v]


def test_parquet_holds_every_row_with_the_csv_names_units_and_values(tmp_path):
    rows = records(2 * ROW_GROUP_ROWS + 300)
    (tmp_path / "both").mkdir()
    (tmp_path / "csv").mkdir()
    log, errors, groups = write_log(tmp_path / "both", rows, ("csv", "parquet"))
    write_log(tmp_path / "csv", rows, ("csv",))
    assert errors == [] and log.write_error is None
    for name in ("ticks.csv", "timing.csv"):  # the CSV stays the same record, byte for byte
        assert (tmp_path / "both" / name).read_bytes() == (tmp_path / "csv" / name).read_bytes()
    assert (tmp_path / "both" / "ticks.csv").read_bytes() == reference_csv(
        TICK_COLUMNS, rows[:, [IDX[c] for c in TICK_COLUMNS]]
    )
    for name, cols in (("ticks.parquet", TICK_COLUMNS), ("timing.parquet", TIMING_COLUMNS)):
        f = pq.ParquetFile(tmp_path / "both" / name)
        assert f.metadata.num_rows == len(rows)
        assert f.metadata.num_row_groups == 3  # 1024 + 1024 + the last 300 at close
        table = f.read()
        assert tuple(table.column_names) == cols
        units = json.loads(table.schema.metadata[b"units"])
        assert units == {c: UNITS[c] for c in cols}  # ticklog's units, in the CSV's order
        assert list(units) == list(cols)
        for c in cols:
            assert table.schema.field(c).metadata[b"unit"].decode() == units[c]
            assert table.column(c).to_pylist() == expected(rows, c), (name, c)
    # row groups went to disk as the ring spilled, not all at the end
    assert groups[ROW_GROUP_ROWS // 32] >= 1 and groups[-1] == 2


def test_parquet_only_writes_no_csv_but_keeps_records_npy(tmp_path):
    rows = records(100)
    write_log(tmp_path, rows, ("parquet",))
    assert not (tmp_path / "ticks.csv").exists() and not (tmp_path / "timing.csv").exists()
    np.testing.assert_array_equal(np.load(tmp_path / "records.npy")["tick"], rows[:, 0])
    assert pq.read_table(tmp_path / "ticks.parquet").column("tick").to_pylist() == list(range(100))


def test_a_full_disk_removes_the_unfinished_parquet_files_and_says_so(tmp_path):
    rows = records(3 * ROW_GROUP_ROWS)
    log, errors, _ = write_log(tmp_path, rows, ("csv", "parquet"), opener=Disk(700_000).open)
    assert len(errors) == 1 and "disk full" in str(log.write_error)
    assert not (tmp_path / "ticks.parquet").exists()
    assert not (tmp_path / "timing.parquet").exists()
    events = (tmp_path / "events.log").read_text()
    assert "ticks.parquet and timing.parquet removed" in events
    k = log.rows_written  # the CSV still ends on a whole row
    assert (tmp_path / "ticks.csv").read_bytes() == reference_csv(
        TICK_COLUMNS, rows[:k, [IDX[c] for c in TICK_COLUMNS]]
    )


def test_without_pyarrow_format_parquet_is_bad_input_saying_what_to_install(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[parquet\]'"):
        ParquetTables(tmp_path, open)
    out = tmp_path / "runs"
    code = main(["run", "--config", "configs/sim.toml", "--path", "O", "--out", str(out)]
                + ["--format", "parquet"])  # fmt: skip
    err = capsys.readouterr().err.strip()
    bad_input = "exit 2: bad input (nothing started)"  # the final line in words
    assert code == 2 and err == f"firmware_host: {bad_input}: {INSTALL_HINT}"
    assert not out.exists()
    args = _parser().parse_args(["run", "--config", "x", "--path", "O"])
    assert run_options.run_options(args).tables == ("csv",)  # the default needs no pyarrow
