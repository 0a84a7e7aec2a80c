"""The camera backends without the bench: VmbPy faked, OpenCV on synthetic clips."""

from __future__ import annotations

import queue
import sys
import threading

import cv2
import numpy as np
import pytest

from hal import Camera
from hal.backends.opencv_camera import (
    OpenCVCamera,
    OpenCVCameraError,
    OpenCVCameraParams,
)
from hal.backends.vimba_camera import (
    CameraClockMap,
    VimbaCamera,
    VimbaCameraError,
    VimbaCameraParams,
    VimbaUnavailable,
    check_driver,
)
from sim_hal import VirtualClock
from tests.firmware_host.fakes import FakeClock
from tests.hal.backends import fake_vmbpy

MS = 1_000_000


def _img(k: int, shape=(48, 64)) -> np.ndarray:
    """A frame that says which it is: value k everywhere but a gradient row."""
    a = np.full(shape, k % 256, dtype=np.uint8)
    a[0] = np.arange(shape[1], dtype=np.uint8)
    return a


def _vimba(params: VimbaCameraParams | None = None, clock=None):
    cam = fake_vmbpy.FakeCamera()
    mod = fake_vmbpy.make_module([cam])
    clock = clock or FakeClock(1_000 * MS)
    return VimbaCamera(params or VimbaCameraParams(), clock, vmbpy=mod), cam, mod, clock


# ---- Allied Vision (VmbPy) -------------------------------------------------------------------
def test_vimba_camera_is_a_hal_camera():
    assert isinstance(_vimba()[0], Camera)


def test_vimba_open_applies_mono8_exposure_gain_roi_and_rate_from_config():
    p = VimbaCameraParams(
        exposure_us=3000.0, gain_db=6.0, frame_rate_hz=100.0,
        roi_x_px=320, roi_y_px=256, roi_width_px=640, roi_height_px=512, buffer_count=6,
    )  # fmt: skip
    vc, cam, _, _ = _vimba(p)
    vc.open()
    f = cam.features
    assert cam.pixel_format == fake_vmbpy.PixelFormat.Mono8
    assert f["ExposureAuto"].get() == "Off" and f["GainAuto"].get() == "Off"
    assert f["ExposureTime"].get() == 3000.0 and f["Gain"].get() == 6.0
    assert (f["Width"].get(), f["Height"].get()) == (640, 512)
    assert (f["OffsetX"].get(), f["OffsetY"].get()) == (320, 256)
    assert f["OffsetX"].history[0] == 0  # offsets cleared before the size was set
    assert f["AcquisitionFrameRateEnable"].get() is True
    assert f["AcquisitionFrameRate"].get() == 100.0
    assert cam.started == 1 and cam.buffer_count == 6
    assert cam.latches == p.latch_tries and vc.stats.latch_bracket_ns == 0
    vc.close()


def test_vimba_full_sensor_when_roi_size_is_zero():
    vc, cam, _, _ = _vimba(VimbaCameraParams(roi_x_px=16, roi_y_px=8))
    vc.open()
    assert (cam.features["Width"].get(), cam.features["Height"].get()) == (1264, 1016)
    vc.close()


def test_vimba_read_gives_the_newest_frame_once_and_counts_what_was_lost():
    vc, cam, _, clock = _vimba()
    vc.open()
    assert vc.read() is None
    cam.emit(_img(0), 100, 0)
    cam.emit(_img(1), 101, 10 * MS)  # overwrites 100 before the loop read it
    f = vc.read()
    assert f.seq == 1 and np.array_equal(f.image, _img(1)) and f.image.shape == (48, 64)
    assert vc.read() is None
    cam.emit(_img(4), 104, 40 * MS)  # 102 and 103 never arrived
    cam.emit(_img(5), 105, 50 * MS, fake_vmbpy.FrameStatus.Incomplete)
    f = vc.read()
    assert f.seq == 4
    assert vc.read() is None
    s = vc.stats
    assert (s.received, s.delivered, s.skipped, s.dropped, s.incomplete) == (3, 2, 1, 2, 1)
    assert len(cam.queued) == 4  # every buffer went back to the driver
    vc.close()


