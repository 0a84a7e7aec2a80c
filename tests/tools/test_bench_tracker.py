"""The tracker benchmark: challenge suite, baseline wrappers, the CLI on a tiny suite and on a
recorded (lossless) video with OTB-style ground truth. No wall clock: the CLI gets a counting
clock, so its timing figures are exact."""

import json
import math

import cv2
import numpy as np
import pytest

from tools import bench_tracker as bt
from tools import make_sequences
from tools.baselines import Estimate, TrackerSpec, from_pixel_box, to_pixel_box, tracker_specs
from tools.challenge_suite import ORIGINAL_SCENARIOS, SCENARIOS, SPECS, build, occlusion_window


class StepClock:
    """hal.Clock that advances step_ns at every reading."""

    def __init__(self, step_ns: int = 1000) -> None:
        self.t = 0
        self.step = step_ns

    def now_ns(self) -> int:
        self.t += self.step
        return self.t

    def sleep_until(self, t_ns: int) -> None:
        self.t = max(self.t, t_ns)


def window_around_the_swimmer(run, w: int = 320, h: int = 256):
    """The run's frames cut to a w x h window around the swimmer's first position, and their
    pixel boxes (OTB's x, y, w, h) shifted into it; asserts the box stays inside. For the tests
    of a recorded clip or an OTB folder, whose claim is the file path and the scoring, not the
    frame's size (whole frames cost ~10 ms each to encode and to decode)."""
    frames = list(run.frames())
    cu, cv = (round(c) for c in frames[0][1].center_px)
    full_h, full_w = frames[0][0].shape[:2]
    u0, v0 = min(max(cu - w // 2, 0), full_w - w), min(max(cv - h // 2, 0), full_h - h)
    out = []
    for image, gt in frames:
        x, y, bw, bh = gt.bbox
        assert u0 <= x and x + bw <= u0 + w and v0 <= y and y + bh <= v0 + h
        box = ",".join(str(v) for v in to_pixel_box((x - u0, y - v0, bw, bh)))
        out.append((np.ascontiguousarray(image[v0 : v0 + h, u0 : u0 + w]), gt, box))
    return out


# ------------------------------------------------------------------------ challenge suite
def test_every_scenario_renders_full_size_frames_with_consistent_truth():
    for name in SCENARIOS:
        run = build(name, 3, seed=2)
        frames = list(run.frames())
        assert len(frames) == 3
        spec = SPECS[name]
        cams = spec.bgr if spec.bgr is not None else (spec.camera,)
        for image, gt in frames:
            shape = (1024, 1280) if len(cams) == 1 else (1024, 1280, 3)
            assert image.shape == shape and image.dtype == np.uint8
            x, y, w, h = gt.bbox
            assert x < gt.center_px[0] < x + w and y < gt.center_px[1] < y + h
            # the body (gray 50 at gain 1, or the scenario's look, in each colour channel) is
            # drawn where the truth says
            u, v = round(gt.center_px[0]), round(gt.center_px[1])
            for c, cam in enumerate(cams):
                plane = image if image.ndim == 2 else image[:, :, c]
                patch = plane[v - 40 : v + 41, u - 40 : u + 41].astype(float)
                reach = 0.6 * (cam.body_gray - cam.water_gray)
                if reach < 0:
                    assert patch.min() < cam.water_gray + reach
                else:
                    assert patch.max() > cam.water_gray + reach
            assert -math.pi <= gt.heading_rad < math.pi


def test_a_scenario_is_the_same_for_the_same_seed_and_differs_for_another():
    a = next(build("distractors", 2, seed=4).frames())[0]
    b = next(build("distractors", 2, seed=4).frames())[0]
    c = next(build("distractors", 2, seed=5).frames())[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_full_length_trajectories_are_fast_and_turn_as_fast_as_the_heading_lag_allows():
    # the seven first scenarios hold both pilots (cruise, fast turns); the appearance ones
    # only change the look, so simulating their 1000 frames too would test nothing more
    speeds, turns = [], []
    for name in ORIGINAL_SCENARIOS:
        tr = build(name, 1000, seed=1).trajectory
        assert len(tr.t_s) == 1000 and tr.t_s[-1] == pytest.approx(9.99)
        assert np.hypot(tr.x_mm, tr.y_mm).max() < 46.5  # the body stays inside the dish
        speeds.append(tr.speed_mm_s.max())
        turns.append(np.degrees(np.abs(np.diff(np.unwrap(tr.heading_rad)))).max() * 100.0)
    assert max(speeds) == pytest.approx(5.0, abs=0.6)
    fast = turns[ORIGINAL_SCENARIOS.index("fast_turns")]
    assert fast > 400.0  # deg/s frame to frame; the lag (0.3 s) limits a 170 deg step to ~570
    assert fast > max(t for n, t in zip(ORIGINAL_SCENARIOS, turns, strict=True) if n == "clean")


def test_the_troubles_are_in_the_frames():
    n = 150
    # +-40 % light within the short run (2 s period)
    run = build("illumination", n, seed=1)
    gains = [run.renderer.illumination_gain(t) for t in run.trajectory.t_s]
    assert max(gains) > 1.39 and min(gains) < 0.62
    # tweezers: exactly 1 s of occluded frames, and dark pixels beside the body then
    run = build("occlusion", n, seed=1)
    t0, t1 = occlusion_window(n)
    flags = [gt.occluded for _, gt in run.frames()]
    assert sum(flags) == round((t1 - t0) * run.fps)
    # debris: dark blobs within 4 mm of the body but never on it
    image, gt = next(build("distractors", n, seed=1).frames())
    x, y, w, h = (round(v) for v in gt.bbox)
    ring = image[y - 40 : y + h + 40, x - 40 : x + w + 40].copy()
    ring[40:-40, 40:-40] = 255
    assert (ring < 100).sum() > 30
    # a shadow dims the water beside the swimmer by > 30 % at its pass (steady light here)
    run = build("shadow", n, seed=1)
    bg = run.renderer.scene.background_u8.astype(np.float64)
    dims = []
    for image, gt in run.frames():
        u, v = round(gt.center_px[0]), round(gt.center_px[1])
        # the water 45 px from the body centre on four sides: the best covered of them
        dims.append(min(
            image[y - 3 : y + 4, x - 3 : x + 4].mean() / bg[y - 3 : y + 4, x - 3 : x + 4].mean()
            for x, y in ((u + 45, v), (u - 45, v), (u, v + 45), (u, v - 45))
        ))  # fmt: skip
    assert min(dims) < 0.7 and max(dims) - min(dims) > 0.25  # and it moves on


# ------------------------------------------------------------------------------ baselines
def test_pixel_boxes_convert_both_ways():
    assert to_pixel_box((9.5, 19.5, 30.0, 10.0)) == (10, 20, 30, 10)
    assert from_pixel_box((10, 20, 30, 10)) == (9.5, 19.5, 30.0, 10.0)
    x, y, w, h = from_pixel_box((10, 20, 31, 11))
    assert (x + w / 2, y + h / 2) == (25.0, 25.0)  # centre x + (w - 1) / 2 of the pixels


def test_every_available_baseline_follows_the_swimmer_for_a_frame():
    frames = list(build("clean", 2, seed=5).frames())
    (img0, gt0), (img1, gt1) = frames
    for key, spec in tracker_specs().items():
        if spec.make is None:
            # only the contrib trackers may be missing, and then the note says what to install
            assert key in ("kcf", "csrt") and "opencv-contrib-python-headless" in spec.note
            continue
        tr = spec.make()
        tr.init(img0, gt0.bbox)
        r = tr.update(img1)
        err = math.hypot(r.center[0] - gt1.center_px[0], r.center[1] - gt1.center_px[1])
        assert err < 10.0, key
        assert not r.lost, key
        assert r.bbox[2] > 0 and r.bbox[3] > 0, key
        # and a BGR frame is taken as well
        tr = spec.make()
        tr.init(cv2.cvtColor(img0, cv2.COLOR_GRAY2BGR), gt0.bbox)
        r = tr.update(cv2.cvtColor(img1, cv2.COLOR_GRAY2BGR))
        assert math.hypot(r.center[0] - gt1.center_px[0], r.center[1] - gt1.center_px[1]) < 10


def test_update_before_init_raises_for_the_wrappers():
    for key in ("fftm", "camshift", "mil"):
        with pytest.raises(RuntimeError):
            tracker_specs()[key].make().update(np.zeros((64, 64), np.uint8))


# ------------------------------------------------------------------------------- scoring
def test_iou_and_failure_episodes():
    assert bt.iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert bt.iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert bt.iou((0, 0, 1, 1), (5, 5, 1, 1)) == 0.0
    assert bt.episodes(np.array([False, True, True, False, True])) == (2, True)
    assert bt.episodes(np.array([True, False, False])) == (1, False)
    assert bt.episodes(np.zeros(4, bool)) == (0, False)


# ------------------------------------------------------------------------------------ CLI
def test_bench_cli_on_a_tiny_suite_writes_the_table_json_and_plot(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["--frames", "12", "--scenarios", "clean,occlusion", "--out", str(out),
            "--trackers", "msftm,meanshift,fftm,camshift"]  # fmt: skip
    assert bt.main(argv, clock=StepClock(1000), cpu_clock=StepClock(500)) == 0
    text = capsys.readouterr().out
    assert "TABLE I" in text and "Accuracy rate" in text and "MSFTM" in text
    doc = json.loads((out / "bench.json").read_text())
    assert set(doc["results"]) == {"clean", "occlusion"}
    assert set(doc["totals"]) == {"msftm", "meanshift", "fftm", "camshift"}
    m = doc["results"]["clean"]["msftm"]
    assert m["frames"] == 11 and m["accuracy"] == 1.0 and m["heading_p95_deg"] < 3.0
    assert m["losses"] == 0 and m["unrecovered"] is False
    # each update is timed between two readings of the injected clocks
    assert m["time_median_ms"] == pytest.approx(0.001) and m["cpu_median_ms"] == pytest.approx(5e-4)
    assert "heading_p95_deg" not in doc["results"]["clean"]["camshift"]
    assert doc["machine"]["cv_threads"] == 1 and "1 mm" in doc["definition"]
    png = (out / "precision.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_bench_cli_rejects_unknown_names_and_a_video_without_gt(tmp_path):
    for argv in (["--scenarios", "moon"], ["--trackers", "nope"], ["--video", "x.avi"]):
        with pytest.raises(SystemExit) as e:
            bt.main([*argv, "--out", str(tmp_path)], clock=StepClock(), cpu_clock=StepClock())
        assert e.value.code == 2


def test_bench_cli_scores_a_recorded_video_with_otb_ground_truth(tmp_path, capsys):
    run = build("fast_turns", 30, seed=3)
    video, gt_file = tmp_path / "clip.avi", tmp_path / "groundtruth_rect.txt"
    # a window of the frames around the swimmer (it moves < 2 mm in 0.3 s)
    frames = window_around_the_swimmer(run)
    # FFV1 is lossless, so the trackers see exactly the rendered frames
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), run.fps, (320, 256), False)
    assert w.isOpened()
    for image, _, _ in frames:
        w.write(image)
    w.release()
    first, lines = frames[0][0], [box for _, _, box in frames]
    # OTB files come with commas, tabs or spaces
    gt_file.write_text(
        "\n".join(ln if i % 2 else ln.replace(",", "\t") for i, ln in enumerate(lines))
    )
    cap = cv2.VideoCapture(str(video))
    ok, back = cap.read()
    cap.release()
    assert ok and np.array_equal(back[:, :, 0], first)
    out = tmp_path / "out"
    argv = ["--video", str(video), "--gt", str(gt_file), "--trackers", "msftm,camshift",
            "--out", str(out), "--no-plot"]  # fmt: skip
    assert bt.main(argv, clock=StepClock(), cpu_clock=StepClock()) == 0
    doc = json.loads((out / "bench.json").read_text())
    assert doc["source"] == "video"
    m = doc["results"]["clip.avi"]["msftm"]
    # the gt box centre is a pixel box's: within half a pixel of the true centre, so the
    # 1 mm accuracy is what it is on the suite; no heading in OTB ground truth
    assert m["frames"] == 29 and m["accuracy"] == 1.0 and m["success"] > 0.9
    assert "heading_p95_deg" not in m
    assert "clip.avi" in capsys.readouterr().out


def test_bench_cli_scores_otb_layout_sequences_with_precision_and_success(tmp_path, capsys):
    root = tmp_path / "lab"
    for name, scen, colour in (
        ("dark_swimmer", "clean", False),
        ("bright", "bright_on_dark", True),
    ):
        (root / name / "img").mkdir(parents=True)
        lines = []
        for image, gt, box in window_around_the_swimmer(build(scen, 8, seed=5)):
            img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if colour else image
            suffix = "jpg" if colour else "png"
            # JPEG at full quality: near-lossless, and the reader must take both kinds
            cv2.imwrite(str(root / name / "img" / f"{gt.index + 1:04d}.{suffix}"), img,
                        [cv2.IMWRITE_JPEG_QUALITY, 100])  # fmt: skip
            lines.append(box)
        (root / name / "groundtruth_rect.txt").write_text("\n".join(lines))
    (root / "not_a_sequence").mkdir()
    out = tmp_path / "out"
    argv = ["--sequences", str(root), "--trackers", "msftm", "--out", str(out), "--no-plot"]
    assert bt.main(argv, clock=StepClock(), cpu_clock=StepClock()) == 0
    doc = json.loads((out / "bench.json").read_text())
    assert doc["source"] == "sequences" and set(doc["results"]) == {"dark_swimmer", "bright"}
    for name in ("dark_swimmer", "bright"):
        m = doc["results"][name]["msftm"]
        assert m["frames"] == 7 and "error" not in m
        assert m["precision_20px"] == 1.0 and m["success"] == 1.0
    assert "precision (centre error <= 20 px)" in capsys.readouterr().out


def test_bench_cli_refuses_a_folder_without_otb_sequences(tmp_path):
    with pytest.raises(SystemExit) as e:
        bt.main(["--sequences", str(tmp_path), "--out", str(tmp_path / "o")],
                clock=StepClock(), cpu_clock=StepClock())  # fmt: skip
    assert e.value.code == 2


def test_heading_is_scored_where_the_body_has_an_axis_and_no_heading_where_it_has_none():
    class Fixed:
        """A tracker that reports heading 0.1 rad while the truth has an axis, else none."""

        def __init__(self, truths):
            self.truths = iter(truths[1:])

        def init(self, image, bbox, heading_rad=None):
            return None

        def update(self, image):
            gt = next(self.truths)
            return Estimate(gt.center, gt.bbox, 0.1 if gt.has_axis else None, 1.0, False)

    img = np.zeros((8, 8), np.uint8)
    truths = [bt.Truth((4.0, 4.0), (2.0, 2.0, 4.0, 4.0), 0.0, a)
              for a in (True, True, None, False, False)]  # fmt: skip
    spec = TrackerSpec("x", "X", lambda: Fixed(truths), heading=True)
    t = bt.run_tracker(iter((img, g) for g in truths), spec, StepClock(), StepClock())
    m = bt.metrics(t)
    # scored: the frame with an axis (5.7 deg off) and the two without one (no heading: right)
    assert t.head_deg == pytest.approx([5.7295780], abs=1e-6)
    assert m["no_heading_no_axis"] == 1.0 and m["iou_mean"] == 1.0


def test_rendered_otb_sequences_are_scored_end_to_end_beside_csrt_and_kcf(tmp_path, capsys):
    root = tmp_path / "seq"
    assert make_sequences.main([str(root), "--scenarios", "outline,tumbling", "--frames", "8"]) == 0
    # the layout a lab's recordings take: cropped frames around the robot, OTB boxes
    first = cv2.imread(str(root / "tumbling" / "img" / "0001.png"), cv2.IMREAD_UNCHANGED)
    assert first.ndim == 2 and first.shape[0] < 400 and first.shape[1] < 400
    boxes = (root / "outline" / "groundtruth_rect.txt").read_text().split()
    assert len(boxes) == 8 and len(sorted((root / "outline" / "img").iterdir())) == 8
    out = tmp_path / "out"
    argv = ["--sequences", str(root), "--trackers", "msftm,kcf,csrt", "--out", str(out),
            "--no-plot"]  # fmt: skip
    assert bt.main(argv, clock=StepClock(), cpu_clock=StepClock()) == 0
    doc = json.loads((out / "bench.json").read_text())
    for name in ("outline", "tumbling"):
        m = doc["results"][name]["msftm"]
        assert m["frames"] == 7 and m["precision_20px"] == 1.0 and m["success"] == 1.0
    specs = tracker_specs()
    for key in ("kcf", "csrt"):
        if specs[key].make is None:  # no contrib build here: skipped, and the note says so
            assert key not in doc["trackers"] and any(key.upper() in n for n in doc["skipped"])
            continue
        # in the same run, on the same frames
        assert all(doc["results"][n][key]["frames"] == 7 for n in ("outline", "tumbling"))
        assert "speedup_median" in doc[f"msftm_vs_{key}"]
    assert "precision (centre error <= 20 px)" in capsys.readouterr().out
