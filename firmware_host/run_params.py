"""The loop's own parameter tables: [run], [safety], [timing]."""

from __future__ import annotations

from dataclasses import dataclass

from hal.params import param


@dataclass(frozen=True)
class RunParams:
    """[run]"""

    name: str = param("sim", "-", doc="run name, used in the run folder name")
    backend: str = param(
        "sim",
        "-",
        doc="sim: the simulated bench; bench: the real devices",
        choices=("sim", "bench"),
    )
    rate_hz: float = param(
        100.0, "Hz", 20.0, 200.0, "loop rate at sync = fixed (sync = camera: the camera's)"
    )
    # camera by default: a tick just after each frame arrives tracks the newest frame at its
    # youngest, so capture -> field takes frame latency + offset + one tick (11.4 ms p50 at
    # 100 fps, one frame of latency); fixed ticks meet frames at whatever phase start-up
    # gave, up to one period later (16.7-21.5 ms p50 measured, issue 10)
    sync: str = param(
        "camera",
        "-",
        doc="camera: ticks at the camera's own frame period, sync_offset_ms after each frame "
        "arrives (the lowest latency); fixed: ticks at rate_hz, at any phase to the frames",
        choices=("fixed", "camera"),
    )
    sync_offset_ms: float = param(
        0.2, "ms", 0.0, 50.0, "sync = camera: tick start after a frame's arrival"
    )
    duration_s: float = param(
        120.0, "s", 0.01, 36000.0, "longest run (ends earlier at the path end)"
    )
    realtime: bool = param(False, "-", doc="pace the simulated bench on the wall clock")
    path_scale: str = param(
        "fit",
        "-",
        doc="an SVG path file's size (--path-scale): fit = its larger side 40 mm; mm = the "
        "drawing's own size (its width/height units, else one user unit = 1 mm), refused if "
        "it leaves the dish; both centred on the dish (a CSV is always in mm)",
        choices=("fit", "mm"),
    )
    # off where nobody looks at the figures (a sweep's runs, tests): drawing them costs more
    # CPU than a short run itself (~0.9 s against ~0.3 s for 0.3 s of path O, issue 10)
    plots: bool = param(
        True,
        "-",
        doc="draw the run folder's figures (trajectory.png, errors.png, timing.png) after the "
        "run; false: summary and logs only, and events.log says so",
    )
    sim_camera_process: bool = param(
        True, "-", doc="realtime sim bench: render frames in their own process, like a camera"
    )
    actuation_delay_ms: float = param(
        0.0, "ms", 0.0, 100.0, "from the write to the moment the field takes effect"
    )
    acquire: str = param(
        "auto",
        "-",
        doc="auto: find the swimmer in the first frame; operator: leave it to the console's "
        "click-to-select (with the console only: a plain run needs auto)",
        choices=("auto", "operator"),
    )
    console_heartbeat_ms: float = param(
        300.0,
        "ms",
        20.0,
        10000.0,
        "operator console, manual mode: B = 0 when no input or heartbeat came for this long",
    )
    console_frame_hz: float = param(
        20.0, "Hz", 1.0, 200.0, "operator console: frames a second handed to the console"
    )
    console_record_max_s: float = param(
        600.0,
        "s",
        1.0,
        36000.0,
        "operator console, Record: refused unless the disk under the run folder holds this "
        "long a recording; the recording stops by itself when it reaches it",
    )


@dataclass(frozen=True)
class SafetyParams:
    """[safety]: what puts the coils to zero (the watchdog, firmware_host.watchdog)."""

    lost_timeout_s: float = param(0.5, "s", 0.0, 60.0, "tracker lost longer than this -> SAFE")
    region_radius_mm: float = param(48.0, "mm", 1.0, 1000.0, "estimate outside this radius -> SAFE")
    camera_timeout_s: float = param(0.1, "s", 0.001, 60.0, "no new frame for this long -> SAFE")
    stale_frame_s: float = param(
        0.05, "s", 0.001, 60.0, "a frame captured longer ago than this when it arrives -> SAFE"
    )
    max_miss_streak: int = param(5, "ticks", 1, 10000, "consecutive deadline misses -> SAFE")
    tick_hard_limit_ms: float = param(
        25.0, "ms", 0.1, 10000.0, "one tick ending later than this after its deadline -> SAFE"
    )
    progress_timeout_s: float = param(
        10.0,
        "s",
        0.1,
        36000.0,
        "progress along the path under progress_min_mm for this long -> SAFE (a swimmer "
        "stuck on the wall or on debris, or one that never lines up at a corner)",
    )
    progress_min_mm: float = param(
        0.5, "mm", 0.01, 100.0, "the least advance along the path that counts as progress"
    )


@dataclass(frozen=True)
class TimingParams:
    """[timing]: per-stage budgets (p99, checked by the tests and the timing audit) and the
    real-time measures of a wall-clock run (ignored on the virtual clock)."""

    camera_ms: float = param(1.0, "ms", 0.01, 1000.0, "camera.read budget")
    track_ms: float = param(2.0, "ms", 0.01, 1000.0, "tracker budget")
    estimate_ms: float = param(1.0, "ms", 0.01, 1000.0, "estimator budget")
    control_ms: float = param(0.5, "ms", 0.01, 1000.0, "servo budget")
    actuate_ms: float = param(0.5, "ms", 0.01, 1000.0, "coil write budget")
    tick_ms: float = param(4.0, "ms", 0.01, 1000.0, "whole tick budget (camera ... actuate)")
    spin_min_us: float = param(
        50.0, "us", 0.0, 10000.0, "hybrid sleep: least busy-wait before a deadline"
    )
    spin_max_us: float = param(
        2000.0, "us", 0.0, 100000.0, "hybrid sleep: most busy-wait (while OS sleeps overshoot)"
    )
    slack_min_ms: float = param(
        1.5, "ms", 0.0, 1000.0, "gc and log writes only with this much time left before a deadline"
    )
    log_chunk_rows: int = param(32, "rows", 1, 100000, "tick-log rows written per slack slot")
    gc_freeze: bool = param(
        True, "-", doc="gc.freeze() after start-up; automatic gc off, young collections in slack"
    )
    sched_fifo: bool = param(True, "-", doc="ask the OS for SCHED_FIFO (the log says if granted)")
    fifo_priority: int = param(50, "-", 1, 99, "SCHED_FIFO priority of the loop thread")
    cpu_affinity: int = param(-1, "cpu", -1, 1023, "pin the loop thread to this CPU (-1: no)")
    rehearse: bool = param(
        False, "-", doc="tracker rehearses on the last frame in the wait before each deadline"
    )

    def budget_ms(self, stage: str) -> float:
        """The p99 budget of one stage (camera, track, estimate, control, actuate, tick)."""
        return float(getattr(self, f"{stage}_ms"))
