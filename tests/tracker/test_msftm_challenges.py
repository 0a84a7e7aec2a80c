"""MSFTM on every scenario of the challenge suite (tools.challenge_suite), shortened to 150
frames (1.5 s) at the full 1280 x 1024. The benchmark (make bench) runs them at 1000 frames
against the baselines and times them; here only accuracy is asserted."""

import functools
import math

import numpy as np
import pytest

from hal import wrap_angle
from sim_hal.features import Twin
from tools.bench_tracker import iou
from tools.challenge_suite import SCENARIOS, build, occlusion_window
from tracker import MSFTM

N_FRAMES = 150
SEED = 11
# a colour frame costs three renders: a shorter run (test_colour follows it too)
N_FRAMES_OF = {"colour": 100}
PX_PER_MM = 10.0
# the sub-pixel bound where the whole body is in view (px); the transparent body is a 2 px
# line whose glare-lit side pulls init and the filled match by up to a pixel; a body whose
# seen size changes is matched by a model up to 10 % off its size between two rebuilds (and
# the size is measured every 5th frame), so a two-block template lines up with one block or
# the other: a few px (issue 13's 1 mm holds)
SUBPIXEL_PX = {"outline": 2.0, "tumbling": 2.0, "zoom": 4.0}
# box IoU with the true box per frame, of the runs above (filled by _run)
_IOU: dict[str, np.ndarray] = {}


@functools.cache
def _run(name: str):
    """MSFTM through the scenario (cached: the specific tests below reuse the runs of the
    parametrized one; the arrays are not modified)."""
    run = build(name, N_FRAMES_OF.get(name, N_FRAMES), SEED)
    tr = MSFTM()
    err, head, lost, occluded, no_axis, ious = [], [], [], [], [], []
    for image, gt in run.frames():
        if gt.index == 0:
            tr.init(image, gt.bbox, heading_rad=gt.heading_rad)
            continue
        r = tr.update(image)
        err.append(math.hypot(r.center[0] - gt.center_px[0], r.center[1] - gt.center_px[1]))
        if gt.has_axis:  # a heading is expected: a missing one counts 180 deg
            head.append(
                180.0
                if r.heading is None
                else abs(math.degrees(wrap_angle(r.heading - gt.heading_rad)))
            )
        elif gt.has_axis is False:  # seen end-on: "no heading", not a wrong one
            no_axis.append(r.heading is None)
        lost.append(r.lost)
        ious.append(iou(r.bbox, gt.bbox))
        occluded.append(gt.occluded)
    _IOU[name] = np.array(ious)
    return run, np.array(err), np.array(head), np.array(lost), np.array(occluded), no_axis


@pytest.mark.parametrize("name", SCENARIOS)
def test_msftm_meets_the_accuracy_targets_in_every_challenge_scenario(name):
    _, err, head, lost, occluded, no_axis = _run(name)
    assert err.size == N_FRAMES_OF.get(name, N_FRAMES) - 1
    # issue 3: >= 99 % of frames within 1 mm, heading p95 <= 3 deg, no loss
    assert np.mean(err <= 1.0 * PX_PER_MM) >= 0.99
    assert np.percentile(head, 95) <= 3.0
    assert not lost.any()
    assert all(no_axis)
    # and far better than the 1 mm: sub-pixel whenever the whole body is in view
    clear = ~occluded
    px = SUBPIXEL_PX.get(name, 1.0)
    assert np.mean(err[clear] <= px) >= 0.95
    assert np.median(err[clear]) < 0.5 * px


def test_occlusion_bends_the_estimate_by_pixels_only_and_it_recovers_afterwards():
    run, err, _, _, occluded, _ = _run("occlusion")
    t0, t1 = occlusion_window(N_FRAMES)
    assert occluded.sum() == round((t1 - t0) * run.fps)  # the tweezers stay 1 s
    assert err[occluded].max() < 5.0
    after = err[~occluded][-10:]  # the last frames, once the tweezers are gone
    assert after.max() < 1.0


def test_a_tumbling_helix_seen_end_on_gives_no_heading_and_the_box_follows_its_size():
    run, err, head, _, _, no_axis = _run("tumbling")
    assert len(no_axis) > 10  # the run passes end-on (a disk)
    assert all(no_axis) and np.percentile(head, 95) <= 3.0


def test_a_second_swimmer_passing_close_by_does_not_take_the_track():
    run, err, _, lost, _, _ = _run("twin")
    # the twin really comes close: its centre within 7 mm of the body's while it passes
    twins = [f for f in run.renderer.features if isinstance(f, Twin)]
    tr = run.trajectory
    gap = min(
        math.hypot(*np.subtract(tw.centre_at(float(t)), (x, y)))
        for tw in twins
        for t, x, y in zip(tr.t_s, tr.x_mm, tr.y_mm, strict=True)
    )
    assert gap < 7.0
    assert not lost.any() and err.max() < 1.0 * PX_PER_MM


@pytest.mark.parametrize("name", ["tumbling", "zoom"])
def test_the_box_follows_a_body_whose_seen_size_changes(name):
    run = _run(name)[0]
    scale = [run.size_scale(t) for t in run.trajectory.t_s[1:]]
    tilt = [run.tilt_rad(t) for t in run.trajectory.t_s[1:]]
    # the run really changes the seen size: zoom by >= 1.3 x, tumbling to end-on (a disk)
    assert max(scale) >= 1.3 or max(tilt) >= 0.45 * math.pi
    box = _IOU[name]
    assert np.mean(box >= 0.5) >= 0.95 and np.mean(box) >= 0.7
