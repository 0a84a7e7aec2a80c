"""The tick log: a bounded ring whatever the run's length, whole rows on disk, rows amended
after their tick, no slack at all, SIGKILL, and 10^7 rows under a fixed memory ceiling."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from firmware_host.runlog import RunLog
from firmware_host.ticklog import IDX, N_FIELDS, TICK_COLUMNS, TickLog
from tests.firmware_host.test_runlog import records, reference_csv

ROOT = Path(__file__).resolve().parents[2]


def fill(tl: TickLog, rows: np.ndarray, spill_every: int | None = 32) -> None:
    for row in rows:
        tl.new_record()[:] = row
        if spill_every and tl.pending() >= spill_every:
            tl.spill(spill_every)


def test_the_ring_does_not_grow_and_every_row_reaches_the_disk_in_order(tmp_path):
    rows = records(3000)
    log = RunLog(tmp_path, lambda: 0)
    tl = TickLog(log, ring_rows=256)
    ring = tl._ring
    fill(tl, rows)
    assert tl._ring is ring and ring.shape == (256, N_FIELDS)
    assert tl.pending() <= 32
    tl.close()
    log.close()
    assert tl.forced_spills == 0
    assert (tmp_path / "ticks.csv").read_bytes() == reference_csv(
        TICK_COLUMNS, rows[:, [IDX[c] for c in TICK_COLUMNS]]
    )
    # after the run the columns come from records.npy (a memmap), every row
    col = tl.ticks.col("b_gauss")
    assert isinstance(col.base, np.memmap) or isinstance(col, np.memmap)
    np.testing.assert_array_equal(col, rows[:, IDX["b_gauss"]])
    np.testing.assert_array_equal(tl.timing.col("slack_us"), rows[:, IDX["slack_us"]])
    assert tl.ticks.n == 3000
    np.testing.assert_array_equal(np.concatenate(list(tl.chunks(700))), rows)


def test_a_row_amended_after_its_tick_is_written_amended(tmp_path):
    log = RunLog(tmp_path, lambda: 0)
    tl = TickLog(log, ring_rows=64)
    for i in range(200):
        rec = tl.new_record()
        rec[IDX["tick"]] = i
        tl.last()[IDX["slack_us"]] = 1000.0 + i  # the loop's slack, after the tick
        tl.spill(8)  # never writes the newest row
    tl.close()
    log.close()
    np.testing.assert_array_equal(tl.timing.col("slack_us"), 1000.0 + np.arange(200))


def test_without_slack_the_ring_writes_in_the_tick_and_stays_bounded(tmp_path):
    rows = records(2000)
    log = RunLog(tmp_path, lambda: 0)
    tl = TickLog(log, ring_rows=128)
    fill(tl, rows, spill_every=None)  # the loop never had slack
    assert tl._ring.shape == (128, N_FIELDS) and tl.forced_spills > 0
    assert tl.n - log.rows_written <= 128
    tl.close()
    log.close()
    np.testing.assert_array_equal(np.load(tmp_path / "records.npy")["tick"], np.arange(2000))


def test_short_run_columns_are_views_of_the_ring_and_the_headers_are_written(tmp_path):
    log = RunLog(tmp_path, lambda: 0)
    tl = TickLog(log)
    tl.start()  # the files exist before the first tick
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "events.log", "records.npy", "ticks.csv", "timing.csv"
    ]  # fmt: skip
    tl.close()  # no row at all
    log.close()
    assert (tmp_path / "ticks.csv").read_text() == ",".join(TICK_COLUMNS) + "\n"
    assert np.load(tmp_path / "records.npy").shape == (0,)
    assert tl.ticks.col("tick").shape == (0,)


def test_sigkill_loses_at_most_the_unspilled_rows_and_never_a_partial_one(tmp_path):
    chunk = 32
    code = f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        from firmware_host.runlog import RunLog
        from firmware_host.ticklog import TickLog, IDX
        log = RunLog(__import__("pathlib").Path({str(tmp_path)!r}), lambda: 0)
        tl = TickLog(log)
        for i in range(1000):
            r = tl.new_record()
            r[IDX["tick"]] = i
            r[IDX["b_gauss"]] = 0.5 * i
            tl.spill({chunk}) if tl.pending() >= {chunk} else None
        os.kill(os.getpid(), signal.SIGKILL)
    """
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], timeout=600)
    assert p.returncode == -9
    rec = np.load(tmp_path / "records.npy")  # its header names the rows on disk
    lines = (tmp_path / "ticks.csv").read_bytes().split(b"\n")
    assert lines[-1] == b""  # ends on a whole row
    assert len(lines) - 2 == len(rec)  # header + rows + the empty tail
    assert 1000 - len(rec) <= chunk + 1  # the rows lost: at most one chunk and the newest
    np.testing.assert_array_equal(rec["tick"], np.arange(len(rec)))


