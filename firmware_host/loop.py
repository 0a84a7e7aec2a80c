"""One tick, left to right (DESIGN.md):

    camera.read -> tracker.update -> estimator.update -> servo.step
        -> coils.currents_for -> coil_driver.write -> log

and the life of one run around it: open, real-time measures, acquire the swimmer and (sync =
camera) lock the ticks to the camera's frames (firmware_host.startup), arm, ticks on absolute
deadlines, safe or stop, close. Every tick is checked by the watchdog
(firmware_host.watchdog); any fault, backend error, exception or signal trips
firmware_host.safety, which zeroes the coils before anything else, and the tick's own log
row already shows SAFE and zero currents.

Between ticks, and only when the next deadline is far enough away, the loop does its
housekeeping: a young-generation garbage collection when one is due, or a chunk of the tick
log to disk. The loop owns no physics and no truth: a `truth` callable, when the bench has
one (the simulated bench), is only logged for scoring, never fed to a stage.
"""

from __future__ import annotations

import math
import resource
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from firmware_host.realtime import GcPolicy, RealtimeMode
from firmware_host.run_params import TimingParams
from firmware_host.runlog import RunLog, TickTable
from firmware_host.safety import Safety, State
from firmware_host.scheduler import CameraPhaseLock, Scheduler
from firmware_host.startup import StartUp, StartupError
from firmware_host.ticklog import PHASE_NAMES, STAGES, STATE_NAMES, TICK_COLUMNS, TIMING_COLUMNS
from firmware_host.watchdog import Watchdog
from hal import Camera, Clock, CoilCalibration, CoilDriver, Frame, Measurement
from tracker.heading import resolve_heading

_STATE = {n: i for i, n in enumerate(STATE_NAMES)}
_PHASE = {n: i for i, n in enumerate(PHASE_NAMES)}
_DEG = 180.0 / math.pi
_NAN = math.nan
_COMMAND = ("b_gauss", "f_hz", "direction_deg", "i_x_amp", "i_y_amp", "i_z_amp")


@dataclass
class Devices:
    clock: Clock
    camera: Camera
    coils: CoilDriver
    truth: Callable[[], object] | None = None  # sim only: for scoring and logging
    frame_truth: Callable[[int], tuple[float, float]] | None = None  # sim: body in frame seq


@dataclass
class LoopResult:
    completed: bool
    state: State
    reason: str | None
    ticks: TickTable
    timing: TickTable
    deadline_misses: int
    events: list[str] = field(default_factory=list)
    period_ns: int = 0
    periods: int = 0  # deadlines that passed while RUNNING: ticks + skipped
    overruns: int = 0
    longest_miss_streak: int = 0
    signal: str | None = None  # SIGINT / SIGTERM if one ended the run
    budgets_ms: dict[str, float] = field(default_factory=dict)
    over_budget: dict[str, int] = field(default_factory=dict)  # ticks over each stage budget
    realtime: dict[str, object] = field(default_factory=dict)


class _Rows:
    """The first n rows of a TickTable (what RunLog.flush_table writes up to)."""

    __slots__ = ("columns", "data", "n")

    def __init__(self, table: TickTable, n: int) -> None:
        self.columns, self.data, self.n = table.columns, table.data, n