def test_vimba_frame_owns_its_pixels_after_the_buffer_is_requeued():
    vc, cam, _, _ = _vimba()
    vc.open()
    buf = _img(7)
    cam.emit(buf, 0, 0)
    buf[:] = 0  # the driver reuses its buffer
    assert vc.read().image[5, 5] == 7
    vc.close()


def test_vimba_frame_time_is_the_exposure_midpoint_on_the_loop_clock():
    p = VimbaCameraParams(exposure_us=3000.0)
    vc, cam, _, clock = _vimba(p)
    cam.camera_ns = 5_000 * MS  # the camera's counter when latched, at loop time 1000 ms
    vc.open()
    clock.t_ns = 1_000 * MS + 14 * MS  # arrival: exposure start + 14 ms (exposure, transfer)
    cam.emit(_img(0), 0, 5_000 * MS + 10 * MS)
    f = vc.read()
    assert f.t_ns == 1_000 * MS + 10 * MS + 1_500_000
    vc.close()


def test_vimba_timestamp_at_exposure_end_takes_half_the_exposure_off():
    p = VimbaCameraParams(exposure_us=3000.0, timestamp_at="exposure_end")
    vc, cam, _, clock = _vimba(p)
    vc.open()
    clock.t_ns += 20 * MS
    cam.emit(_img(0), 0, 10 * MS)
    assert vc.read().t_ns == 1_000 * MS + 10 * MS - 1_500_000
    vc.close()


def test_vimba_refuses_a_roi_the_sensor_does_not_allow_and_releases_the_camera():
    vc, cam, mod, _ = _vimba(VimbaCameraParams(roi_width_px=1283))
    with pytest.raises(VimbaCameraError, match=r"camera.vimba.roi_width_px = 1283.*steps of 8"):
        vc.open()
    assert cam.inside == 0 and mod.system.inside == 0 and cam.started == 0


def test_vimba_unknown_camera_id_names_the_cameras_seen():
    vc, cam, mod, _ = _vimba(VimbaCameraParams(camera_id="DEV_NOPE"))
    with pytest.raises(VimbaCameraError, match="DEV_NOPE.*DEV_000F315C0001 \\(Mako U-130B\\)"):
        vc.open()
    assert mod.system.inside == 0


def test_vimba_no_camera_at_all_says_so_in_plain_words():
    vc = VimbaCamera(VimbaCameraParams(), FakeClock(), vmbpy=fake_vmbpy.make_module([]))
    with pytest.raises(VimbaCameraError, match="no Allied Vision camera found"):
        vc.open()


def test_vimba_missing_driver_is_one_line_naming_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "vmbpy", None)  # import vmbpy -> ImportError
    vc = VimbaCamera(VimbaCameraParams(), FakeClock())
    with pytest.raises(VimbaUnavailable) as e:
        vc.open()
    msg = str(e.value)
    assert "\n" not in msg and "pip install vmbpy" in msg and "Vimba X" in msg
    assert check_driver() == msg


def test_vimba_close_stops_streaming_and_leaves_every_context_once():
    vc, cam, mod, _ = _vimba()
    vc.open()
    assert cam.inside == 1 and mod.system.inside == 1
    vc.close()
    vc.close()
    assert cam.stopped == 1 and cam.inside == 0 and mod.system.inside == 0


def test_vimba_handler_error_is_counted_never_raised_into_the_driver():
    vc, cam, _, _ = _vimba()
    vc.open()
    bad = fake_vmbpy.FakeFrame(_img(0), 0, 0, fake_vmbpy.FrameStatus.Complete)
    bad.as_numpy_ndarray = lambda: (_ for _ in ()).throw(ValueError("pixel format"))
    cam.handler(cam, None, bad)
    assert vc.stats.handler_errors == 1 and "pixel format" in vc.stats.last_error
    assert cam.queued == [bad] and vc.read() is None
    vc.close()


def test_vimba_frames_from_the_driver_thread_arrive_in_order():
    vc, cam, _, clock = _vimba()
    vc.open()
    n = 3000
    img = _img(1, (8, 8))

    def driver():
        for k in range(n):
            cam.emit(img, k, k * MS)

    t = threading.Thread(target=driver)
    t.start()
    seqs = []
    while True:
        alive = t.is_alive()
        f = vc.read()
        if f is not None:
            seqs.append(f.seq)
        elif not alive:  # the driver is done and its last frame was taken
            break
    t.join()
    s = vc.stats
    assert seqs == sorted(set(seqs)) and seqs[-1] == n - 1
    assert s.delivered + s.skipped == s.received == n
    vc.close()


