"""Render challenge scenarios as OTB-layout sequences, for tools.bench_tracker --sequences.

    python -m tools.make_sequences OUT [--scenarios clean,outline,...] [--frames 100]
        [--seed 1] [--format png|jpg] [--full-frame]

Writes OUT/<scenario>/img/0001.png ... and OUT/<scenario>/groundtruth_rect.txt (one integer
pixel box x,y,w,h per frame, 0-based, OTB style), the same layout a lab's own recordings
take. By default each sequence is cropped to the union of its truth boxes plus a margin of
CROP_MARGIN_PX (a small recording around the robot: cheap to write and to read back);
--full-frame keeps the 1280 x 1024 frames. A colour scenario is written in colour (BGR).
PNG is lossless, so a tracker sees exactly the rendered frames; JPEG (quality 95) is the
lossy kind most recordings come in. Not RT-safe (a tool).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from tools.baselines import to_pixel_box
from tools.challenge_suite import SCENARIOS, SPECS, build

CROP_MARGIN_PX = 64
_JPEG_QUALITY = 95


def crop_window(
    boxes: list[tuple[float, float, float, float]], shape_hw: tuple[int, int], margin_px: int
) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) px of the union of boxes (x, y, w, h) grown by margin_px, in the
    frame."""
    hgt, wid = shape_hw
    x0 = max(math.floor(min(b[0] for b in boxes)) - margin_px, 0)
    y0 = max(math.floor(min(b[1] for b in boxes)) - margin_px, 0)
    x1 = min(math.ceil(max(b[0] + b[2] for b in boxes)) + margin_px, wid)
    y1 = min(math.ceil(max(b[1] + b[3] for b in boxes)) + margin_px, hgt)
    return x0, y0, x1, y1


def write_sequence(
    root: Path, name: str, n_frames: int, seed: int, fmt: str = "png", crop: bool = True
) -> Path:
    """One scenario as root/name/img/*.<fmt> + root/name/groundtruth_rect.txt; the folder."""
    frames = list(build(name, n_frames, seed).frames())
    boxes = [gt.bbox for _, gt in frames]
    hgt, wid = frames[0][0].shape[:2]
    x0, y0, x1, y1 = crop_window(boxes, (hgt, wid), CROP_MARGIN_PX) if crop else (0, 0, wid, hgt)
    img_dir = root / name / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY] if fmt == "jpg" else []
    lines = []
    for image, gt in frames:
        path = img_dir / f"{gt.index + 1:04d}.{fmt}"
        if not cv2.imwrite(str(path), np.ascontiguousarray(image[y0:y1, x0:x1]), params):
            raise OSError(f"cannot write {path}")
        bx, by, bw, bh = gt.bbox
        px, py, pw, ph = to_pixel_box((bx - x0, by - y0, bw, bh))
        lines.append(f"{px},{py},{pw},{ph}")
    (root / name / "groundtruth_rect.txt").write_text("\n".join(lines) + "\n")
    return root / name


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="folder to write the sequences into")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--frames", type=int, default=100, help="frames per sequence")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--format", choices=("png", "jpg"), default="png")
    ap.add_argument("--full-frame", action="store_true", help="do not crop around the robot")
    a = ap.parse_args(argv)
    names = a.scenarios.split(",")
    bad = [n for n in names if n not in SPECS]
    if bad:
        ap.error(f"unknown scenario(s) {bad}; known: {', '.join(SPECS)}")
    if a.frames < 2:
        ap.error("--frames must be >= 2")
    for n in names:
        d = write_sequence(a.out, n, a.frames, a.seed, a.format, not a.full_frame)
        print(f"{d}: {a.frames} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
