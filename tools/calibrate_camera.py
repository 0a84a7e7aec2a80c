"""Camera calibration: the pixel -> millimetre map ([camera_map]) from one view of a target.

    .venv/bin/python -m tools.calibrate_camera --image board.png \\
        --checkerboard 9x6 --square-mm 10 [--origin-px U,V] [--focal-px F] [--no-lens] \\
        [--write configs/bench.toml] [--report runs/camera_map.json] [--overlay PNG]

    .venv/bin/python -m tools.calibrate_camera --config configs/bench.toml --frames 10 \\
        --rim-diameter-mm 100 [--rotation-deg A] [--edge inner|strongest] [--write ...]

Image: --image FILE (a picture, or a video whose first --frames frames are averaged), or
--config FILE to take --frames frames from the camera that config names (averaged: less
noise). Target (tools.camera_geometry):
  --checkerboard COLSxROWS --square-mm S: inner corners; scale, rotation and origin (the
    board's centre, or --origin-px, e.g. the dish centre from a rim calibration), plus the
    radial lens distortion k1 (written with the map: `run` maps through the lens model;
    --no-lens fits an ideal lens).
  --rim-diameter-mm D: the dish's circular edge (its inner wall by default); scale and
    origin = the dish centre; rotation from --rotation-deg (a circle has none).
The camera must see the target as it sees the swimmer: same ROI, focus and height (put the
board on the water surface, or correct for its thickness).

Output: the [camera_map] section, printed; --write CONFIG replaces that section in the
config file in place (the rest of the file is kept as it is), so `run --config CONFIG` uses
it; --report FILE writes every figure as JSON. An overlay image (tools.calibration_overlay:
the detected corners or rim points, where the map puts them, the world axes) is written to
--overlay PNG, else beside the report (FILE.png), else beside --write CONFIG
(CONFIG_camera_map.png), so the fit can be checked by eye. Exit codes: 0 done, 1 target not found,
2 bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from firmware_host import config
from firmware_host.config import ConfigError
from hal import CameraCalibration
from tools.calibration_overlay import checkerboard_overlay, rim_overlay, write_overlay
from tools.camera_geometry import (
    CheckerboardResult,
    RimResult,
    SimilarityFit,
    calibrate_checkerboard,
    calibrate_rim,
)

EXIT_OK, EXIT_NOT_FOUND, EXIT_USAGE = 0, 1, 2
_HEADER = re.compile(r"^\s*\[\s*camera_map\s*\]")
_ANY_HEADER = re.compile(r"^\s*\[")
_GRAB_TIMEOUT_S = 5.0


# ---- images --------------------------------------------------------------------------------
def _mean(frames: list[np.ndarray]) -> np.ndarray:
    gray = [f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    return np.rint(np.mean(np.stack(gray).astype(np.float64), axis=0)).astype(np.uint8)


def load_image(path: str | Path, frames: int = 1) -> np.ndarray:
    """A Mono8 image from a picture, or the mean of a video's first `frames` frames."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"image not found: {p}")
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is not None:
        return img
    cap = cv2.VideoCapture(str(p))
    got = []
    while cap.isOpened() and len(got) < frames:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f)
    cap.release()
    if not got:
        raise ConfigError(f"{p}: neither an image nor a video OpenCV can read")
    return _mean(got)


def grab_image(
    config_path: str, frames: int, overrides: list[str] | tuple[str, ...] = ()
) -> np.ndarray:
    """The mean of `frames` frames from the camera the config names."""
    from tools.camera_source import open_source

    src = open_source(config_path, overrides)
    clock = src.clock
    got: list[np.ndarray] = []
    src.camera.open()
    try:
        t_end = clock.now_ns() + round(_GRAB_TIMEOUT_S * 1e9)
        while len(got) < frames and clock.now_ns() < t_end:
            f = src.camera.read()
            if f is not None:
                got.append(f.image)
            clock.sleep_until(clock.now_ns() + 5_000_000)
    finally:
        src.camera.close()
    if not got:
        raise RuntimeError(f"no frame from the camera within {_GRAB_TIMEOUT_S} s")
    return _mean(got)


