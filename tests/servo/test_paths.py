import math

import numpy as np
import pytest

from servo import KNOWN_PATHS, Path, make_path


def test_known_paths_are_the_papers_two_and_three_more():
    assert set(KNOWN_PATHS) == {"O", "N", "line", "square", "figure8"}


@pytest.mark.parametrize("name", ["O", "N", "line", "square", "figure8"])
def test_every_named_path_lies_well_inside_the_dish_and_starts_on_its_tangent(name):
    p = make_path(name)
    p.check_inside(30.0)
    x, y, th = p.start_pose()
    assert (x, y) == pytest.approx(tuple(p.points_mm[0]))
    assert th == pytest.approx(p.tangent_rad_at(0.0))


def test_line_square_and_figure8_geometry():
    line = make_path("line")
    assert not line.closed and line.length_mm == pytest.approx(40.0)
    assert line.start_pose() == pytest.approx((-20.0, 0.0, 0.0))
    sq = make_path("square")
    assert sq.closed and sq.length_mm == pytest.approx(120.0)
    assert sq.corners() == pytest.approx((15.0, 45.0, 75.0, 105.0))  # not at the start
    assert all(abs(sq.turn_angle_rad_at(c)) == pytest.approx(math.pi / 2) for c in sq.corners())
    f8 = make_path("figure8")
    assert f8.closed and f8.corners() == ()
    assert f8.start_pose() == pytest.approx((0.0, 0.0, -math.pi / 4), abs=1e-3)
    # it crosses itself at the centre, half a lap on, at right angles
    s_half, d = f8.closest_in(0.0, 0.0, 0.4 * f8.length_mm, 0.6 * f8.length_mm)
    assert d < 1e-6 and s_half == pytest.approx(0.5 * f8.length_mm, rel=1e-3)
    assert abs(f8.tangent_rad_at(s_half) - f8.tangent_rad_at(0.0)) == pytest.approx(
        math.pi / 2, abs=0.02
    )
    xs = f8.points_mm[:, 0]
    assert xs.max() == pytest.approx(27.0, abs=1e-3) and xs.min() == pytest.approx(-27.0, abs=1e-3)


def test_o_is_one_closed_lap_of_a_20_mm_circle():
    o = make_path("O")
    assert o.closed
    assert o.length_mm == pytest.approx(2 * math.pi * 20.0, rel=1e-5)
    r = np.hypot(o.points_mm[:, 0], o.points_mm[:, 1])
    np.testing.assert_allclose(r, 20.0, rtol=1e-12)
    assert o.point_at(o.length_mm) == pytest.approx(o.point_at(0.0), abs=1e-9)
    assert o.end_point() == pytest.approx((20.0, 0.0))
    assert o.start_pose() == pytest.approx((20.0, 0.0, math.pi / 2), abs=1e-2)
    assert o.corners() == ()


def test_n_lengths_corners_and_shape():
    n = make_path("N")
    assert not n.closed
    assert n.length_mm == pytest.approx(40.0 + 50.0 + 40.0)
    assert n.corners() == pytest.approx((40.0, 90.0))
    assert n.start_pose() == pytest.approx((-15.0, 20.0, -math.pi / 2))
    assert n.point_at(40.0) == pytest.approx((-15.0, -20.0))
    assert n.point_at(65.0) == pytest.approx((0.0, 0.0))
    assert n.end_point() == pytest.approx((15.0, -20.0))
    # the diagonal runs down the image (+y) from top-left to bottom-right
    assert n.tangent_rad_at(65.0) == pytest.approx(math.atan2(40.0, 30.0))
    assert n.turn_angle_rad_at(40.0) == pytest.approx(math.pi / 2 + math.atan2(40.0, 30.0))
    assert n.turn_angle_rad_at(20.0) == 0.0
    # a higher threshold than its 143 deg turns finds no corner
    assert n.corners(math.radians(150.0)) == ()


def test_point_at_clamps_open_and_wraps_closed_paths():
    n = make_path("N")
    assert n.point_at(-5.0) == pytest.approx((-15.0, 20.0))
    assert n.point_at(500.0) == pytest.approx((15.0, -20.0))
    o = make_path("O")
    assert o.point_at(o.length_mm + 3.0) == pytest.approx(o.point_at(3.0))


def test_closest_point_on_n():
    n = make_path("N")
    assert n.closest(0.0, 0.0) == pytest.approx((65.0, 0.0))
    assert n.closest(-16.0, 0.0) == pytest.approx((20.0, 1.0))
    # beyond the end: the end point
    s, d = n.closest(15.0, -23.0)
    assert s == pytest.approx(130.0)
    assert d == pytest.approx(3.0)
    assert n.distance_to(-16.0, 0.0) == pytest.approx(1.0)


def test_closest_with_hint_does_not_jump_across_a_self_crossing():
    # a "Z" whose first and last segments cross at (5, 5)
    z = Path(np.array([(0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0)]), name="bowtie")
    leg = 10.0 * math.sqrt(2.0)
    near_cross = (5.05, 5.0)
    s_any, _ = z.closest(*near_cross)
    assert s_any < leg  # without a hint: the first leg (lowest s on a tie)
    s_late, d = z.closest(*near_cross, s_hint_mm=leg + 10.0 + leg / 2, window_mm=5.0)
    assert s_late > leg + 10.0  # with a hint on the last leg: stays on the last leg
    assert d < 0.05


