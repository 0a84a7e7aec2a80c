"""The progress bar of `run` on stderr: what it says, how often it redraws (from the tick
records, a few times a second of wall time), and when it is not drawn at all."""

from __future__ import annotations

import io

import numpy as np
import pytest

from firmware_host import progress
from firmware_host.cli import main
from firmware_host.progress import RunProgress, for_run
from firmware_host.ticklog import IDX, N_FIELDS, PHASE_NAMES
from servo import make_path


class Tty(io.StringIO):
    """stderr as a terminal would be (isatty), keeping what was written."""

    def isatty(self) -> bool:
        return True


class Wall:
    """An injected wall clock (ns) that a test moves by hand."""

    def __init__(self) -> None:
        self.t_ns = 0

    def __call__(self) -> int:
        return self.t_ns


def chunk(t0_s: float, s_mm: float, ct_mm: float, n: int = 32, phase: str = "follow"):
    rows = np.full((n, N_FIELDS), np.nan)
    rows[:, IDX["t_ns"]] = (t0_s + 0.01 * np.arange(n)) * 1e9
    rows[:, IDX["s_mm"]] = s_mm
    rows[:, IDX["cross_track_mm"]] = ct_mm
    rows[:, IDX["phase"]] = PHASE_NAMES.index(phase)
    return rows


def last_line(stream: Tty) -> str:
    return stream.getvalue().rsplit("\r", 1)[-1]


def test_the_bar_says_path_progress_sim_time_and_cross_track_error_so_far():
    out, wall = Tty(), Wall()
    bar = RunProgress("N", 200.0, 120.0, stream=out, wall_ns=wall)
    bar(chunk(0.0, 40.0, 0.3))
    line = last_line(out)
    assert line.startswith("path N  20%|") and "t 0.3/120 s sim" in line
    assert "cross-track rms 0.30 mm" in line
    wall.t_ns += 300_000_000
    bar(chunk(0.32, 86.0, 0.4, n=16))  # rms over all 48 rows: sqrt((32*.09 + 16*.16) / 48)
    line = last_line(out)
    assert "path N  43%|" in line and "t 0.5/120 s sim, cross-track rms 0.34 mm" in line
    wall.t_ns += 300_000_000
    bar(chunk(0.48, 150.0, np.nan, phase="done"))  # NaN: not measured, not counted
    assert " 100%|" in last_line(out) and bar.cross_track_rms_mm == pytest.approx(0.3367, 1e-3)
    bar.close()
    assert last_line(out).strip() == ""  # cleared before the summary line


def test_the_bar_redraws_at_most_every_quarter_second_of_wall_time():
    out, wall = Tty(), Wall()
    bar = RunProgress("O", 125.0, 60.0, stream=out, wall_ns=wall)
    for i in range(100):  # 3200 ticks spilled within one wall-clock instant: one redraw
        bar(chunk(0.32 * i, float(i), 0.1))
    assert bar.redraws == 1 and bar.t_s == pytest.approx(31.99)
    wall.t_ns += progress.MIN_INTERVAL_S * 1e9 - 1
    bar(chunk(40.0, 101.0, 0.1))
    assert bar.redraws == 1
    wall.t_ns += 1
    bar(chunk(41.0, 102.0, 0.1))
    assert bar.redraws == 2 and "path O  82%|" in last_line(out)


def test_no_bar_off_a_terminal_or_when_quiet():
    path = make_path("O")
    assert for_run(path, 60.0, enabled=True, stream=io.StringIO()) is None  # a pipe, a file
    assert for_run(path, 60.0, enabled=False, stream=Tty()) is None  # --quiet
    assert for_run(path, 60.0, enabled=True, stream=Tty(), isatty=lambda: False) is None
    assert isinstance(for_run(path, 60.0, enabled=True, stream=Tty()), RunProgress)


def test_quiet_turns_the_bar_off():
    from firmware_host.cli import _parser
    from firmware_host.run_options import run_options

    base = ["run", "--config", "configs/sim.toml", "--path", "N"]
    assert run_options(_parser().parse_args(base)).progress
    assert not run_options(_parser().parse_args(base + ["--quiet"])).progress


def test_a_run_on_a_terminal_shows_the_bar_on_stderr_then_clears_it(tmp_path, monkeypatch, capsys):
    err = Tty()
    monkeypatch.setattr("sys.stderr", err)
    monkeypatch.setattr("firmware_host.plots.write_all", lambda *a, **k: None)  # not tested here
    argv = ["run", "--config", "configs/sim.toml", "--path", "N", "--out", str(tmp_path)]
    assert main([*argv, "--duration", "0.4", "--format", "both"]) == 0
    shown = err.getvalue()
    assert "path N " in shown and "s sim, cross-track rms" in shown
    assert last_line(err).strip() == ""  # cleared: stdout's summary stands alone
    assert "exit 0: completed" in capsys.readouterr().out
    (run_dir,) = tmp_path.iterdir()  # and the Parquet tick log of a real run, beside the CSV
    names = {p.name for p in run_dir.iterdir()}
    assert {"ticks.csv", "timing.csv", "ticks.parquet", "timing.parquet"} <= names
