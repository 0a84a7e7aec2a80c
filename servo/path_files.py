"""User paths from files: a CSV of points or an SVG drawing, so a lab can write any letter.

CSV (`*.csv`): one point per line, `x_mm,y_mm`, in world millimetres (x right, y down the
image, origin at the dish centre), used as they are. An optional header line (`x_mm,y_mm`),
blank lines and `#` comments are skipped. If the last point repeats the first, the path is
closed (one lap). Two equal consecutive points are refused (a zero-length segment).

SVG (`*.svg`): every shape the drawing draws (servo.svg_drawing: `<path>`, `<rect>`,
`<circle>`, `<ellipse>`, `<line>`, `<polyline>`, `<polygon>`, `<use>`; transforms, viewBox and
physical width/height applied). Several shapes, or several subpaths of one `<path>`, are swum
one after the other in document order (the order a drawing program stacks them), each from
its own start and in its own direction, joined by straight swims from one's end to the next
one's start (the swimmer cannot lift a pen); a closed shape is swum once round. A drawing
that is one closed shape (a circle, a rect, a path ending in `Z`) is a closed path. SVG's y
axis points down, like the image, so a letter reads the right way round in the camera image.
Scale rule (`scale=`, the config's run.path_scale, `--path-scale`):
    "fit" (the default): the drawing's bounding box is scaled uniformly so that its larger
          side is `size_mm` (40 mm, the size of the paper's "N"), and centred on the dish;
    "mm": the drawing's own size: its width/height units when the root `<svg>` gives them
          (width="50mm" viewBox="0 0 100 100": a user unit is 0.5 mm), else one user unit is
          one millimetre; the bounding box is centred on the dish. With max_radius_mm, a
          drawing that then leaves the dish is refused saying how large it is.
Curves are flattened into segments of at most FLATTEN_STEP_MM. A command that draws
nothing (zero length) is refused with its element and piece number. A file that draws no
line (only `<text>` or an `<image>`) is refused with a hint.
"""

from __future__ import annotations

import math
import os
from pathlib import Path as FsPath

import numpy as np

from servo.paths import Path
from servo.svg_drawing import MAX_COORD, Drawing, read_svg
from servo.svg_path import SubPath

DEFAULT_SVG_SIZE_MM = 40.0
FLATTEN_STEP_MM = 0.25
# A path the servo follows has a few thousand points (a 40 mm letter at 0.25 mm: ~1000); a
# file that flattens to more is refused before its points are made (a 490 kB SVG once made
# 1.77 GB of them).
MAX_PATH_POINTS = 200_000
SVG_SCALES = ("fit", "mm")


def _read_text(file: FsPath) -> str:
    if not file.is_file():
        raise ValueError(f"path file not found: {file}")
    try:
        return file.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"path file {file}: cannot read it ({e})") from None


# -- CSV ------------------------------------------------------------------------------------


