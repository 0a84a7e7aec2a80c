"""An SVG drawing read into subpaths: every shape it draws, in document order.

svgelements (pure Python) reads the document: `<path>`, `<rect>` (rounded corners too),
`<circle>`, `<ellipse>`, `<line>`, `<polyline>`, `<polygon>`, `<use>` of a shape or a
`<symbol>`, element and group `transform`s, the root's `viewBox` (with
`preserveAspectRatio`) and its `width`/`height` in physical units. What only decorates or is
never drawn by itself (`<defs>`, `<symbol>` outside a `<use>`, `<clipPath>`, `<mask>`,
`<marker>`, `<pattern>`, `<metadata>`, `display="none"`) is not swum. `<text>` and `<image>`
have no line to follow: a file with nothing else is refused with a hint.

Units of the result (`Drawing.unit`):
    "mm"         the root `<svg>` gives width or height in a unit (mm, cm, in, pt, pc, px or
                 none, which is px; 96 px to the inch, as CSS and Inkscape): the drawing is
                 in millimetres, viewBox scaling included;
    "user unit"  no width/height (or only %): one user unit is taken as one millimetre.

Our own code (servo.svg_path) still checks what svgelements passes over silently: a `d`
attribute or a `transform` it cannot read is refused saying where, not half-drawn. The
geometry is taken untransformed (arcs and quadratics as exact-enough cubics in the shape's
own frame) and mapped by the shape's whole transform, which maps cubics exactly, so a skewed
circle stays an ellipse (svgelements' own reified arcs do not, under skew).
"""

from __future__ import annotations

import io
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import svgelements as se

from servo.svg_path import SubPath, parse_d, parse_transform

SHAPE_TAGS = ("path", "rect", "circle", "ellipse", "line", "polyline", "polygon")
_HIDDEN = {"defs", "clipPath", "mask", "symbol", "marker", "pattern", "metadata"}
_NOT_LINES = {"text", "image", "foreignObject"}  # drawn, but with no line to follow
MM_PER_PX = 25.4 / 96.0  # CSS: 96 px to the inch
# Deeper nesting is no drawing (Inkscape nests a few groups), and svgelements reads groups
# by recursion: refused before it could run out of stack.
MAX_DEPTH = 100
# A <use> copies its target: a target holding another <use> could copy copies of copies
# (exponentially many from a small upload), so targets are plain shapes and groups.
MAX_USES = 256
_LENGTH = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z%]*)\s*$")
_UNIT_MM = {"": MM_PER_PX, "px": MM_PER_PX, "mm": 1.0, "cm": 10.0, "in": 25.4, "q": 0.25}
_UNIT_MM |= {"pt": 25.4 / 72.0, "pc": 25.4 / 6.0}
SVG_NS = "{http://www.w3.org/2000/svg}"
XLINK_HREF = "{http://www.w3.org/1999/xlink}href"


@dataclass
class Shape:
    """One drawn element: its kind (tag), where it is (for messages), its subpaths (units of
    the Drawing, transforms applied)."""

    kind: str
    where: str
    subpaths: list[SubPath] = field(default_factory=list)


@dataclass
class Drawing:
    """What an SVG file draws: its shapes in document order, the unit they are in ("mm" or
    "user unit", module docstring), and the elements that have no line (tag -> count)."""

    shapes: list[Shape]
    unit: str
    not_lines: dict[str, int] = field(default_factory=dict)

    @property
    def subpaths(self) -> list[SubPath]:
        return [sp for s in self.shapes for sp in s.subpaths]


def _local(tag: object) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _where(node: ET.Element) -> str:
    ident = node.get("id")
    tag = _local(node.tag)
    return f"<{tag} id={ident!r}>" if ident else f"<{tag}>"


def _length_mm(text: str | None) -> float | None:
    """A width/height attribute in mm, None when absent, in % or unreadable."""
    m = _LENGTH.match(text or "")
    if m is None or m.group(2).lower() not in _UNIT_MM:
        return None
    return float(m.group(1)) * _UNIT_MM[m.group(2).lower()]


def _href(node: ET.Element) -> str | None:
    return node.get("href") or node.get(XLINK_HREF)