class ClosedLoop:
    """Wires the stages; `run()` is the whole life of one run (arm ... safe)."""

    def __init__(
        self,
        *,
        devices: Devices,
        tracker,
        estimator,
        servo,
        acquire,
        coil_cal: CoilCalibration,
        camera_map,
        run_params,
        safety_params,
        log: RunLog,
        timing_params: TimingParams | None = None,
    ) -> None:
        self.dev = devices
        self.tracker = tracker
        self.est = estimator
        self.servo = servo
        self.acquire = acquire
        self.cal = coil_cal
        self.cam_map = camera_map
        self.rp = run_params
        self.sp = safety_params
        self.tp = timing_params if timing_params is not None else TimingParams()
        self.log = log
        self.safety = Safety(devices.coils, log.event)
        self.wd = Watchdog(safety_params)
        self.period_ns = round(1e9 / run_params.rate_hz)
        self.delay_ns = round(run_params.actuation_delay_ms * 1e6)
        self._alloc_tables(self.period_ns)
        self._stop_reason: str | None = None
        self._signal: str | None = None
        self._prev_deadline_ns = 0
        self._frame_t_ns: int | None = None  # the newest frame the estimator has seen
        self._tick_frame_t_ns: int | None = None  # this tick's new frame, if any
        self._flushed = 0
        self._slack_min_ns = round(self.tp.slack_min_ms * 1e6)
        self._realtime = False
        # a driver that senses its currents (NI current sense, the simulated coils)
        self._sense = getattr(devices.coils, "measured_amp_a", None)

    def _alloc_tables(self, period_ns: int) -> None:
        rows = int(self.rp.duration_s * 1e9 / period_ns) + 2
        self.ticks = TickTable(TICK_COLUMNS, rows)
        self.timing = TickTable(TIMING_COLUMNS, rows)
        self._c = self.ticks.index
        self._tc = self.timing.index

    # ---- one tick ---------------------------------------------------------------------------
    def _track(self, frame: Frame, row: np.ndarray) -> Measurement:
        c = self._c
        p = self.est.predict_ahead(frame.t_ns)
        r = self.tracker.update(frame.image, self.cam_map.to_px(p.x_mm, p.y_mm))
        x_mm, y_mm = self.cam_map.to_mm(*r.center)
        h = None
        if r.heading is not None:
            # The body is symmetric end to end: the image gives its axis; the direction
            # of travel is the branch nearest the filter's heading.
            h = resolve_heading(self.cam_map.heading_to_mm(r.heading, r.center), p.heading_rad)
        row[c["meas_x_mm"]] = x_mm
        row[c["meas_y_mm"]] = y_mm
        row[c["meas_heading_deg"]] = _NAN if h is None else h * _DEG
        row[c["track_score"]] = r.score
        row[c["lost"]] = 1.0 if r.lost else 0.0
        return Measurement(frame.t_ns, x_mm, y_mm, h, float(r.score), bool(r.lost))

    def _tick(self, deadline_ns: int, late_ns: int) -> None:
        """One tick; never raises (a fault or exception trips SAFE in this very tick).

        RT-safe: no allocation beyond small objects, no I/O but the devices."""
        pc = time.perf_counter_ns
        c = self._c
        row = self.ticks.new_row()
        trow = self.timing.new_row()
        # thread_time_ns for CPU time: getrusage's utime/stime come in scheduler ticks here
        ru0 = resource.getrusage(resource.RUSAGE_THREAD)
        cpu0 = time.thread_time_ns()
        t0 = pc()
        t1 = t2 = t3 = t4 = -1
        row[c["tick"]] = self.ticks.n - 1
        row[c["t_ns"]] = deadline_ns
        self._tick_frame_t_ns = None
        stage = "camera"
        fault = None
        done = False
        wrote = False
        latency_us = _NAN
        try:
            frame = self.dev.camera.read()
            t1 = pc()
            stage = "track"
            fault = self.wd.frame(deadline_ns, frame)
            meas = None
            if frame is not None:
                row[c["frame_seq"]] = frame.seq
                row[c["frame_t_ns"]] = frame.t_ns
                if fault is None:
                    meas = self._track(frame, row)
                    self._frame_t_ns = self._tick_frame_t_ns = frame.t_ns
            t2 = pc()

            stage = "estimate"
            if meas is not None:
                self.est.update(meas)
            # Latency compensation: control the pose at the moment the new field takes effect.
            pose = self.est.predict_ahead(deadline_ns + self.delay_ns)
            row[c["est_x_mm"]] = pose.x_mm
            row[c["est_y_mm"]] = pose.y_mm
            row[c["est_heading_deg"]] = pose.heading_rad * _DEG
            t3 = pc()

            stage = "control"
            dt_s = (deadline_ns - self._prev_deadline_ns) * 1e-9  # > period after a skip
            self._prev_deadline_ns = deadline_ns
            out = self.servo.step(pose, dt_s)
            done = out.done
            row[c["ref_x_mm"]] = out.x_d_mm
            row[c["ref_y_mm"]] = out.y_d_mm
            row[c["ref_heading_deg"]] = out.theta_d_rad * _DEG
            row[c["s_mm"]] = out.s_mm
            row[c["cross_track_mm"]] = out.cross_track_mm
            row[c["heading_err_deg"]] = out.heading_error_rad * _DEG
            row[c["phase"]] = _PHASE.get(out.phase, 0)
            t4 = pc()

            stage = "actuate"
            if fault is None:
                fault = (
                    self.wd.tracking(deadline_ns, meas)
                    or self.wd.pose(pose)
                    or self.wd.progress(deadline_ns, out.s_mm)
                    or self.wd.running_time(self.dev.clock.now_ns() - deadline_ns)
                )
            if fault is None and not done:
                cmd = out.cmd
                currents = self.cal.currents_for(cmd)
                t_apply = deadline_ns + self.delay_ns
                stage = "coil write"
                wrote = self.safety.write(currents, t_apply)
                if wrote:
                    # the command takes effect at t_apply, or at once if written after it
                    t_effect = max(t_apply, self.dev.clock.now_ns())
                    latency_us = (t_effect - self._frame_t_ns) / 1e3
                    row[c["b_gauss"]] = cmd.b_gauss
                    row[c["f_hz"]] = cmd.f_hz
                    row[c["direction_deg"]] = cmd.direction_rad * _DEG
                    row[c["i_x_amp"]], row[c["i_y_amp"]], row[c["i_z_amp"]] = currents.amp_a
            if self._sense is not None and fault is None:  # what the coils carry now
                stage = "coil sense"
                amp = self._sense()
                if amp is not None:
                    row[c["sense_x_amp"]], row[c["sense_y_amp"]], row[c["sense_z_amp"]] = amp
        except Exception as e:  # any exception -> SAFE, in this tick
            if stage == "camera":
                fault = f"camera error: {type(e).__name__}: {e}"
            elif stage in ("coil write", "coil sense"):
                fault = f"coil driver error: {type(e).__name__}: {e}"
            else:
                fault = f"exception in {stage}: {type(e).__name__}: {e}"
        if fault is not None:
            self.safety.trip(fault)
        elif done and self._stop_reason is None:  # zero the coils in this very tick
            self._stop_reason = "path completed"
            self.safety.stop(self._stop_reason)
        if not wrote or self.safety.state is not State.RUNNING:
            self._zero_row(row)
        row[c["state"]] = _STATE[self.safety.state.value]
        t5 = pc()
        cpu5 = time.thread_time_ns()
        ru5 = resource.getrusage(resource.RUSAGE_THREAD)

        try:  # scoring only: never fed back, but a failure here is a fault like any other
            if self.dev.truth is not None:
                tr = self.dev.truth()
                row[c["true_x_mm"]] = tr.x_mm
                row[c["true_y_mm"]] = tr.y_mm
                row[c["true_heading_deg"]] = tr.heading_rad * _DEG
            if self.dev.frame_truth is not None and not math.isnan(row[c["frame_seq"]]):
                ft = self.dev.frame_truth(int(row[c["frame_seq"]]))
                row[c["frame_true_x_mm"]], row[c["frame_true_y_mm"]] = ft
        except Exception as e:
            self.safety.trip(f"exception in truth logging: {type(e).__name__}: {e}")
            self._zero_row(row)
            row[c["state"]] = _STATE[self.safety.state.value]

        tc = self._tc
        trow[tc["tick"]] = row[c["tick"]]
        trow[tc["t_ns"]] = deadline_ns
        trow[tc["start_late_us"]] = late_ns / 1e3
        trow[tc["camera_us"]] = (t1 - t0) / 1e3 if t1 >= 0 else _NAN
        trow[tc["track_us"]] = (t2 - t1) / 1e3 if t2 >= 0 else _NAN
        trow[tc["estimate_us"]] = (t3 - t2) / 1e3 if t3 >= 0 else _NAN
        trow[tc["control_us"]] = (t4 - t3) / 1e3 if t4 >= 0 else _NAN
        trow[tc["actuate_us"]] = (t5 - t4) / 1e3 if t4 >= 0 else _NAN
        trow[tc["tick_us"]] = (t5 - t0) / 1e3
        trow[tc["tick_cpu_us"]] = (cpu5 - cpu0) / 1e3
        trow[tc["page_faults"]] = ru5.ru_minflt - ru0.ru_minflt + ru5.ru_majflt - ru0.ru_majflt
        trow[tc["ctx_switches"]] = ru5.ru_nvcsw - ru0.ru_nvcsw + ru5.ru_nivcsw - ru0.ru_nivcsw
        trow[tc["latency_us"]] = latency_us

    def _zero_row(self, row: np.ndarray) -> None:
        """The coils are commanded to zero this tick."""
        c = self._c
        for name in _COMMAND:
            row[c[name]] = 0.0

    def _after_tick(self, sched: Scheduler, deadline_ns: int, end_ns: int, skipped: int) -> None:
        """The tick-level watchdog (hard limit, miss streak) and the timing row's tail."""
        trow = self.timing.data[self.timing.n - 1]
        tc = self._tc
        trow[tc["slack_us"]] = (deadline_ns + sched.period_ns - end_ns) / 1e3
        trow[tc["skipped"]] = skipped
        if self.safety.state is not State.RUNNING:
            return
        fault = self.wd.running_time(end_ns - deadline_ns)
        if fault is None and skipped:
            fault = self.wd.misses(sched.stats.miss_streak)
        if fault is not None:
            self.safety.trip(fault)
            row = self.ticks.data[self.ticks.n - 1]
            self._zero_row(row)
            row[self._c["state"]] = _STATE[self.safety.state.value]

    def _housekeeping(self, sched: Scheduler, gcp: GcPolicy) -> None:
        """In slack time only: one young gc collection if due, else a chunk of the log."""
        if sched.slack_ns() < self._slack_min_ns:
            return
        t0 = time.perf_counter_ns()
        if not gcp.collect_if_due():
            done = self.ticks.n - 1  # the last row may still change (its housekeeping)
            if done - self._flushed < self.tp.log_chunk_rows:
                return
            n = self._flushed + self.tp.log_chunk_rows
            self.log.flush_table("ticks.csv", _Rows(self.ticks, n))
            self.log.flush_table("timing.csv", _Rows(self.timing, n))
            self._flushed = n
        self.timing.data[self.timing.n - 1, self._tc["housekeeping_us"]] = (
            time.perf_counter_ns() - t0
        ) / 1e3

    # ---- the whole run -------------------------------------------------------------------------
    def run(self, heading_hint_rad: float) -> LoopResult:
        dev = self.dev
        clock = dev.clock
        tp = self.tp
        old_handlers = {}

        def on_signal(signum, _frame):
            name = signal.Signals(signum).name
            self._signal = self._signal or name
            self.safety.trip(f"signal {name}")  # coils first; the log is flushed on the way out

        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                old_handlers[s] = signal.signal(s, on_signal)
            except ValueError:  # not the main thread
                pass
        # the real bench always runs on the wall clock; the simulated one when asked to
        realtime = bool(self.rp.realtime) or getattr(self.rp, "backend", "sim") != "sim"
        self._realtime = realtime
        mode = RealtimeMode(tp.sched_fifo, tp.fifo_priority, tp.cpu_affinity) if realtime else None
        gcp = GcPolicy(enabled=realtime and tp.gc_freeze)
        in_mode = False
        sched: Scheduler | None = None
        grants = None
        periods = 0
        try:
            dev.coils.open()
            dev.camera.open()
            if realtime:  # before the acquisition, so the first tick follows it at once
                self.log.event(gcp.start())
            if mode is not None:
                grants = mode.__enter__()
                in_mode = True
                for line in grants.lines:
                    self.log.event(f"realtime: {line}")
                note = getattr(dev.camera, "realtime_note", "")
                if note:  # a simulated camera rendering in its own process
                    self.log.event(f"realtime: {note}")
            start = StartUp(
                clock, dev.camera, self.acquire, self.tracker, self.est, self.cam_map,
                self.log, self._track, self.wd.stale_ns, len(TICK_COLUMNS),
            )  # fmt: skip
            start.acquire_swimmer(heading_hint_rad, self.period_ns)
            if self.rp.sync == "camera":
                period_ns, arrival_ns, frame = start.lock_to_camera()
                t0 = arrival_ns + period_ns + round(self.rp.sync_offset_ms * 1e6)
                now = clock.now_ns()
                if t0 <= now:  # the last frame came late: lock onto a later one
                    t0 += ((now - t0) // period_ns + 1) * period_ns
                lock = CameraPhaseLock(period_ns, t0 - (frame.t_ns + period_ns))
                self.log.event(
                    f"camera sync: period {period_ns} ns ({1e9 / period_ns:.3f} Hz), "
                    f"ticks {(t0 - frame.t_ns - period_ns) / 1e6:.3f} ms after each capture"
                )
            else:
                ((arrival_ns, frame),) = start.settle(1)
                period_ns, t0, lock = self.period_ns, None, None
            if period_ns != self.period_ns:
                self.period_ns = period_ns
                self._alloc_tables(period_ns)
            self._frame_t_ns = frame.t_ns
            self.wd.start(arrival_ns, frame.seq, frame.t_ns)
            self.log.flush_table("ticks.csv", self.ticks)  # headers now: no file opens later
            self.log.flush_table("timing.csv", self.timing)
            sched = Scheduler(clock, period_ns)
            self.safety.arm()
            self.safety.run()
            sched.start(t0)
            if t0 is None:
                t0 = sched.next_ns
            self._prev_deadline_ns = t0 - period_ns
            max_periods = int(self.rp.duration_s * 1e9 / period_ns)
            while periods < max_periods:
                deadline, late = sched.wait_next()
                self._tick(deadline, late)
                end = clock.now_ns()
                skipped = sched.finish_tick(end)
                periods += 1 + skipped
                self._after_tick(sched, deadline, end, skipped)
                if self.safety.state is not State.RUNNING:
                    break
                if lock is not None:
                    sched.shift(lock.correction_ns(deadline, self._tick_frame_t_ns))
                self._housekeeping(sched, gcp)
            if self.safety.state is State.RUNNING:
                self.safety.stop(self._stop_reason or f"duration {self.rp.duration_s} s reached")
        except StartupError as e:
            self.safety.trip(f"start-up failed: {e}")
        except BaseException as e:  # any exception: coils first, then the log
            self.safety.trip(f"exception: {type(e).__name__}: {e}")
            if not isinstance(e, Exception):
                raise
        finally:
            self.safety.stop()  # coils to zero before anything else
            if in_mode:
                mode.__exit__(None, None, None)
            gcp.stop()
            for s, h in old_handlers.items():
                signal.signal(s, h)
            try:
                dev.coils.close()
            finally:
                dev.camera.close()
                self.log.flush_table("ticks.csv", self.ticks)
                self.log.flush_table("timing.csv", self.timing)
        return self._result(sched, periods, grants, gcp)

    def _result(self, sched: Scheduler | None, periods: int, grants, gcp: GcPolicy) -> LoopResult:
        st = sched.stats if sched is not None else None
        budgets = {s: self.tp.budget_ms(s) for s in STAGES}
        over = {}
        for s in STAGES:
            v = self.timing.col(f"{s}_us")
            over[s] = int(np.count_nonzero(v[np.isfinite(v)] > budgets[s] * 1e3))
        rt: dict[str, object] = {"realtime": self._realtime, "sync": self.rp.sync}
        if grants is not None:
            rt.update(grants.as_dict())
        rt["gc"] = {"frozen": gcp.frozen, "collections_in_slack": gcp.collections}
        stats = getattr(self.dev.clock, "stats", None)
        if callable(stats):
            rt["clock"] = stats()
        late = getattr(self.dev.camera, "late_renders", None)
        if late is not None:
            rt["camera_late_renders"] = late
        note = getattr(self.dev.camera, "realtime_note", "")
        if note:
            rt["camera"] = note
        return LoopResult(
            completed=self._stop_reason == "path completed",
            state=self.safety.state,
            reason=self.safety.reason,
            ticks=self.ticks,
            timing=self.timing,
            deadline_misses=st.deadline_misses if st else 0,
            period_ns=self.period_ns,
            periods=periods,
            overruns=st.overruns if st else 0,
            longest_miss_streak=st.longest_miss_streak if st else 0,
            signal=self._signal,
            budgets_ms=budgets,
            over_budget=over,
            realtime=rt,
        )
