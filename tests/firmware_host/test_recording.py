"""`run --record raw|overlay`: the size said and checked before, every frame on the virtual
clock, the overlay drawn where the path and the swimmer are, drops (never a blocked tick)
when the recorder process falls behind on the wall clock, a dead recorder never hanging the
loop, and the recorder process joined at the end."""

from __future__ import annotations

import csv
import json
import os
import signal
import threading

import numpy as np
import pytest

from firmware_host import session
from firmware_host.cli import main
from firmware_host.config import ConfigError
from firmware_host.recording import RunRecorder, pick_overlay_format
from firmware_host.ticklog import IDX, N_FIELDS

CFG = "configs/sim.toml"
# small frames (5 px/mm, the dish centre at the image centre): a 1 s run is cheap
SMALL = [
    "sim.camera.width_px=320", "sim.camera.height_px=256", "camera_map.u0_px=160",
    "camera_map.v0_px=128", "camera_map.px_per_mm=5", "tracker.body_length_px=40",
    "tracker.body_width_px=10",
]  # fmt: skip


def _recorder(mode, sets=(), record_fps_hz=None, **kw) -> RunRecorder:
    cfg = session.resolve_config(CFG, list(sets))
    return RunRecorder(mode, cfg, session.get_path("O", cfg), record_fps_hz, **kw)


def test_raw_says_its_size_a_minute_and_what_the_duration_needs():
    # the paper's camera: 1280 x 1024 Mono8 at 100 fps is 7.9 GB a minute (README, console)
    rec = _recorder("raw", ["run.duration_s=60"], free_bytes=lambda p: 20 * 10**9)
    line = rec.plan("runs")
    assert "1280 x 1024 Mono8 at 100 frames/s" in line
    assert "7.9 GB/min, 60 s need 7.9 GB, 20.0 GB free" in line
    half = _recorder("raw", ["run.duration_s=60"], record_fps_hz=50.0, free_bytes=lambda p: 2e10)
    assert "3.9 GB/min" in half.plan("runs")  # --record-fps 50: half the frames


def test_raw_is_refused_with_exit_2_and_nothing_started_when_the_disk_is_too_small(
    tmp_path, capsys, monkeypatch
):
    from firmware_host import recording

    monkeypatch.setattr(recording, "disk_free_bytes", lambda p: 2 * 10**9)  # 2 GB free
    out = tmp_path / "runs"
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(out), "--record", "raw"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "exit 2: bad input" in err
    # 120 s (run.duration_s) of 7.9 GB/min does not fit in 2 GB
    assert "--record raw refused" in err and "15.7 GB" in err and "2.0 GB free" in err
    assert not out.exists()


def test_record_fps_without_record_is_bad_input(tmp_path, capsys):
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(tmp_path), "--record-fps", "5"]
    assert main(argv) == 2
    assert "--record-fps needs --record" in capsys.readouterr().err


def test_overlay_falls_back_to_avi_when_the_mp4_codec_is_missing(tmp_path):
    fourcc, suffix, note = pick_overlay_format(tmp_path, (("XXXX", ".mp4"), ("MJPG", ".avi")))
    assert (fourcc, suffix) == ("MJPG", ".avi")
    assert note == "XXXX .mp4 not available in this OpenCV: MJPG .avi"
    assert not list(tmp_path.iterdir())  # the probes are gone


@pytest.fixture(scope="module")
def overlay_run(tmp_path_factory):
    """1 s of path O on the virtual clock, recorded as an overlay video."""
    cfg = session.resolve_config(CFG, [*SMALL, "run.duration_s=1.0"])
    rec = RunRecorder("overlay", cfg, session.get_path("O", cfg))
    out = tmp_path_factory.mktemp("rec")
    rec.plan(out)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
        s, run_dir, result = session.execute(cfg, "O", out, recorder=rec)
    return s, run_dir, result


