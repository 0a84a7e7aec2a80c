"""SVG drawings made of shapes (servo.svg_drawing through servo.path_files): every element
kind, transforms, viewBox and physical units, scale fit vs mm, several shapes, bad files."""

import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from servo import load_svg_path, make_path

NS = 'xmlns="http://www.w3.org/2000/svg"'
PATHS = FsPath(__file__).resolve().parents[2] / "paths"


def svg(tmp_path, body, root=""):
    f = tmp_path / "d.svg"
    f.write_text(f"<svg {NS} {root}>{body}</svg>")
    return f


def mm(tmp_path, body, root="", **kw):
    """The drawing at its own size (user units = mm without width/height), its bounding box
    centred on the dish."""
    return load_svg_path(svg(tmp_path, body, root), scale="mm", **kw)


def ptp(p):
    return np.ptp(p.points_mm, axis=0)


# ---- each element kind ---------------------------------------------------------------------


def test_rect_is_one_closed_lap_from_its_top_left_corner_clockwise(tmp_path):
    p = mm(tmp_path, '<rect x="10" y="10" width="20" height="30"/>')
    assert p.closed and p.length_mm == pytest.approx(100.0)
    assert ptp(p) == pytest.approx((20.0, 30.0))
    # centred: the top-left corner (10, 10) is at (-10, -15); first along +x (clockwise on
    # the image, y down)
    assert p.start_pose() == pytest.approx((-10.0, -15.0, 0.0))
    assert len(p.corners()) == 4


def test_rounded_rect_has_quarter_circle_corners(tmp_path):
    p = mm(tmp_path, '<rect width="20" height="30" rx="4"/>')
    assert p.closed
    assert p.length_mm == pytest.approx(2 * (20 + 30) - 8 * 4 + 2 * math.pi * 4, rel=1e-3)
    assert p.corners() == ()  # rounded: no turn in place


@pytest.mark.parametrize(
    ("body", "rx", "ry"),
    [
        ('<circle cx="50" cy="50" r="10"/>', 10, 10),
        ('<ellipse cx="5" cy="7" rx="10" ry="4"/>', 10, 4),
    ],
)
def test_circle_and_ellipse_are_closed_laps_on_their_curve(tmp_path, body, rx, ry):
    p = mm(tmp_path, body)
    assert p.closed and ptp(p) == pytest.approx((2 * rx, 2 * ry), rel=1e-6)
    x, y = p.points_mm.T
    np.testing.assert_allclose((x / rx) ** 2 + (y / ry) ** 2, 1.0, atol=1e-3)
    assert p.start_pose()[:2] == pytest.approx((rx, 0.0))  # from the rightmost point


def test_line_polyline_and_polygon(tmp_path):
    line = mm(tmp_path, '<line x1="0" y1="0" x2="30" y2="40"/>')
    assert not line.closed and line.length_mm == pytest.approx(50.0)
    pts = "0,0 20,0 20,10"
    poly = mm(tmp_path, f'<polyline points="{pts}"/>')
    assert not poly.closed and poly.length_mm == pytest.approx(30.0)
    np.testing.assert_allclose(poly.points_mm + (10, 5), [(0, 0), (20, 0), (20, 10)])
    gon = mm(tmp_path, f'<polygon points="{pts}"/>')
    assert gon.closed and gon.length_mm == pytest.approx(30.0 + math.hypot(20, 10))


def test_path_elements_still_read_every_command(tmp_path):
    p = mm(tmp_path, '<path d="M 0 0 h 10 q 10 0 10 10 a 5 5 0 0 1 -10 0 z"/>')
    assert p.closed
    np.testing.assert_allclose(ptp(p), (20.0, 15.0), atol=0.05)


# ---- transforms, viewBox, units ------------------------------------------------------------


def test_a_skewed_rotated_circle_stays_on_its_ellipse(tmp_path):
    body = '<g transform="translate(3 4) skewX(30)"><circle r="10" transform="rotate(20)"/></g>'
    p = mm(tmp_path, body)
    # centred on the dish: the ellipse's centre (3, 4) goes to (0, 0); undo the skew (the
    # rotation leaves the circle a circle) and every point is 10 from the centre
    x, y = p.points_mm.T
    np.testing.assert_allclose(np.hypot(x - math.tan(math.radians(30)) * y, y), 10.0, rtol=1e-3)


def test_viewbox_and_width_in_mm_set_the_size(tmp_path):
    root = 'width="50mm" height="25mm" viewBox="0 0 100 50"'
    p = mm(tmp_path, '<line x1="0" y1="10" x2="100" y2="10"/>', root)
    assert p.length_mm == pytest.approx(50.0)  # a user unit is 0.5 mm


@pytest.mark.parametrize(
    ("root", "length_mm"),
    [
        ('width="2in" height="1in"', 96 * 25.4 / 96),  # no viewBox: user units are px
        ('width="4cm" viewBox="0 0 96 48"', 40.0),  # height from the viewBox's aspect
        ('height="2cm" viewBox="0 0 96 48"', 40.0),
        ('width="96" height="48"', 25.4),  # unitless is px
        ('viewBox="0 0 300 300"', 96.0),  # no size: a user unit is a millimetre
        ('width="100%" height="100%" viewBox="0 0 300 300"', 96.0),
    ],
)
def test_physical_units_and_viewbox(tmp_path, root, length_mm):
    p = mm(tmp_path, '<line x1="0" y1="0" x2="96" y2="0"/>', root)
    assert p.length_mm == pytest.approx(length_mm, rel=1e-9)