# ---- the camera clock map ----------------------------------------------------------------------
def _arrivals(rng, n, period_ns, drift, offset_ns, floor_ns):
    """Camera stamps (ns, its own crystal) and loop-clock arrivals: floor + random delay."""
    loop = np.arange(n) * period_ns + offset_ns
    cam = np.rint((loop - offset_ns) * (1.0 + drift)).astype(np.int64)  # a fast crystal
    arrival = loop + floor_ns + rng.exponential(0.3 * MS, n).astype(np.int64)
    return cam, arrival, loop


def test_clock_map_with_latch_measures_the_crystal_drift():
    rng = np.random.default_rng(11)
    n, period, drift = 6000, 10 * MS, 40e-6  # 60 s at 100 fps, camera 40 ppm fast
    cam, arrival, loop = _arrivals(rng, n, period, drift, 7 * MS, 4 * MS)
    m = CameraClockMap(1e9, block_frames=200, max_drift_ppm=500.0)
    m.latch(0, 7 * MS - 20_000, 7 * MS + 20_000)  # the latch read the counter at 0
    err = np.array(
        [m.to_loop_ns(int(c), int(a)) - lp for c, a, lp in zip(cam, arrival, loop, strict=True)]
    )
    # loop = cam / (1 + drift): the map's d is the loop's rate against the camera's
    assert m.drift * 1e6 == pytest.approx(-drift / (1 + drift) * 1e6, abs=0.5)
    assert np.abs(err[-1000:]).max() < 50_000  # within 50 us at the end of a minute
    assert m.fixes == 0


def test_clock_map_without_latch_pulls_the_first_arrival_down_to_the_latency_floor():
    rng = np.random.default_rng(12)
    cam, arrival, loop = _arrivals(rng, 2000, 10 * MS, 0.0, 0, 3 * MS)
    arrival[0] += 20 * MS  # the first frame came late
    m = CameraClockMap(1e9, block_frames=200, max_drift_ppm=500.0)
    mapped = np.array([m.to_loop_ns(int(c), int(a)) for c, a in zip(cam, arrival, strict=True)])
    err = mapped - loop
    assert m.fixes > 0 and np.all(mapped <= arrival)  # never taken after it arrived
    # what is left is the latency floor (3 ms) plus the smallest delay seen
    assert np.abs(err[-500:] - 3 * MS).max() < 50_000


def test_clock_map_converts_ticks_at_the_camera_frequency():
    m = CameraClockMap(125e6, 10, 500.0)  # a GigE camera: 8 ns ticks
    assert m.camera_ns(125_000_000) == 1_000_000_000


# ---- OpenCV: video files ----------------------------------------------------------------------
def _clip(path, n=20, fps=25.0, shape=(48, 64)):
    w = cv2.VideoWriter(
        str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"Y800"), fps, shape[::-1], False
    )
    assert w.isOpened()
    for k in range(n):
        w.write(_img(10 * k, shape))
    w.release()
    return path


def test_file_replay_paced_gives_the_newest_due_frame_on_the_loop_clock(tmp_path):
    clip = _clip(tmp_path / "clip.avi")
    clock = VirtualClock(500 * MS)
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip)), clock)
    assert isinstance(cam, Camera)
    cam.open()
    assert cam.fps_hz == 25.0 and cam.frame_count == 20 and cam.size_px == (64, 48)
    f = cam.read()  # the film starts at the first read: frame 0 due now
    assert (f.seq, f.t_ns) == (0, 500 * MS) and np.array_equal(f.image, _img(0))
    clock.advance(39 * MS)
    assert cam.read() is None  # frame 1 is due at 40 ms
    clock.advance(1 * MS)
    f = cam.read()
    assert (f.seq, f.t_ns) == (1, 540 * MS) and np.array_equal(f.image, _img(10))
    clock.advance(170 * MS)  # 210 ms: frames 2..4 passed over, 5 due
    f = cam.read()
    assert (f.seq, f.t_ns) == (5, 700 * MS) and np.array_equal(f.image, _img(50))
    assert cam.stats.skipped == 3
    clock.advance(10_000 * MS)
    assert cam.read().seq == 19 and cam.finished and cam.read() is None
    cam.close()