def test_overlay_on_the_virtual_clock_records_every_frame_the_loop_tracked(overlay_run):
    import cv2

    s, run_dir, result = overlay_run
    r = s["recording"]
    assert json.loads((run_dir / "summary.json").read_text())["recording"] == r
    seqs = result.ticks.col("frame_seq")
    tracked = np.unique(seqs[np.isfinite(seqs)]).astype(int)
    assert len(tracked) >= 95  # 1 s at 100 frames/s
    assert r["frames"] == len(tracked) and r["dropped"] == 0 and r["failed"] == 0
    assert r["file"] == "overlay.mp4"  # this OpenCV writes MP4 (the AVI is the fallback)
    cap = cv2.VideoCapture(str(run_dir / r["file"]))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == r["frames"]
    ok, img = cap.read()
    assert ok and img.shape == (256, 320, 3)
    cap.release()
    rows = list(csv.DictReader(open(run_dir / r["csv"])))
    assert [int(row["seq"]) for row in rows] == tracked.tolist()  # in order, none twice


def _record(**vals) -> np.ndarray:
    rec = np.full(N_FIELDS, np.nan)
    for k, v in vals.items():
        rec[IDX[k]] = v
    return rec


def test_the_overlay_draws_the_path_the_box_the_reference_and_the_heading():
    from firmware_host import overlay
    from hal import CameraCalibration

    cam = CameraCalibration(px_per_mm=5.0, u0_px=160.0, v0_px=128.0)
    path = session.get_path("O", session.resolve_config(CFG, []))
    painter = overlay.OverlayPainter(overlay.path_px(path, cam), cam)
    gray = np.full((256, 320), 128, np.uint8)
    x, y = path.point_at(0.0)  # the swimmer at the path's start, heading +y (down)
    rec = _record(
        t_ns=1.5e9, state=2, phase=0, b_gauss=60.0, f_hz=11.0, est_x_mm=x - 3.0, est_y_mm=y,
        est_heading_deg=90.0, ref_x_mm=x, ref_y_mm=y - 10.0, box_u_px=100, box_v_px=60,
        box_w_px=20, box_h_px=40, lost=0,
    )  # fmt: skip
    img = painter.draw(gray, rec)
    assert img.shape == (256, 320, 3) and gray.max() == 128  # the frame itself is untouched

    def colour_at(x_mm, y_mm):
        u, v = cam.to_px(x_mm, y_mm)
        return tuple(int(c) for c in img[round(v), round(u)])

    assert colour_at(*path.point_at(60.0)) == overlay.PATH_BGR
    assert tuple(img[60, 110]) == overlay.BOX_BGR  # the box's top edge

    def near(c, ref):  # anti-aliased lines: the colour within a few levels
        return max(abs(a - b) for a, b in zip(c, ref, strict=True)) < 40

    # the heading arrow: 8 mm from the estimate along +y
    assert near(colour_at(x - 3.0, y + 4.0), overlay.BOX_BGR)
    ring = [colour_at(x + dx, y - 10.0) for dx in (-1.0, 1.0)]  # the 1 mm reference ring
    assert all(near(c, overlay.REF_BGR) for c in ring), ring
    lost = painter.draw(gray, _record(**{**{k: rec[IDX[k]] for k in IDX}, "lost": 1.0}))
    assert tuple(lost[60, 110]) == overlay.LOST_BGR  # a lost swimmer: the box turns red
    assert overlay.status_text(rec) == "t 1.50 s  RUNNING follow  B 60.0 G  f 11.0 Hz"


def _publish(rec, k0, k1):
    image = np.zeros((256, 320), np.uint8)
    for k in range(k0, k1):
        rec.publish(_record(frame_t_ns=k * 10_000_000, frame_seq=k, t_ns=k * 1e7, tick=k), image)


def _in_thread(fn, *args) -> bool:
    """fn(*args) ran to its end within 60 s (a wait that never ends fails, not hangs)."""
    t = threading.Thread(target=fn, args=args, daemon=True)
    t.start()
    t.join(60.0)
    return not t.is_alive()