def load_csv_path(file: str | os.PathLike, name: str | None = None) -> Path:
    """A path from a CSV of `x_mm,y_mm` points (module docstring). ValueError names the file
    and line of anything wrong."""
    f = FsPath(file)
    pts: list[tuple[float, float]] = []
    lines: list[int] = []
    for no, raw in enumerate(_read_text(f).splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if not pts and all(not _is_number(c) for c in cells):
                continue  # a header line
            msg = f"{f}:{no}: expected two numbers x_mm,y_mm, got {raw.strip()!r}"
            raise ValueError(msg) from None
        if len(vals) != 2:
            raise ValueError(f"{f}:{no}: expected two numbers x_mm,y_mm, got {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{f}:{no}: point {raw.strip()!r} is not finite")
        if max(abs(vals[0]), abs(vals[1])) > MAX_COORD:
            raise ValueError(
                f"{f}:{no}: point {raw.strip()!r} is beyond +-{MAX_COORD:g} mm (not a drawing)"
            )
        if len(pts) >= MAX_PATH_POINTS:
            raise ValueError(f"{f}: more than {MAX_PATH_POINTS} points (the most a path may have)")
        if pts and (vals[0], vals[1]) == pts[-1]:
            raise ValueError(
                f"{f}:{no}: repeats the point of line {lines[-1]} {pts[-1]} (a zero-length segment)"
            )
        pts.append((vals[0], vals[1]))
        lines.append(no)
    if len(pts) < 2:
        raise ValueError(f"{f}: a path needs at least 2 points, found {len(pts)}")
    closed = len(pts) >= 4 and pts[0] == pts[-1]
    return Path(np.array(pts), closed, name or f.stem)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# -- SVG ------------------------------------------------------------------------------------


def _bezier(p0, c1, c2, p1, n: int, endpoint: bool = True) -> np.ndarray:
    """n + 1 points of a cubic Bezier at t = 0 .. 1 (without t = 0)."""
    t = np.linspace(0.0, 1.0, n + 1)[1:, None]
    u = 1.0 - t
    a, b, c, d = (np.asarray(p, dtype=float) for p in (p0, c1, c2, p1))
    # B(t) = u^3 p0 + 3 u^2 t c1 + 3 u t^2 c2 + t^3 p1
    return u**3 * a + 3.0 * u * u * t * b + 3.0 * u * t * t * c + t**3 * d


def _flatten(
    subs: list[tuple[str, SubPath]], step: float | None, k: float = 1.0
) -> list[np.ndarray]:
    """Each (where, subpath) as an (M, 2) polyline. step None: a coarse 16 points per curve
    (for the bounding box); else curves in pieces of at most `step` after scaling by k."""
    out = []
    total = 0
    for where, s in subs:
        pts = [np.asarray([s.start], dtype=float)]
        cur = s.start
        for pi, pc in enumerate(s.pieces, start=1):
            if all(p == cur for p in pc[1:]):
                raise ValueError(
                    f"{where}, piece {pi} ({pc[0]}) has zero length at "
                    f"({cur[0]:g}, {cur[1]:g}) (user units)"
                )
            if pc[0] == "L":
                pts.append(np.asarray([pc[1]], dtype=float))
            else:
                poly = math.dist(cur, pc[1]) + math.dist(pc[1], pc[2]) + math.dist(pc[2], pc[3])
                n = 16 if step is None else max(2, math.ceil(k * poly / step))
                total += n
                if step is not None and total > MAX_PATH_POINTS:  # before they are made
                    raise ValueError(
                        f"flattens to more than {MAX_PATH_POINTS} points at {step:g} mm "
                        "per segment (the most a path may have)"
                    )
                pts.append(_bezier(cur, *pc[1:], n))
            total += 1
            cur = pc[-1]
        out.append(np.vstack(pts))
    return out


def _labelled(drawing: Drawing) -> list[tuple[str, SubPath]]:
    """Every subpath with where it is drawn ("<rect id='a'>", "<path>, subpath 2")."""
    out = []
    for shape in drawing.shapes:
        many = len(shape.subpaths) > 1
        for i, sp in enumerate(shape.subpaths, start=1):
            out.append((f"{shape.where}, subpath {i}" if many else shape.where, sp))
    n = sum(1 + len(sp.pieces) for _, sp in out)
    if n > MAX_PATH_POINTS:
        raise ValueError(f"more than {MAX_PATH_POINTS} path pieces (the most a path may have)")
    return out


def load_svg_path(
    file: str | os.PathLike,
    *,
    scale: str = "fit",
    size_mm: float = DEFAULT_SVG_SIZE_MM,
    name: str | None = None,
    max_radius_mm: float | None = None,
) -> Path:
    """A path from the shapes of an SVG file (scale rule: module docstring). With
    max_radius_mm, a drawing that leaves the dish (radius from its centre) is refused."""
    f = FsPath(file)
    if scale not in SVG_SCALES:
        raise ValueError(f"SVG scale {scale!r}: expected one of {', '.join(SVG_SCALES)}")
    if not (math.isfinite(size_mm) and size_mm > 0.0):
        raise ValueError(f"SVG size_mm = {size_mm!r} must be > 0")
    text = _read_text(f)
    try:
        drawing = read_svg(text)
        subs = _labelled(drawing)
        coarse = np.vstack(_flatten(subs, None))
        lo, hi = coarse.min(axis=0), coarse.max(axis=0)
        extent = float((hi - lo).max())
        if not extent > 0.0:
            raise ValueError("the drawing has no extent")
        polys = _flatten(subs, FLATTEN_STEP_MM, size_mm / extent if scale == "fit" else 1.0)
    except ValueError as e:
        raise ValueError(f"{f}: {e}") from None
    fine = np.vstack(polys)  # the bounding box of what is swum, not of the coarse sketch
    lo, hi = fine.min(axis=0), fine.max(axis=0)
    k = size_mm / float((hi - lo).max()) if scale == "fit" else 1.0
    centre = 0.5 * (lo + hi)
    # world = k * (drawing - bbox centre): the drawing centred on the dish
    polys = [k * (p - centre) for p in polys]
    if max_radius_mm is not None:
        _check_in_dish(f, polys, scale, drawing.unit, k * (hi - lo), max_radius_mm)
    joined = [polys[0]]
    for p in polys[1:]:
        # the next subpath is reached by a straight swim; a shared end point is not repeated
        joined.append(p[1:] if np.array_equal(p[0], joined[-1][-1]) else p)
    pts = np.vstack(joined)
    closed = len(subs) == 1 and subs[0][1].closed
    return Path(pts, closed, name or f.stem)


def _check_in_dish(f, polys, scale: str, unit: str, size, max_radius_mm: float) -> None:
    """Refuse a drawing that leaves the dish once scaled and centred, saying how big it is
    and what to do about it."""
    r = max(float(np.hypot(p[:, 0], p[:, 1]).max()) for p in polys)
    if r <= max_radius_mm:
        return
    w, h = float(size[0]), float(size[1])
    if scale == "mm":
        what = "from its width/height" if unit == "mm" else "one user unit taken as 1 mm"
        hint = "use scale fit (--path-scale fit) or draw it smaller"
        head = f"at scale mm ({what}) the drawing is {w:.1f} x {h:.1f} mm"
    else:
        hint = f"the dish is too small for a {max(w, h):.0f} mm drawing"
        head = f"scaled to fit, the drawing is {w:.1f} x {h:.1f} mm"
    raise ValueError(
        f"{f}: {head} and leaves the dish: a point is {r:.1f} mm from the dish centre, beyond "
        f"safety.region_radius_mm {max_radius_mm:g} mm; {hint}"
    )


def load_path(
    file: str | os.PathLike, *, scale: str = "fit", max_radius_mm: float | None = None
) -> Path:
    """A path from a .csv or .svg file (by its suffix). `scale` sizes an SVG (module
    docstring; a CSV is in world mm as it is); with max_radius_mm, a path that leaves the
    dish is refused."""
    suffix = FsPath(file).suffix.lower()
    if suffix == ".csv":
        if scale not in SVG_SCALES:
            raise ValueError(f"path scale {scale!r}: expected one of {', '.join(SVG_SCALES)}")
        p = load_csv_path(file)
        if max_radius_mm is not None:
            p.check_inside(max_radius_mm)
        return p
    if suffix == ".svg":
        return load_svg_path(file, scale=scale, max_radius_mm=max_radius_mm)
    raise ValueError(f"path file {file}: expected a .csv or .svg file")
