"""Small copies of figures for the README's gallery (docs/figures/): downscaled, palette PNGs.

    python -m tools.gallery --out docs/figures [--width 760] [--colours 96] FIGURE.png ...

Each figure is resized to at most --width pixels wide (area averaging: no aliasing of thin
lines) and stored with a palette of at most --colours colours (a figure has few; an octree
palette keeps the rare saturated colours of lines and markers), which makes it a few tens
of kB. The names are kept; two inputs with one name are refused. Prints
each file written with its size. Not RT-safe."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from PIL import Image


def shrink(src: Path, dst: Path, width_px: int, colours: int) -> int:
    """Write the small copy of src to dst; returns its size in bytes."""
    with Image.open(src) as im:
        im = im.convert("RGB")
        if im.width > width_px:
            h = round(im.height * width_px / im.width)
            im = im.resize((width_px, h), Image.Resampling.BOX)
        small = im.quantize(colors=colours, method=Image.Quantize.FASTOCTREE, dither=0)
    dst.parent.mkdir(parents=True, exist_ok=True)
    small.save(dst, optimize=True)
    return dst.stat().st_size


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.gallery", description=__doc__.split("\n")[0])
    p.add_argument("figures", nargs="+", type=Path, help="PNG files to copy small")
    p.add_argument("--out", required=True, type=Path, help="folder of the small copies")
    p.add_argument("--width", type=int, default=760, help="largest width, px (default 760)")
    p.add_argument("--colours", type=int, default=96, help="palette size, 2-256 (default 96)")
    args = p.parse_args(argv)
    names = [f.name for f in args.figures]
    dup = sorted({n for n in names if names.count(n) > 1})
    missing = [str(f) for f in args.figures if not f.is_file()]
    if dup or missing or not (2 <= args.colours <= 256) or args.width < 16:
        why = (
            [f"not found: {', '.join(missing)}"] * bool(missing)
            + [f"two inputs named {', '.join(dup)}"] * bool(dup)
            + ["--colours must be 2-256"] * (not 2 <= args.colours <= 256)
            + ["--width must be >= 16"] * (args.width < 16)
        )
        print(f"tools.gallery: {'; '.join(why)}", file=sys.stderr)
        return 2
    sizes = []
    for f in args.figures:
        n = shrink(f, args.out / f.name, args.width, args.colours)
        sizes.append(n)
        print(f"{args.out / f.name}: {n / 1024:.0f} kB")
    print(f"{len(sizes)} figures, {sum(sizes) / 1024:.0f} kB in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