def test_on_the_wall_clock_a_stalled_recorder_drops_frames_and_never_blocks_the_loop(tmp_path):
    rec = _recorder("overlay", [*SMALL, "run.realtime=true"])
    assert not rec.block
    rec.plan(tmp_path)
    rec.open(tmp_path)
    proc = rec._proc
    _publish(rec, 0, 1)
    assert rec._wait_until(lambda: rec.frames.taken == 1)  # the recorder has frame 0
    os.kill(proc.pid, signal.SIGSTOP)  # the recorder process stalls (a busy disk, a core)
    os.waitpid(proc.pid, os.WUNTRACED)  # ... and is stopped before the loop goes on
    assert _in_thread(_publish, rec, 1, 100)  # 99 frames to a stalled recorder: none waited
    os.kill(proc.pid, signal.SIGCONT)
    kept = rec.frames.n_slots - 1  # the ring's slots but the one that may be mid-write
    assert kept == 31  # 0.32 s at 100 frames/s
    r = rec.close()
    assert proc.returncode == 0  # joined
    assert r["frames"] == 1 + kept and r["dropped"] == 99 - kept and r["failed"] == 0
    assert rec.offered == 100
    rows = list(csv.DictReader(open(tmp_path / "overlay.csv")))
    assert [int(row["seq"]) for row in rows] == [0, *range(100 - kept, 100)]


def test_on_the_virtual_clock_a_dead_recorder_fails_the_recording_not_the_loop(tmp_path):
    rec = _recorder("raw", SMALL)
    assert rec.block
    rec.plan(tmp_path)
    rec.open(tmp_path)
    proc = rec._proc
    proc.kill()  # the recorder process dies before it took a frame
    proc.wait()
    # the loop waits for room only once the ring is full: then sees the recorder gone
    assert _in_thread(_publish, rec, 0, 40)
    slots = rec.frames.n_slots - 1  # frames the ring took before the loop had to wait
    r = rec.close()
    assert r["frames"] == 0 and r["dropped"] == slots and r["failed"] == 40 - slots
    assert "recorder process ended (exit code -9)" in r["error"]
    assert rec.close() is r  # idempotent


def test_a_bad_record_mode_or_rate_is_bad_input():
    with pytest.raises(ConfigError, match="one of raw, overlay"):
        _recorder("mp4")
    with pytest.raises(ConfigError, match="--record-fps"):
        _recorder("raw", record_fps_hz=0.0)


def test_raw_on_the_virtual_clock_is_every_frame_lossless_in_seq_order(tmp_path):
    import cv2

    cfg = session.resolve_config(CFG, [*SMALL, "run.duration_s=0.3"])
    rec = RunRecorder("raw", cfg, session.get_path("O", cfg))
    assert "320 x 256 Mono8 at 100 frames/s" in rec.plan(tmp_path)
    seen = {}
    publish = rec.publish

    def keep(record, image):  # the frames exactly as the loop handed them over
        if image is not None:
            seen[int(record[IDX["frame_seq"]])] = image.copy()
        publish(record, image)

    rec.publish = keep
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
        s, run_dir, _ = session.execute(cfg, "O", tmp_path, recorder=rec)
    r = s["recording"]
    assert r["file"] == "rec.avi" and r["frames"] == len(seen) >= 28 and r["dropped"] == 0
    rows = list(csv.DictReader(open(run_dir / "rec.csv")))
    assert [int(row["seq"]) for row in rows] == sorted(seen)
    cap = cv2.VideoCapture(str(run_dir / "rec.avi"))
    for row in rows:
        ok, img = cap.read()
        assert ok and np.array_equal(img[:, :, 0], seen[int(row["seq"])])  # lossless
    cap.release()


def test_a_frame_not_of_this_tick_and_frames_between_record_slots_are_not_recorded(tmp_path):
    rec = _recorder("raw", SMALL, record_fps_hz=25.0)  # one frame of every 4 at 100 fps
    rec.plan(tmp_path)
    rec.open(tmp_path)
    image = np.zeros((256, 320), np.uint8)
    rec.publish(_record(), image)  # the start-up's frame: no seq, no time in this record
    # 10 frames kept: more than the ring's room (7 at 25 frames/s), published before the
    # recorder process is up: the loop waits for it, woken by its first read
    assert rec.frames.room() == 7
    for k in range(40):
        rec.publish(_record(frame_t_ns=k * 10_000_000, frame_seq=k), image)
    r = rec.close()
    assert rec.offered == 10 and r["frames"] == 10 and r["fps"] == 25.0
    assert r["dropped"] == 0 and r["error"] is None
    rows = list(csv.DictReader(open(tmp_path / "rec.csv")))
    assert [int(row["seq"]) for row in rows] == list(range(0, 40, 4))
