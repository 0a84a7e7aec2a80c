"""Issue 4's targets on the simulated bench (the loop runs the real tracker on rendered frames).

Reference scenario (configs/sim.toml): O and N completed with rmsd <= 0.5 mm, heading rms
<= 2 deg and |heading| <= 5 deg outside the turn-in-place phases, within 1.2x the ideal time
(path length / the model's speed at b_nominal and f). Robustness: drift and bias doubled and
the swimmer 40 % slower than the model, still completed with rmsd <= 1.5 mm."""

from __future__ import annotations

import pytest

from firmware_host.session import resolve_config
from servo import SpeedModel, make_path

CONFIG = "configs/sim.toml"
STRESSED = [
    "sim.swimmer.speed_gain=0.6",
    "sim.swimmer.heading_bias_deg_s=8",
    "sim.disturbance.drift_mm_s=0.4",
    # the stress is on the swimmer, not the camera: 800 x 640 px at the same 10 px/mm (the
    # dish centre at the image centre) still sees the swimmer anywhere within 32 mm of it,
    # and a tick is simulated and rendered in 0.6 ms instead of 1.05 ms; the summaries agree
    # with 1280 x 1024's to 0.001 mm rmsd (O 0.0654 / 0.0651, N 0.1212 / 0.1209, 2026-12-16)
    "sim.camera.width_px=800",
    "sim.camera.height_px=640",
    "camera_map.u0_px=400",
    "camera_map.v0_px=320",
]
SCENARIOS = {"reference": [], "stressed": STRESSED}


@pytest.fixture(scope="module")
def runs(sim_runs):
    """runs(scenario, path) -> (summary, time ratio): each run made once for the session;
    the reference ones are test_closed_loop.py's too (tests/firmware_host/conftest.py). The
    stressed ones are asked for only by the tests named test_stressed_* (their own xdist
    group, tests/conftest.py: on another worker than the reference runs)."""

    def get(scen: str, p: str) -> tuple[dict, float]:
        sets = SCENARIOS[scen]
        cfg = resolve_config(CONFIG, sets)
        s, _, _ = sim_runs.get(p, tuple(sets), with_plots=False)
        # summary.json's ideal time: path length / the model's speed at b_nominal and f
        v_nom = SpeedModel.from_params(cfg.servo.model).speed_mm_s(
            cfg.servo.b_nominal_gauss, cfg.servo.f_hz
        )
        assert s["ideal_time_s"] == pytest.approx(make_path(p).length_mm / v_nom, abs=1e-3)
        return s, s["time_ratio"]

    return get


@pytest.mark.parametrize("path", ["O", "N"])
def test_reference_scenario_meets_the_issue_targets(runs, path):
    s, time_ratio = runs("reference", path)
    assert s["completed"] and s["final_state"] == "STOPPED", s
    assert s["rmsd_mm"] <= 0.5, s
    assert s["heading_rms_deg"] <= 2.0, s
    assert s["heading_max_abs_deg"] <= 5.0, s  # outside the turn-in-place phases
    assert time_ratio <= 1.2, (time_ratio, s)


@pytest.mark.parametrize("path", ["O", "N"])
def test_stressed_scenario_still_completes_within_one_and_a_half_mm(runs, path):
    s, _ = runs("stressed", path)
    assert s["completed"] and s["final_state"] == "STOPPED", s
    assert s["rmsd_mm"] <= 1.5, s


def _turns_in_place_at_the_corners_of_n_only(runs, scen: str) -> None:
    assert runs(scen, "O")[0]["turn"]["phases"] == 0
    n_turn = runs(scen, "N")[0]["turn"]
    assert n_turn["phases"] == 2
    # a turn of 143 deg in place takes the swimmer's lag a few times over, not more
    assert 0.3 < n_turn["duration_s"] / 2 < 2.5, n_turn


def test_turns_in_place_happen_at_the_corners_of_n_only(runs):
    _turns_in_place_at_the_corners_of_n_only(runs, "reference")


def test_stressed_turns_in_place_happen_at_the_corners_of_n_only_too(runs):
    _turns_in_place_at_the_corners_of_n_only(runs, "stressed")
