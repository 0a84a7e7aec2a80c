import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import Measurement, wrap_angle
from tracker import EstimatorParams, PoseEstimator

MS = 1_000_000  # ns


def _meas(t_ns, x, y, h, lost=False):
    return Measurement(t_ns=t_ns, x_mm=x, y_mm=y, heading_rad=h, score=1.0, lost=lost)


def test_heading_wraps_across_pi():
    est = PoseEstimator()
    est.reset(0.0, 0.0, math.radians(179.0), 0)
    est.update(_meas(20 * MS, 0.0, 0.0, math.radians(179.0)))
    pose = est.update(_meas(40 * MS, 0.0, 0.0, math.radians(-179.0)))
    # near 180 deg, not averaged towards 0
    assert abs(wrap_angle(pose.heading_rad - math.pi)) < math.radians(2.0)
    assert -math.pi <= pose.heading_rad < math.pi
    assert abs(est.innovation[2]) < math.radians(5.0)  # the wrapped residual, not ~358 deg


def test_turn_across_pi_is_tracked_with_a_positive_turn_rate():
    est = PoseEstimator()
    est.reset(0.0, 0.0, math.radians(150.0), 0)
    rate = math.radians(90.0)  # rad/s
    for k in range(1, 101):
        t = k * 20 * MS
        pose = est.update(_meas(t, 0.0, 0.0, wrap_angle(math.radians(150.0) + rate * t * 1e-9)))
    assert pose.turn_rate_rad_s == pytest.approx(rate, rel=0.05)
    truth = wrap_angle(math.radians(150.0) + rate * 2.0)
    assert abs(wrap_angle(pose.heading_rad - truth)) < math.radians(1.0)


def _constant_velocity(est, n, v=(5.0, -2.0), dt_ns=20 * MS):
    est.reset(0.0, 0.0, 0.0, 0)
    for k in range(1, n + 1):
        t = k * dt_ns
        est.update(_meas(t, v[0] * t * 1e-9, v[1] * t * 1e-9, 0.3))
    return n * dt_ns


def test_estimator_bridges_a_lost_measurement_by_prediction():
    est = PoseEstimator()
    t_last = _constant_velocity(est, 50)
    p_before = est.covariance[0, 0]
    t = t_last + 20 * MS
    pose = est.update(_meas(t, 999.0, 999.0, 2.0, lost=True))  # the guess is ignored
    assert pose.t_ns == t
    assert pose.x_mm == pytest.approx(5.0 * t * 1e-9, abs=0.05)
    assert pose.y_mm == pytest.approx(-2.0 * t * 1e-9, abs=0.05)
    assert pose.heading_rad == pytest.approx(0.3, abs=0.01)
    assert est.covariance[0, 0] > p_before  # less sure without a measurement
    assert np.all(est.innovation == 0.0)


def test_predict_ahead_extrapolates_without_changing_the_filter():
    est = PoseEstimator()
    t_last = _constant_velocity(est, 50)
    x_before, p_before = est.x, est.covariance
    ahead = est.predict_ahead(t_last + 100 * MS)
    assert ahead.x_mm == pytest.approx(5.0 * (t_last + 100 * MS) * 1e-9, abs=0.05)
    assert ahead.vx_mm_s == pytest.approx(5.0, abs=0.2)
    np.testing.assert_array_equal(est.x, x_before)
    np.testing.assert_array_equal(est.covariance, p_before)
    assert est.t_ns == t_last


def test_update_without_heading_corrects_position_only():
    est = PoseEstimator()
    est.reset(0.0, 0.0, 1.0, 0)
    pose = est.update(_meas(20 * MS, 0.5, 0.0, None))
    assert pose.heading_rad == pytest.approx(1.0)
    assert pose.x_mm > 0.4
    assert est.innovation[2] == 0.0 and est.innovation[0] == pytest.approx(0.5)


def test_predict_to_an_earlier_time_does_not_move_backwards():
    est = PoseEstimator()
    _constant_velocity(est, 10)
    t = est.t_ns
    before = est.pose()
    assert est.predict(t - 5 * MS) == before
    assert est.t_ns == t


def test_a_long_gap_is_predicted_in_bounded_steps():
    est = PoseEstimator(max_dt_s=0.1)
    t_last = _constant_velocity(est, 50)
    pose = est.predict(t_last + 2_000 * MS)
    assert pose.x_mm == pytest.approx(5.0 * (t_last + 2_000 * MS) * 1e-9, abs=0.3)