def test_ten_million_rows_under_a_fixed_memory_ceiling():
    """10^7 ticks through the ring, the spills and the summary's accumulators, in a fresh
    process. The CSV text is replaced by a short binary row (formatting 5 * 10^8 cells
    would take minutes; it is bounded per chunk anyway) and the files are /dev/null-like
    sinks. The records alone would be 4 GB; the process's peak resident memory (VmHWM) may
    grow by at most 24 MB after the first 10^5 rows, and stays under 200 MB."""
    code = f"""
        import json, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        import numpy as np
        from firmware_host import runlog, summary
        from firmware_host.ticklog import IDX, N_FIELDS, TickLog
        from servo import make_path

        runlog.format_rows = lambda names, rows: rows[:, :2].astype("<f4").tobytes()

        class Null:
            def write(self, b): return len(b)
            def seek(self, *a): return 0
            def truncate(self, *a): return 0
            def close(self): pass

        log = runlog.RunLog(__import__("pathlib").Path("/tmp"), lambda: 0,
                            opener=lambda p: Null())
        log._events = None  # no events.log in /tmp
        acc = summary.RunAccumulator(make_path("square"))
        log.add_reader(acc)
        tl = TickLog(log)
        rng = np.random.default_rng(11)
        block = np.full((4096, N_FIELDS), np.nan)
        block[:, IDX["state"]] = 2.0
        block[:, IDX["phase"]] = 0.0
        for name in ("true_x_mm", "true_y_mm", "ref_heading_deg", "true_heading_deg"):
            block[:, IDX[name]] = rng.normal(0.0, 5.0, 4096)
        # a position in 1 row of 8 (the accumulators' cost per row is not what is measured)
        block[np.arange(4096) % 8 != 0, IDX["true_x_mm"]] = np.nan
        for name in ("tick_us", "camera_us", "latency_us", "start_late_us"):
            block[:, IDX[name]] = rng.gamma(2.0, 300.0, 4096)
        def peak_kb():  # this process's own peak (ru_maxrss would count the parent's too:
            # Linux carries the forking process's high-water mark across exec)
            with open("/proc/self/status") as f:
                return int(next(x for x in f if x.startswith("VmHWM")).split()[1])

        n, rss = 0, {{}}
        t0 = time.perf_counter()
        while n < 10**7:
            k = min(4096, 10**7 - n)
            block[:k, IDX["tick"]] = np.arange(n, n + k)
            tl.append_rows(block[:k])
            n += k
            tl.spill(4096)
            if n >= 100_000 and "warm" not in rss:
                rss["warm"] = peak_kb()
        tl.close()
        acc.finish()
        rss["end"] = peak_kb()
        print(json.dumps({{"rss_kb": rss, "n": acc.n, "written": log.rows_written,
                          "rmsd": acc.disp["true"].rms(), "s": time.perf_counter() - t0}}))
    """
    p = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=1800
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["n"] == out["written"] == 10**7
    assert np.isfinite(out["rmsd"])
    grow_mb = (out["rss_kb"]["end"] - out["rss_kb"]["warm"]) / 1024
    assert grow_mb < 24, out
    assert out["rss_kb"]["end"] / 1024 < 200, out
