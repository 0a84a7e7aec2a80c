"""Microbenchmarks of the loop's hot path: the estimator update, and the tracker's update
inside against outside the loop's conditions.

    python -m tools.bench_hotpath [--config configs/sim.toml] [--steps 5000] [--frames 150]
        [--rounds 3] [--only estimator,tracker,stages] [--ab REF] [--out DIR]

estimator   one predict + correct 10 ms later, on the loop's PoseEstimator (tracker.kalman's
            scalar pairs) against the same filter on filterpy (tracker.estimator_reference),
            and the loop's whole estimate stage (update + predict_ahead to the deadline)
tracker     the frames and Kalman priors of a real run of the loop (configs/sim.toml on the
            virtual clock, recorded at tracker.update), replayed on a fresh MSFTM under each
            condition that differs between tools.bench_tracker and the loop:
              hot          frames back to back, already in memory (the tracker alone)
              fresh copy   each frame copied into a new array first (as ProcessCamera.read)
              render here  a full frame rendered in this process before each update (as
                           SimCamera, and tools.bench_tracker)
              render beside  the simulated camera's render process (sim_hal.camera_process)
                           rendering the next frame on the other CPU during the update (as
                           the loop at run.sync = fixed/camera with the default phase)
              paced 100 Hz the updates 10 ms apart on the wall clock, sleeping between
                           them (as the loop's ticks: the OS runs others or idles the core)
              paced 100 Hz, spinning  the same pace, busy-waiting between (at SCHED_OTHER the
                           OS still gives the core to others; at SCHED_FIFO, where allowed,
                           the core is the benchmark's alone, as the loop's is while it
                           spins before a deadline)
              paced, rehearsal  the same pace, with the tracker's rehearsal on the previous
                           frame 1 ms before each update (MSFTM.rehearse, the loop's idle work
                           at timing.rehearse): how much of the pause's cost is the tracker's
                           code and data gone cold
            plus the loop's own work around tracker.update in the track stage
            (predict_ahead, the camera map, the heading branch), and tools.bench_tracker's
            own "clean" frames (no prior, as it calls update), hot and with the render
            before each update that bench_tracker does.
            Conditions are interleaved round by round (A B C ... A B C ...) so that a change
            in the machine's load hits all of them alike.
stages      the loop's own stages (estimate, control, actuate) and the tick's bookkeeping,
            CPU time per tick inside the loop on the virtual clock (tools.bench_stages;
            --ab REF: the same rounds on commit REF, interleaved)

Every figure is a median and a p99 of the wall clock and of the thread's CPU time (the
machine is shared: CPU time leaves out the time another process held the core); the load
average is printed. Figures, not checks: the tests never time anything.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from firmware_host import config, session
from firmware_host.bench_config import BenchConfig
from firmware_host.runlog import RunLog
from hal import Measurement
from sim_hal.clock import WallClock
from tools.challenge_suite import build
from tracker import MSFTM, EstimatorParams, PoseEstimator
from tracker.estimator_reference import FilterpyPoseFilter
from tracker.heading import resolve_heading

_MS = 1_000_000


def _stats(ns: list[int]) -> dict[str, float]:
    a = np.asarray(ns, dtype=np.float64) / 1e3
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"n": int(a.size), "p50_us": round(float(p50), 2), "p99_us": round(float(p99), 2)}


def _timed(fn, n: int) -> tuple[list[int], list[int]]:
    pc, tt = time.perf_counter_ns, time.thread_time_ns
    wall, cpu = [], []
    for i in range(n):
        c0, t0 = tt(), pc()
        fn(i)
        t1, c1 = pc(), tt()
        wall.append(t1 - t0)
        cpu.append(c1 - c0)
    return wall, cpu


# ---- estimator ------------------------------------------------------------------------------
def _measurements(n: int, seed: int) -> list[Measurement]:
    rng = np.random.default_rng(seed)
    out, h = [], 3.0
    for k in range(1, n + 1):
        h = math.remainder(h + 0.03, 2 * math.pi)
        hd = None if k % 10 == 0 else h + rng.normal(0.0, 0.03)
        x, y = 0.05 * k, -0.02 * k
        out.append(Measurement(k * 10 * _MS, x, y, hd, 1.0, k % 17 == 0))
    return out


def bench_estimator(steps: int, seed: int) -> dict[str, object]:
    """Median and p99 of one update (predict 10 ms + correct), three ways."""
    p = EstimatorParams()
    meas = _measurements(steps, seed)
    est = PoseEstimator(p)
    est.reset(0.0, 0.0, 3.0, 0)
    ref = FilterpyPoseFilter(p, 0.0, 0.0, 3.0)

    def ours(i: int) -> None:
        est.update(meas[i])

    def filterpy(i: int) -> None:
        ref.predict(0.01)
        ref.update(meas[i])

    est2 = PoseEstimator(p)
    est2.reset(0.0, 0.0, 3.0, 0)

    def stage(i: int) -> None:  # the loop's estimate stage: update, then the pose at the deadline
        est2.update(meas[i])
        est2.predict_ahead(meas[i].t_ns + 3 * _MS)

    res = {}
    for name, fn in (("PoseEstimator.update", ours), ("filterpy KalmanFilter", filterpy),
                     ("estimate stage (update + predict_ahead)", stage)):  # fmt: skip
        wall, cpu = _timed(fn, steps)
        res[name] = {"wall": _stats(wall), "cpu": _stats(cpu)}
    return res


# ---- tracker --------------------------------------------------------------------------------
class _Recorder:
    """Stands in for the loop's tracker: records init and every update, then delegates."""

    def __init__(self, tracker: MSFTM, keep: int) -> None:
        self.tracker = tracker
        self.keep = keep
        self.init_args: tuple | None = None
        self.updates: list[tuple[np.ndarray, object]] = []

    def init(self, image, bbox, heading_rad=None):
        self.init_args = (image.copy(), bbox, heading_rad)
        self.updates.clear()
        return self.tracker.init(image, bbox, heading_rad)

    def update(self, image, prior=None, prior_heading_rad=None):
        if len(self.updates) < self.keep:
            self.updates.append((image.copy(), prior))
        return self.tracker.update(image, prior, prior_heading_rad)


