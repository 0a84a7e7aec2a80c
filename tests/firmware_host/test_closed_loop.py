"""The whole loop on the simulated bench: sim camera -> MSFTM -> Kalman -> PID/PI -> coils."""

from __future__ import annotations

import json

import numpy as np
import pytest

from firmware_host import session
from firmware_host.session import execute, resolve_config
from tests.firmware_host.small_frames import SMALL_FRAMES

CONFIG = "configs/sim.toml"


# The frames' size does not matter to a test of the determinism of the loop: SMALL_FRAMES.


@pytest.fixture(scope="module")
def runs(sim_runs):
    """The reference O and N runs (shared with test_servo_scenarios.py: tests/firmware_host/
    conftest.py), at the full 1280 x 1024: the tracking figures below are about frames."""
    return {p: sim_runs.get(p) for p in ("O", "N")}


@pytest.mark.parametrize("path", ["O", "N"])
def test_reference_scenario_completes_the_path_within_the_issue_bounds(runs, path):
    s, run_dir, result = runs[path]
    assert s["completed"] and s["final_state"] == "STOPPED"
    # put down on the path: no approach, so the path's figures are those of every tick
    assert s["approach"]["reached"] and s["approach"]["time_s"] == 0.0
    assert s["approach"]["distance_mm"] == 0.0
    assert s["rmsd_mm"] < 1.5
    assert s["heading_rms_deg"] < 10.0
    assert s["track_lost_frames"] == 0
    assert s["track_center_rms_mm"] < 0.1  # 1 px
    assert s["deadline_misses"] == 0
    assert json.loads((run_dir / "summary.json").read_text()) == s


def test_the_sensed_coil_currents_are_logged_and_follow_the_command(runs):
    s, _, result = runs["N"]
    t = result.ticks
    running = t.col("state") == 2
    for ax in ("x", "y", "z"):
        sense = t.col(f"sense_{ax}_amp")[running]
        assert np.isfinite(sense).all() and (sense >= 0.0).all()
        cs = s["coil_sense"][ax]
        # the simulated amplifiers follow the command within their bandwidth (~1 % at 11 Hz)
        assert cs["pairs"] > 1000 and abs(cs["ratio_p50"] - 1.0) < 0.01, (ax, cs)
        assert cs["error_p99_a"] < 0.05


@pytest.mark.parametrize("path", ["O", "N"])
def test_run_folder_holds_what_design_lists(runs, path):
    _, run_dir, _ = runs[path]
    for name in (
        "config.toml",
        "ticks.csv",
        "timing.csv",
        "events.log",
        "summary.json",
        "trajectory.png",
        "errors.png",
        "timing.png",
    ):
        assert (run_dir / name).stat().st_size > 0, name
    lines = (run_dir / "ticks.csv").read_text().splitlines()
    header = lines[0].split(",")
    last = dict(zip(header, lines[-1].split(","), strict=True))
    assert last["state"] == "STOPPED"
    # the coils are at zero on the last row, after the path is done
    assert float(last["b_gauss"]) == 0.0 and float(last["i_z_amp"]) == 0.0
    events = (run_dir / "events.log").read_text()
    assert "RUNNING -> STOPPED: path completed" in events


def test_summary_has_every_figure_the_issue_names(runs):
    s, _, _ = runs["O"]
    for key in (
        "path",
        "seed",
        "sim_time_s",
        "ticks",
        "ideal_time_s",
        "time_ratio",
        "completed",
        "rmsd_mm",
        "heading_rms_deg",
        "heading_max_abs_deg",
        "track_center_rms_mm",
        "track_lost_frames",
        "deadline_misses",
        "stage_ms",
    ):
        assert key in s
    for stage in ("camera", "track", "estimate", "control", "actuate", "tick"):
        assert set(s["stage_ms"][stage]) == {"p50", "p99", "max"}
        assert s["stage_ms"][stage]["p50"] > 0.0


def test_same_config_and_seed_give_byte_identical_tick_logs(tmp_path, monkeypatch):
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    # 2 s: past start-up and into the path, every stage and the noise draws in each tick
    cfg = resolve_config(CONFIG, ["run.duration_s=2.0", *SMALL_FRAMES])
    _, a, _ = execute(cfg, "N", tmp_path / "a")
    _, b, _ = execute(cfg, "N", tmp_path / "b")
    ta, tb = (a / "ticks.csv").read_bytes(), (b / "ticks.csv").read_bytes()
    assert len(ta.splitlines()) == 201
    assert ta == tb
    other = resolve_config(CONFIG, ["run.duration_s=2.0", "sim.seed=2", *SMALL_FRAMES])
    _, c, _ = execute(other, "N", tmp_path / "c")
    assert (c / "ticks.csv").read_bytes() != ta