def test_fit_ignores_units_and_sizes_the_larger_side_to_40_mm(tmp_path):
    f = svg(tmp_path, '<rect width="10" height="5"/>', 'width="1in" viewBox="0 0 10 10"')
    assert ptp(load_svg_path(f)) == pytest.approx((40.0, 20.0))
    assert ptp(load_svg_path(f, scale="mm")) == pytest.approx((25.4, 12.7))


def test_mm_scale_leaving_the_dish_is_refused_saying_its_size(tmp_path):
    f = svg(
        tmp_path,
        '<rect width="120" height="80"/>',
        'width="120mm" height="80mm" viewBox="0 0 120 80"',
    )
    with pytest.raises(ValueError, match=r"120\.0 x 80\.0 mm and leaves the dish.*fit"):
        make_path(str(f), scale="mm", max_radius_mm=48.0)
    assert ptp(make_path(str(f), max_radius_mm=48.0)) == pytest.approx((40.0, 80 / 3))


# ---- what is drawn, what is not, several shapes ---------------------------------------------


def test_several_shapes_are_swum_in_document_order_joined_by_straight_swims(tmp_path):
    body = '<rect x="0" y="0" width="10" height="10"/><circle cx="30" cy="5" r="5"/>'
    p = mm(tmp_path, body)
    assert not p.closed  # two laps and a join: an open path
    join = math.hypot(35.0, 5.0)  # from the rect's start (0, 0) to the circle's start (35, 5)
    assert p.length_mm == pytest.approx(40.0 + join + 2 * math.pi * 5, rel=1e-3)
    shift = np.array((17.5, 5.0))  # bbox 0..35 x 0..10 centred on the dish
    assert p.points_mm[0] + shift == pytest.approx((0.0, 0.0))
    assert p.end_point() + shift == pytest.approx((35.0, 5.0))
    s, d = p.closest(35.0 - 17.5, 0.0)
    assert d < 1e-6 and s > 40.0  # the circle comes after the rect


def test_symbol_marker_mask_and_hidden_content_is_not_swum_but_a_use_is(tmp_path):
    body = (
        '<symbol id="s"><rect width="7" height="7"/></symbol>'
        '<marker id="m"><rect width="50" height="50"/></marker>'
        '<mask id="k"><rect width="60" height="60"/></mask>'
        '<defs><line id="l" x1="0" y1="0" x2="90" y2="0"/></defs>'
        '<path d="M 0 0 L 80 80" display="none"/>'
        '<use href="#s" x="10"/>'
    )
    p = mm(tmp_path, body)
    assert p.closed and p.length_mm == pytest.approx(28.0)  # only the used symbol's square


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("<text x='1' y='5'>N</text>", r"1 <text> but no shape.*Object to Path"),
        ("<image href='a.png' width='9' height='9'/>", r"1 <image> but no shape.*Trace Bitmap"),
        ("<g><title>nothing</title></g>", r"nothing to follow: no shape"),
        ("<rect width='0' height='5'/>", r"nothing to follow"),
    ],
)
def test_a_file_with_nothing_to_follow_says_why(tmp_path, body, match):
    with pytest.raises(ValueError, match=match):
        load_svg_path(svg(tmp_path, body))


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('<path id="a" d="M 0 0 L 10"/>', r"<path id='a'>: SVG path: command 2"),
        ('<g transform="rotate(x)"><rect width="3" height="3"/></g>', r"<g>: SVG transform"),
        (
            '<polyline id="p" points="0,0 5,0 5,0 9,9"/>',
            r"<polyline id='p'>, piece 2 \(L\) has zero",
        ),
        ('<line x2="1e300" y2="0"/><line x2="1" y2="0"/>', r"<line>: coordinate 1e\+300"),
        ('<g id="g"><use href="#g"/></g><use href="#g"/>', r"holds a <use> itself"),
        ("<g>" * 120 + "<rect width='1' height='1'/>" + "</g>" * 120, "nested more than 100"),
    ],
)
def test_bad_drawings_are_refused_saying_where(tmp_path, body, match):
    with pytest.raises(ValueError, match=match):
        load_svg_path(svg(tmp_path, body))


def test_the_shipped_example_drawings_fit_the_dish_at_both_scales():
    for f in sorted(PATHS.glob("*.svg")):
        for scale in ("fit", "mm"):
            p = make_path(str(f), scale=scale, max_radius_mm=48.0)
            assert p.length_mm > 100.0, f
    rc = make_path(str(PATHS / "rect_and_circle.svg"), scale="mm")
    assert ptp(rc) == pytest.approx((36.0, 22.0))
    assert len(rc.corners()) == 5  # off the circle onto the join, onto the rect, 3 more


def test_a_viewbox_that_is_not_numbers_is_refused_saying_so(tmp_path):
    f = svg(tmp_path, '<rect width="1" height="1"/>', 'width="9mm" viewBox="0 0 a 1"')
    with pytest.raises(ValueError, match=r"d.svg: <svg>: viewBox '0 0 a 1' is not four numbers"):
        load_svg_path(f)
