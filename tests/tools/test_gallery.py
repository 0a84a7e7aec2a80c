"""tools.gallery: the README's small copies of the figures."""

from __future__ import annotations

import numpy as np
from PIL import Image

from tools import gallery


def test_a_figure_is_copied_smaller_as_a_palette_png_of_the_same_picture(tmp_path, capsys):
    rng = np.random.default_rng(1)
    big = np.full((500, 1000, 3), 255, np.uint8)
    big[100:400, 200:800] = (31, 119, 180)  # a blue block with a 2-px red line on white
    big[250:252, :] = (214, 39, 40)
    big[rng.random(big.shape[:2]) < 0.001] = 0
    src = tmp_path / "trajectory.png"
    Image.fromarray(big).save(src)
    assert gallery.main(["--out", str(tmp_path / "small"), "--width", "400", str(src)]) == 0
    assert "1 figures" in capsys.readouterr().out
    with Image.open(tmp_path / "small" / "trajectory.png") as im:
        assert im.mode == "P" and im.size == (400, 200)
        rgb = np.asarray(im.convert("RGB")).astype(int)
    assert np.abs(rgb[60, 200] - (31, 119, 180)).max() <= 8  # the block keeps its colour
    assert np.abs(rgb[60, 50] - 255).max() <= 8
    line = rgb[95:106, 20]  # the line, blended with the white but there (area averaging)
    assert ((line[:, 0] > 200) & (line[:, 1] < 180)).any()
    assert (tmp_path / "small" / "trajectory.png").stat().st_size < src.stat().st_size


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    a, b = tmp_path / "a" / "x.png", tmp_path / "b" / "x.png"
    for p in (a, b):
        p.parent.mkdir()
        Image.new("RGB", (20, 20)).save(p)
    assert gallery.main(["--out", str(tmp_path), str(a), str(b), str(tmp_path / "no.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not found" in err and "two inputs named x.png" in err
