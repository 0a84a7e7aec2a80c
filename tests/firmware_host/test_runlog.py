"""The run folder: whole rows only, a disk that fills up, folders that cannot be made, names
that try to leave --out, and the CSV bytes of the fast formatter."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest

from firmware_host import runlog
from firmware_host.csvrows import cell, format_rows
from firmware_host.runlog import LogWriteError, RunDirError, RunLog, make_run_dir, run_name
from firmware_host.ticklog import (
    IDX,
    N_FIELDS,
    PHASE_NAMES,
    STATE_NAMES,
    TICK_COLUMNS,
    TIMING_COLUMNS,
    TickLog,
)


def records(n: int, seed: int = 3) -> np.ndarray:
    """Seeded records with every kind of cell: NaN, -0.0, big integers, names."""
    rng = np.random.default_rng(seed)
    r = rng.normal(0.0, 300.0, (n, N_FIELDS)) * rng.choice([1.0, 1e-5, 1e5, 0.0], (n, N_FIELDS))
    r[rng.random(r.shape) < 0.15] = np.nan
    r[rng.random(r.shape) < 0.03] = -0.0
    r[:, IDX["tick"]] = np.arange(n)
    r[:, IDX["t_ns"]] = 1_700_000_000_000_000 + 5_000_000 * np.arange(n)
    r[:, IDX["state"]] = rng.integers(0, len(STATE_NAMES), n)
    r[:, IDX["phase"]] = rng.integers(0, len(PHASE_NAMES), n)
    r[rng.random(n) < 0.1, IDX["phase"]] = np.nan
    return r


def reference_csv(names: tuple[str, ...], rows: np.ndarray) -> bytes:
    lines = [",".join(names)] + [
        ",".join(cell(c, v) for c, v in zip(names, row, strict=True)) for row in rows.tolist()
    ]
    return ("\n".join(lines) + "\n").encode()


def test_fast_formatter_gives_the_bytes_of_the_per_cell_rule():
    rows = records(3000)
    for names in (TICK_COLUMNS, TIMING_COLUMNS):
        sub = rows[:, [IDX[c] for c in names]]
        assert format_rows(names, sub) == reference_csv(names, sub).split(b"\n", 1)[1]


class Disk:
    """A disk with `free` bytes left: a write takes what fits, then ENOSPC (or `err`)."""

    def __init__(self, free: int, err: int = errno.ENOSPC) -> None:
        self.free, self.err = free, err

    def open(self, path: Path):
        disk = self

        class Full:
            def __init__(self) -> None:
                self.f = open(path, "wb", buffering=0)  # noqa: SIM115

            def write(self, b) -> int:
                if disk.free <= 0:
                    raise OSError(disk.err, os.strerror(disk.err))
                k = min(len(b), disk.free)
                disk.free -= k
                return self.f.write(bytes(b[:k]))

            def __getattr__(self, name):  # seek, truncate, close
                return getattr(self.f, name)

        return Full()


def run_log_rows(tmp_path: Path, disk: Disk | None, rows: np.ndarray, chunk: int = 32):
    log = RunLog(tmp_path, lambda: 0, opener=disk.open if disk else None)
    seen = []
    log.add_reader(lambda r: seen.append(r.copy()))
    tl = TickLog(log, ring_rows=256)
    errors = []
    for row in rows:
        tl.new_record()[:] = row
        if tl.pending() >= chunk:
            try:
                tl.spill(chunk)
            except LogWriteError as e:
                errors.append(e)
    tl.close()
    log.close()
    return log, tl, errors, np.concatenate(seen)


@pytest.mark.parametrize("free", [0, 100, 5_000, 40_000, 150_000, 400_000])
def test_disk_full_leaves_whole_rows_and_one_error_and_the_summary_still_sees_every_row(
    tmp_path, free
):
    rows = records(1200)
    log, tl, errors, seen = run_log_rows(tmp_path, Disk(free), rows)
    assert len(errors) <= 1  # raised once, at the spill that hit the full disk
    assert log.write_error is not None
    msg = str(log.write_error)
    assert msg.startswith("disk full writing ") and f"after {log.rows_written} rows" in msg
    k = log.rows_written
    assert k < len(rows)
    # every table ends on the same whole row
    for name, names in (("ticks.csv", TICK_COLUMNS), ("timing.csv", TIMING_COLUMNS)):
        p = tmp_path / name
        if not p.exists():
            continue
        data = p.read_bytes()
        sub = rows[:k, [IDX[c] for c in names]]
        want = reference_csv(names, sub)
        assert data in (want, b"")  # nothing at all if even the header did not fit
    npy = tmp_path / "records.npy"
    if npy.exists() and npy.stat().st_size:
        got = np.load(npy).view(np.float64).reshape(-1, N_FIELDS)
        assert got.shape[0] == k
        np.testing.assert_array_equal(got, rows[:k])
    # the readers (the summary) saw every row, in order, once
    np.testing.assert_array_equal(seen, rows)
    assert "disk full" in (tmp_path / "events.log").read_text()
    assert tl.n == len(rows)


def test_an_io_error_is_named_as_such(tmp_path):
    log, _, errors, _ = run_log_rows(tmp_path, Disk(30_000, errno.EIO), records(400))
    assert "input/output error writing" in str(log.write_error)
    assert errors == [log.write_error]


def test_without_a_failure_the_tables_hold_every_row(tmp_path):
    rows = records(1000)
    log, tl, errors, _ = run_log_rows(tmp_path, None, rows)
    assert errors == [] and log.write_error is None and log.rows_written == 1000
    assert (tmp_path / "ticks.csv").read_bytes() == reference_csv(
        TICK_COLUMNS, rows[:, [IDX[c] for c in TICK_COLUMNS]]
    )
    np.testing.assert_array_equal(
        np.load(tmp_path / "records.npy")["b_gauss"], rows[:, IDX["b_gauss"]]
    )


def test_summary_json_that_cannot_be_written_gives_false(tmp_path):
    log = RunLog(tmp_path, lambda: 0)
    assert log.try_write_summary({"a": 1.0, "b": float("nan")})
    assert (tmp_path / "summary.json").read_text() == '{\n  "a": 1.0,\n  "b": null\n}\n'
    (tmp_path / "file").write_text("")
    log.dir = tmp_path / "file"  # a folder that is a file: every write fails
    assert log.try_write_summary({"a": 1.0}) is False
    log.close()


def test_an_event_the_disk_refuses_is_kept_not_raised(tmp_path):
    log = RunLog(tmp_path, lambda: 7)
    log._events.close()  # what a failing disk looks like to write(): an exception
    log._events = open(os.devnull)  # noqa: SIM115
    log.event("coils zeroed")
    assert list(log.unwritten_events) == ["7 coils zeroed"]
    log.close()


def test_out_that_is_a_file_is_one_clear_error(tmp_path):
    f = tmp_path / "x"
    f.write_text("")
    with pytest.raises(RunDirError, match=r"^--out .*x is a file, not a folder$"):
        make_run_dir(f, "sim-O")
    with pytest.raises(RunDirError, match="a part of it is a file"):
        make_run_dir(f / "sub", "sim-O")


def test_read_only_out_is_one_clear_error(tmp_path, monkeypatch):
    def refuse(self, *a, **k):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))

    monkeypatch.setattr(runlog.Path, "mkdir", refuse)
    with pytest.raises(RunDirError) as e:
        make_run_dir(tmp_path / "ro", "sim-O")
    assert str(e.value) == f"cannot create run folder in {tmp_path / 'ro'}: read-only file system"


@pytest.mark.parametrize(
    "name", ["../../x", "/etc/passwd", "a/../../b", "x\x00y", "q\"u'o`te", "..", "a\\b", " sp "]
)
def test_a_run_folder_is_always_inside_out(tmp_path, name):
    out = tmp_path / "runs"
    try:
        d = make_run_dir(out, name)
    except RunDirError as e:
        assert "no usable character" in str(e)
        return
    assert d.parent == out and d.is_dir()
    assert not set("/\\\x00\"'` ") & set(d.name)
    assert list(tmp_path.iterdir()) == [out]


def test_run_names_are_sanitised_not_refused_when_something_is_left():
    assert run_name("sim-O") == "sim-O"
    assert run_name("../../x") == "_.._x"
    assert run_name('my "run"') == "my__run_"
    with pytest.raises(RunDirError):
        run_name("..")


def test_two_runs_in_the_same_second_get_two_folders(tmp_path):
    import datetime as dt

    now = dt.datetime(2026, 12, 16, 2, 0, 0, tzinfo=dt.UTC)
    a, b = make_run_dir(tmp_path, "n", now), make_run_dir(tmp_path, "n", now)
    assert a != b and a.name == "20261216T020000Z-n" and b.name == "20261216T020000Z-n-2"


def test_a_plot_that_fails_is_one_line_in_events_log_not_an_exception(tmp_path):
    from types import SimpleNamespace

    from firmware_host import plots

    class BrokenPath:
        name = "broken"

        @property
        def points_mm(self):
            raise ValueError("no points")

    log = RunLog(tmp_path, lambda: 0)
    tl = TickLog(log)
    for row in records(300):
        tl.new_record()[:] = row
    tl.close()
    log.close()
    result = SimpleNamespace(ticks=tl.ticks, timing=tl.timing)
    failed = plots.write_all(result, BrokenPath(), tmp_path, 200.0)
    assert failed == [
        "plot trajectory.png not written: ValueError: no points",
        "plot errors.png not written: ValueError: no points",
    ]
    lines = (tmp_path / "events.log").read_text().splitlines()
    assert lines == [f"plots {f}" for f in failed]
    assert (tmp_path / "timing.png").stat().st_size > 0


def test_a_reader_that_raises_is_dropped_and_the_rows_are_still_written(tmp_path):
    log = RunLog(tmp_path, lambda: 0)
    calls = []

    def bad(rows):
        calls.append(len(rows))
        raise RuntimeError("bug")

    log.add_reader(bad)
    rows = records(100)
    log.write_records(rows[:50])
    log.write_records(rows[50:])
    log.close()
    assert calls == [50] and log.rows_written == 100
    assert "dropped: RuntimeError: bug" in (tmp_path / "events.log").read_text()
