"""Tracker benchmark: the challenge suite (or a recorded video) through every tracker.

    python -m tools.bench_tracker [--frames 1000] [--out DIR] [--scenarios a,b] \\
        [--trackers msftm,csrt,...] [--seed 1] [--video FILE --gt FILE] [--sequences DIR]

Every tracker sees the same frames (the scenario is rendered again, deterministically, for
each tracker, so that no tracker runs with another's data in the caches), initialised on
frame 0 with the ground-truth box (OTB style).
The trackers that report a heading (MSFTM, MeanShift) also get the first frame's heading as
a direction hint, since the body is symmetric end to end (the closed loop gives the path's
start direction the same way); they measure the heading from the image from then on.
Frames 1.. are scored. Per tracker and scenario:

    accuracy   fraction of frames with centre error <= 1 mm (10 px at 10 px/mm): our reading
               of Table I's "accuracy rate"; also the fraction within 1 px
    success    fraction of frames with IoU(box, true box) >= 0.5
    heading    p95 of |heading error| in degrees (a frame without a heading counts 180);
               only for trackers that report one (MSFTM, MeanShift), over the frames whose
               body has an axis; where it has none (a helix seen end-on) "no heading" is
               right: no_heading_no_axis is the fraction of those frames without one
    iou        mean IoU of the box with the true box (the box follows the apparent size)
    losses     failure episodes (centre error > 1 mm or flagged lost); unrecovered: the run
               ends inside one
    time       update() per frame, median and p99 ms, on the wall clock (sim_hal.WallClock),
               and the same in this thread's CPU time (the machine may be shared: the load
               average is recorded); OpenCV runs single-threaded unless --cv-threads says

Writes DIR/bench.json and DIR/precision.png (unless --no-plot; fraction of frames within a
centre-error threshold, per tracker, per scenario and pooled) and prints a table like the paper's
Table I. --video/--gt scores a recording: gt has one `x,y,w,h` line per frame (integer pixel
box, top-left pixel x, y, OpenCV/OTB style, 0-based; commas, tabs or spaces).
--sequences DIR scores a lab's own recordings in the OTB layout: DIR/<name>/img/*.jpg|png
(frames in name order) and DIR/<name>/groundtruth_rect.txt (as --gt), one sequence per
folder; the tracking literature's precision (centre error <= 20 px) and success (IoU >= 0.5)
are reported per sequence and pooled; a tracker whose init refuses a sequence is reported
with its reason (no frame of it scored). CSRT and KCF (the `bench` extra) run beside MSFTM
in the same run, and MSFTM's speed-up and precision/success gains over each are reported
(msftm_vs_csrt, msftm_vs_kcf). tools.make_sequences renders the challenge scenarios in this
layout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from hal import Clock, wrap_angle
from sim_hal.clock import WallClock
from tools.baselines import TrackerSpec, from_pixel_box, tracker_specs
from tools.challenge_suite import SCENARIOS, SPECS, build

PX_PER_MM = 10.0
ACCURACY_PX = 1.0 * PX_PER_MM  # 1 mm
PRECISION_PX = 20.0  # the tracking literature's precision threshold (OTB)
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
DEFINITION = (
    "accuracy = fraction of scored frames (1..N-1) whose centre error is <= 1 mm (10 px); "
    "success = IoU >= 0.5; heading p95 in degrees (missing heading = 180); losses = "
    "episodes with centre error > 1 mm or flagged lost; time = update() per frame"
)


@dataclass
class Track:
    """Per-frame record of one tracker on one sequence."""

    err_px: list[float] = field(default_factory=list)
    iou: list[float] = field(default_factory=list)
    head_deg: list[float] = field(default_factory=list)
    lost: list[bool] = field(default_factory=list)
    time_ns: list[int] = field(default_factory=list)
    cpu_ns: list[int] = field(default_factory=list)
    no_axis_ok: list[bool] = field(default_factory=list)
    has_heading: bool = False
    error: str = ""


def iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x, y, w, h) boxes."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0.0 else 0.0


def episodes(fail: np.ndarray) -> tuple[int, bool]:
    """Number of runs of True in fail, and whether the last frame is inside one."""
    if fail.size == 0:
        return 0, False
    starts = np.count_nonzero(fail[1:] & ~fail[:-1]) + int(fail[0])
    return int(starts), bool(fail[-1])


def metrics(t: Track) -> dict[str, object]:
    """The figures of one tracker on one sequence."""
    e = np.asarray(t.err_px, dtype=np.float64)
    n = e.size
    out: dict[str, object] = {"frames": n}
    if t.error:
        out["error"] = t.error
    if n == 0:
        return out
    fail = (e > ACCURACY_PX) | np.asarray(t.lost, dtype=bool)
    n_ep, unrecovered = episodes(fail)
    ms = np.asarray(t.time_ns, dtype=np.float64) * 1e-6
    cpu = np.asarray(t.cpu_ns, dtype=np.float64) * 1e-6
    out.update(
        accuracy=float(np.mean(e <= ACCURACY_PX)),
        within_1px=float(np.mean(e <= 1.0)),
        precision_20px=float(np.mean(e <= PRECISION_PX)),
        success=float(np.mean(np.asarray(t.iou) >= 0.5)),
        iou_mean=float(np.mean(t.iou)),
        center_err_mean_px=float(e.mean()),
        center_err_p95_px=float(np.percentile(e, 95)),
        center_err_max_px=float(e.max()),
        lost_frames=int(np.count_nonzero(t.lost)),
        losses=n_ep,
        unrecovered=unrecovered,
        time_median_ms=float(np.median(ms)),
        time_p99_ms=float(np.percentile(ms, 99)),
        time_mean_ms=float(ms.mean()),
        cpu_median_ms=float(np.median(cpu)) if cpu.size else None,
        cpu_p99_ms=float(np.percentile(cpu, 99)) if cpu.size else None,
    )
    if t.has_heading and t.head_deg:
        h = np.asarray(t.head_deg, dtype=np.float64)
        out["heading_p95_deg"] = float(np.percentile(h, 95))
        out["heading_mean_deg"] = float(h.mean())
    if t.has_heading and t.no_axis_ok:
        out["no_heading_no_axis"] = float(np.mean(t.no_axis_ok))
    return out


def pooled(tracks: Iterable[Track]) -> Track:
    """All frames of several sequences as one record."""
    p = Track(has_heading=True)
    for t in tracks:
        p.err_px += t.err_px
        p.iou += t.iou
        p.lost += t.lost
        p.time_ns += t.time_ns
        p.cpu_ns += t.cpu_ns
        p.head_deg += t.head_deg
        p.no_axis_ok += t.no_axis_ok
        p.has_heading &= t.has_heading
    return p


# ----------------------------------------------------------------------------- running
@dataclass(frozen=True)
class Truth:
    """What the scorer needs of one frame: centre (px), box (x, y, w, h), heading or None,
    and whether the body has an axis (None: either answer is right)."""

    center: tuple[float, float]
    bbox: tuple[float, float, float, float]
    heading: float | None
    has_axis: bool | None = True


class ThreadCpuClock:
    """hal.Clock on this thread's CPU time: what an update costs, without the time another
    process held the core (the machine is shared). For timing only: it cannot sleep."""

    def now_ns(self) -> int:
        return time.thread_time_ns()

    def sleep_until(self, t_ns: int) -> None:
        raise NotImplementedError("ThreadCpuClock measures; it does not wait")


def run_tracker(
    frames: Iterator[tuple[np.ndarray, Truth]], spec: TrackerSpec, clock: Clock, cpu_clock: Clock
) -> Track:
    """Init one tracker on the first frame's box, then update it on every later frame."""
    t = Track(has_heading=spec.heading)
    assert spec.make is not None
    tr = spec.make()
    first = True
    for image, gt in frames:
        if first:
            first = False
            try:
                if spec.heading and gt.heading is not None:
                    tr.init(image, gt.bbox, heading_rad=gt.heading)  # type: ignore[call-arg]
                else:
                    tr.init(image, gt.bbox)
            except Exception as exc:  # a baseline that cannot start is reported, not fatal
                t.error = f"init: {type(exc).__name__}: {exc}"
                return t
            continue
        c0 = cpu_clock.now_ns()
        t0 = clock.now_ns()
        try:
            r = tr.update(image)
        except Exception as exc:
            t.error = f"frame {len(t.err_px) + 1}: {type(exc).__name__}: {exc}"
            return t
        t.time_ns.append(clock.now_ns() - t0)
        t.cpu_ns.append(cpu_clock.now_ns() - c0)
        cx, cy = r.center  # type: ignore[attr-defined]
        t.err_px.append(math.hypot(cx - gt.center[0], cy - gt.center[1]))
        t.iou.append(iou(r.bbox, gt.bbox))  # type: ignore[attr-defined]
        t.lost.append(bool(r.lost))  # type: ignore[attr-defined]
        h = getattr(r, "heading", None)
        if t.has_heading and gt.heading is not None and gt.has_axis:
            t.head_deg.append(180.0 if h is None else abs(math.degrees(wrap_angle(h - gt.heading))))
        elif t.has_heading and gt.has_axis is False:
            t.no_axis_ok.append(h is None)
    return t


