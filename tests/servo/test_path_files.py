"""User paths from CSV and SVG files: loading, scaling, validation messages."""

import math

import numpy as np
import pytest

from servo import load_path, load_svg_path, make_path
from servo.path_files import FLATTEN_STEP_MM

SVG = '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">{}</svg>'


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_points_are_world_mm_with_header_comments_and_blank_lines(tmp_path):
    f = write(tmp_path, "zig.csv", "x_mm,y_mm\n# a zig-zag\n0,0\n\n10, 0\n10,10  # up\n")
    p = make_path(str(f))
    assert p.name == "zig" and not p.closed
    np.testing.assert_allclose(p.points_mm, [(0, 0), (10, 0), (10, 10)])
    assert p.corners() == pytest.approx((10.0,))


def test_csv_repeating_the_first_point_last_is_a_closed_path(tmp_path):
    f = write(tmp_path, "tri.csv", "0,0\n10,0\n0,10\n0,0\n")
    p = load_path(f)
    assert p.closed and len(p.points_mm) == 3
    assert p.length_mm == pytest.approx(20.0 + 10.0 * math.sqrt(2.0))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("0,0\n1,0\n1,0\n2,0\n", r"bad\.csv:3: repeats the point of line 2"),
        ("0,0\n1,x\n", r"bad\.csv:2: expected two numbers"),
        ("0,0\n1,2,3\n", r"bad\.csv:2: expected two numbers x_mm,y_mm, got 3"),
        ("0,0\n", "at least 2 points"),
        ("0,0\nnan,1\n", "not finite"),
    ],
)
def test_bad_csv_is_refused_naming_file_and_line(tmp_path, text, match):
    f = write(tmp_path, "bad.csv", text)
    with pytest.raises(ValueError, match=match):
        make_path(str(f))


def test_missing_file_and_unknown_suffix_are_refused(tmp_path):
    with pytest.raises(ValueError, match="path file not found"):
        make_path(str(tmp_path / "nope.svg"))
    with pytest.raises(ValueError, match="expected a .csv or .svg"):
        load_path(tmp_path / "p.txt")


def test_svg_is_fitted_into_40_mm_and_centred_on_the_dish(tmp_path):
    # an "L": down then right, in user units 0..50 x 0..100
    f = write(tmp_path, "L.svg", SVG.format('<path d="M 0 0 V 100 H 50"/>'))
    p = make_path(str(f))
    lo, hi = p.points_mm.min(axis=0), p.points_mm.max(axis=0)
    assert hi - lo == pytest.approx((20.0, 40.0))
    assert 0.5 * (lo + hi) == pytest.approx((0.0, 0.0))
    # y down like the image: the stroke starts at the top (-y) and goes down (+y)
    assert p.start_pose() == pytest.approx((-10.0, -20.0, math.pi / 2))
    assert p.corners() == pytest.approx((40.0,))
    assert p.turn_angle_rad_at(40.0) == pytest.approx(-math.pi / 2)


def test_svg_in_mm_keeps_its_size_and_group_transforms_apply(tmp_path):
    body = '<g transform="scale(0.5)"><path d="M 0 0 h 20 v 10"/></g>'
    f = write(tmp_path, "s.svg", SVG.format(body))
    p = load_svg_path(f, scale="mm")
    assert p.length_mm == pytest.approx(15.0)
    p40 = load_svg_path(f, size_mm=30.0)
    assert np.ptp(p40.points_mm[:, 0]) == pytest.approx(30.0)


def test_svg_curves_are_flattened_finely_and_a_closed_circle_is_one_lap(tmp_path):
    d = "M 50 10 A 40 40 0 0 1 50 90 A 40 40 0 0 1 50 10 Z"
    f = write(tmp_path, "o.svg", SVG.format(f'<path d="{d}"/>'))
    p = make_path(str(f))
    assert p.closed
    r = np.hypot(p.points_mm[:, 0], p.points_mm[:, 1])
    np.testing.assert_allclose(r, 20.0, rtol=1e-3)
    assert p.length_mm == pytest.approx(2 * math.pi * 20.0, rel=1e-3)
    seg = np.hypot(*np.diff(p.points_mm, axis=0).T)
    assert seg.max() <= FLATTEN_STEP_MM + 1e-9
    assert p.corners() == ()


def test_svg_subpaths_are_joined_in_order_and_defs_are_ignored(tmp_path):
    body = (
        '<defs><path d="M 0 0 L 100 100"/></defs>'
        '<path d="M 0 0 L 0 40 M 20 40 L 20 0"/><path d="M 40 0 L 40 40"/>'
    )
    f = write(tmp_path, "ii.svg", SVG.format(body))
    p = load_svg_path(f, scale="mm")
    assert not p.closed
    # three 40 unit strokes and two 20 unit joins
    assert p.length_mm == pytest.approx(3 * 40.0 + 2 * 20.0)
    np.testing.assert_allclose(p.points_mm[[0, -1]] + (20.0, 20.0), [(0, 0), (40, 40)])


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('<path d="M 0 0 L 10 0 L 10 0 L 20 5"/>', r"<path>, piece 2 \(L\) has zero length"),
        ('<path d="M 0 0 L 9 0 M 0 5 L 9 5 L 9 5"/>', r"<path>, subpath 2, piece 2 \(L\) has zero"),
        ('<path id="a" d="M 0 0 L 10"/>', r"<path id='a'>: SVG path: command 2"),
        ("<text>N</text>", "nothing to follow"),
        ('<path d="M 5 5 L 5 5"/>', "zero length"),
    ],
)
def test_bad_svg_is_refused_with_a_clear_message(tmp_path, body, match):
    f = write(tmp_path, "bad.svg", SVG.format(body))
    with pytest.raises(ValueError, match=match):
        make_path(str(f))
    with pytest.raises(ValueError, match="not a readable SVG"):
        make_path(str(write(tmp_path, "broken.svg", "<svg><path d='M 0 0'></svg")))


def test_a_user_path_outside_the_dish_is_refused_by_check_inside(tmp_path):
    f = write(tmp_path, "big.csv", "-60,0\n60,0\n")
    p = make_path(str(f))
    with pytest.raises(ValueError, match=r"'big'.*outside the allowed radius 48 mm"):
        p.check_inside(48.0)


def _nested_svg(depth: int) -> str:
    return (
        '<svg xmlns="http://www.w3.org/2000/svg">'
        + "<g>" * depth
        + '<path d="M 0 0 L 10 0 L 10 10"/>'
        + "</g>" * depth
        + "</svg>"
    )


def test_an_svg_nested_3000_groups_deep_is_refused_readably_without_recursion(tmp_path):
    f = tmp_path / "deep.svg"
    f.write_text(_nested_svg(3000))
    with pytest.raises(ValueError, match="deep.svg: elements nested more than 100 deep"):
        load_svg_path(f)
    f.write_text(_nested_svg(50))  # a drawing program's nesting is read
    assert load_svg_path(f).length_mm > 40.0  # the 10 x 10 corner scaled to 40 mm


@pytest.mark.parametrize("point", ["1e300,0", "0,-1e999"])
def test_a_csv_point_beyond_any_drawing_is_named_readably(tmp_path, point):
    f = tmp_path / "far.csv"
    f.write_text(f"0,0\n1,0\n{point}\n")
    with pytest.raises(ValueError, match=r"far.csv:3: point .* (beyond|not finite)"):
        load_path(f)
