"""The SVG path mini-language (the `d` attribute), parsed into straight and cubic pieces.

Supported: M L H V C S Q T A Z, absolute (upper case) and relative (lower case), implicit
repeats (extra coordinate pairs after M are L, after m are l), numbers like "1.5.5" or
"1e-3", compact arc flags ("a1 1 0 011 1"). Quadratic pieces and elliptical arcs become
cubic Beziers (a quadratic exactly; an arc in spans of at most 90 deg, relative error
< 3e-4 of its radius), so a subpath is a start point and a list of pieces
(("L", p1) or ("C", c1, c2, p1)). An affine transform maps cubics exactly, so the caller
scales and flattens after parsing (servo.path_files).

svgelements reads the drawings (servo.svg_drawing) but passes over what it cannot read
without a word (a `d` cut short, a transform with the wrong arity): parse_d and
parse_transform check every `d` and `transform` first, so such a file is refused saying
where instead of being swum half-drawn. SubPath is the piece list both produce.

Element `transform` attributes use the same affine matrix [a c e; b d f] as SVG:
matrix(a b c d e f), translate, scale, rotate(angle [cx cy]), skewX, skewY.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

_TOKEN = re.compile(
    r"\s*(?:([MmLlHhVvCcSsQqTtAaZz])|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?))\s*,?"
)
_ARITY = {"M": 2, "L": 2, "H": 1, "V": 1, "C": 6, "S": 4, "Q": 4, "T": 2, "A": 7, "Z": 0}


@dataclass
class SubPath:
    """One subpath in user units: start point, pieces, and whether it ended with Z."""

    start: tuple[float, float]
    pieces: list[tuple] = field(default_factory=list)
    closed: bool = False

    def transformed(self, m: np.ndarray) -> SubPath:
        """The subpath mapped by the 2 x 3 affine matrix m (exact for lines and cubics)."""

        def t(p: tuple[float, float]) -> tuple[float, float]:
            return (
                float(m[0, 0] * p[0] + m[0, 1] * p[1] + m[0, 2]),
                float(m[1, 0] * p[0] + m[1, 1] * p[1] + m[1, 2]),
            )

        pieces = [(pc[0], *(t(p) for p in pc[1:])) for pc in self.pieces]
        return SubPath(t(self.start), pieces, self.closed)


def _tokens(d: str) -> list[str | float]:
    out: list[str | float] = []
    pos = 0
    d = d.strip()
    while pos < len(d):
        m = _TOKEN.match(d, pos)
        if m is None or m.end() == pos:
            raise ValueError(f"SVG path: cannot read {d[pos : pos + 20]!r} at character {pos}")
        out.append(m.group(1) if m.group(1) else float(m.group(2)))
        pos = m.end()
    return out


def _split_flag_digits(d: str) -> str:
    """Insert spaces inside arc commands so "a1 1 0 011 1" reads as flags 0, 1 then 1."""
    out = []
    for m in re.finditer(r"([Aa])([^MmLlHhVvCcSsQqTtAaZz]*)", d):
        out.append((m.start(2), m.end(2)))
    if not out:
        return d
    pieces, last = [], 0
    for a, b in out:
        pieces.append(d[last:a])
        pieces.append(_respace_arc_args(d[a:b]))
        last = b
    pieces.append(d[last:])
    return "".join(pieces)


_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _respace_arc_args(s: str) -> str:
    """Arc arguments come in sevens: rx ry rot large sweep x y; the two flags are single
    digits that may be written without separators."""
    out: list[str] = []
    pos, k = 0, 0
    while True:
        while pos < len(s) and (s[pos].isspace() or s[pos] == ","):
            pos += 1
        if pos >= len(s):
            break
        if k % 7 in (3, 4) and s[pos] in "01":
            out.append(s[pos])
            pos += 1
        else:
            m = _NUM.match(s, pos)
            if m is None:
                raise ValueError(f"SVG path: bad arc argument {s[pos : pos + 20]!r}")
            out.append(m.group(0))
            pos = m.end()
        k += 1
    return " " + " ".join(out) + " "


def _arc_to_cubics(
    p0: tuple[float, float],
    rx: float,
    ry: float,
    rot_deg: float,
    large: bool,
    sweep: bool,
    p1: tuple[float, float],
) -> list[tuple]:
    """SVG elliptical arc (endpoint form, SVG 1.1 appendix F.6) as cubic pieces."""
    if p0 == p1:
        return []
    rx, ry = abs(rx), abs(ry)
    if rx == 0.0 or ry == 0.0:
        return [("L", p1)]
    phi = math.radians(rot_deg)
    cp, sp = math.cos(phi), math.sin(phi)
    dx2, dy2 = 0.5 * (p0[0] - p1[0]), 0.5 * (p0[1] - p1[1])
    x1p = cp * dx2 + sp * dy2
    y1p = -sp * dx2 + cp * dy2
    # F.6.6: scale the radii up if the end points cannot be joined
    lam = (x1p / rx) ** 2 + (y1p / ry) ** 2
    if lam > 1.0:
        rx, ry = rx * math.sqrt(lam), ry * math.sqrt(lam)
    num = rx * rx * ry * ry - rx * rx * y1p * y1p - ry * ry * x1p * x1p
    den = rx * rx * y1p * y1p + ry * ry * x1p * x1p
    co = math.sqrt(max(0.0, num / den)) if den > 0.0 else 0.0
    if large == sweep:
        co = -co
    cxp, cyp = co * rx * y1p / ry, -co * ry * x1p / rx
    cx = cp * cxp - sp * cyp + 0.5 * (p0[0] + p1[0])
    cy = sp * cxp + cp * cyp + 0.5 * (p0[1] + p1[1])

    def ang(ux: float, uy: float, vx: float, vy: float) -> float:
        return math.atan2(ux * vy - uy * vx, ux * vx + uy * vy)

    th1 = ang(1.0, 0.0, (x1p - cxp) / rx, (y1p - cyp) / ry)
    dth = ang((x1p - cxp) / rx, (y1p - cyp) / ry, (-x1p - cxp) / rx, (-y1p - cyp) / ry)
    if not sweep and dth > 0.0:
        dth -= 2.0 * math.pi
    elif sweep and dth < 0.0:
        dth += 2.0 * math.pi
    n = max(1, math.ceil(abs(dth) / (0.5 * math.pi) - 1e-9))
    step = dth / n
    k = 4.0 / 3.0 * math.tan(step / 4.0)

    def on(t: float, dxu: float = 0.0, dyu: float = 0.0) -> tuple[float, float]:
        ux, uy = math.cos(t) + dxu, math.sin(t) + dyu
        return (cx + rx * ux * cp - ry * uy * sp, cy + rx * ux * sp + ry * uy * cp)

    out: list[tuple] = []
    for i in range(n):
        a, b = th1 + i * step, th1 + (i + 1) * step
        c1 = on(a, -k * math.sin(a), k * math.cos(a))
        c2 = on(b, k * math.sin(b), -k * math.cos(b))
        end = p1 if i == n - 1 else on(b)
        out.append(("C", c1, c2, end))
    return out


def parse_d(d: str) -> list[SubPath]:
    """The subpaths of an SVG path's `d` attribute, in user units. Raises ValueError with
    the position of anything it cannot read."""
    toks = _tokens(_split_flag_digits(d))
    subs: list[SubPath] = []
    cur = (0.0, 0.0)
    start = (0.0, 0.0)
    prev_ctrl: tuple[float, float] | None = None  # reflected by S (cubic) / T (quadratic)
    prev_kind = ""
    i = 0
    cmd = ""
    n_cmd = 0
    while i < len(toks):
        t = toks[i]
        if isinstance(t, str):
            cmd = t
            i += 1
            n_cmd += 1
            if cmd in "Zz":
                if not subs:
                    raise ValueError(f"SVG path: command {n_cmd} 'Z' before any 'M'")
                if cur != start:
                    subs[-1].pieces.append(("L", start))
                subs[-1].closed = True
                cur = start
                prev_kind, prev_ctrl = "Z", None
                continue
        elif not cmd:
            raise ValueError("SVG path: it must begin with a move command 'M' or 'm'")
        elif cmd in "Zz":
            raise ValueError(f"SVG path: a number after command {n_cmd} 'Z' (it takes none)")
        up = cmd.upper()
        rel = cmd != up
        k = _ARITY[up]
        args = toks[i : i + k]
        if len(args) < k or any(isinstance(a, str) for a in args):
            raise ValueError(
                f"SVG path: command {n_cmd} {cmd!r} needs {k} numbers, got {len(args)}"
            )
        a = [float(v) for v in args]  # type: ignore[arg-type]
        i += k
        ox, oy = cur if rel else (0.0, 0.0)
        if not subs and up != "M":
            raise ValueError("SVG path: it must begin with a move command 'M' or 'm'")
        if up == "M":
            cur = (ox + a[0], oy + a[1])
            start = cur
            subs.append(SubPath(cur))
            cmd = "l" if rel else "L"  # further pairs are line-tos
            prev_kind, prev_ctrl = "M", None
            continue
        if subs[-1].closed:  # drawing on after Z starts a new subpath at the start point
            subs.append(SubPath(cur))
        pieces = subs[-1].pieces
        if up in "LHV":
            if up == "L":
                p = (ox + a[0], oy + a[1])
            elif up == "H":
                p = ((cur[0] if rel else 0.0) + a[0], cur[1])
            else:
                p = (cur[0], (cur[1] if rel else 0.0) + a[0])
            pieces.append(("L", p))
            prev_ctrl = None
        elif up in "CS":
            if up == "C":
                c1 = (ox + a[0], oy + a[1])
                c2, p = (ox + a[2], oy + a[3]), (ox + a[4], oy + a[5])
            else:
                c1 = cur
                if prev_kind in "CS" and prev_ctrl is not None:
                    c1 = (2 * cur[0] - prev_ctrl[0], 2 * cur[1] - prev_ctrl[1])
                c2, p = (ox + a[0], oy + a[1]), (ox + a[2], oy + a[3])
            pieces.append(("C", c1, c2, p))
            prev_ctrl = c2
        elif up in "QT":
            if up == "Q":
                q, p = (ox + a[0], oy + a[1]), (ox + a[2], oy + a[3])
            else:
                q = cur
                if prev_kind in "QT" and prev_ctrl is not None:
                    q = (2 * cur[0] - prev_ctrl[0], 2 * cur[1] - prev_ctrl[1])
                p = (ox + a[0], oy + a[1])
            # a quadratic is the cubic with controls 2/3 of the way to q
            c1 = (cur[0] + 2 / 3 * (q[0] - cur[0]), cur[1] + 2 / 3 * (q[1] - cur[1]))
            c2 = (p[0] + 2 / 3 * (q[0] - p[0]), p[1] + 2 / 3 * (q[1] - p[1]))
            pieces.append(("C", c1, c2, p))
            prev_ctrl = q
        else:  # A
            p = (ox + a[5], oy + a[6])
            pieces += _arc_to_cubics(cur, a[0], a[1], a[2], a[3] != 0.0, a[4] != 0.0, p)
            prev_ctrl = None
        prev_kind = up
        cur = p
    return [s for s in subs if s.pieces]


# -- transforms -----------------------------------------------------------------------------

_TRANSFORM = re.compile(r"\s*(matrix|translate|scale|rotate|skewX|skewY)\s*\(([^)]*)\)\s*,?")


def _mat(a: float, b: float, c: float, d: float, e: float, f: float) -> np.ndarray:
    return np.array([[a, c, e], [b, d, f], [0.0, 0.0, 1.0]])


def parse_transform(text: str | None) -> np.ndarray:
    """An SVG transform attribute as a 3 x 3 affine matrix (identity for None or "")."""
    m = np.eye(3)
    if not text:
        return m
    pos = 0
    text = text.strip()
    while pos < len(text):
        g = _TRANSFORM.match(text, pos)
        if g is None:
            raise ValueError(f"SVG transform: cannot read {text[pos : pos + 30]!r}")
        pos = g.end()
        name = g.group(1)
        v = [float(x) for x in _NUM.findall(g.group(2))]
        if name == "matrix" and len(v) == 6:
            t = _mat(*v)
        elif name == "translate" and len(v) in (1, 2):
            t = _mat(1, 0, 0, 1, v[0], v[1] if len(v) == 2 else 0.0)
        elif name == "scale" and len(v) in (1, 2):
            t = _mat(v[0], 0, 0, v[1] if len(v) == 2 else v[0], 0, 0)
        elif name == "rotate" and len(v) in (1, 3):
            c, s = math.cos(math.radians(v[0])), math.sin(math.radians(v[0]))
            t = _mat(c, s, -s, c, 0, 0)
            if len(v) == 3:
                t = _mat(1, 0, 0, 1, v[1], v[2]) @ t @ _mat(1, 0, 0, 1, -v[1], -v[2])
        elif name == "skewX" and len(v) == 1:
            t = _mat(1, 0, math.tan(math.radians(v[0])), 1, 0, 0)
        elif name == "skewY" and len(v) == 1:
            t = _mat(1, math.tan(math.radians(v[0])), 0, 1, 0, 0)
        else:
            raise ValueError(f"SVG transform: {name}({g.group(2).strip()}) has the wrong arity")
        m = m @ t
    return m
