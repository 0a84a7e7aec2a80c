"""The whole loop (session.execute on the simulated bench) with one fault injected, and what
the run's own log says the watchdog should have done about it.

A fault begins START_NS after the loop first drives the coils (sim_hal.faults.Trigger). For
every kind, expected_safe_row() derives from the logged data alone the first tick at which
the condition holds; the tests then demand SAFE in exactly that tick (within one tick of
the fault), RUNNING before it, and zero coil currents from it on.
"""

from __future__ import annotations

import csv
import math
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_host import session
from firmware_host.runlog import STATE_NAMES
from sim_hal.faults import FaultyCamera, FaultyCoils, inject
from tests.firmware_host.small_frames import SMALL_FRAMES
from tracker import PoseEstimator

CONFIG = "configs/sim.toml"
_BUILD_DEVICES = session.build_devices  # the real one, whatever a test patches in later
START_NS = 300_000_000
PERIOD_NS = 10_000_000
RUNNING = STATE_NAMES.index("RUNNING")
SAFE = STATE_NAMES.index("SAFE")

# Every watchdog limit but the one a test is about is widened, so that a stall of the shared
# (virtual) machine cannot end a real-clock run before the fault under test does: to 10 s,
# since 1 s was not enough once (session 5, a fresh-clone make test: the render process got
# no CPU for 1.06 s while the VM held the other CPU, and the 20 s timing run ended SAFE on
# a camera timeout).
WIDE = [
    "safety.camera_timeout_s=10",
    "safety.stale_frame_s=10",
    "safety.lost_timeout_s=10",
    "safety.tick_hard_limit_ms=10000",
    "safety.max_miss_streak=10000",
]

# kind -> (FaultyCamera kind, its keyword arguments, config overrides, words in the reason)
FAULTS = {
    # timeouts well above a shared VM's stalls, which must not trip them before the fault
    "camera timeout": ("freeze", {}, ["safety.camera_timeout_s=0.5"], "camera timeout"),
    "stale frame": ("stale", {}, [], "stale frame"),
    "camera error": ("error", {}, [], "camera error: OSError"),
    "tracker lost": ("blank", {}, ["safety.lost_timeout_s=0.5"], "tracker lost"),
    "miss streak": (
        "stall",
        {"stall_ns": 12_000_000, "count": 3},
        ["safety.max_miss_streak=3"],
        "3 consecutive deadline misses",
    ),
    # far above the stalls of a shared VM (tens of ms), which must not trip it first
    "hard limit": (
        "stall",
        {"stall_ns": 300_000_000},
        ["safety.tick_hard_limit_ms=250"],
        "tick over the hard limit",
    ),
    "region": ("push", {"push_mm": 0.4}, ["safety.region_radius_mm=24"], "outside the allowed"),
    "no progress": (
        "hold",
        {},
        ["safety.progress_timeout_s=0.5", "safety.progress_min_mm=0.1"],
        "no progress along the path",
    ),
    "coil error": ("none", {}, [], "coil driver error: OSError"),
    "exception": ("none", {}, [], "exception in estimate: RuntimeError"),
    "SIGTERM": ("signal", {}, [], "signal SIGTERM"),
    "SIGINT": ("signal", {"signum": signal.SIGINT}, [], "signal SIGINT"),
}


@dataclass
class FaultRun:
    kind: str
    summary: dict
    run_dir: Path
    result: object
    camera: FaultyCamera
    coils: FaultyCoils
    bench: object
    cols: dict[str, np.ndarray]
    exploded_at_ns: int | None = None

    @property
    def fired_ns(self) -> int:
        if self.kind == "coil error":
            return self.coils.fired_ns
        if self.kind == "exception":
            return self.exploded_at_ns
        return self.camera.fired_ns

    def row_at(self, t_ns: int) -> int:
        """The tick during which loop time t_ns fell (the last one starting at or before)."""
        return int(np.flatnonzero(self.cols["t_ns"] <= t_ns)[-1])

    def csv_rows(self) -> list[dict[str, str]]:
        with open(self.run_dir / "ticks.csv", newline="") as f:
            return list(csv.DictReader(f))


