"""The run figures (firmware_host.plots) on small synthetic tick tables: the files a run
folder gets, and what a reader of each figure relies on (panels, labelled axes with units,
legend entries, the +-5 deg band, the dish, the corners)."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.patches import Polygon, Rectangle

from firmware_host import plots
from firmware_host.plots import common
from firmware_host.plots.trajectory import N_ARROWS
from firmware_host.ticklog import PHASE_NAMES, TICK_COLUMNS, TIMING_COLUMNS
from servo.shapes import make_path

RATE_HZ = 100.0
TURN = PHASE_NAMES.index("turn")


class Columns:
    """A tick table as the figures read it (.n, .col(name)), from a dict of arrays."""

    def __init__(self, cols: dict[str, np.ndarray], names: tuple[str, ...]) -> None:
        self._c, self.columns = cols, names
        self.n = len(cols["tick"])

    def col(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise KeyError(name)
        return self._c.get(name, np.full(self.n, np.nan))


def synthetic_run(path_name: str = "N", n: int = 1200, *, truth: bool = True, sense: bool = True,
                  seed: int = 5) -> SimpleNamespace:  # fmt: skip
    """A run along the path at constant speed with a turn in place at each corner: the
    estimate 0.05 mm and the truth 0.1 mm off the path, as the simulated bench gives."""
    rng = np.random.default_rng(seed)
    path = make_path(path_name)
    corners = [c for c in path.corners(math.radians(45.0)) if c > 0]
    s = np.linspace(0.0, path.length_mm, n)
    phase = np.zeros(n)
    for c in corners:  # 40 ticks of turning, the progress held at the corner
        i = int(np.searchsorted(s, c))
        s[i : i + 40] = c
        phase[i : i + 40] = TURN
    xy = np.array([path.point_at(v) for v in s])
    th = np.array([path.tangent_rad_at(v) for v in s])
    normal = np.column_stack([-np.sin(th), np.cos(th)])
    c = {name: np.full(n, np.nan) for name in TICK_COLUMNS + TIMING_COLUMNS}
    c["tick"] = np.arange(n, dtype=float)
    c["t_ns"] = 1e9 / RATE_HZ * np.arange(n)
    c["s_mm"] = s
    c["phase"] = phase
    est = xy + normal * 0.05 * np.sin(s / 3.0)[:, None] + rng.normal(0, 0.01, (n, 2))
    c["est_x_mm"], c["est_y_mm"] = est[:, 0], est[:, 1]
    c["ref_heading_deg"] = np.degrees(th)
    c["est_heading_deg"] = np.degrees(th) + rng.normal(0.0, 1.0, n) + 30.0 * (phase == TURN)
    if truth:
        tru = xy + normal * 0.1 * np.sin(s / 5.0)[:, None]
        c["true_x_mm"], c["true_y_mm"] = tru[:, 0], tru[:, 1]
        c["true_heading_deg"] = c["est_heading_deg"] + 0.2
    c["b_gauss"] = np.where(phase == TURN, 12.0, 60.0)
    c["f_hz"] = np.full(n, 11.0)
    c["direction_deg"] = np.degrees(th)
    for k, a in enumerate("xyz"):
        c[f"i_{a}_amp"] = 1.0 + k + 0.1 * np.sin(s / 7.0)
        if sense:
            c[f"sense_{a}_amp"] = np.concatenate([[0.0], c[f"i_{a}_amp"][:-1]]) * 0.99
    for st in ("camera", "track", "estimate", "control", "actuate", "tick"):
        c[f"{st}_us"] = rng.gamma(4.0, 100.0, n)
    return SimpleNamespace(
        ticks=Columns(c, TICK_COLUMNS), timing=Columns(c, TIMING_COLUMNS), path=path
    )


SIM_INFO = common.RunInfo(RATE_HZ, dish_radius_mm=50.0, region_radius_mm=48.0)
BENCH_INFO = common.RunInfo(RATE_HZ, dish_radius_mm=None, region_radius_mm=48.0)


def legend_texts(fig) -> list[str]:
    out = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return out


def assert_axes_labelled_with_units(fig) -> None:
    for ax in fig.axes:
        if ax.get_visible():
            for label in (ax.get_xlabel() or ax.xaxis.get_label().get_text(), ax.get_ylabel()):
                if ax.get_xlabel() == "" and label == "":  # shared x: labelled on the bottom
                    continue
                assert "(" in label and label.endswith(")"), (ax.get_title(), label)


def png_size(p: Path) -> tuple[int, int]:
    head = p.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{p.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def run_n():
    return synthetic_run("N")


def test_write_all_writes_every_figure_as_a_png_of_sane_size(run_n, tmp_path):
    (tmp_path / "config.toml").write_text(
        '[run]\nbackend = "sim"\n[safety]\nregion_radius_mm = 48.0\n[sim]\ndish_radius_mm = 50.0\n'
    )
    assert plots.write_all(run_n, run_n.path, tmp_path, RATE_HZ) == []
    assert not (tmp_path / "events.log").exists()  # nothing failed, nothing to say
    for name in ("trajectory.png", "errors.png", "field_coils.png", "timing.png"):
        w, h = png_size(tmp_path / name)
        assert 600 <= w <= 1400 and 350 <= h <= 1000, (name, w, h)
        assert 10_000 < (tmp_path / name).stat().st_size < 600_000, name


def test_run_info_reads_the_dish_only_on_the_simulated_bench(tmp_path):
    cfg = '[run]\nbackend = "{}"\n[safety]\nregion_radius_mm = 40.0\n[sim]\ndish_radius_mm = 60.0\n'
    cfg += "[servo]\ncorner_angle_rad = 1.0\n"
    (tmp_path / "config.toml").write_text(cfg.format("sim"))
    info = common.RunInfo.from_run_dir(tmp_path, 50.0)
    assert (info.dish_radius_mm, info.region_radius_mm, info.corner_angle_rad) == (60.0, 40.0, 1.0)
    (tmp_path / "config.toml").write_text(cfg.format("bench"))
    assert common.RunInfo.from_run_dir(tmp_path, 50.0).dish_radius_mm is None
    (tmp_path / "config.toml").write_text("not [toml")
    assert common.RunInfo.from_run_dir(tmp_path, 50.0) == common.RunInfo(50.0)


def test_trajectory_tells_desired_estimated_and_true_apart_and_marks_start_end_corners(run_n):
    fig = plots.trajectory_figure(run_n.ticks, run_n.path, SIM_INFO)
    traj, err, zoom = fig.axes  # the path, the error along it, the zoom on the largest error
    assert_axes_labelled_with_units(fig)
    texts = legend_texts(fig)
    for want in ("desired path", "estimated (Kalman)", "true (simulator)", "start", "end",
                 "dish wall (r = 50 mm)", "safety region (r = 48 mm)",
                 "target letter (3 mm stroke)"):  # fmt: skip
        assert want in texts, (want, texts)
    assert any(t.startswith("corner: turn in place\n(2 turns, 0.8 s") for t in texts), texts
    lines = {ln.get_label(): ln for ln in traj.get_lines()}
    des, est, tru = lines["desired path"], lines["estimated (Kalman)"], lines["true (simulator)"]
    # they overlap to a tenth of a mm: told apart by width, style and drawing order
    assert tru.get_linewidth() > 2 * est.get_linewidth()
    assert des.get_linestyle() == "--" and est.get_linestyle() == tru.get_linestyle() == "-"
    assert tru.get_zorder() < est.get_zorder() < des.get_zorder()
    assert lines["target letter (3 mm stroke)"].get_zorder() < tru.get_zorder()
    # the letter's stroke is 3 mm wide at the panel's scale
    w_in = traj.get_position().width * fig.get_figwidth()
    mm_per_pt = np.ptp(traj.get_xlim()) / (w_in * 72.0)
    assert lines["target letter (3 mm stroke)"].get_linewidth() * mm_per_pt == pytest.approx(3.0)
    # the two corners of N where it turns in place, start and end of the swim
    cx, cy = lines[next(t for t in texts if t.startswith("corner"))].get_data()
    assert sorted(zip(np.round(cx), np.round(cy), strict=True)) == [(-15, -20), (15, 20)]
    sx, sy = lines["start"].get_data()
    assert math.dist((sx[0], sy[0]), run_n.path.point_at(0.0)) < 0.2
    ex, ey = lines["end"].get_data()
    assert math.dist((ex[0], ey[0]), run_n.path.end_point()) < 0.2
    arrows = [a for a in traj.texts if a.arrow_patch is not None]
    assert len(arrows) == N_ARROWS  # the direction of travel
    assert traj.get_ylim()[0] > traj.get_ylim()[1]  # y down the image, as the camera sees it
    assert traj.get_xlim() == pytest.approx((-52.5, 52.5))  # the whole dish in view
    # the error along the path: against arc length, true and estimate, corners marked
    assert err.get_xlabel() == "arc length along the path s (mm)"
    etexts = [t.get_text() for t in err.get_legend().get_texts()]
    assert etexts[0].startswith("estimated: rmsd") and etexts[1].startswith("true: rmsd 0.07")
    assert "corner" in etexts and "magnified x" in err.get_title()
    assert np.ptp(zoom.get_xlim()) < 2.0  # a window of a millimetre or so


def test_trajectory_on_a_real_bench_has_no_truth_and_no_dish(run_n):
    run = synthetic_run("O", 600, truth=False)
    fig = plots.trajectory_figure(run.ticks, run.path, BENCH_INFO)
    texts = legend_texts(fig)
    assert "true (simulator)" not in texts and not any(t.startswith("dish") for t in texts)
    assert "safety region (r = 48 mm)" in texts and "estimated (Kalman)" in texts
    assert not any(t.startswith("corner") for t in texts)  # a circle has none
    assert_axes_labelled_with_units(fig)


def test_errors_has_displacement_and_heading_with_the_5_deg_band(run_n):
    fig = plots.errors_figure(run_n.ticks, run_n.path, SIM_INFO)
    a1, a2 = fig.axes
    assert a1.get_ylabel() == "displacement error (mm)"
    assert a2.get_ylabel() == "heading error (deg)" and a2.get_xlabel() == "time (s)"
    (band,) = [p for p in a2.patches if p.get_label() == "+-5 deg (paper)"]
    ys = band.get_xy()[:, 1] if isinstance(band, Polygon) else band.get_bbox().intervaly
    assert (min(ys), max(ys)) == (-5.0, 5.0)
    assert isinstance(band, (Polygon, Rectangle))
    texts = legend_texts(fig)
    assert "+-5 deg (paper)" in texts and "turn in place" in texts
    assert any(t.startswith("true position: rmsd 0.07") for t in texts), texts
    # the following phases' 1-deg noise is inside the band; the turns' 30 deg are off scale
    assert any(t.startswith("true heading: 100.0 % of following") for t in texts), texts
    assert 10.0 <= a2.get_ylim()[1] < 30.0
    t_end = run_n.ticks.n / RATE_HZ
    assert a2.get_lines()[-1].get_xdata()[-1] == pytest.approx(t_end, abs=0.02)


def test_field_figure_plots_b_f_direction_and_currents_commanded_and_sensed(run_n):
    fig = plots.field_figure(run_n.ticks, SIM_INFO, "N")
    axs = fig.axes
    assert [a.get_ylabel() for a in axs] == [
        "B (G)", "f (Hz)", "direction (deg)", "coil current amplitude (A)"
    ]  # fmt: skip
    assert axs[-1].get_xlabel() == "time (s)"
    texts = legend_texts(fig)
    for a in "xyz":
        assert f"{a} commanded" in texts and f"{a} sensed" in texts
    # sensed dashed against commanded solid, of the same axis's hue
    lines = {ln.get_label(): ln for ln in axs[-1].get_lines()}
    assert lines["x sensed"].get_linestyle() == "--" and lines["x commanded"].get_linestyle() == "-"
    np.testing.assert_allclose(lines["z commanded"].get_ydata(), run_n.ticks.col("i_z_amp"))
    # a coil driver without a current sense: said so, no sensed lines
    fig = plots.field_figure(synthetic_run("N", 300, sense=False).ticks, SIM_INFO)
    assert not any(t.endswith("sensed") for t in legend_texts(fig))
    assert "no current sense on this coil driver" in [t.get_text() for t in fig.axes[-1].texts]


def test_a_long_run_is_drawn_from_at_most_max_points_per_line(monkeypatch):
    run = synthetic_run("line", 5000)
    monkeypatch.setattr(common, "MAX_POINTS", 1000)
    fig = plots.errors_figure(run.ticks, run.path, SIM_INFO)
    assert max(len(ln.get_xdata()) for ln in fig.axes[0].get_lines()) == 1000
    fig = plots.field_figure(run.ticks, SIM_INFO)
    assert max(len(ln.get_xdata()) for a in fig.axes for ln in a.get_lines()) == 1000


def test_a_figure_that_fails_is_one_line_and_the_others_are_still_written(
    run_n, tmp_path, monkeypatch
):
    saved = []  # what reaches the disk (writing PNGs is the first test's)
    monkeypatch.setattr(plots, "save", lambda fig, p: saved.append((p.name, len(fig.axes))))
    cols = dict(run_n.ticks._c)
    del cols["b_gauss"]  # an old log without a column: only the field figure needs it
    names = tuple(c for c in TICK_COLUMNS if c != "b_gauss")
    broken = SimpleNamespace(ticks=Columns(cols, names), timing=run_n.timing)
    failed = plots.write_all(broken, run_n.path, tmp_path, RATE_HZ)
    assert failed == ["plot field_coils.png not written: KeyError: 'b_gauss'"]
    assert (tmp_path / "events.log").read_text() == f"plots {failed[0]}\n"
    assert saved == [("trajectory.png", 3), ("errors.png", 2), ("timing.png", 1)]
    # a disk that refuses the file: one line too, never an exception out of write_all
    monkeypatch.setattr(plots, "save", lambda fig, p: (_ for _ in ()).throw(OSError(28, "full")))
    failed = plots.write_all(run_n, run_n.path, tmp_path, RATE_HZ)
    assert failed == [f"plot {n} not written: OSError: [Errno 28] full" for n in plots.FIGURES]


def test_timing_shows_every_stage_on_log_bins_with_its_p50_and_p99(run_n):
    fig = plots.timing_figure(run_n.timing)
    (ax,) = fig.axes
    assert ax.get_xscale() == "log" and ax.get_xlabel().startswith("latency (ms")
    assert ax.get_ylabel() == "ticks (count)"
    texts = legend_texts(fig)
    assert len(texts) == 6
    v = run_n.timing.col("track_us") / 1e3
    p50, p99 = np.percentile(v, (50, 99))
    assert f"track: p50 {p50:.3g}, p99 {p99:.3g} ms" in texts