def _prepare(root: ET.Element) -> tuple[dict[str, int], tuple[float | None, float | None]]:
    """Check and tidy the document before svgelements reads it: every `d` and `transform`
    readable (ValueError saying where), nesting and <use> bounded, never-drawn containers
    moved into one <defs> at the top (svgelements would draw a loose <symbol>'s content, and
    a <marker>'s or a <mask>'s). Returns the undrawable elements counted and the root's width
    and height in mm (None where not given in a unit). An iterative walk: no recursion."""
    if _local(root.tag) != "svg":
        raise ValueError(f"not an SVG drawing: its root element is <{_local(root.tag)}>")
    by_id: dict[str, ET.Element] = {}
    hidden: list[tuple[ET.Element, ET.Element]] = []
    uses: list[ET.Element] = []
    not_lines: dict[str, int] = {}
    stack: list[tuple[ET.Element, ET.Element | None, int, bool]] = [(root, None, 0, False)]
    while stack:
        node, parent, depth, in_hidden = stack.pop()
        tag = _local(node.tag)
        if depth > MAX_DEPTH:
            raise ValueError(f"elements nested more than {MAX_DEPTH} deep (not a drawing)")
        if node.get("id"):
            by_id[node.get("id", "")] = node
        if tag == "metadata":
            if parent is not None:
                hidden.append((parent, node))
            continue
        try:
            parse_transform(node.get("transform"))
            if tag == "path" and node.get("d"):
                parse_d(node.get("d", ""))
        except ValueError as e:
            raise ValueError(f"{_where(node)}: {e}") from None
        if tag in _HIDDEN and not in_hidden and parent is not None:
            hidden.append((parent, node))
        if tag == "use":
            uses.append(node)
        if tag in _NOT_LINES and not in_hidden:
            not_lines[tag] = not_lines.get(tag, 0) + 1
        inside = in_hidden or tag in _HIDDEN
        stack.extend((c, node, depth + 1, inside) for c in reversed(node))
    if len(uses) > MAX_USES:
        raise ValueError(f"more than {MAX_USES} <use> elements (not a drawing)")
    for use in uses:
        target = by_id.get((_href(use) or "").removeprefix("#"))
        if target is not None and any(_local(n.tag) == "use" for n in target.iter()):
            raise ValueError(
                f"{_where(use)}: uses {_where(target)}, which holds a <use> itself "
                "(copies of copies are not read)"
            )
    defs = ET.Element(f"{SVG_NS}defs")
    for parent, node in hidden:
        parent.remove(node)
        defs.append(node)
    root.insert(0, defs)
    w, h = _length_mm(root.get("width")), _length_mm(root.get("height"))
    try:
        vb = [float(v) for v in re.split(r"[\s,]+", (root.get("viewBox") or "").strip()) if v]
    except ValueError:
        raise ValueError(f"<svg>: viewBox {root.get('viewBox')!r} is not four numbers") from None
    if len(vb) == 4 and vb[2] > 0 and vb[3] > 0 and (w is None) != (h is None):
        # only one of them given: the other from the viewBox's aspect ratio (SVG 2's auto),
        # which svgelements would otherwise take as 100 % of nothing
        if w is None:
            root.set("width", f"{h * vb[2] / vb[3]!r}mm")
        else:
            root.set("height", f"{w * vb[3] / vb[2]!r}mm")
    return not_lines, (w, h)


def _pt(p) -> tuple[float, float]:
    return (float(p.x), float(p.y))


def _segments_to_subpaths(path: se.Path) -> list[SubPath]:
    """svgelements segments (in the shape's own frame) as our subpaths of ("L", p) and
    ("C", c1, c2, p) pieces."""
    subs: list[SubPath] = []
    cur = start = (0.0, 0.0)
    for seg in path.segments(transformed=False):
        if isinstance(seg, se.Move):
            cur = start = _pt(seg.end)
            subs.append(SubPath(cur))
            continue
        if not subs or subs[-1].closed:  # drawing on after a close: from where it stands
            subs.append(SubPath(cur))
            start = cur
        pieces = subs[-1].pieces
        if isinstance(seg, se.Close):
            if pieces and math.dist(cur, start) <= 1e-9 * (1.0 + max(map(abs, start))):
                pieces[-1] = (*pieces[-1][:-1], start)  # round-off of an arc back to start
            elif cur != start:
                pieces.append(("L", start))
            subs[-1].closed = True
            cur = start
            continue
        end = _pt(seg.end)
        if isinstance(seg, se.Line):
            pieces.append(("L", end))
        elif isinstance(seg, se.CubicBezier):
            pieces.append(("C", _pt(seg.control1), _pt(seg.control2), end))
        elif isinstance(seg, se.QuadraticBezier):
            q = _pt(seg.control)
            # a quadratic is the cubic with controls 2/3 of the way to q
            c1 = (cur[0] + 2 / 3 * (q[0] - cur[0]), cur[1] + 2 / 3 * (q[1] - cur[1]))
            c2 = (end[0] + 2 / 3 * (q[0] - end[0]), end[1] + 2 / 3 * (q[1] - end[1]))
            pieces.append(("C", c1, c2, end))
        elif isinstance(seg, se.Arc):
            if seg.rx == 0 or seg.ry == 0:
                pieces.append(("L", end))
            else:
                for c in seg.as_cubic_curves():
                    pieces.append(("C", _pt(c.control1), _pt(c.control2), _pt(c.end)))
                # the last cubic ends on the arc's end exactly (a close finds no gap)
                if pieces and pieces[-1][0] == "C":
                    pieces[-1] = (*pieces[-1][:3], end)
        else:
            raise ValueError(f"unknown SVG segment {type(seg).__name__}")
        cur = end
    return [s for s in subs if s.pieces]


