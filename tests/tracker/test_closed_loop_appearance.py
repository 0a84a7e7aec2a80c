"""The whole loop on the simulated bench (virtual clock) with a swimmer that does not look
like the reference one: a bright swimmer on dark water, and a low-contrast swimmer. Both must
be acquired in the first frame and complete path O like the reference swimmer.

The frames are the full 1280 x 1024 of configs/sim.toml (not tests/firmware_host/
small_frames.py): acquisition searches the whole first frame, and only at this size are the
dish rim and the bench beyond it in view (the dish's 50 mm radius against a 64 x 51 mm view at
640 x 512), so their levels, which each look sets, are part of what the tracker must see past.
No plots: no test here reads them (run.plots = false; they cost ~1.5 s of CPU a run)."""

from __future__ import annotations

import pytest

from firmware_host.session import execute, resolve_config

CONFIG = "configs/sim.toml"
LOOKS = {
    # a bright body (and joint) on dark water, a dim rim and bench
    "bright_on_dark": [
        "sim.camera.water_gray=40", "sim.camera.body_gray=220", "sim.camera.joint_gray=170",
        "sim.camera.rim_gray=90", "sim.camera.outside_gray=60",
    ],
    # 50 gray of contrast instead of 120 (below the old fixed 30 % acquisition darkening)
    "low_contrast": ["sim.camera.body_gray=120", "sim.camera.joint_gray=140"],
}  # fmt: skip


@pytest.mark.parametrize("look", sorted(LOOKS))
def test_a_swimmer_of_another_look_completes_path_o_like_the_reference(tmp_path, look):
    s, _, _ = execute(resolve_config(CONFIG, [*LOOKS[look], "run.plots=false"]), "O", tmp_path)
    assert s["completed"] and s["final_state"] == "STOPPED"
    # the reference swimmer's bounds (tests/firmware_host/test_closed_loop.py)
    assert s["rmsd_mm"] < 1.5
    assert s["heading_rms_deg"] < 10.0
    assert s["track_lost_frames"] == 0
    assert s["track_center_rms_mm"] < 0.1  # 1 px
