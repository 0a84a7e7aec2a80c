"""Named paths, and make_path(): a name or a .csv / .svg file -> a Path.

World frame: x right, y down the image, origin at the dish centre (so "up" is -y). Every
figure fits well inside the 48 mm safety radius of the reference bench.

    "O"        the paper's circle (Fig. 10): radius 20 mm, one closed lap from (20, 0),
               travelling towards +y (clockwise as seen in the image)
    "N"        the paper's letter (Fig. 10): 40 mm tall, 30 mm wide, up - diagonal down -
               up, two sharp (143 deg) corners
    "line"     40 mm straight along +x through the centre, from (-20, 0) to (20, 0)
    "square"   30 mm side, closed, from the middle of its bottom edge (0, 15) towards +x,
               four 90 deg corners
    "figure8"  a figure-eight (lemniscate of Bernoulli, a = 27 mm: 54 mm wide, 19 mm tall,
               tightest radius a / 3 = 9 mm at its tips), closed, from the centre where it
               crosses itself at 90 deg, heading -45 deg (up and right in the image)
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np

from servo.path_files import load_path
from servo.paths import Path

O_RADIUS_MM = 20.0
O_POINTS = 720  # 0.5 deg per vertex: far below any corner threshold, 0.17 mm segments
LINE_LENGTH_MM = 40.0
SQUARE_SIDE_MM = 30.0
FIGURE8_HALF_WIDTH_MM = 27.0
FIGURE8_POINTS = 1080


def _path_o() -> Path:
    a = np.linspace(0.0, 2.0 * math.pi, O_POINTS, endpoint=False)
    return Path(np.column_stack([O_RADIUS_MM * np.cos(a), O_RADIUS_MM * np.sin(a)]), True, "O")


def _path_n() -> Path:
    # y points down the image, so y = +20 is the bottom: up, diagonal down, up reads "N".
    pts = [(-15.0, 20.0), (-15.0, -20.0), (15.0, 20.0), (15.0, -20.0)]
    return Path(np.array(pts), False, "N")


def _path_line() -> Path:
    h = 0.5 * LINE_LENGTH_MM
    return Path(np.array([(-h, 0.0), (h, 0.0)]), False, "line")


def _path_square() -> Path:
    h = 0.5 * SQUARE_SIDE_MM
    pts = [(0.0, h), (h, h), (h, -h), (-h, -h), (-h, h)]
    return Path(np.array(pts), True, "square")


def _path_figure8() -> Path:
    # x = a cos t / (1 + sin^2 t), y = a sin t cos t / (1 + sin^2 t); t = -pi/2 is the centre
    a = FIGURE8_HALF_WIDTH_MM
    t = np.linspace(-0.5 * math.pi, 1.5 * math.pi, FIGURE8_POINTS, endpoint=False)
    d = 1.0 + np.sin(t) ** 2
    x, y = a * np.cos(t) / d, a * np.sin(t) * np.cos(t) / d
    x[0] = y[0] = 0.0  # exactly at the centre (cos(-pi/2) is 6e-17)
    return Path(np.column_stack([x, y]), True, "figure8")


_FACTORIES: dict[str, Callable[[], Path]] = {
    "O": _path_o,
    "N": _path_n,
    "line": _path_line,
    "square": _path_square,
    "figure8": _path_figure8,
}
KNOWN_PATHS: tuple[str, ...] = tuple(_FACTORIES)
PATH_FILE_SUFFIXES = (".csv", ".svg")


def make_path(
    name: str | os.PathLike, *, scale: str = "fit", max_radius_mm: float | None = None
) -> Path:
    """A named figure (module docstring) or a user path from a .csv / .svg file
    (servo.path_files: an SVG is fitted into 40 mm, or at scale "mm" its own size, centred
    on the dish; with max_radius_mm a file's path that leaves the dish is refused)."""
    if isinstance(name, str) and name in _FACTORIES:
        return _FACTORIES[name]()
    if isinstance(name, str | os.PathLike) and os.fspath(name).lower().endswith(PATH_FILE_SUFFIXES):
        return load_path(name, scale=scale, max_radius_mm=max_radius_mm)
    known = ", ".join(repr(k) for k in KNOWN_PATHS)
    raise ValueError(f"unknown path {name!r}; known paths: {known}, or a .csv or .svg file")
