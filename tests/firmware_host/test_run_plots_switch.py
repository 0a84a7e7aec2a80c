"""run.plots: a run whose figures nobody reads (a sweep's, a test's) can skip drawing them,
which costs more CPU than a short run itself; the run's data stays the same."""

from __future__ import annotations

from firmware_host import cli, session

SHORT = [
    "--set", "sim.camera.width_px=640", "--set", "sim.camera.height_px=512",
    "--set", "camera_map.u0_px=320", "--set", "camera_map.v0_px=256",
]  # fmt: skip


def _run(out, monkeypatch, *sets: str) -> tuple[int, list, object]:
    drawn = []  # what reaches the figure writer (drawing itself is test_plots.py's)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: drawn.append(a[2]) or [])
    argv = ["run", "--config", "configs/sim.toml", "--path", "O", "--duration", "0.1"]
    code = cli.main([*argv, "--quiet", "--out", str(out), *SHORT, *sets])
    (run_dir,) = out.iterdir()
    return code, drawn, run_dir


def test_plots_false_draws_no_figure_says_so_and_keeps_the_data(tmp_path, monkeypatch):
    code, drawn, run_dir = _run(tmp_path / "off", monkeypatch, "--set", "run.plots=false")
    assert code == 0 and drawn == []
    assert "plots not drawn: run.plots = false" in (run_dir / "events.log").read_text()
    assert (run_dir / "summary.json").stat().st_size > 0
    assert "plots = false" in (run_dir / "config.toml").read_text()
    # the same run with its figures: the same tick log, and the writer called on its folder
    code, drawn, run_on = _run(tmp_path / "on", monkeypatch)
    assert code == 0 and drawn == [run_on]
    assert "plots not drawn" not in (run_on / "events.log").read_text()
    assert (run_on / "ticks.csv").read_bytes() == (run_dir / "ticks.csv").read_bytes()