def test_file_replay_fast_gives_every_frame_once_stamped_now(tmp_path):
    clip = _clip(tmp_path / "clip.avi", n=6)
    clock = VirtualClock()
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip), replay="fast"), clock)
    cam.open()
    got = []
    while (f := cam.read()) is not None:
        got.append((f.seq, f.t_ns, int(f.image[5, 5])))
        clock.advance(MS)
    assert got == [(k, k * MS, 10 * k) for k in range(6)] and cam.finished
    cam.close()


def test_file_replay_follows_the_recordings_csv_timing_and_seq(tmp_path):
    clip = _clip(tmp_path / "rec.avi", n=4)
    (tmp_path / "rec.csv").write_text(
        "frame,seq,t_ns\n0,7,1000000000\n1,8,1010000000\n2,11,1040000000\n3,12,1050000000\n"
    )
    clock = VirtualClock()
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip)), clock)
    cam.open()
    got = []
    for _ in range(60):
        f = cam.read()
        if f is not None:
            got.append((f.seq, f.t_ns))
        clock.advance(MS)
    assert got == [(7, 0), (8, 10 * MS), (11, 40 * MS), (12, 50 * MS)]
    cam.close()


def test_file_replay_needs_a_rate_when_the_file_has_none(tmp_path):
    clip = _clip(tmp_path / "clip.avi", n=3)
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip), file_fps_hz=50.0), VirtualClock())
    cam.open()
    assert cam.fps_hz == 50.0
    cam.close()


def test_missing_source_file_names_the_key(tmp_path):
    cam = OpenCVCamera(OpenCVCameraParams(source=str(tmp_path / "nope.avi")), VirtualClock())
    with pytest.raises(OpenCVCameraError, match="camera.opencv.source"):
        cam.open()


def test_colour_file_is_delivered_mono8_unless_asked(tmp_path):
    path = tmp_path / "c.avi"
    w = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (32, 16))
    bgr = np.zeros((16, 32, 3), np.uint8)
    bgr[..., 1] = 200
    w.write(bgr)
    w.release()
    for mono, shape in ((True, (16, 32)), (False, (16, 32, 3))):
        cam = OpenCVCamera(OpenCVCameraParams(source=str(path), mono=mono), VirtualClock())
        cam.open()
        f = cam.read()
        assert f.image.shape == shape
        if mono:
            assert int(f.image[0, 0]) == round(0.587 * 200)
        cam.close()


# ---- OpenCV: a live camera (VideoCapture faked) --------------------------------------------------
class _FakeCapture:
    """A UVC camera: grab() blocks until the test hands it a frame (None = a failed grab)."""

    def __init__(self, src, api) -> None:
        self.src, self.frames = src, queue.Queue()
        self.asked = threading.Semaphore(0)  # released each time the grabber asks again
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0,
                      cv2.CAP_PROP_FPS: 30.0}  # fmt: skip
        self._img = None
        self.released = self.closing = False
        _FakeCapture.last = self

    def isOpened(self):  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop, value):
        if prop == cv2.CAP_PROP_FRAME_WIDTH and value != 640:
            return False  # this camera has one mode
        self.props[prop] = value
        return True

    def get(self, prop):
        return self.props.get(prop, 0.0)

    def grab(self):
        if self.closing:
            return False
        self.asked.release()
        self._img = self.frames.get(timeout=5)
        return self._img is not None

    def retrieve(self):
        return True, self._img

    def release(self):
        self.released = True


def _live(monkeypatch, **kw):
    monkeypatch.setattr(cv2, "VideoCapture", _FakeCapture)
    clock = FakeClock(100 * MS)
    cam = OpenCVCamera(OpenCVCameraParams(source="0", latency_ms=4.0, **kw), clock)
    cam.open()
    cap = _FakeCapture.last
    cap.asked.acquire(timeout=5)  # the grabber waits in grab()
    return cam, cap, clock