def test_closest_across_the_seam_of_a_closed_loop():
    o = make_path("O")
    a = -0.01  # just before the start, going round
    x, y = 20.0 * math.cos(a), 20.0 * math.sin(a)
    s_unwrapped, d = o.closest_in(x, y, -5.0, 5.0)
    assert s_unwrapped == pytest.approx(-0.2, abs=1e-3)
    assert d < 1e-3
    s, _ = o.closest(x, y, s_hint_mm=0.0)
    assert s == pytest.approx(o.length_mm - 0.2, abs=1e-3)
    # at the end of the lap the same point is found at s ~ L, not at 0
    s_end, _ = o.closest_in(x, y, o.length_mm - 5.0, o.length_mm)
    assert s_end == pytest.approx(o.length_mm - 0.2, abs=1e-3)


def test_closest_in_respects_its_window():
    n = make_path("N")
    s, d = n.closest_in(0.0, 0.0, 0.0, 40.0)  # the diagonal is outside the window
    assert s <= 40.0
    assert d == pytest.approx(15.0)
    with pytest.raises(ValueError, match="window"):
        n.closest_in(0.0, 0.0, 10.0, 5.0)


def test_unknown_path_name_is_rejected_naming_it_and_the_known_ones():
    with pytest.raises(ValueError) as e:
        make_path("S")
    msg = str(e.value)
    assert "'S'" in msg and "'O'" in msg and "'N'" in msg and ".csv" in msg and ".svg" in msg


@pytest.mark.parametrize(
    ("points", "closed", "match"),
    [
        ([(0.0, 0.0)], False, "at least 2"),
        ([(0.0, 0.0), (1.0, 0.0)], True, "at least 3"),
        ([(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 0.0)], False, "zero-length segment"),
        ([(0.0, 0.0), (math.nan, 0.0)], False, "not finite"),
        ([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], False, r"\(N, 2\)"),
    ],
)
def test_invalid_paths_are_rejected(points, closed, match):
    with pytest.raises(ValueError, match=match):
        Path(np.array(points), closed, "bad")


def test_vertex_turns_lists_every_vertex_with_its_signed_turn():
    sq = Path(np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]), True, "sq")
    s, turn = sq.vertex_turns()
    np.testing.assert_allclose(s, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(turn, [math.pi / 2] * 4)  # +x to +y: positive, y down
    s, turn = make_path("N").vertex_turns()
    np.testing.assert_allclose(s, [40.0, 90.0])
    assert turn[0] == pytest.approx(-turn[1])


def test_closed_path_drops_a_repeated_closing_point():
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    a = Path(np.array(sq), True, "square")
    b = Path(np.array([*sq, sq[0]]), True, "square")
    assert a.length_mm == b.length_mm == pytest.approx(4.0)
    assert len(b.points_mm) == 4
    assert a.corners() == pytest.approx((0.0, 1.0, 2.0, 3.0))


def test_check_inside_reports_the_offending_point():
    n = make_path("N")  # its corners are 25 mm from the centre
    n.check_inside(25.0)
    with pytest.raises(ValueError, match=r"'N'.*25\.000 mm.*radius 24 mm"):
        n.check_inside(24.0)


def test_path_points_are_read_only():
    o = make_path("O")
    with pytest.raises(ValueError):
        o.points_mm[0, 0] = 1.0


def _span_everywhere(p: Path, x: float, y: float, lo: float, hi: float) -> tuple[float, float]:
    """The closest point comparing every segment of the window (the vectorized search)."""
    n = len(p._s0)
    i0 = min(int(np.searchsorted(p._s1, lo, side="left")), n - 1)
    i1 = max(int(np.searchsorted(p._s0, hi, side="right")), i0 + 1)
    return p._span_numpy(x, y, lo, hi, i0, i1)


@pytest.mark.parametrize("name", ["O", "figure8", "N", "square"])
def test_block_search_finds_the_same_closest_point_as_comparing_every_segment(name):
    # the per-tick search skips blocks of segments by a distance bound; it must never skip
    # the closest point, whatever the point's distance from the path and the window's size
    p = make_path(name)
    rng = np.random.default_rng(7)
    anchors = [a[2] for a in p._anchors]  # where one block of segments meets the next
    for k in range(400):
        # half the points beside a block's edge, where the nearest block is the hard call
        s = rng.uniform(0.0, p.length_mm) if k % 2 else rng.choice(anchors) + rng.normal(0, 0.2)
        x, y = p.point_at(s)
        sd = rng.choice([0.01, 0.3, 3.0, 30.0])
        x, y = x + rng.normal(0.0, sd), y + rng.normal(0.0, sd)
        w = rng.choice([0.2, 5.0, 20.0])
        lo = max(0.0, s - w * rng.uniform())
        hi = min(p.length_mm, s + w * rng.uniform())
        assert p._closest_span(x, y, lo, hi) == _span_everywhere(p, x, y, lo, hi)


def test_block_search_breaks_a_tie_at_the_lowest_arc_length():
    # the centre of the circle is 20 mm from every vertex: the first one in the window wins
    o = make_path("O")
    lo, hi = 10.0, 14.0
    s, d2 = o._closest_span(0.0, 0.0, lo, hi)
    assert (s, d2) == _span_everywhere(o, 0.0, 0.0, lo, hi)
    assert lo <= s <= hi and math.sqrt(d2) == pytest.approx(20.0, abs=1e-3)
