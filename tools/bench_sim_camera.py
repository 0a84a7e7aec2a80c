"""Time the simulated world: render cost per 1280 x 1024 frame, and the physics per sub-step.

    .venv/bin/python -m tools.bench_sim_camera --frames 500
    .venv/bin/python -m tools.bench_sim_camera --frames 500 --baseline 42c857a   # A/B

Runs the reference scenario (SimParams() defaults, a 60 G / 11 Hz field whose direction the
loop turns a little every frame, as it writes a command every tick) on the virtual clock; per
frame it times the physics catch-up (10 sub-steps at 100 fps, one capture snapshot among
them) and the render (SimCamera.read once the world is current), wall clock and process CPU
time (OpenCV may run a pass on a second thread), and prints median / p99 / max. Then it
times the physics alone in blocks of 100 sub-steps (thread CPU, no render between them: the
sub-step itself, with warm caches; the per-frame figure is what a loop pays).

--baseline REV loads sim_hal as it was at git revision REV (renamed sim_hal_base, beside
today's) and times both benches in the same process, frame by frame in alternating order, so
both see the same machine: the ratio is the figure to trust on a shared machine, the absolute
times move with the load. Targets (issue 10): render median <= 0.45 ms, physics <= 8 us per
sub-step.
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import math
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

import sim_hal
from hal import CameraCalibration, CoilCalibration, CoilParams, FieldCommand

_REPO = Path(__file__).resolve().parents[1]


def _stats(ns: list[int], scale: float = 1e-6) -> dict[str, float]:
    v = np.asarray(ns, dtype=np.float64) * scale
    return {
        "median": float(np.median(v)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
        "mean": float(v.mean()),
    }


def load_baseline(rev: str, into: Path) -> ModuleType:
    """sim_hal at git revision rev, importable beside today's as sim_hal_base. Not RT-safe."""
    tar = subprocess.run(
        ["git", "-C", str(_REPO), "archive", "--format=tar", rev, "sim_hal"],
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        try:
            t.extractall(into, filter="data")
        except TypeError:  # Python < 3.11.4: no extraction filters (git's own archive)
            t.extractall(into)
    pkg = into / "sim_hal_base"
    (into / "sim_hal").rename(pkg)
    for f in pkg.glob("*.py"):
        src = f.read_text()
        src = src.replace("from sim_hal.", "from sim_hal_base.").replace(
            "from sim_hal import", "from sim_hal_base import"
        )
        f.write_text(src.replace("import sim_hal.", "import sim_hal_base."))
    sys.path.insert(0, str(into))
    importlib.invalidate_caches()
    return importlib.import_module("sim_hal_base")


class _Subject:
    """One bench (today's or the baseline's) and its timings."""

    def __init__(self, name: str, pkg: ModuleType, seed: int) -> None:
        self.name = name
        params = pkg.SimParams(seed=seed)
        self.coil_cal = CoilCalibration.from_params(CoilParams())
        self.bench = pkg.SimBench(
            params, self.coil_cal, CameraCalibration(), start_pose=(-20.0, 10.0, 0.3)
        )
        self.bench.coils.open()
        self.bench.coils.arm()
        self.bench.camera.open()
        self.period_ns = self.bench.camera.period_ns
        self.steps = self.period_ns // params.physics_dt_ns
        self.image = (params.camera.height_px, params.camera.width_px)
        self.physics_wall: list[int] = []
        self.physics_cpu: list[int] = []
        self.render_wall: list[int] = []
        self.render_cpu: list[int] = []
        self.block_cpu: list[int] = []
        self.last_frame: np.ndarray | None = None

    def frame(self, k: int, keep: bool) -> None:
        b = self.bench
        t_ns = b.clock.now_ns()
        # the loop's command of this tick: 60 G, 11 Hz, the direction turning slowly
        cmd = FieldCommand(60.0, 11.0, 0.3 + 0.8 * math.sin(t_ns * 1e-9))
        b.coils.write(self.coil_cal.currents_for(cmd), t_ns)
        b.clock.advance(self.period_ns)
        c0, w0 = time.process_time_ns(), time.perf_counter_ns()
        b.truth()  # physics up to now
        c1, w1 = time.process_time_ns(), time.perf_counter_ns()
        frame = b.camera.read()  # the world is current: this is the render
        c2, w2 = time.process_time_ns(), time.perf_counter_ns()
        if frame is None:
            raise RuntimeError(f"{self.name}: no frame at frame {k}")
        if keep:
            self.physics_wall.append(w1 - w0)
            self.physics_cpu.append(c1 - c0)
            self.render_wall.append(w2 - w1)
            self.render_cpu.append(c2 - c1)
        self.last_frame = frame.image

    def physics_block(self, steps: int) -> None:
        """steps sub-steps in one go, no render between them (warm caches): thread CPU."""
        b = self.bench
        b.clock.advance(steps * (self.period_ns // self.steps))
        c0 = time.thread_time_ns()
        b.truth()
        self.block_cpu.append((time.thread_time_ns() - c0) // steps)

    def result(self) -> dict[str, object]:
        per_step = 1e-3 / self.steps  # ns per frame -> us per sub-step
        return {
            "physics_alone_cpu_us_per_substep": _stats(self.block_cpu, 1e-3),
            "render_ms": _stats(self.render_wall),
            "render_cpu_ms": _stats(self.render_cpu),
            "physics_us_per_substep": _stats(self.physics_wall, per_step),
            "physics_cpu_us_per_substep": _stats(self.physics_cpu, per_step),
            "substeps_per_frame": self.steps,
        }


def run(frames: int, warmup: int, seed: int, baseline: str | None) -> dict[str, object]:
    subjects = [_Subject("today", sim_hal, seed)]
    tmp = None
    if baseline:
        tmp = tempfile.TemporaryDirectory(prefix="bench_sim_")
        subjects.append(_Subject(baseline, load_baseline(baseline, Path(tmp.name)), seed))
    try:
        for k in range(warmup + frames):
            order = subjects if k % 2 == 0 else subjects[::-1]
            for s in order:
                s.frame(k, keep=k >= warmup)
        for k in range(max(20, frames // 10)):  # the physics alone, 100 sub-steps a block
            for s in subjects if k % 2 == 0 else subjects[::-1]:
                s.physics_block(100)
    finally:
        if tmp is not None:
            tmp.cleanup()
    out: dict[str, object] = {
        "frames": frames,
        "image": list(subjects[0].image),
        "load_avg_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
        "results": {s.name: s.result() for s in subjects},
    }
    if baseline:
        a, b = (s.result() for s in subjects)
        out["ratio_today_over_baseline"] = {
            key: a[key]["median"] / b[key]["median"]
            for key in (
                "render_ms",
                "render_cpu_ms",
                "physics_us_per_substep",
                "physics_alone_cpu_us_per_substep",
            )
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--baseline", default=None, help="git revision to time beside today's")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    a = ap.parse_args(argv)
    r = run(a.frames, a.warmup, a.seed, a.baseline)
    if a.json:
        print(json.dumps(r, indent=2))
        return 0
    h, w = r["image"]
    print(
        f"sim world, {r['frames']} frames of {w} x {h} Mono8 (after {a.warmup} warm-up), "
        f"load average {r['load_avg_1min']:.2f} on {r['cpus']} CPUs"
    )
    for name, res in r["results"].items():
        print(f" {name} ({res['substeps_per_frame']} physics sub-steps per frame)")
        for key, unit in (
            ("render_ms", "ms"),
            ("render_cpu_ms", "ms"),
            ("physics_us_per_substep", "us"),
            ("physics_cpu_us_per_substep", "us"),
            ("physics_alone_cpu_us_per_substep", "us"),
        ):
            s = res[key]
            print(
                f"  {key:27s} median {s['median']:7.3f} {unit}  p99 {s['p99']:7.3f} {unit}  "
                f"max {s['max']:7.3f} {unit}  mean {s['mean']:7.3f} {unit}"
            )
    for key, v in r.get("ratio_today_over_baseline", {}).items():
        print(f" today / {a.baseline} median {key}: {v:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
