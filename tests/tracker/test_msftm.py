import dataclasses
import math

import cv2
import numpy as np
import pytest

from hal import CameraCalibration, wrap_angle
from tests.tracker.synth import Truth, swim
from tracker import MSFTM, MSFTMParams, find_swimmer


def _start(tracker, scene, t: Truth, **kw):
    img = scene.render(t)
    return tracker.init(img, find_swimmer(img), heading_rad=t.heading, **kw)


def _errors(tracker, scene, truths):
    ec, eh, lost = [], [], 0
    for t in truths:
        r = tracker.update(scene.render(t))
        lost += r.lost
        ec.append(math.hypot(r.center[0] - t.x, r.center[1] - t.y))
        eh.append(math.inf if r.heading is None else abs(wrap_angle(r.heading - t.heading)))
    return np.array(ec), np.degrees(eh), lost


@pytest.mark.parametrize("gain_amp", [0.2, 0.4])
def test_msftm_follows_a_swimmer_turning_through_360_degrees(scene, gain_amp):
    # 45 px/s, 360 deg in 4 s at 50 fps, 1 px wobble at 11 Hz, bending joint, slow light change
    truths = swim(
        201, 50.0, start=(560.0, 470.0), heading0=0.3, speed_px_s=45.0,
        turn_rate_rad_s=2.0 * math.pi / 4.0, gain=(1.0, gain_amp, 0.25),
    )  # fmt: skip
    assert np.ptp(np.unwrap([t.heading for t in truths])) >= 2.0 * math.pi - 1e-9
    tr = MSFTM()
    _start(tr, scene, truths[0])
    ec, eh, lost = _errors(tr, scene, truths[1:])
    assert lost == 0
    assert ec.mean() < 0.3 and ec.max() < 1.0
    assert eh.mean() < 3.0 and eh.max() < 6.0


def test_without_a_hint_the_direction_is_resolved_from_the_motion(scene):
    # heading0 = 2.5 rad: init sees only the axis, in (-pi/2, pi/2], i.e. the wrong way round
    truths = swim(60, 50.0, start=(700.0, 560.0), heading0=2.5, turn_rate_rad_s=3.0)
    tr = MSFTM()
    img = scene.render(truths[0])
    r0 = tr.init(img, find_swimmer(img))
    assert -math.pi / 2 < r0.heading <= math.pi / 2
    assert abs(wrap_angle(r0.heading - truths[0].heading - math.pi)) < math.radians(3.0)
    errs = []
    for t in truths[1:]:
        r = tr.update(scene.render(t))
        assert abs(math.sin(r.heading - t.heading)) < math.sin(math.radians(3.0))  # the axis
        errs.append(abs(wrap_angle(r.heading - t.heading)))
    # 45 px/s at 50 fps: flipped once the body has moved direction_flip_px backwards
    flipped = next(i for i, e in enumerate(errs) if e < math.radians(3.0))
    assert 3 <= flipped <= 15
    assert max(errs[flipped:]) < math.radians(3.0)


def test_without_motion_the_direction_stays_the_one_chosen_at_init(scene):
    t = Truth(640.0, 500.0, 2.5, 10.0, 1.0)
    tr = MSFTM()
    img = scene.render(t)
    r0 = tr.init(img, find_swimmer(img))
    for _ in range(30):  # sensor noise only: no backward motion to act on
        r = tr.update(scene.render(t))
        assert abs(wrap_angle(r.heading - r0.heading)) < math.radians(3.0)


def test_template_match_rejected_below_epsilon_keeps_the_mean_shift_position(scene):
    a = Truth(620.0, 500.0, 0.9, 10.0, 1.0)
    b = Truth(623.5, 498.0, 0.92, 8.0, 1.05)
    frame_b = scene.render(b)
    strict = MSFTM(epsilon=0.999)  # no real match is that good
    _start(strict, scene, a)
    r = strict.update(frame_b)
    assert not r.template_accepted and r.ncc < 0.999
    assert r.center == r.ms_center
    assert not r.lost
    # the same frame with the default epsilon takes X_p instead
    normal = MSFTM()
    _start(normal, scene, a)
    r2 = normal.update(frame_b)
    assert r2.template_accepted and r2.ncc > MSFTMParams().epsilon
    assert r2.center != r2.ms_center
    assert math.hypot(r2.center[0] - b.x, r2.center[1] - b.y) < 0.5


def test_loss_is_flagged_when_the_target_vanishes_and_recovered_where_it_reappears(scene):
    p = MSFTMParams()
    tr = MSFTM.from_params(p)
    t = Truth(500.0, 500.0, 0.4, 10.0, 1.0)
    _start(tr, scene, t)
    assert not tr.update(scene.render(t)).lost
    gone = dataclasses.replace(t, visible=False)
    flags = [tr.update(scene.render(gone)) for _ in range(p.lost_frames + 2)]
    assert [r.lost for r in flags] == [False] * (p.lost_frames - 1) + [True] * 3
    assert all(r.heading is None and r.score == 0.0 for r in flags[p.lost_frames - 1 :])
    # the lost tracker reports the last good position, not where mean shift wandered
    assert math.hypot(flags[-1].center[0] - t.x, flags[-1].center[1] - t.y) < 0.5
    back = Truth(820.0, 640.0, 1.4, 10.0, 0.9)
    r = tr.update(scene.render(back))
    assert not r.lost and r.template_accepted
    assert math.hypot(r.center[0] - back.x, r.center[1] - back.y) < 0.5
    # of the two directions of the axis, the one nearer the last heading (0.4 rad)
    assert abs(wrap_angle(r.heading - back.heading)) < math.radians(3.0)
    # and it keeps tracking from there
    nxt = Truth(back.x + 1.0, back.y + 0.5, 1.4, 10.0, 0.9)
    r = tr.update(scene.render(nxt))
    assert not r.lost and math.hypot(r.center[0] - nxt.x, r.center[1] - nxt.y) < 0.5