def test_params_or_keywords_not_both():
    assert PoseEstimator(pos_noise_mm=0.2).params.pos_noise_mm == 0.2
    p = EstimatorParams(heading_noise_rad=0.1)
    assert PoseEstimator(p).params == p == PoseEstimator.from_params(p).params
    with pytest.raises(TypeError):
        PoseEstimator(p, pos_noise_mm=0.2)
    with pytest.raises(RuntimeError):
        PoseEstimator().predict(0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=20))
def test_state_heading_stays_wrapped(headings):
    est = PoseEstimator()
    est.reset(0.0, 0.0, headings[0], 0)
    for k, h in enumerate(headings, start=1):
        pose = est.update(_meas(k * 20 * MS, 0.0, 0.0, h))
        assert -math.pi <= pose.heading_rad < math.pi
        assert -math.pi <= est.x[4] < math.pi


def test_scalar_filter_matches_filterpy_over_10000_steps_with_wraps_and_misses():
    # imported here, not with the module: filterpy brings scipy.stats (~0.9 s of CPU), which
    # every xdist worker would pay at collection for the one worker that runs this test
    from tracker.estimator_reference import FilterpyPoseFilter

    rng = np.random.default_rng(10)
    p = EstimatorParams(max_dt_s=0.05)
    est = PoseEstimator(p)
    est.reset(1.0, -2.0, 3.0, 0)
    ref = FilterpyPoseFilter(p, 1.0, -2.0, 3.0)
    t_ns, x, y, h = 0, 1.0, -2.0, 3.0
    wraps = lost = no_heading = long_gaps = 0
    worst_x = worst_p = 0.0
    for _ in range(10_000):
        # 10 ms ticks with jitter, now and then a long gap split into max_dt steps
        gap_ns = int(rng.integers(7, 14)) * 1_000_000 + int(rng.integers(0, 1000))
        if rng.random() < 0.01:
            gap_ns += 120_000_000
            long_gaps += 1
        t_ns += gap_ns
        # a swimmer turning at up to 3 rad/s: the heading crosses +-pi again and again
        x += rng.normal(0.0, 0.05)
        y += rng.normal(0.0, 0.05)
        h_new = wrap_angle(h + rng.uniform(-0.05, 0.12))
        wraps += abs(h_new - h) > math.pi
        h = h_new
        u = rng.random()
        heading = None if u < 0.1 else wrap_angle(h + rng.normal(0.0, 0.03))
        m = _meas(t_ns, x + rng.normal(0.0, 0.05), y + rng.normal(0.0, 0.05), heading,
                  lost=u > 0.93)  # fmt: skip
        lost += m.lost
        no_heading += heading is None and not m.lost
        ref.predict((t_ns - est.t_ns) * 1e-9)
        y_ref = ref.update(m)
        est.update(m)
        x_ref, p_ref = ref.kf.x[:, 0], ref.kf.P
        dx = np.abs(est.x - x_ref)
        dx[4] = abs(wrap_angle(est.x[4] - x_ref[4]))  # equal angles either side of +-pi
        worst_x = max(worst_x, float(dx.max()))
        worst_p = max(worst_p, float(np.abs(est.P - p_ref).max()))
        # what assert_allclose(rtol=0, atol=1e-9) checked at every step, without its ~0.1 ms
        # a call (over a second of the 10,000 steps): the same shape, no element further
        # apart, and a NaN fails
        y_est = est.innovation
        assert y_est.shape == y_ref.shape == (3,)
        dy = float(np.abs(y_est - y_ref).max())
        assert dy <= 1e-9, (t_ns, y_est, y_ref)
    assert worst_x <= 1e-9 and worst_p <= 1e-9, (worst_x, worst_p)
    # the run did exercise what it claims to
    assert wraps > 50 and lost > 500 and no_heading > 500 and long_gaps > 50


def test_filter_matrices_are_filterpys():
    from filterpy.common import Q_discrete_white_noise

    est = PoseEstimator(accel_noise_mm_s2=3.0, turn_accel_noise_rad_s2=0.5)
    q = est.Q(0.01)
    np.testing.assert_allclose(q[np.ix_((0, 2), (0, 2))], Q_discrete_white_noise(2, 0.01, 9.0))
    np.testing.assert_allclose(q[np.ix_((4, 5), (4, 5))], Q_discrete_white_noise(2, 0.01, 0.25))
    assert est.F(0.01)[0, 2] == est.F(0.01)[4, 5] == 0.01
    assert est.H @ np.arange(6.0) == pytest.approx([0.0, 1.0, 4.0])
    np.testing.assert_array_equal(np.diag(est.R), [0.05**2, 0.05**2, 0.03**2])