# ---- the section ---------------------------------------------------------------------------
def section_text(fit: SimilarityFit, what: str, lens_line: str | None = None) -> str:
    c = fit.calibration
    mm = fit.rms_px / c.px_per_mm
    lines = [
        f"[camera_map]           # tools.calibrate_camera: {what}; rms {fit.rms_px:.3f} px "
        f"({mm * 1e3:.0f} um), max {fit.max_px:.3f} px over {fit.n_points} points",
        f"px_per_mm = {c.px_per_mm!r}",
        f"u0_px = {c.u0_px!r}",
        f"v0_px = {c.v0_px!r}",
        f"rotation_rad = {c.rotation_rad!r}   # {math.degrees(c.rotation_rad):.4f} deg",
    ]
    if c.has_lens:
        lines += [
            f"lens_f_px = {c.lens_f_px!r}   # focal length fixed, not fitted (one view)",
            f"lens_cx_px = {c.lens_cx_px!r}",
            f"lens_cy_px = {c.lens_cy_px!r}",
            f"lens_k1 = {c.lens_k1!r}",
        ]
    if lens_line:
        lines.append(lens_line)
    return "\n".join(lines) + "\n"


def write_section(path: str | Path, text: str) -> CameraCalibration:
    """Replace (or append) [camera_map] in a TOML file; returns the map as read back."""
    p = Path(path)
    old = p.read_text().splitlines(keepends=True) if p.is_file() else []
    start = next((i for i, line in enumerate(old) if _HEADER.match(line)), None)
    if start is None:
        sep = "\n" if old and old[-1].strip() else ""
        new = "".join(old) + sep + text
    else:
        end = next((i for i in range(start + 1, len(old)) if _ANY_HEADER.match(old[i])), len(old))
        # Blank and comment lines just above the next header belong to that header.
        while end - 1 > start and (not old[end - 1].strip() or old[end - 1].lstrip()[0] == "#"):
            end -= 1
        new = "".join(old[:start]) + text + "".join(old[end:])
    table = tomllib.loads(new).get("camera_map", {})
    cal = config.build(CameraCalibration, table, "camera_map.")
    p.write_text(new)
    return cal


def _fit_dict(f: SimilarityFit | None) -> dict[str, Any] | None:
    if f is None:
        return None
    c = f.calibration
    return {
        "px_per_mm": c.px_per_mm,
        "u0_px": c.u0_px,
        "v0_px": c.v0_px,
        "rotation_rad": c.rotation_rad,
        "rotation_deg": math.degrees(c.rotation_rad),
        "rms_px": f.rms_px,
        "max_px": f.max_px,
        "rms_mm": f.rms_px / c.px_per_mm,
        "n_points": f.n_points,
    }


