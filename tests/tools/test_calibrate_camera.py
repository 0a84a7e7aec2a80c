"""Camera calibration on rendered images of known geometry."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from firmware_host import config
from firmware_host.bench_config import BenchConfig
from hal import CameraCalibration
from sim_hal import SimCameraParams, SwimmerParams, SwimmerRenderer
from tests.tools.render_targets import render_checkerboard, render_dish
from tools import calibrate_camera, calibration_overlay, camera_geometry
from tools.camera_geometry import board_grid_mm, calibrate_checkerboard, calibrate_rim

ROOT = Path(__file__).resolve().parents[2]
SIZE = (800, 640)


def _assert_close(got: CameraCalibration, want: CameraCalibration) -> None:
    assert got.px_per_mm == pytest.approx(want.px_per_mm, rel=0.005)  # scale within 0.5 %
    assert math.degrees(abs(got.rotation_rad - want.rotation_rad)) < 0.2
    assert math.hypot(got.u0_px - want.u0_px, got.v0_px - want.v0_px) < 1.0


@pytest.mark.parametrize(
    ("px_per_mm", "u0", "v0", "rot_deg", "want_deg"),
    [
        (7.3, 405.4, 318.7, 3.7, 3.7),
        (5.1, 380.0, 333.3, -31.0, -31.0),
        (6.2, 410.9, 300.2, 178.0, -2.0),  # upside down: the same board, axes nearest the image
    ],
)
def test_checkerboard_recovers_scale_rotation_and_origin(px_per_mm, u0, v0, rot_deg, want_deg):
    rng = np.random.default_rng(7)
    truth = CameraCalibration(px_per_mm, u0, v0, math.radians(rot_deg))
    img = render_checkerboard(truth, 9, 6, 8.0, SIZE, rng, ss=3)
    r = calibrate_checkerboard(img, 9, 6, 8.0, lens=False)
    want = CameraCalibration(px_per_mm, u0, v0, math.radians(want_deg))
    _assert_close(r.fit.calibration, want)
    assert r.fit.n_points == 54 and r.fit.rms_px < 0.3


def test_checkerboard_origin_can_be_given_as_a_pixel():
    rng = np.random.default_rng(8)
    truth = CameraCalibration(7.0, 400.0, 320.0, math.radians(10.0))
    img = render_checkerboard(truth, 9, 6, 8.0, SIZE, rng, ss=3)
    r = calibrate_checkerboard(img, 9, 6, 8.0, origin_px=(390.5, 311.25), lens=False)
    c = r.fit.calibration
    assert (c.u0_px, c.v0_px) == (390.5, 311.25)
    assert c.px_per_mm == pytest.approx(7.0, rel=0.005)


def test_checkerboard_lens_distortion_is_estimated_and_taken_out():
    rng = np.random.default_rng(9)
    truth = CameraCalibration(7.3, 640.0, 512.0, math.radians(-2.1))
    f = 2560.0
    k = np.array([[f, 0, 639.5], [0, f, 511.5], [0, 0, 1.0]])
    dist = np.array([-0.15, 0.0, 0.0, 0.0, 0.0])
    img = render_checkerboard(truth, 9, 6, 10.0, (1280, 1024), rng, ss=2, lens=(k, dist))
    r = calibrate_checkerboard(img, 9, 6, 10.0, focal_px=f)
    assert r.lens.k1 == pytest.approx(-0.15, rel=0.2)
    _assert_close(r.fit_undistorted.calibration, truth)
    # the barrel shrinks the board: the map without the lens model is biased and fits worse
    assert r.fit.calibration.px_per_mm < truth.px_per_mm * 0.999
    assert r.fit_undistorted.max_px < r.fit.max_px
    # the map with the lens model (what the CLI writes) takes the pixels as the camera sees
    # them to where they truly are on the board; the one without errs at the board's edge
    cal = r.fit_undistorted.calibration
    assert cal.has_lens and cal.lens_k1 == r.lens.k1 and cal.lens_f_px == f
    true_map = replace(truth, lens_f_px=f, lens_cx_px=639.5, lens_cy_px=511.5, lens_k1=-0.15)
    err_lens = [math.dist(cal.to_mm(u, v), true_map.to_mm(u, v)) for u, v in r.corners_px]
    err_none = [math.dist(r.fit.calibration.to_mm(u, v), true_map.to_mm(u, v))
                for u, v in r.corners_px]  # fmt: skip
    assert max(err_lens) < 0.02 < max(err_none), (max(err_lens), max(err_none))
    # and beyond the board, at the edge of the view where the swimmer can be, by far more
    edge = [(40.0, 511.5), (1240.0, 511.5), (639.5, 40.0), (639.5, 984.0), (120.0, 100.0)]
    err_lens = [math.dist(cal.to_mm(u, v), true_map.to_mm(u, v)) for u, v in edge]
    err_none = [math.dist(r.fit.calibration.to_mm(u, v), true_map.to_mm(u, v)) for u, v in edge]
    assert max(err_lens) < 0.1 < 0.5 < max(err_none), (max(err_lens), max(err_none))


def test_checkerboard_not_in_view_is_an_error():
    with pytest.raises(ValueError, match="no 9 x 6 checkerboard"):
        calibrate_checkerboard(np.full((200, 300), 128, np.uint8), 9, 6, 8.0)


def test_rim_recovers_scale_and_origin_of_the_simulated_dish():
    truth = CameraCalibration(8.7, 618.2, 531.6, 0.0)
    img = render_dish(truth, 50.0, (1280, 1024), seed=5)
    r = calibrate_rim(img, 100.0, rotation_rad=math.radians(1.5))
    want = CameraCalibration(8.7, 618.2, 531.6, math.radians(1.5))
    _assert_close(r.fit.calibration, want)
    assert r.n_points > 500 and r.rms_px < 0.5


def test_rim_is_found_with_the_swimmer_beside_the_wall():
    truth = CameraCalibration(9.6, 641.0, 505.0, 0.0)
    cam = SimCameraParams()
    rend = SwimmerRenderer(cam, SwimmerParams(), truth, 50.0, np.random.default_rng(3))
    img = rend.render(0.0, 46.0, 0.0, 0.4, 0.0, noise_offset=0).image  # 4 mm from the wall
    r = calibrate_rim(img, 100.0)
    _assert_close(r.fit.calibration, truth)


def test_rim_edge_choice_inner_wall_or_strongest_contrast():
    # water (170) -> dark rim (35) at 50 mm; rim -> a bright outside (250) at 53 mm
    truth = CameraCalibration(6.0, 640.0, 512.0, 0.0)
    img = render_dish(truth, 50.0, (1280, 1024), seed=6, outside_gray=250.0, vignetting=0.0)
    inner = calibrate_rim(img, 100.0, edge="inner")
    assert inner.radius_px == pytest.approx(300.0, abs=0.5)
    strongest = calibrate_rim(img, 106.0, edge="strongest")
    assert strongest.radius_px == pytest.approx(318.0, abs=0.5)
    assert strongest.fit.calibration.px_per_mm == pytest.approx(6.0, rel=0.005)


# ---- the command line --------------------------------------------------------------------------
BOARD_TRUTH = CameraCalibration(7.1, 402.0, 315.5, math.radians(4.0))


@pytest.fixture(scope="module")
def board_file(tmp_path_factory) -> Path:
    """The board of BOARD_TRUTH as a PNG, rendered once for the command-line and overlay
    tests (none of them changes it)."""
    img = render_checkerboard(BOARD_TRUTH, 9, 6, 8.0, SIZE, np.random.default_rng(4), ss=3)
    path = tmp_path_factory.mktemp("board") / "board.png"
    cv2.imwrite(str(path), img)
    return path


# find_corners' result per image (its bytes) and board size: the command-line tests read the
# same PNG five times, and the corner search is ~0.25 s of CPU each (a pure function of them)
_CORNERS: dict[tuple, np.ndarray | None] = {}


@pytest.fixture
def board_png(board_file, monkeypatch) -> Path:
    """board_file, with the corner search of an image done once per module: the first test
    to read it searches, the others get the same corners (a copy)."""
    search = camera_geometry.find_corners

    def find_once(image: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
        digest = hashlib.sha256(np.ascontiguousarray(image)).digest()
        key = (image.shape, image.dtype.str, digest, cols, rows)
        if key not in _CORNERS:
            _CORNERS[key] = search(image, cols, rows)
        got = _CORNERS[key]
        return None if got is None else got.copy()

    monkeypatch.setattr(camera_geometry, "find_corners", find_once)
    return board_file


def test_cli_writes_the_camera_map_that_run_reads(board_png, tmp_path, capsys):
    truth, png = BOARD_TRUTH, board_png
    cfg = tmp_path / "bench.toml"
    shutil.copy(ROOT / "configs" / "sim.toml", cfg)
    before = cfg.read_text()
    code = calibrate_camera.main(
        ["--image", str(png), "--checkerboard", "9x6", "--square-mm", "8",
         "--write", str(cfg), "--report", str(tmp_path / "map.json")]
    )  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert out.startswith("[camera_map]") and "written to" in out
    loaded = config.load(BenchConfig, cfg).camera_map
    _assert_close(loaded, truth)
    # everything outside [camera_map] is as it was
    after = cfg.read_text()
    head = before.split("[camera_map]")[0]
    tail = before.split("[servo]")[1]
    assert after.startswith(head) and after.endswith(tail)
    report = json.loads((tmp_path / "map.json").read_text())
    assert report["method"] == "checkerboard" and "k1" in report["lens"]
    assert report["camera_map"]["px_per_mm"] == loaded.px_per_mm
    # the lens model is written with the map, and read back by the config
    assert f"lens_k1 = {report['lens']['k1']!r}" in out
    assert loaded.lens_k1 == report["lens"]["k1"] and loaded.lens_f_px == report["lens"]["f_px"]
    assert report["read_back"]["lens_k1"] == loaded.lens_k1
    # --no-lens: an ideal lens, no lens keys
    code = calibrate_camera.main(
        ["--image", str(png), "--checkerboard", "9x6", "--square-mm", "8", "--no-lens",
         "--write", str(cfg)]
    )  # fmt: skip
    assert code == 0 and "lens_k1" not in capsys.readouterr().out
    assert not config.load(BenchConfig, cfg).camera_map.has_lens


def test_cli_appends_the_section_to_a_file_without_one(board_png, tmp_path):
    png = board_png
    cfg = tmp_path / "map.toml"
    cfg.write_text('[run]\nname = "bench"\n')
    args = ["--image", str(png), "--checkerboard", "9x6", "--square-mm", "8", "--no-lens"]
    assert calibrate_camera.main([*args, "--write", str(cfg)]) == 0
    text = cfg.read_text()
    assert text.startswith('[run]\nname = "bench"\n\n[camera_map]')
    assert calibrate_camera.main([*args, "--write", str(cfg)]) == 0  # again: replaced, not added
    assert cfg.read_text().count("[camera_map]") == 1


def test_cli_target_not_found_exits_1_with_one_line(tmp_path, capsys):
    png = tmp_path / "blank.png"
    cv2.imwrite(str(png), np.full((100, 120), 90, np.uint8))
    code = calibrate_camera.main(["--image", str(png), "--rim-diameter-mm", "100"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "no dish rim" in err


def test_cli_bad_input_exits_2(board_png, tmp_path, capsys):
    code = calibrate_camera.main(["--image", str(tmp_path / "x.png"), "--rim-diameter-mm", "9"])
    assert code == 2 and "image not found" in capsys.readouterr().err
    code = calibrate_camera.main(["--image", str(board_png), "--checkerboard", "9x6"])
    assert code == 2 and "--square-mm" in capsys.readouterr().err


# ---- the overlay: the fit drawn on the image, to check by eye -----------------------------------


def test_checkerboard_overlay_rings_every_corner_beside_the_report(board_png, tmp_path, capsys):
    report = tmp_path / "out" / "map.json"
    args = ["--image", str(board_png), "--checkerboard", "9x6", "--square-mm", "8"]
    assert calibrate_camera.main([*args, "--report", str(report)]) == 0
    over = tmp_path / "out" / "map.png"  # beside the report
    assert f"overlay (check the fit by eye): {over}" in capsys.readouterr().out
    full = cv2.imread(str(over), cv2.IMREAD_COLOR)
    # the image at full resolution (a pixel's error shows), the figures and loupes below it
    assert full.shape[1] == SIZE[0] and full.shape[0] > SIZE[1] + 100
    img = full[: SIZE[1]]
    # a green ring around every corner of the board (where the truth puts them)
    green = (img[..., 1] > 150) & (img[..., 2] < 120) & (img[..., 0] < 120)
    grid = board_grid_mm(9, 6, 8.0)
    for x, y in grid:
        u, v = BOARD_TRUTH.to_px(x, y)
        u, v = round(u), round(v)
        ring = green[v - 9 : v + 10, u - 9 : u + 10]
        hole = green[v - 1 : v + 2, u - 1 : u + 2]  # a ring, not a dot: the corner stays visible
        assert ring.sum() > 10 and not hole.any(), (u, v)
    assert green.sum() < 60 * len(grid)  # and not much else green on a grey image


def test_the_overlay_goes_beside_the_output_or_where_asked():
    ns = calibrate_camera._parser().parse_args
    base = ["--image", "b.png", "--rim-diameter-mm", "100"]
    assert calibrate_camera.overlay_path(ns([*base, "--overlay", "x/o.png"])) == Path("x/o.png")
    got = calibrate_camera.overlay_path(ns([*base, "--report", "r/m.json", "--write", "c/b.toml"]))
    assert got == Path("r/m.png")
    got = calibrate_camera.overlay_path(ns([*base, "--write", "configs/bench.toml"]))
    assert got == Path("configs/bench_camera_map.png")
    assert calibrate_camera.overlay_path(ns(base)) is None  # only printed: no picture


def test_predicted_corners_follow_a_given_origin_and_show_a_wrong_scale():
    # corners exactly where a map puts a board; the world origin elsewhere (a given pixel)
    grid = board_grid_mm(9, 6, 8.0)
    board = CameraCalibration(7.0, 400.0, 320.0, math.radians(10.0))
    corners = np.array([board.to_px(x, y) for x, y in grid])
    cal = replace(board, u0_px=390.5, v0_px=311.25)  # the same map, origin moved
    pred = calibration_overlay.predicted_corners_px(cal, grid, corners)
    assert np.abs(pred - corners).max() < 1e-9  # the origin moves the world, not the board
    wrong = replace(cal, px_per_mm=cal.px_per_mm * 1.01)  # 1 % off: the outer corners move
    pred = calibration_overlay.predicted_corners_px(wrong, grid, corners)
    assert np.abs(pred - corners).max() > 1.5
    lens = replace(cal, lens_f_px=1600.0, lens_cx_px=399.5, lens_cy_px=319.5, lens_k1=-0.1)
    seen = np.array([lens.distort_px(u, v) for u, v in corners])  # as a barrel lens shows them
    pred = calibration_overlay.predicted_corners_px(lens, grid, seen)
    assert np.abs(pred - seen).max() < 1e-6  # through the lens model, where the camera sees


def test_rim_overlay_draws_the_fitted_circle_and_its_edge_points(tmp_path, capsys):
    truth = CameraCalibration(5.0, 400.0, 320.0, 0.0)
    png = tmp_path / "dish.png"
    cv2.imwrite(str(png), render_dish(truth, 50.0, SIZE, seed=5))
    over = tmp_path / "rim_check.png"
    code = calibrate_camera.main(
        ["--image", str(png), "--rim-diameter-mm", "100", "--overlay", str(over)]
    )
    assert code == 0 and f"overlay (check the fit by eye): {over}" in capsys.readouterr().out
    o = cv2.imread(str(over), cv2.IMREAD_COLOR)[: SIZE[1]]  # the image, not the strip below
    red = (o[..., 2] > 180) & (o[..., 1] < 100) & (o[..., 0] < 100)
    vv, uu = np.nonzero(red)
    r_px = np.hypot(uu - 400.0, vv - 320.0)
    assert (np.abs(r_px - 250.0) < 2.0).sum() > 1200 and (r_px > 255).sum() == 0  # the circle
    green = (o[..., 1] > 150) & (o[..., 2] < 120) & (o[..., 0] < 120)
    gv, gu = np.nonzero(green)
    g_r = np.hypot(gu - 400.0, gv - 320.0)
    far = g_r > 100  # beside the y axis arrow at the centre: the edge points, on the rim
    assert far.sum() > 500 and (np.abs(g_r[far] - 250.0) < 4.0).mean() > 0.95