def record_run(config_path: str, frames: int) -> tuple[_Recorder, object, BenchConfig]:
    """The loop on the virtual clock (path O), its tracker's inputs recorded."""
    cfg = config.load(BenchConfig, config_path, [])
    n_ticks = frames + 40
    sets = [f"run.duration_s={n_ticks / cfg.run.rate_hz}", "run.realtime=false"]
    cfg = config.load(BenchConfig, config_path, sets)
    path = session.get_path("O", cfg)
    start = path.start_pose()
    devices = session.build_devices(cfg, start)
    with tempfile.TemporaryDirectory() as tmp:
        log = RunLog(Path(tmp), devices.clock.now_ns)
        from servo import PathFollower, SpeedModel

        follower = PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model))
        loop = session.make_loop(cfg, devices, follower, log)
        rec = _Recorder(loop.tracker, frames + 8)
        # start-up tracks through the loop, the ticks through their Tick: both must record
        loop.tracker = loop.tick.tracker = rec
        loop.run(heading_hint_rad=start[2])
        log.close()
    return rec, devices, cfg


def _serve_renders(renderer, conn) -> None:
    """The child: render a full frame with the simulated camera's renderer on each request."""
    import cv2

    cv2.setNumThreads(1)  # as sim_hal.camera_process
    k = 0
    while conn.recv() is not None:
        k += 1
        renderer.render(0.1 * (k % 50), 0.0, 0.01 * k, 0.2 * k, 0.01 * k)
        conn.send(k)