def run_sequence(
    frames: Callable[[], Iterator[tuple[np.ndarray, Truth]]],
    specs: Sequence[TrackerSpec],
    clock: Clock,
    cpu_clock: Clock,
) -> dict[str, Track]:
    """Each tracker in its own pass over the same (deterministically re-rendered) frames, so
    that one tracker's memory traffic does not slow the next one's update."""
    return {s.key: run_tracker(frames(), s, clock, cpu_clock) for s in specs}


def suite_frames(name: str, n_frames: int, seed: int) -> Iterator[tuple[np.ndarray, Truth]]:
    for image, gt in build(name, n_frames, seed).frames():
        yield image, Truth(gt.center_px, gt.bbox, gt.heading_rad, gt.has_axis)


def read_gt(path: Path) -> list[tuple[float, float, float, float]]:
    """OTB-style ground truth: one integer pixel box x,y,w,h per line -> continuous boxes."""
    out = []
    for i, line in enumerate(path.read_text().splitlines()):
        if not line.strip():
            continue
        vals = [float(v) for v in re.split(r"[,\s]+", line.strip())]
        if len(vals) != 4:
            raise ValueError(f"{path}:{i + 1}: expected x,y,w,h, got {line!r}")
        out.append(from_pixel_box(tuple(vals)))  # type: ignore[arg-type]
    return out