def test_prior_seeds_mean_shift_after_a_jump(scene):
    a = Truth(600.0, 500.0, 0.0, 10.0, 1.0)
    b = Truth(690.0, 530.0, 0.0, 10.0, 1.0)  # far beyond the kernel: only a prior helps
    without, with_prior = MSFTM(lost_frames=1), MSFTM(lost_frames=1)
    _start(without, scene, a)
    _start(with_prior, scene, a)
    frame = scene.render(b)
    assert without.update(frame).lost
    r = with_prior.update(frame, prior=(b.x - 4.0, b.y + 3.0))
    assert not r.lost and math.hypot(r.center[0] - b.x, r.center[1] - b.y) < 0.5


def test_bgr_frames_give_the_same_result_as_mono8(scene):
    a = Truth(560.0, 520.0, -0.6, 10.0, 1.0)
    b = Truth(562.0, 519.0, -0.58, 9.0, 1.0)
    img_a, img_b = scene.render(a), scene.render(b)
    mono, bgr = MSFTM(), MSFTM()
    bb = find_swimmer(img_a)
    mono.init(img_a, bb, heading_rad=a.heading)
    bgr.init(cv2.cvtColor(img_a, cv2.COLOR_GRAY2BGR), bb, heading_rad=a.heading)
    r1 = mono.update(img_b)
    r2 = bgr.update(cv2.cvtColor(img_b, cv2.COLOR_GRAY2BGR))
    assert r1.center == pytest.approx(r2.center, abs=1e-6)
    assert r1.heading == pytest.approx(r2.heading, abs=1e-9)


def test_result_fields_are_consistent(scene):
    t = Truth(640.0, 512.0, 1.0, 10.0, 1.0)
    tr = MSFTM()
    _start(tr, scene, t)
    r = tr.update(scene.render(t))
    x, y, w, h = r.bbox
    assert x <= r.center[0] <= x + w and y <= r.center[1] <= y + h
    assert 0.0 <= r.score <= 1.0 and r.score == pytest.approx(r.ncc)
    assert 0.0 < r.bhattacharyya <= 1.0 + 1e-9
    assert r.iterations >= 1
    assert -math.pi <= r.heading < math.pi


def test_update_before_init_raises():
    with pytest.raises(RuntimeError):
        MSFTM().update(np.zeros((64, 64), np.uint8))


def test_init_on_empty_water_raises(scene):
    gone = Truth(640.0, 512.0, 0.0, 10.0, 1.0, visible=False)
    with pytest.raises(ValueError):
        MSFTM().init(scene.render(gone), (600, 490, 80, 44))


def test_result_converts_to_a_world_measurement(scene):
    t = Truth(700.0, 462.0, 0.5, 10.0, 1.0)
    tr = MSFTM()
    _start(tr, scene, t)
    r = tr.update(scene.render(t))
    cal = CameraCalibration(rotation_rad=0.1)
    m = r.to_measurement(123, cal)
    assert (m.t_ns, m.score, m.lost) == (123, r.score, False)
    assert cal.to_px(m.x_mm, m.y_mm) == pytest.approx(r.center, abs=1e-9)
    assert m.heading_rad == pytest.approx(wrap_angle(r.heading - 0.1))
    # 10 px/mm, origin at (640, 512)
    assert CameraCalibration().to_mm(*r.center) == pytest.approx((6.0, -5.0), abs=0.05)


def test_a_rehearsal_leaves_every_later_update_as_it_would_have_been(scene):
    # the loop lends the wait before each deadline to tr.rehearse(last frame): the track,
    # its template, direction, size and loss state must be those of no rehearsal at all
    truths = swim(40, 50.0, start=(600.0, 500.0), heading0=0.4, speed_px_s=45.0,
                  turn_rate_rad_s=1.5)  # fmt: skip
    frames = [scene.render(t) for t in truths]
    plain, rehearsed = MSFTM(), MSFTM()
    bb = find_swimmer(frames[0])
    plain.init(frames[0], bb, heading_rad=truths[0].heading)
    rehearsed.init(frames[0], bb, heading_rad=truths[0].heading)
    water = np.full_like(frames[0], int(np.median(frames[0])))
    seq = frames[1:] + [water] * 12 + frames[1:4]  # the swimmer gone: lost, then searched
    prev, lost = frames[0], []
    for img in seq:
        rehearsed.rehearse(prev)
        rehearsed.rehearse(cv2.cvtColor(prev, cv2.COLOR_GRAY2BGR))  # a colour frame too
        r = plain.update(img)
        assert rehearsed.update(img) == r  # every field, bit for bit
        lost.append(r.lost)
        prev = img
    assert not any(lost[:39]) and any(lost[39:])  # tracked, then lost (rehearsals skipped)
    MSFTM().rehearse(frames[0])  # before init: nothing to rehearse, nothing raised
