"""Speed characterization on the simulated bench, and the calibration file it writes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from firmware_host import session
from firmware_host.calibration import (
    Calibration,
    apply_calibration,
    calibration_overrides,
    dumps_calibration,
    read_calibration,
    write_calibration,
)
from firmware_host.config import ConfigError
from firmware_host.session import resolve_config
from servo import SpeedModelParams
from tools import characterize as ch

CONFIG = "configs/sim.toml"
# The swims go along y = 0 (tools.characterize): a strip of the full width, a quarter of the
# height (+-12.8 mm at 10 px/mm) holds them and renders 4x faster; a frame test this is not.
STRIP = ["sim.camera.height_px=256", "camera_map.v0_px=128"]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("char")
    with pytest.MonkeyPatch.context() as mp:  # each swim's own plots are not under test
        mp.setattr(session.plots, "write_all", lambda *a, **k: None)
        report = ch.characterize(CONFIG, out, quick=True, quiet=True, sets=STRIP)
    return out, report


def test_fit_recovers_the_simulators_effective_gain_and_natural_frequency(quick):
    _, rep = quick
    sim = resolve_config(CONFIG, []).sim.swimmer
    g_true = sim.deflection_gain_mm_per_gauss * sim.speed_gain**0.5
    assert rep["model"]["deflection_gain_mm_per_gauss"] == pytest.approx(g_true, rel=0.05)
    assert rep["model"]["natural_freq_hz"] == pytest.approx(sim.natural_freq_hz, rel=0.05)
    assert rep["fit"]["natural_freq_identified"]
    assert rep["sim_truth"]["effective_deflection_gain_mm_per_gauss"] == pytest.approx(g_true)
    # the controller's prior model is 25 % optimistic: the fit must not just return it
    prior = rep["prior_model"]["deflection_gain_mm_per_gauss"]
    assert abs(rep["model"]["deflection_gain_mm_per_gauss"] / prior - 1.0) > 0.1


def test_outputs_are_written_and_the_calibration_file_loads_into_the_controller(quick):
    out, rep = quick
    for name in ("calibration.toml", "characterization.json", "fig9_displacement.png",
                 "speed_fit.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "characterization.json").read_text()) == rep
    assert len(list((out / "swims").iterdir())) == len(ch.sweep_settings(quick=True))
    cal = read_calibration(out / "calibration.toml")
    assert cal.model.deflection_gain_mm_per_gauss == rep["model"]["deflection_gain_mm_per_gauss"]
    assert cal.model.natural_freq_hz == rep["model"]["natural_freq_hz"]
    assert len(cal.swims) == len(rep["swims"])
    cfg = resolve_config(CONFIG, calibration_overrides(cal))
    assert cfg.servo.model == cal.model
    assert apply_calibration(resolve_config(CONFIG, []), cal).servo.model == cal.model
    # an explicit --set after the calibration still wins
    cfg = resolve_config(CONFIG, calibration_overrides(cal) + ["servo.model.natural_freq_hz=30"])
    assert cfg.servo.model.natural_freq_hz == 30.0


def test_swim_speed_comes_from_the_tracker_not_the_truth(quick, tmp_path):
    out, rep = quick
    first = rep["swims"][0]
    src = Path(first["run_dir"])
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    lines = (dst / "ticks.csv").read_text().splitlines()
    head = lines[0].split(",")
    cols = [head.index(c) for c in ("true_x_mm", "true_y_mm", "frame_true_x_mm")]
    rows = []
    for line in lines[1:]:  # wreck the simulator's truth columns
        cells = line.split(",")
        for c in cols:
            cells[c] = "123.0"
        rows.append(",".join(cells))
    (dst / "ticks.csv").write_text("\n".join([lines[0], *rows]) + "\n")
    sign = 1.0 if first["direction_deg"] == 0.0 else -1.0
    a = ch.read_swim(src, first["b_gauss"], first["f_hz"], sign)
    b = ch.read_swim(dst, first["b_gauss"], first["f_hz"], sign)
    assert a.speed_mm_s == b.speed_mm_s == pytest.approx(first["speed_mm_s"], abs=1e-5)


def test_calibration_file_round_trips_with_units_and_is_validated(tmp_path):
    model = SpeedModelParams(0.0118, 31.0, 3.0)
    cal = Calibration(model, "configs/sim.toml", {"rms_residual_mm_s": 0.03}, ({
        "b_gauss": 60.0, "f_hz": 11.0, "direction_deg": 0.0, "fit_duration_s": 2.0,
        "speed_mm_s": 3.0, "model_speed_mm_s": 3.01,
    },))  # fmt: skip
    p = write_calibration(tmp_path / "c.toml", cal)
    text = p.read_text()
    assert "deflection_gain_mm_per_gauss = 0.0118  # mm/G" in text
    assert "natural_freq_hz = 31.0  # Hz" in text
    assert read_calibration(p) == cal

    def bad(text, match):
        q = tmp_path / "bad.toml"
        q.write_text(text)
        with pytest.raises(ConfigError, match=match):
            read_calibration(q)

    good = dumps_calibration(cal)
    bad(good.replace("natural_freq_hz = 31.0", "natural_freq_hz = 0.0"), r"natural_freq_hz = 0.0")
    bad(good.replace("natural_freq_hz = 31.0  # Hz\n", ""), "model.natural_freq_hz is missing")
    bad(
        good.replace("\n[model]\n", "\n[model]\nspeed_gain = 1.0\n"), "unknown key model.speed_gain"
    )
    bad(good.replace("version = 1", "version = 7"), "version = 7")
    bad(good.replace("speed calibration", "something"), "format")
    bad(good.replace("\nspeed_mm_s = 3.0", '\nspeed_mm_s = "fast"'), "swim 1 speed_mm_s")
    bad("this is = not toml", "not valid TOML")
    with pytest.raises(ConfigError, match="calibration file not found"):
        read_calibration(tmp_path / "none.toml")


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert ch.main(["--config", "configs/nope.toml", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "config file not found" in err
    assert ch.main(["--config", CONFIG, "--out", str(tmp_path), "--set", "sim.nope=1"]) == 2
    assert "sim.nope" in capsys.readouterr().err


def test_progress_is_shown_per_swim(tmp_path, capsys, monkeypatch):
    # two short swims are enough to see the progress (no fit: too few for one)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    swims, _ = ch.run_swims(CONFIG, tmp_path, [(60.0, 11.0), (70.0, 20.0)], sets=STRIP, swim_s=1.2)
    err = capsys.readouterr().err
    assert "2/2" in err and "B 70 G f 20 Hz" in err
    assert [s.sign for s in swims] == [1.0, -1.0]  # alternate directions
    assert swims[1].speed_mm_s > swims[0].speed_mm_s > 0.0