def _render_child(renderer):
    """A render process like the simulated camera's (sim_hal.camera_process), on request."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_serve_renders, args=(renderer, child), daemon=True)
    proc.start()
    parent.send(0)  # warm up: imports done, first frame rendered
    parent.recv()
    return proc, parent


@contextlib.contextmanager
def _fifo(priority: int = 10):
    """This thread at SCHED_FIFO while inside (True if the OS allowed it), then as it was."""
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, old[0], old[1])


def bench_tracker(config_path: str, frames: int, rounds: int) -> dict[str, object]:
    rec, devices, cfg = record_run(config_path, frames)
    assert rec.init_args is not None
    # the startup updates come first: replay from init through all of them, time the loop's
    loop_seq = (rec.init_args, rec.updates)
    # tools.bench_tracker's own frames: its "clean" scenario, no prior (as it calls update)
    run_clean = build("clean", frames + 1, 1)
    it = run_clean.frames()
    img0, gt0 = next(it)
    bench_seq = ((img0, gt0.bbox, gt0.heading_rad), [(img, None) for img, _ in it])
    renderer = devices.camera.renderer
    cam_map = cfg.camera_map
    clock = WallClock()
    est = PoseEstimator(cfg.estimator)
    est.reset(0.0, 0.0, 0.0, 0)
    prior_pose = est.pose()

    def fresh_tracker(init_args) -> MSFTM:
        t = MSFTM.from_params(cfg.tracker)
        t.init(*init_args)
        return t

    proc, conn = _render_child(renderer)
    results: dict[str, dict[str, list[int]]] = {}

    def run(
        name: str,
        before=None,
        pace_ns: int = 0,
        loop_work: bool = False,
        spin: bool = False,
        warm: bool = False,
        frames=loop_seq,
    ) -> None:
        init_args, seq = frames
        tr = fresh_tracker(init_args)
        wall, cpu = results.setdefault(name, {"wall": [], "cpu": []}).values()
        pc, tt = time.perf_counter_ns, time.thread_time_ns
        next_ns = clock.now_ns()
        for i, (img, prior) in enumerate(seq):
            if before is not None:
                img = before(img)
            if pace_ns:
                next_ns += pace_ns
                if warm and i > 0:  # the rehearsal on the last frame, 1 ms before
                    clock.sleep_until(next_ns - _MS)
                    tr.rehearse(seq[i - 1][0])
                if spin:  # busy until the next period: the core never goes to another task
                    while clock.now_ns() < next_ns:
                        pass
                else:
                    clock.sleep_until(next_ns)
            c0, t0 = tt(), pc()
            if loop_work:  # the rest of the loop's track stage around the update
                p = est.predict_ahead(i * 10 * _MS)
                cam_map.to_px(p.x_mm, p.y_mm)
            r = tr.update(img, prior)
            if loop_work:
                cam_map.to_mm(*r.center)
                if r.heading is not None:
                    resolve_heading(cam_map.heading_to_mm(r.heading, r.center),
                                    prior_pose.heading_rad)  # fmt: skip
            t1, c1 = pc(), tt()
            if i >= 4:  # past the start-up's own updates
                wall.append(t1 - t0)
                cpu.append(c1 - c0)
            if before is beside:
                conn.recv()  # the render of the next frame is done

    def copy(img):
        return img.copy()

    def render_here(img):
        renderer.render(0.0, 0.0, 0.0, 0.0, 0.0)
        return img

    def beside(img):
        conn.send(1)  # the next frame's render starts now, as at a tick's camera.read
        return img

    try:
        for _ in range(rounds):
            run("hot")
            run("fresh copy", copy)
            run("render here", render_here)
            run("render beside", beside)
            run("paced 100 Hz", pace_ns=10 * _MS)
            run("paced 100 Hz, spinning between", pace_ns=10 * _MS, spin=True)
            run("paced 100 Hz, rehearsal 1 ms before", pace_ns=10 * _MS, warm=True)
            with _fifo() as granted:
                if granted:
                    run("paced 100 Hz, spinning at SCHED_FIFO", pace_ns=10 * _MS, spin=True)
            run("track stage (loop work + update), hot", loop_work=True)
            run("bench_tracker's clean frames, hot", frames=bench_seq)
            run("bench_tracker's clean frames, render here", render_here, frames=bench_seq)
    finally:
        conn.send(None)
        proc.join(timeout=10)
        if proc.is_alive():
            proc.terminate()
    return {k: {"wall": _stats(v["wall"]), "cpu": _stats(v["cpu"])} for k, v in results.items()}


def _print(title: str, res: dict) -> None:
    print(f"\n{title}")
    print(f"{'':44s} {'wall p50':>9s} {'wall p99':>9s} {'cpu p50':>9s} {'cpu p99':>9s}  (us)")
    for k, v in res.items():
        w, c = v["wall"], v["cpu"]
        print(
            f"{k:44s} {w['p50_us']:9.1f} {w['p99_us']:9.1f} {c['p50_us']:9.1f} {c['p99_us']:9.1f}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tools.bench_hotpath", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--config", default="configs/sim.toml")
    ap.add_argument("--steps", type=int, default=5000, help="estimator updates")
    ap.add_argument("--frames", type=int, default=150, help="tracker frames per condition")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the conditions")
    ap.add_argument("--only", default="estimator,tracker", help="any of estimator,tracker,stages")
    ap.add_argument("--ab", metavar="REF", help="stages: also measure commit REF, interleaved")
    ap.add_argument("--ticks", type=int, default=1200, help="stages: ticks per round")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write bench_hotpath.json here")
    a = ap.parse_args(argv)
    parts = set(a.only.split(","))
    load0 = os.getloadavg()
    out: dict[str, object] = {}
    if "estimator" in parts:
        out["estimator"] = bench_estimator(a.steps, a.seed)
        _print("estimator: one update (10 ms predict + correct)", out["estimator"])
    if "tracker" in parts:
        out["tracker"] = bench_tracker(a.config, a.frames, a.rounds)
        _print("tracker: MSFTM.update on the loop's own frames and priors", out["tracker"])
    if "stages" in parts:
        from tools import bench_stages

        out["stages"] = bench_stages.run(a.config, "O", a.ticks, a.rounds, a.ab)
        bench_stages.print_table(out["stages"])
    load1 = os.getloadavg()
    out["load_avg"] = {"start": [round(x, 2) for x in load0], "end": [round(x, 2) for x in load1]}
    print(f"\nload average {out['load_avg']['start']} -> {out['load_avg']['end']} "
          f"({os.cpu_count()} CPUs, shared machine)")  # fmt: skip
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "bench_hotpath.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