# ---- the command ---------------------------------------------------------------------------
def _pair(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace("x", ",").split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise ConfigError(f"{name} {text!r}: expected {n} numbers")
    return vals


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tools.calibrate_camera", description=__doc__.split("\n")[0]
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--image", help="picture or video of the target")
    src.add_argument("--config", help="take the image from the camera this config names")
    p.add_argument("--frames", type=int, default=1, help="frames to average (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    tgt = p.add_mutually_exclusive_group(required=True)
    tgt.add_argument("--checkerboard", metavar="COLSxROWS", help="inner corners, e.g. 9x6")
    tgt.add_argument("--rim-diameter-mm", type=float, help="diameter of the dish's edge, mm")
    p.add_argument("--square-mm", type=float, help="checkerboard square side, mm")
    p.add_argument("--origin-px", help="checkerboard: world origin pixel U,V (default centre)")
    p.add_argument("--focal-px", type=float, help="checkerboard: focal length / pixel pitch")
    p.add_argument("--no-lens", action="store_true", help="checkerboard: skip the lens model")
    p.add_argument("--rotation-deg", type=float, default=0.0, help="rim: world rotation, deg")
    p.add_argument("--edge", choices=("inner", "strongest"), default="inner", help="rim edge")
    p.add_argument("--rim-guess", metavar="U,V,R", help="rim: start circle instead of Hough")
    p.add_argument("--write", metavar="CONFIG", help="replace [camera_map] in this file")
    p.add_argument("--report", metavar="FILE", help="write every figure as JSON")
    p.add_argument(
        "--overlay", metavar="PNG", help="the fit drawn on the image (default: beside the output)"
    )
    return p


def run(args: argparse.Namespace) -> tuple[str, dict[str, Any], Callable[[], np.ndarray]]:
    """Calibrate; returns (section text, report, a function drawing the overlay image)."""
    if args.image:
        image = load_image(args.image, args.frames)
    else:
        image = grab_image(args.config, args.frames, args.set)
    report: dict[str, Any] = {"image_size_px": [int(image.shape[1]), int(image.shape[0])]}
    if args.checkerboard:
        cols, rows = (int(v) for v in _pair(args.checkerboard, 2, "--checkerboard"))
        if not args.square_mm or args.square_mm <= 0:
            raise ConfigError("--checkerboard needs --square-mm > 0")
        origin = _pair(args.origin_px, 2, "--origin-px") if args.origin_px else None
        r: CheckerboardResult = calibrate_checkerboard(
            image, cols, rows, args.square_mm, origin, args.focal_px, lens=not args.no_lens
        )
        what = f"checkerboard {cols}x{rows}, {args.square_mm} mm"
        lens_line = None
        fit = r.fit
        if r.lens is not None:
            m = r.lens
            lens_line = (
                f"# without the lens model: rms {r.fit.rms_px:.3f} px, max {r.fit.max_px:.3f} px"
            )
            fit = r.fit_undistorted
            what += f", radial lens k1 = {m.k1:.4g}"
            report["lens"] = {
                "f_px": m.f_px,
                "cx_px": m.cx_px,
                "cy_px": m.cy_px,
                "k1": m.k1,
                "k2": m.k2,
            }
            report["fit_without_lens"] = _fit_dict(r.fit)
        report.update(method="checkerboard", cols=cols, rows=rows, square_mm=args.square_mm)

        def overlay() -> np.ndarray:
            return checkerboard_overlay(image, r, fit.calibration, what)
    else:
        if args.rim_diameter_mm <= 0:
            raise ConfigError("--rim-diameter-mm must be > 0")
        guess = _pair(args.rim_guess, 3, "--rim-guess") if args.rim_guess else None
        rr: RimResult = calibrate_rim(
            image, args.rim_diameter_mm, math.radians(args.rotation_deg), args.edge, guess
        )
        what = f"dish rim ({args.edge} edge) {args.rim_diameter_mm} mm, rotation given"
        lens_line = None
        fit = rr.fit
        report.update(
            method="rim", diameter_mm=args.rim_diameter_mm, radius_px=rr.radius_px, edge=args.edge
        )

        def overlay() -> np.ndarray:
            return rim_overlay(image, rr, fit.calibration, what)

    report["camera_map"] = _fit_dict(fit)
    return section_text(fit, what, lens_line), report, overlay


def overlay_path(args: argparse.Namespace) -> Path | None:
    """Where the overlay goes: --overlay, else beside --report (same name, .png), else beside
    --write (<config>_camera_map.png); None when the map is only printed."""
    if args.overlay:
        return Path(args.overlay)
    if args.report:
        return Path(args.report).with_suffix(".png")
    if args.write:
        w = Path(args.write)
        return w.with_name(f"{w.stem}_camera_map.png")
    return None


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        text, report, overlay = run(args)
        if args.write:
            cal = write_section(args.write, text)
            report["written_to"] = str(args.write)
            report["read_back"] = dataclasses.asdict(cal)
    except ConfigError as e:
        print(f"tools.calibrate_camera: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, RuntimeError, ImportError) as e:  # target not found, camera failed
        print(f"tools.calibrate_camera: {e}", file=sys.stderr)
        return EXIT_NOT_FOUND
    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    print(text, end="")
    if args.write:
        print(f"written to {args.write}")
    where = overlay_path(args)
    if where is not None:
        try:  # the map stands without its picture: a failure is one line, exit still 0
            print(f"overlay (check the fit by eye): {write_overlay(where, overlay())}")
        except Exception as e:
            print(f"tools.calibrate_camera: overlay not written: {type(e).__name__}: {e}",
                  file=sys.stderr)  # fmt: skip
    return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