def _hand(cap, img):
    cap.frames.put(img)
    assert cap.asked.acquire(timeout=5)  # the grabber stored it and came back for more


def test_live_camera_stamps_grab_time_minus_latency_and_keeps_the_newest(monkeypatch):
    cam, cap, clock = _live(monkeypatch)
    assert cap.src == 0 and cam.read() is None
    bgr = np.zeros((48, 64, 3), np.uint8)
    bgr[...] = 90
    _hand(cap, bgr)
    clock.t_ns = 150 * MS
    _hand(cap, bgr + 10)
    f = cam.read()
    assert f.seq == 1 and f.t_ns == 150 * MS - 4 * MS and f.image.shape == (48, 64)
    assert f.image[0, 0] == 100 and cam.read() is None and cam.stats.skipped == 1
    cap.closing = True
    cap.frames.put(bgr)  # let the grabber out of grab() so close() can join it
    cam.close()
    assert cap.released


def test_live_camera_that_stops_delivering_raises_on_read(monkeypatch):
    cam, cap, _ = _live(monkeypatch)
    for _ in range(49):
        _hand(cap, None)
    cap.frames.put(None)  # the 50th failure: the grabber gives up
    cam._thread.join(timeout=5)
    with pytest.raises(OpenCVCameraError, match="stopped delivering"):
        cam.read()
    cam.close()


def test_live_camera_refuses_a_mode_it_does_not_have(monkeypatch):
    monkeypatch.setattr(cv2, "VideoCapture", _FakeCapture)
    cam = OpenCVCamera(OpenCVCameraParams(source="0", width_px=1280), FakeClock())
    with pytest.raises(OpenCVCameraError, match="gives 640 x 480"):
        cam.open()
    assert _FakeCapture.last.released


# ---- replay: a recording that is cut short or the wrong size (issue 11, section 5) -------------


def test_a_truncated_replay_says_at_which_frame_it_ended_not_a_camera_timeout(tmp_path):
    clip = _clip(tmp_path / "clip.avi", n=20)
    data = clip.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the recorder was killed mid-file
    cam = OpenCVCamera(OpenCVCameraParams(source=str(cut), replay="fast"), VirtualClock())
    cam.open()
    assert cam.frame_count == 20  # the header still promises 20
    got = 0
    with pytest.raises(OpenCVCameraError) as e:
        while cam.read() is not None:
            got += 1
    assert 0 < got < 20 and cam.finished
    assert f"replay ended at frame {got} of 20" in str(e.value)
    assert f"frame {got} unreadable" in str(e.value) and "cut.avi" in str(e.value)
    cam.close()


def test_a_complete_replay_ends_quietly(tmp_path):
    clip = _clip(tmp_path / "clip.avi", n=5)
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip), replay="fast"), VirtualClock())
    cam.open()
    assert [cam.read() is not None for _ in range(6)] == [True] * 5 + [False]
    assert cam.finished
    cam.close()


def test_a_replay_is_a_finite_camera_that_counts_its_frames(tmp_path):
    from firmware_host.devices import FiniteCamera  # the capability the loop resolves

    clip = _clip(tmp_path / "clip.avi", n=4)
    cam = OpenCVCamera(OpenCVCameraParams(source=str(clip), replay="fast"), VirtualClock())
    assert isinstance(cam, FiniteCamera)
    cam.open()
    seen = []
    while not cam.finished:
        assert cam.read() is not None
        seen.append(cam.frames_delivered)
    assert seen == [1, 2, 3, 4]  # finished with the last frame's read, not one read later
    cam.close()


def test_a_replay_whose_size_differs_from_the_config_is_refused_before_and_at_open(tmp_path):
    from hal.backends.opencv_camera import probe_video

    clip = _clip(tmp_path / "clip.avi", n=3)  # 64 x 48
    p = OpenCVCameraParams(source=str(clip), width_px=1280, height_px=1024)
    msg = probe_video(p)
    assert msg is not None and "is 64 x 48 px" in msg and "1280 x 1024" in msg
    with pytest.raises(OpenCVCameraError, match="is 64 x 48 px"):
        OpenCVCamera(p, VirtualClock()).open()
    assert probe_video(OpenCVCameraParams(source=str(clip), width_px=64, height_px=48)) is None
