"""`run` and `console` inputs: --path-scale and SVG path files from the command line and the
console's upload (bad files: exit 2, one line, nothing started)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_host import run_options
from firmware_host.cli import _parser, main
from firmware_host.console.validate import Invalid, Limits, check
from firmware_host.session import get_path, resolve_config

CFG = "configs/sim.toml"
NS = 'xmlns="http://www.w3.org/2000/svg"'
BIG = (
    f'<svg {NS} width="100mm" height="20mm" viewBox="0 0 100 20">'
    '<rect width="100" height="20"/></svg>'
)


def _run_bad(tmp_path, capsys, argv):
    out = tmp_path / "runs"
    code = main(["run", "--config", CFG, "--out", str(out), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()  # nothing started
    return err


@pytest.mark.parametrize(
    ("text", "argv", "words"),
    [
        (
            f"<svg {NS}><text>N</text></svg>",
            [],
            ["nothing to follow", "1 <text>", "Object to Path"],
        ),
        (f'<svg {NS}><path id="n" d="M 0 0 L"/></svg>', [], ["<path id='n'>", "command 2"]),
        (BIG, ["--path-scale", "mm"], ["100.0 x 20.0 mm and leaves the dish"]),
        (f"<svg {NS}><rect width='1' height='1'</svg>", [], ["not a readable SVG"]),
    ],
)
def test_a_bad_svg_is_one_line_exit_2_and_nothing_started(tmp_path, capsys, text, argv, words):
    f = tmp_path / "drawing.svg"
    f.write_text(text)
    err = _run_bad(tmp_path, capsys, ["--path", str(f), *argv])
    for w in words:
        assert w in err, err


def test_path_scale_is_the_config_key_and_the_option_wins_over_set(tmp_path):
    args = _parser().parse_args(
        ["run", "--config", CFG, "--path", "O", "--set", "run.path_scale=fit", "--path-scale", "mm"]
    )
    cfg = resolve_config(CFG, list(args.set) + run_options.overrides(args))
    assert cfg.run.path_scale == "mm"
    f = tmp_path / "big.svg"
    f.write_text(BIG)
    with pytest.raises(ValueError, match=r"100\.0 x 20\.0 mm and leaves the dish"):
        get_path(str(f), cfg)
    fit = get_path(str(f), resolve_config(CFG, []))  # the default: fitted into 40 mm
    assert np.ptp(fit.points_mm, axis=0) == pytest.approx((40.0, 8.0))
    console = _parser().parse_args(["console", "--config", CFG, "--path-scale", "mm"])
    assert run_options.overrides(console) == ['run.path_scale="mm"']


def _upload(lim: Limits, text: str):
    msg = {"kind": "SET_PATH", "name": "lab.svg", "text": text}
    return check(msg, lim, lim.calibration(), seq=1, t_ns=0)


def test_the_console_upload_sizes_an_svg_by_the_run_path_scale():
    small = f'<svg {NS} width="20mm" height="10mm" viewBox="0 0 2 1"><rect width="2" height="1"/>'
    small += "</svg>"
    fit, own = _upload(Limits(), small), _upload(Limits(path_scale="mm"), small)
    assert np.ptp(fit.points_mm, axis=0) == pytest.approx((40.0, 20.0))
    assert np.ptp(own.points_mm, axis=0) == pytest.approx((20.0, 10.0))
    with pytest.raises(Invalid, match="lab.svg: .*leaves the dish"):
        _upload(Limits(path_scale="mm"), BIG)
