"""A swimmer put down off the path (sim.start_offset_*): the servo approaches the path first,
the summary reports the approach apart, and the path's rmsd starts where the path is reached.
On the virtual clock, with small frames and a 50 Hz camera: one path O in about 2 s."""

from __future__ import annotations

import math

import pytest

from firmware_host import session, summary
from firmware_host.cli import main

CFG = "configs/sim.toml"
FAST = [
    "sim.camera.width_px=320", "sim.camera.height_px=256", "camera_map.u0_px=160",
    "camera_map.v0_px=128", "camera_map.px_per_mm=5", "tracker.body_length_px=40",
    "tracker.body_width_px=10", "sim.camera.fps=50",
]  # fmt: skip
# 10 mm to the right of the start of O (towards the circle's centre), turned 60 deg from it
OFFSET = ["sim.start_offset_mm=10", "sim.start_offset_deg=90", "sim.start_heading_deg=60"]


@pytest.fixture(scope="module")
def offset_run(tmp_path_factory):
    cfg = session.resolve_config(CFG, FAST + OFFSET)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
        s, run_dir, result = session.execute(cfg, "O", tmp_path_factory.mktemp("offset"))
    return cfg, s, result


def test_the_swimmer_starts_at_the_offset_and_completes_path_O(offset_run):
    cfg, s, result = offset_run
    x0, y0, h0 = cfg.sim.start_pose_on(session.get_path("O", cfg).start_pose())
    t = result.ticks
    # the first tick: where it was put down (it drifts 0.2 mm/s during the start-up)
    assert math.hypot(t.col("true_x_mm")[0] - x0, t.col("true_y_mm")[0] - y0) < 0.5
    assert s["completed"] and s["final_state"] == "STOPPED"


def test_the_approach_is_reported_apart_from_the_path_figures(offset_run):
    cfg, s, _ = offset_run
    a = s["approach"]
    assert a["reached"] and a["tolerance_mm"] == cfg.servo.arrival_tolerance_mm
    assert a["start_distance_mm"] == pytest.approx(10.0, abs=0.5)
    # it swims to the path, not around the dish: at most half again the straight distance
    assert a["start_distance_mm"] - 1.0 <= a["distance_mm"] < 1.5 * a["start_distance_mm"]
    # at most 2x the model's nominal speed (eq. 7 at 60 G, 11 Hz: ~4 mm/s), in under 10 s
    assert a["distance_mm"] / 8.0 < a["time_s"] < 10.0
    # the path's own figures, from its reaching on: as for a start on the path (< 1.5 mm)
    assert s["rmsd_mm"] < 0.5 and s["displacement_max_mm"] < 2.0
    assert s["heading_rms_deg"] < 5.0
    line = summary.one_line(s)
    assert f"approach {a['time_s']} s over {a['distance_mm']} mm, rmsd {s['rmsd_mm']}" in line


def test_a_start_outside_the_region_is_bad_input_and_nothing_starts(tmp_path, capsys):
    out = tmp_path / "runs"
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(out)]
    argv += ["--set", "sim.start_offset_mm=30", "--set", "sim.start_offset_deg=-90"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "sim.start_offset_mm = 30" in err and "safety.region_radius_mm = 48" in err
    assert len(err.splitlines()) == 1 and not out.exists()
