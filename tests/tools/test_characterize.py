"""Speed characterization on the simulated bench, and the calibration file it writes."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer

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
from tools import characterize_plots
from tools.characterize_plots import (
    displacement_figure,
    plus_minus,
    speed_fit_figure,
    window_speed_se,
)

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


# ---- the figures (tools.characterize_plots), on synthetic swims: no runs -------------------
def synthetic_swims(repeats: int, seed: int = 11) -> list[ch.Swim]:
    """Swims of the quick sweep at eq. 7's speed (g 0.0118 mm/G, f_n 32.5 Hz) plus a
    0.15 mm/s drift along +x, their displacement with 0.02 mm of noise."""
    rng = np.random.default_rng(seed)
    model = SpeedModelParams(0.0118, 32.5, 3.0)
    from servo import SpeedModel

    m = SpeedModel.from_params(model)
    swims = []
    for k, (b, f) in enumerate(ch.sweep_settings(quick=True, repeats=repeats)):
        sign = 1.0 if k % 2 == 0 else -1.0
        v = m.speed_mm_s(b, f) * (1.0 + 0.02 * rng.normal()) + 0.15 * sign
        t = np.arange(0.0, 2.5, 0.01)
        disp = v * np.clip(t - 0.3, 0.0, None) + rng.normal(0.0, 0.02, t.size)
        w = t >= 0.4
        speed = float(np.polyfit(t[w], disp[w], 1)[0])
        se = window_speed_se(t[w], disp[w])
        swims.append(ch.Swim(b, f, sign, t, disp, 0.4, speed, f"swim{k}", se))
    return swims


def test_speed_fit_figure_has_titles_error_bars_and_the_fit_with_its_uncertainty():
    swims = synthetic_swims(repeats=2)
    fit = ch.fit_swims(swims, 3.0)
    fig = speed_fit_figure(swims, fit, ch.F_FOR_B, ch.B_FOR_F)
    a, b = fig.axes
    assert a.get_title(loc="left") == "(a) speed against B at f = 11 Hz"
    assert b.get_title(loc="left") == "(b) speed against f at B = 70 G"
    assert (a.get_xlabel(), b.get_xlabel(), a.get_ylabel()) == ("B (G)", "f (Hz)", "speed (mm/s)")
    for ax, key, n in ((a, "b_gauss", 3), (b, "f_hz", 4)):
        (bars,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        xs, vs = bars.lines[0].get_data()
        assert list(xs) == sorted({getattr(s, key) for s in swims if s in ax_group(swims, key)})
        assert len(xs) == n
        # each bar is the sd of the setting's two swims, drift removed
        segs = bars.lines[2][0].get_segments()
        half = [0.5 * (sg[1][1] - sg[0][1]) for sg in segs]
        for x, h, v in zip(xs, half, vs, strict=True):
            pair = [s.speed_mm_s - fit.drift_mm_s * s.sign for s in ax_group(swims, key)
                    if getattr(s, key) == x]  # fmt: skip
            assert len(pair) == 2 and h == pytest.approx(np.std(pair, ddof=1))
            assert v == pytest.approx(np.mean(pair))
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "measured, drift removed (± sd of 2 swims)" in texts
        (label,) = [t for t in texts if t.startswith("eq. 7 fitted:")]
        g, sd = fit.deflection_gain_mm_per_gauss, fit.deflection_gain_sd_mm_per_gauss
        assert "g = " + plus_minus(g, sd, "mm/G") in label
        fn, fn_sd = fit.natural_freq_hz, fit.natural_freq_sd_hz
        assert fit.natural_freq_identified and "f_n = " + plus_minus(fn, fn_sd, "Hz") in label
    assert fit.deflection_gain_mm_per_gauss == pytest.approx(0.0118, rel=0.02)


def ax_group(swims, key):
    return [s for s in swims if (s.f_hz == ch.F_FOR_B if key == "b_gauss" else
                                 s.b_gauss == ch.B_FOR_F and s.f_hz != ch.F_FOR_B)]  # fmt: skip


def test_one_swim_per_setting_has_its_own_standard_error_as_the_bar():
    swims = synthetic_swims(repeats=1)
    fit = ch.fit_swims(swims, 3.0)
    fig = speed_fit_figure(swims, fit, ch.F_FOR_B, ch.B_FOR_F)
    (bars,) = [c for c in fig.axes[0].containers if isinstance(c, ErrorbarContainer)]
    half = [0.5 * (sg[1][1] - sg[0][1]) for sg in bars.lines[2][0].get_segments()]
    want = [s.speed_se_mm_s for s in sorted(ax_group(swims, "b_gauss"), key=lambda s: s.b_gauss)]
    assert half == pytest.approx(want) and all(0.0 < h < 0.05 for h in half)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "measured, drift removed (± s.e. within the swim)" in texts


def test_plus_minus_gives_the_sd_to_two_digits_and_the_value_to_the_same_decimals():
    assert plus_minus(0.0119284, 4.03e-5, "mm/G") == "0.011928 ± 0.000040 mm/G"
    assert plus_minus(32.3751, 0.0723, "Hz") == "32.375 ± 0.072 Hz"
    assert plus_minus(32.3751, 1.6, "Hz") == "32.4 ± 1.6 Hz"
    assert plus_minus(32.3751, math.nan, "Hz") == "32.38 Hz (sd unknown)"


def test_window_speed_se_is_zero_on_a_straight_line_and_grows_with_noise():
    t = np.arange(0.0, 3.0, 0.01)
    assert window_speed_se(t, 2.0 * t) == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(2)
    noisy = 2.0 * t + rng.normal(0.0, 0.05, t.size)
    assert 0.01 < window_speed_se(t, noisy) < 0.2
    assert math.isnan(window_speed_se(t[:50], 2.0 * t[:50]))  # under two windows


def test_fig9_panels_and_a_failed_figure_is_one_line(tmp_path, monkeypatch):
    swims = synthetic_swims(repeats=1)
    fit = ch.fit_swims(swims, 3.0)
    fig = displacement_figure(swims, fit, ch.F_FOR_B, ch.B_FOR_F)
    a, b = fig.axes
    assert a.get_title(loc="left").startswith("(a) f = 11 Hz")
    assert b.get_title(loc="left").startswith("(b) B = 70 G")
    assert a.get_ylabel() == "displacement along the line (mm)" and a.get_xlabel() == "time (s)"
    texts = [t.get_text() for t in a.get_legend().get_texts()]
    assert texts[:3] == ["B = 40 G", "B = 60 G", "B = 80 G"] and "fitted model" in texts

    def broken(*a, **k):
        raise RuntimeError("no ink")

    monkeypatch.setattr(characterize_plots, "displacement_figure", broken)
    failed = characterize_plots.write_plots(swims, fit, tmp_path, ch.F_FOR_B, ch.B_FOR_F)
    assert failed == ["plot fig9_displacement.png not written: RuntimeError: no ink"]
    assert (tmp_path / "speed_fit.png").read_bytes()[:4] == b"\x89PNG"