def video_frames(video: Path, gt: Path) -> Iterator[tuple[np.ndarray, Truth]]:
    """Frames of a recording with its ground truth (no heading); stops at the shorter."""
    boxes = read_gt(gt)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise OSError(f"cannot open video {video}")
    try:
        for b in boxes:
            ok, img = cap.read()
            if not ok:
                break
            yield img, Truth((b[0] + 0.5 * b[2], b[1] + 0.5 * b[3]), b, None)
    finally:
        cap.release()


def find_sequences(root: Path) -> dict[str, Path]:
    """The OTB-layout sequences under root: name -> folder holding img/ and
    groundtruth_rect.txt. Raises ValueError when there is none."""
    seqs = {
        d.name: d
        for d in sorted(root.iterdir() if root.is_dir() else [])
        if (d / "img").is_dir() and (d / "groundtruth_rect.txt").is_file()
    }
    if not seqs:
        raise ValueError(f"no <name>/img/ + <name>/groundtruth_rect.txt sequence under {root}")
    return seqs


def sequence_frames(folder: Path) -> Iterator[tuple[np.ndarray, Truth]]:
    """Frames of one OTB-layout sequence (img/ in name order) with its ground truth (no
    heading); stops at the shorter of the two. Gray images stay Mono8."""
    boxes = read_gt(folder / "groundtruth_rect.txt")
    files = sorted(p for p in (folder / "img").iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    for b, path in zip(boxes, files, strict=False):
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise OSError(f"cannot read image {path}")
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        if img.dtype != np.uint8:  # 16-bit recordings: the top 8 bits
            img = (img >> 8).astype(np.uint8)
        yield img, Truth((b[0] + 0.5 * b[2], b[1] + 0.5 * b[3]), b, None)


# ---------------------------------------------------------------------------- reporting
def _fmt(v: object, pct: bool = False, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{100.0 * v:.1f}" if pct else f"{v:.{nd}f}"
    return str(v)


def table(results: dict[str, dict[str, dict]], totals: dict[str, dict], labels: dict) -> str:
    """Table I of the paper for the pooled suite, then one detail row per scenario."""
    keys = list(totals)
    rows = [
        ("Accuracy rate, <= 1 mm (%)", "accuracy", True),
        ("Within 1 px (%)", "within_1px", True),
        ("Success, IoU >= 0.5 (%)", "success", True),
        ("Box IoU, mean (%)", "iou_mean", True),
        ("No heading where no axis (%)", "no_heading_no_axis", True),
        ("Heading error p95 (deg)", "heading_p95_deg", False),
        ("Losses (unrecovered)", None, False),
        ("Identification time median (ms)", "time_median_ms", False),
        ("Identification time p99 (ms)", "time_p99_ms", False),
        ("CPU time median (ms)", "cpu_median_ms", False),
        ("CPU time p99 (ms)", "cpu_p99_ms", False),
    ]
    w0 = 34
    lines = ["TABLE I  COMPARISON OF TRACKING ALGORITHMS (challenge suite, pooled)"]
    lines.append(f"{'':{w0}s}" + "".join(f"{labels[k]:>12s}" for k in keys))
    for title, m, pct in rows:
        cells = []
        for k in keys:
            t = totals[k]
            if m is None:
                un = sum(bool(results[s][k].get("unrecovered")) for s in results if k in results[s])
                cells.append(f"{t.get('losses', '-')} ({un})")
            else:
                cells.append(_fmt(t.get(m), pct))
        lines.append(f"{title:{w0}s}" + "".join(f"{c:>12s}" for c in cells))
    lines.append("")
    hdr = ("scenario", "tracker", "acc%", "1px%", "IoU%", "mIoU%", "err_mean", "err_p95", "head95",
           "losses", "unrec", "ms_med", "ms_p99", "cpu_med", "cpu_p99")  # fmt: skip
    ws = max([13, *(len(s) + 1 for s in results)])  # a lab's sequence names may be long
    lines.append(f"{hdr[0]:{ws}s}{hdr[1]:12s}" + "".join(f"{h:>9s}" for h in hdr[2:]))
    for s, per in results.items():
        for k, m in per.items():
            if "accuracy" not in m:
                lines.append(f"{s:{ws}s}{labels[k]:12s} {m.get('error', 'no frames')}")
                continue
            cells = (
                _fmt(m["accuracy"], True), _fmt(m["within_1px"], True), _fmt(m["success"], True),
                _fmt(m["iou_mean"], True),
                _fmt(m["center_err_mean_px"]), _fmt(m["center_err_p95_px"]),
                _fmt(m.get("heading_p95_deg")), str(m["losses"]), _fmt(m["unrecovered"]),
                _fmt(m["time_median_ms"], nd=3), _fmt(m["time_p99_ms"], nd=3),
                _fmt(m["cpu_median_ms"], nd=3), _fmt(m["cpu_p99_ms"], nd=3),
            )  # fmt: skip
            lines.append(f"{s:{ws}s}{labels[k]:12s}" + "".join(f"{c:>9s}" for c in cells))
    return "\n".join(lines)


def precision_plot(tracks: dict[str, dict[str, Track]], labels: dict, path: Path) -> None:
    """Fraction of frames within a centre-error threshold (0-30 px), per scenario + pooled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [*tracks, "all"]
    cols = min(4, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.2 * rows), squeeze=False)
    thr = np.linspace(0.0, 30.0, 301)
    keys = list(next(iter(tracks.values()))) if tracks else []
    for ax, name in zip(axes.flat, names, strict=False):
        for k in keys:
            t = pooled(tracks[s][k] for s in tracks) if name == "all" else tracks[name][k]
            e = np.sort(np.asarray(t.err_px))
            if e.size == 0:
                continue
            frac = np.searchsorted(e, thr, side="right") / e.size
            ax.plot(thr, frac, label=labels[k])
        ax.axvline(ACCURACY_PX, color="k", lw=0.8, ls="--")
        ax.set_title(name)
        ax.set_xlim(0, 30)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("centre error threshold (px; 10 px = 1 mm)")
        ax.set_ylabel("precision")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------------------------- CLI
def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def main(
    argv: list[str] | None = None, clock: Clock | None = None, cpu_clock: Clock | None = None
) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames per scenario")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--trackers", default="all", help="comma list of keys, or all")
    ap.add_argument("--video", type=Path, help="score a recording instead of the suite")
    ap.add_argument("--gt", type=Path, help="ground truth of --video (x,y,w,h per line)")
    ap.add_argument("--sequences", type=Path, help="score OTB-layout recordings under DIR")
    ap.add_argument("--cv-threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    ap.add_argument("--no-plot", action="store_true", help="do not draw precision.png")
    a = ap.parse_args(argv)
    if (a.video is None) != (a.gt is None):
        ap.error("--video and --gt go together")
    if a.video is not None and a.sequences is not None:
        ap.error("--video and --sequences are two sources: give one")
    clock = clock if clock is not None else WallClock()
    cpu_clock = cpu_clock if cpu_clock is not None else ThreadCpuClock()
    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(a.cv_threads)
    try:
        return _run(a, ap, clock, cpu_clock)
    finally:
        cv2.setNumThreads(threads_before)


def _run(a: argparse.Namespace, ap: argparse.ArgumentParser, clock: Clock, cpu_clock: Clock) -> int:
    specs_all = tracker_specs()
    want = list(specs_all) if a.trackers == "all" else a.trackers.split(",")
    unknown = [k for k in want if k not in specs_all]
    if unknown:
        ap.error(f"unknown tracker(s) {unknown}; known: {', '.join(specs_all)}")
    notes = [specs_all[k].note for k in want if specs_all[k].make is None]
    specs = [specs_all[k] for k in want if specs_all[k].make is not None]
    labels = {s.key: s.label for s in specs}
    if a.sequences is not None:
        try:
            found = find_sequences(a.sequences)
        except ValueError as e:
            ap.error(str(e))
        sequences = {n: (lambda d=d: sequence_frames(d)) for n, d in found.items()}
    elif a.video is None:
        names = a.scenarios.split(",")
        bad = [n for n in names if n not in SPECS]
        if bad:
            ap.error(f"unknown scenario(s) {bad}; known: {', '.join(SCENARIOS)}")
        if a.frames < 2:
            ap.error("--frames must be >= 2")
        sequences = {n: (lambda n=n: suite_frames(n, a.frames, a.seed)) for n in names}
    else:
        sequences = {a.video.name: lambda: video_frames(a.video, a.gt)}
    for n in notes:
        print(f"note: {n}")
    load0 = _loadavg()
    t_start = clock.now_ns()
    tracks: dict[str, dict[str, Track]] = {}
    for name, frames in sequences.items():
        t0 = clock.now_ns()
        tracks[name] = run_sequence(frames, specs, clock, cpu_clock)
        print(f"{name}: {(clock.now_ns() - t0) * 1e-9:.1f} s", file=sys.stderr)
    wall_s = (clock.now_ns() - t_start) * 1e-9
    results = {s: {k: metrics(t) for k, t in per.items()} for s, per in tracks.items()}
    totals = {s.key: metrics(pooled(tracks[n][s.key] for n in tracks)) for s in specs}
    for k, m in totals.items():
        m["losses"] = sum(int(results[n][k].get("losses", 0)) for n in results)
        m["unrecovered"] = sum(bool(results[n][k].get("unrecovered")) for n in results)
    doc = {
        "definition": DEFINITION,
        "source": "video" if a.video else ("sequences" if a.sequences else "challenge_suite"),
        "frames_per_sequence": a.frames if a.video is None and a.sequences is None else None,
        "seed": a.seed,
        "sequences": {
            n: (
                SPECS[n].description
                if n in SPECS and a.sequences is None
                else str(a.sequences / n if a.sequences else a.video)
            )
            for n in tracks
        },  # fmt: skip
        "trackers": {s.key: s.label for s in specs},
        "skipped": notes,
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": load0,
            "loadavg_end": _loadavg(),
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "numpy": np.__version__,
            "cv_threads": a.cv_threads,
        },
        "wall_s": round(wall_s, 1),
        "results": results,
        "totals": totals,
    }
    # MSFTM against OpenCV's CSRT and KCF in the same run (issue 13's targets: precision and
    # success at least theirs, at >= 20 x their speed)
    for other in ("csrt", "kcf"):
        if "msftm" not in totals or other not in totals:
            continue
        m, c = totals["msftm"], totals[other]
        if "time_median_ms" in m and "time_median_ms" in c:
            doc[f"msftm_vs_{other}"] = {
                "speedup_median": c["time_median_ms"] / m["time_median_ms"],
                "cpu_speedup_median": c["cpu_median_ms"] / m["cpu_median_ms"],
                "accuracy_gain": m["accuracy"] - c["accuracy"],
                "precision_gain": m["precision_20px"] - c["precision_20px"],
                "success_gain": m["success"] - c["success"],
            }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "bench.json").write_text(json.dumps(doc, indent=2))
    if not a.no_plot:
        precision_plot(tracks, labels, a.out / "precision.png")
    print(table(results, totals, labels))
    if a.sequences is not None:
        print(f"\nprecision (centre error <= {PRECISION_PX:g} px) / success (IoU >= 0.5), %")
        for n in [*results, "pooled"]:
            per = totals if n == "pooled" else results[n]
            cells = [f"{labels[k]} {_fmt(per[k].get('precision_20px'), True)}/"
                     f"{_fmt(per[k].get('success'), True)}" for k in per]  # fmt: skip
            print(f"{n:<16} " + "  ".join(cells))
    for other in ("csrt", "kcf"):
        v = doc.get(f"msftm_vs_{other}")
        if v:
            print(f"MSFTM vs {other.upper()}: {v['cpu_speedup_median']:.1f} x faster (CPU median),"
                  f" precision {100 * v['precision_gain']:+.1f} %, success"
                  f" {100 * v['success_gain']:+.1f} %")  # fmt: skip
    print(f"\n{DEFINITION}")
    print(f"load average {load0} -> {doc['machine']['loadavg_end']}, {wall_s:.0f} s; "
          f"wrote {a.out / 'bench.json'}" + ("" if a.no_plot else
          f" and {a.out / 'precision.png'}"))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