def _matrix(m: se.Matrix, k: float) -> np.ndarray:
    """svgelements' matrix (SVG's [a c e; b d f]) scaled by k, as a 2 x 3 array."""
    return k * np.array([[m.a, m.c, m.e], [m.b, m.d, m.f]], dtype=float)


def read_svg(text: str) -> Drawing:
    """What the SVG document `text` draws (module docstring). Raises ValueError with a
    readable reason; never returns a Drawing without shapes."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ValueError(f"not a readable SVG ({e})") from None
    not_lines, (w_mm, h_mm) = _prepare(root)
    sized = w_mm is not None or h_mm is not None
    try:
        svg = se.SVG.parse(io.StringIO(ET.tostring(root, encoding="unicode")), reify=False)
        elements = list(svg.elements())
        # a sized root: svgelements gives px; mm per px from the root's own size, which
        # cancels svgelements' rounded unit factors (its mm is 1.00000054 mm)
        k = 1.0
        if w_mm is not None and svg.width:
            k = w_mm / float(svg.width)
        elif h_mm is not None and svg.height:
            k = h_mm / float(svg.height)
    except RecursionError:
        raise ValueError("elements nested too deep to read (not a drawing)") from None
    except (ValueError, TypeError, ZeroDivisionError) as e:
        raise ValueError(f"not a readable SVG ({type(e).__name__}: {e})") from None
    shapes: list[Shape] = []
    for e in elements:
        if not isinstance(e, se.Shape):
            continue
        kind = str(e.values.get("tag", type(e).__name__.lower()))
        ident = e.values.get("id")
        where = f"<{kind} id={ident!r}>" if ident else f"<{kind}>"
        path = e if isinstance(e, se.Path) else se.Path(e)
        raw = _segments_to_subpaths(path)
        for sp in raw:  # as written (inf would make NaN in the transform) ...
            check_coords(sp, where)
        m = _matrix(e.transform, k)
        subs = [sp.transformed(m) for sp in raw]
        for sp in subs:  # ... and where the transforms put it
            check_coords(sp, where)
        if subs:
            shapes.append(Shape(kind, where, subs))
    if not shapes:
        raise ValueError(_nothing_drawable(not_lines))
    return Drawing(shapes, "mm" if sized else "user unit", not_lines)


# |coordinate| beyond this (user units or mm) is no drawing: 1e300 makes zero-length pieces
# out of real ones (1e300 + 1 == 1e300) and 1e999 reads as inf.
MAX_COORD = 1e9


def check_coords(sp: SubPath, where: str) -> None:
    """Every point finite and within +-MAX_COORD, or a readable ValueError."""
    for pc in [("M", sp.start), *sp.pieces]:
        for x, y in pc[1:]:
            if not (abs(x) <= MAX_COORD and abs(y) <= MAX_COORD):  # NaN fails too
                v = x if not abs(x) <= MAX_COORD else y
                raise ValueError(
                    f"{where}: coordinate {v:g} is beyond +-{MAX_COORD:g} user units "
                    "(not a drawing)"
                )


def _nothing_drawable(not_lines: dict[str, int]) -> str:
    kinds = ", ".join(f"<{t}>" for t in SHAPE_TAGS)
    if not_lines:
        have = " and ".join(f"{n} <{t}>" for t, n in sorted(not_lines.items()))
        hint = (
            "a swimmer follows lines: turn text into paths (Inkscape: Path > Object to Path) "
            "or trace the image (Path > Trace Bitmap)"
        )
        return f"nothing to follow: the drawing has {have} but no shape ({kinds}); {hint}"
    return f"nothing to follow: no shape ({kinds}) draws a line in this file"