def run_with_fault(out: Path, monkeypatch, kind: str, *, realtime: bool) -> FaultRun:
    cam_kind, kw, sets, _ = FAULTS[kind]
    # the watchdog is not about frames: small ones, on either clock; nor about the wake-up:
    # on the real clock the clock spins at most 0.1 ms before a deadline instead of up to
    # 2 ms (a fifth of a core at 100 Hz; a late start is no miss unless the tick then overruns)
    # on the real clock the frames are rendered in the loop's process (run.sim_camera_process
    # = false): a render process costs each run ~0.4 s of start-up and ~0.25 s of CPU, and
    # the watchdog under test sees the same frames, or none, through FaultyCamera either way
    # (the render process's own faults: tests/sim_hal/test_camera_process.py; on the real
    # clock with the watchdog: the timing run and the SIGINT run of test_realtime_loop.py)
    spin = ["timing.spin_max_us=100", "run.sim_camera_process=false"] if realtime else []
    cfg = session.resolve_config(
        CONFIG, ["run.duration_s=3.0", *SMALL_FRAMES, *WIDE, *spin, *sets], realtime=realtime
    )
    made: dict[str, object] = {}
    real_build = _BUILD_DEVICES

    def build(c, start):
        dev = real_build(c, start)
        bench = dev.truth.__self__
        trig, dev.camera, dev.coils = inject(
            bench, dev.camera, dev.coils, cam_kind, kw,
            coil_fail=kind == "coil error", after_start_ns=START_NS,
        )  # fmt: skip
        made["camera"], made["coils"] = dev.camera, dev.coils
        made["bench"], made["trigger"] = bench, trig
        return dev

    class Exploding(PoseEstimator):
        def update(self, meas):
            trig = made["trigger"]
            if kind == "exception" and trig.due():
                made.setdefault("exploded_at_ns", trig.clock.now_ns())
                raise RuntimeError("filter diverged (injected)")
            return super().update(meas)

    monkeypatch.setattr(session, "build_devices", build)
    monkeypatch.setattr(session, "PoseEstimator", Exploding)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    s, run_dir, result = session.execute(cfg, "O", out)
    t = result.ticks
    cols = {name: t.col(name).copy() for name in t.columns}
    return FaultRun(
        kind,
        s,
        run_dir,
        result,
        made["camera"],
        made["coils"],
        made["bench"],
        cols,
        made.get("exploded_at_ns"),
    )


def expected_safe_row(run: FaultRun, cfg_safety) -> int:
    """The first tick at which the fault's condition holds, from the logged data alone."""
    c = run.cols
    t = c["t_ns"]
    k = run.row_at(run.fired_ns)
    if run.kind == "camera timeout":
        last = int(np.flatnonzero(np.isfinite(c["frame_seq"][:k]))[-1])
        quiet = t - t[last]
        return int(np.flatnonzero(quiet > cfg_safety.camera_timeout_s * 1e9)[0])
    if run.kind == "tracker lost":
        first = int(np.flatnonzero(c["lost"] == 1.0)[0])
        since = c["frame_t_ns"][first]
        return int(
            np.flatnonzero((t - since > cfg_safety.lost_timeout_s * 1e9) & (t >= t[first]))[0]
        )
    if run.kind == "miss streak":
        return k + cfg_safety.max_miss_streak - 1
    if run.kind == "no progress":  # the watchdog's rule, on the logged progress s
        s_mm = c["s_mm"]
        low, since = math.inf, None
        for i in range(len(t)):
            if s_mm[i] > low + cfg_safety.progress_min_mm:
                low, since = s_mm[i], t[i]
            elif s_mm[i] < low:
                low = s_mm[i]
            if since is not None and t[i] - since > cfg_safety.progress_timeout_s * 1e9:
                return i
        raise AssertionError("the logged progress never stalls for the timeout")
    if run.kind == "region":
        r = np.hypot(c["est_x_mm"], c["est_y_mm"])
        return int(np.flatnonzero(r > cfg_safety.region_radius_mm)[0])
    return k  # immediate: the very tick of the fault


def safety_params(kind: str):
    cfg = session.resolve_config(CONFIG, [*WIDE, *FAULTS[kind][2]])
    return cfg.safety


def zero_currents(row: dict[str, str]) -> bool:
    return all(math.isclose(float(row[k]), 0.0) for k in ("i_x_amp", "i_y_amp", "i_z_amp"))


def run_every_fault(out: Path, *, realtime: bool) -> dict[str, FaultRun]:
    """Each fault of FAULTS once, in its own run under out."""
    import pytest

    mp = pytest.MonkeyPatch()
    try:
        return {k: run_with_fault(out, mp, k, realtime=realtime) for k in FAULTS}
    finally:
        mp.undo()


def first_safe_row(run: FaultRun) -> int:
    return int(np.flatnonzero(run.cols["state"] == SAFE)[0])
