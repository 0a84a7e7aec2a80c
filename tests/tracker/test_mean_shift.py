import math

from tests.tracker.synth import Truth
from tracker import MeanShift, MSFTMParams, find_swimmer
from tracker.mean_shift import mean_shift
from tracker.target import TargetModel, measure_body

P = MSFTMParams()


def _model(scene, t: Truth):
    img = scene.render(t)
    body = measure_body(img, find_swimmer(img), P.contrast_fraction, t.heading)
    return TargetModel(img, body, P)


def test_mean_shift_converges_onto_a_shifted_target(scene):
    a = Truth(600.0, 480.0, 0.7, 10.0, 1.0)
    model = _model(scene, a)
    b = Truth(a.x + 7.3, a.y - 5.6, a.heading, 10.0, 1.0)
    fix = mean_shift(scene.render(b), (a.x, a.y), model, P)
    assert math.hypot(fix.x - b.x, fix.y - b.y) < 0.5
    assert 1 < fix.iterations < P.max_iterations  # stopped on the 0.1 px tolerance
    assert fix.rho > 0.9


def test_mean_shift_converges_under_darker_illumination(scene):
    a = Truth(700.0, 560.0, -1.2, 10.0, 1.0)
    model = _model(scene, a)
    b = Truth(a.x - 6.0, a.y + 4.0, a.heading, 10.0, 0.6)  # 40 % darker
    fix = mean_shift(scene.render(b), (a.x, a.y), model, P)
    assert math.hypot(fix.x - b.x, fix.y - b.y) < 0.5
    assert fix.rho > 0.8


def test_mean_shift_iteration_cap_is_respected(scene):
    a = Truth(600.0, 480.0, 0.0, 10.0, 1.0)
    p = MSFTMParams(max_iterations=1)
    img = scene.render(a)
    model = TargetModel(img, measure_body(img, find_swimmer(img), p.contrast_fraction), p)
    b = Truth(a.x + 10.0, a.y, 0.0, 10.0, 1.0)
    fix = mean_shift(scene.render(b), (a.x, a.y), model, p)
    assert fix.iterations == 1
    assert fix.x > a.x + 1.0  # one step moved towards the target, not onto it
    assert abs(fix.x - b.x) > P.shift_tolerance_px


def test_mean_shift_baseline_tracks_a_translating_swimmer(scene):
    tr = MeanShift()
    t = Truth(500.0, 450.0, 0.3, 10.0, 1.0)
    img = scene.render(t)
    tr.init(img, find_swimmer(img), heading_rad=t.heading)
    for i in range(1, 30):
        t = Truth(500.0 + 1.2 * i, 450.0 + 0.4 * i, 0.3, 10.0, 1.0)
        r = tr.update(scene.render(t))
        assert not r.lost and not r.template_accepted and math.isnan(r.ncc)
        assert math.hypot(r.center[0] - t.x, r.center[1] - t.y) < 1.0
        assert r.center == r.ms_center
