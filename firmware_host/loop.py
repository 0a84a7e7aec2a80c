"""The life of one run, top to bottom (`ClosedLoop.run`):

    signals    SIGINT / SIGTERM trip SAFE (coils first); during teardown they are only noted
    real time  SCHED_FIFO, affinity, gc freeze when the run is on the wall clock
    open       coils, then camera
    start-up   find the swimmer, settle, choose the first deadline (firmware_host.startup)
    ticks      on absolute deadlines: [operator command,] Tick.step (firmware_host.tick: the
               five stages into one record), the tick-level watchdog, then in the slack the
               console's copy of the record and the housekeeping
    teardown   coils to zero, real-time measures off, close coils, camera, the tick log

The loop owns no physics and no truth: a `truth` callable, when the bench has one (the
simulated bench), is only logged for scoring, never fed to a stage. With an operator console
(`commands`), a run begins ARMED and waits for START, a failed acquisition waits for the
operator to select the swimmer, and a fault leaves the run SAFE until the operator re-arms
or stops it; without one, the run begins RUNNING and any fault ends it.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from firmware_host.commands import CommandSource, RecordSink
from firmware_host.devices import Capabilities, Devices
from firmware_host.realtime import GcPolicy, RealtimeMode, RunQueueWait, opencv_on_one_thread
from firmware_host.run_params import TimingParams
from firmware_host.runlog import RunLog
from firmware_host.safety import Safety, State
from firmware_host.scheduler import Scheduler
from firmware_host.startup import AcquisitionFailed, StartUp, StartupError
from firmware_host.tick import Tick
from firmware_host.ticklog import IDX, STAGES, TableView, TickLog
from firmware_host.watchdog import Watchdog
from hal import CoilCalibration

__all__ = ["ClosedLoop", "Devices", "LoopResult"]

_START_LATE, _RUNQ_WAIT = IDX["start_late_us"], IDX["runq_wait_us"]
_RUNQ_NOTE = {
    True: "from the kernel's schedstat (timing.csv runq_wait_us)",
    False: "not reported by this kernel (runq_wait_us left NaN)",
}


@dataclass
class LoopResult:
    completed: bool
    state: State
    reason: str | None
    ticks: TableView
    timing: TableView
    deadline_misses: int
    events: list[str] = field(default_factory=list)
    period_ns: int = 0
    periods: int = 0  # deadlines that passed while ticking: ticks + skipped
    overruns: int = 0
    longest_miss_streak: int = 0
    signal: str | None = None  # SIGINT / SIGTERM if one ended the run (or came in teardown)
    budgets_ms: dict[str, float] = field(default_factory=dict)
    over_budget: dict[str, int] = field(default_factory=dict)  # ticks over each stage budget
    realtime: dict[str, object] = field(default_factory=dict)
    after_run: str = ""  # what a signal after the loop cut short (set by session.execute)


class _Signals:
    """SIGINT / SIGTERM while the run lives: trip SAFE. During teardown: only note the signal,
    so a second Ctrl-C cannot cut the SAFE row, the summary or the plots short."""

    _WHICH = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        self.old: dict[int, object] = {}
        self.teardown = False
        for s in self._WHICH:
            try:
                self.old[s] = signal.signal(s, self._on_signal)
            except ValueError:  # not the main thread: the caller handles signals
                pass

    def _on_signal(self, signum, _frame) -> None:
        name = signal.Signals(signum).name
        self.loop._signal = self.loop._signal or name
        if not self.teardown:  # coils first; the log is flushed on the way out
            self.loop.safety.trip(f"signal {name}")

    def restore(self) -> None:
        for s, h in self.old.items():
            signal.signal(s, h)


class ClosedLoop:
    """Wires the stages; `run()` is the whole life of one run (open ... close)."""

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
        commands: CommandSource | None = None,
        sink: RecordSink | None = None,
        servo_params=None,
        make_servo=None,
        sink_records_frames: bool = False,
    ) -> None:
        self.dev = devices
        self.tracker = tracker
        self.est = estimator
        self.acquire = acquire
        self.cam_map = camera_map
        self.rp = run_params
        self.tp = timing_params if timing_params is not None else TimingParams()
        self.log = log
        self.caps = Capabilities.of(devices)  # optional features, resolved once
        self.safety = Safety(devices.coils, log.event)
        self.wd = Watchdog(safety_params)
        self.period_ns = round(1e9 / run_params.rate_hz)
        self.records = TickLog(log)  # a fixed ring, whatever the duration
        self.tick = Tick(
            clock=devices.clock,
            camera=devices.camera,
            tracker=tracker,
            estimator=estimator,
            servo=servo,
            coil_cal=coil_cal,
            camera_map=camera_map,
            safety=self.safety,
            watchdog=self.wd,
            records=self.records,
            delay_ns=round(run_params.actuation_delay_ms * 1e6),
            sense=self.caps.sense,
            pet=self.caps.pet,
            truth=devices.truth,
            frame_truth=devices.frame_truth,
            stop_at_end=commands is None,
            finite_camera=self.caps.finite_camera,
        )
        self.operator = None
        if commands is not None:  # a console run only: a plain run never loads the operator
            from firmware_host.operator import Operator

            self.operator = Operator(
                source=commands,
                tick=self.tick,
                safety=self.safety,
                watchdog=self.wd,
                servo_params=servo_params,
                safety_params=safety_params,
                run_params=run_params,
                log=log,
                make_servo=make_servo,
            )
        self.sink = sink
        # `run --record` (firmware_host.recording): the sink records, so every new frame
        self._sink_records = sink_records_frames
        # the frame reaches the console about console_frame_hz times a second
        self._image_every = max(1, round(run_params.rate_hz / run_params.console_frame_hz))
        self._published_seq = -1  # the last frame handed to the sink (recording: each once)
        self._signal: str | None = None
        self._slack_min_ns = round(self.tp.slack_min_ms * 1e6)
        self._realtime = False

    # ---- the whole run ------------------------------------------------------------------------
    def run(self, heading_hint_rad: float) -> LoopResult:
        dev, clock, tp = self.dev, self.dev.clock, self.tp
        signals = _Signals(self)
        # the real bench always runs on the wall clock; the simulated one when asked to
        realtime = bool(self.rp.realtime) or getattr(self.rp, "backend", "sim") != "sim"
        self._realtime = realtime
        mode = RealtimeMode(tp.sched_fifo, tp.fifo_priority, tp.cpu_affinity) if realtime else None
        gcp = GcPolicy(enabled=realtime and tp.gc_freeze)
        # On the virtual clock the run is one thread of CPU-bound work: OpenCV's worker pool
        # (a LUT over the frame, the tracker's warps) adds only its wake-ups and spins, ~5 % of
        # a run's CPU here. On the wall clock RealtimeMode does the same for the priority.
        cv_threads = None if realtime else opencv_on_one_thread()
        in_mode = False
        runq = RunQueueWait()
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
                cam = self.caps.camera_report
                if cam is not None and cam.realtime_note:  # a camera in its own process
                    self.log.event(f"realtime: {cam.realtime_note}")
            first = self._start_up(heading_hint_rad)
            if first is None:  # a signal during start-up: SAFE already, nothing was driven
                return self._result(sched, periods, grants, gcp)
            self.period_ns = period_ns = first.period_ns
            self.tick.frame_t_ns = first.frame.t_ns
            self.tick.last_frame = first.frame
            self.wd.start(first.arrival_ns, first.frame.seq, first.frame.t_ns)
            self.records.start()  # the tables' files open now, not in a tick's slack
            if realtime:  # opened on the loop's thread: the file is this thread's
                self.log.event(f"realtime: run-queue wait per tick {_RUNQ_NOTE[runq.open()]}")
            sched = Scheduler(clock, period_ns, idle=self._idle_work(realtime))
            self.safety.arm()
            if self.operator is None:
                self.safety.run()  # with an operator: ARMED until START
            sched.start(first.t0_ns)
            self.tick.prev_deadline_ns = sched.next_ns - period_ns
            max_periods = int(self.rp.duration_s * 1e9 / period_ns)
            while periods < max_periods:
                runq.mark()
                deadline, late = sched.wait_next()
                if self.operator is not None:
                    self.operator.poll(deadline)  # at most one command, before the stages
                rec = self.tick.step(deadline)
                rec[_START_LATE] = late / 1e3
                rec[_RUNQ_WAIT] = runq.since_mark_us()  # the OS's share of any lateness
                end = clock.now_ns()
                skipped = sched.finish_tick(end)
                periods += 1 + skipped
                self._after_tick(rec, sched, deadline, end, skipped)
                self._publish(rec)  # every record, the run's last one too
                if not self._goes_on():
                    break
                if first.lock is not None:
                    sched.shift(first.lock.correction_ns(deadline, self.tick.tick_frame_t_ns))
                self._housekeeping(rec, sched, gcp)
            if self.safety.state in (State.RUNNING, State.ARMED):
                reason = self.tick.stop_reason or f"duration {self.rp.duration_s} s reached"
                self.safety.stop(reason)
        except StartupError as e:
            self.safety.trip(f"start-up failed: {e}")
        except BaseException as e:  # any exception: coils first, then the log
            self.safety.trip(f"exception: {type(e).__name__}: {e}")
            if not isinstance(e, Exception):
                raise
        finally:
            signals.teardown = True  # from here on a signal is only noted
            try:
                self._teardown(in_mode, mode, gcp)
            finally:
                runq.close()
                if cv_threads is not None:
                    cv2.setNumThreads(cv_threads)
                signals.restore()
        return self._result(sched, periods, grants, gcp)

    def _idle_work(self, realtime: bool):
        """What the scheduler lends its waits to on the wall clock: the simulated world's
        catch-up (Devices.idle) and the tracker's rehearsal (timing.rehearse), in that order."""
        world = self.caps.idle
        if not (realtime and self.tp.rehearse):
            return world
        rehearse = self.tick.rehearse
        if world is None:
            return rehearse

        def both() -> None:
            world()
            rehearse()

        return both

    def _start_up(self, heading_hint_rad: float):
        """Acquire, settle, first deadline (firmware_host.startup); None if a signal came."""
        start = StartUp(
            self.dev.clock, self.dev.camera, self.acquire, self.tracker, self.est,
            self.cam_map, self.log, self.wd.stale_ns, cancelled=lambda: self._signal is not None,
        )  # fmt: skip
        try:
            start.acquire_swimmer(heading_hint_rad, self.period_ns)
        except AcquisitionFailed as e:
            if self.operator is None or self._signal is not None:
                raise
            self.log.event(f"{e}: waiting for the operator to select the swimmer")
        except StartupError:
            if self._signal is not None:
                return None
            raise
        self.tick.targeted = start.targeted
        if self.operator is not None:
            self.operator.heading_hint_rad = heading_hint_rad
        try:
            return start.first_deadline(
                self.rp.sync, self.period_ns, round(self.rp.sync_offset_ms * 1e6)
            )
        except StartupError:
            if self._signal is not None:
                return None
            raise

    def _goes_on(self) -> bool:
        """RUNNING goes on; with an operator, so do ARMED and SAFE (until STOP or a signal)."""
        state = self.safety.state
        if state is State.RUNNING:
            return True
        return (
            self.operator is not None
            and self._signal is None
            and self.tick.stop_reason is None  # the operator's STOP ends a SAFE run too
            and state in (State.ARMED, State.SAFE)
        )

    def _teardown(self, in_mode: bool, mode, gcp: GcPolicy) -> None:
        """Coils to zero before anything else, then give back the process and close."""
        self.safety.stop()
        try:
            if in_mode:
                mode.__exit__(None, None, None)
            gcp.stop()
        finally:
            try:
                self.dev.coils.close()
            finally:
                try:
                    self.dev.camera.close()
                finally:
                    self.records.close()

    # ---- between ticks ------------------------------------------------------------------------
    def _after_tick(
        self, rec: np.ndarray, sched: Scheduler, deadline_ns: int, end_ns: int, skipped: int
    ) -> None:
        """The tick-level watchdog (hard limit, miss streak) and the record's scheduling tail."""
        rec[IDX["slack_us"]] = (deadline_ns + sched.period_ns - end_ns) / 1e3
        rec[IDX["skipped"]] = skipped
        if self.safety.state is not State.RUNNING:
            return
        fault = self.wd.running_time(end_ns - deadline_ns)
        if fault is None and skipped:
            fault = self.wd.misses(sched.stats.miss_streak)
        if fault is not None:
            self.tick.trip(rec, fault)

    def _publish(self, rec: np.ndarray) -> None:
        """The console's copy of the record (and every Nth tick, the newest frame; while the
        operator records, every new frame once, for the server's recorder). The sink copies
        and never blocks. Between ticks only."""
        if self.sink is None:
            return
        image = None
        frame = self.tick.last_frame
        if frame is not None:
            if self._sink_records or (self.operator is not None and self.operator.recording):
                if frame.seq != self._published_seq:  # a tick without a new frame: none
                    image = frame.image
            elif int(rec[IDX["tick"]]) % self._image_every == 0:
                image = frame.image
            if image is not None:
                self._published_seq = frame.seq
        self.sink.publish(rec, image)

    def _housekeeping(self, rec: np.ndarray, sched: Scheduler, gcp: GcPolicy) -> None:
        """In slack time only: one young gc collection if due, else a chunk of the log."""
        if sched.slack_ns() < self._slack_min_ns:
            return
        t0 = time.perf_counter_ns()
        if not gcp.collect_if_due():
            if self.records.pending() < self.tp.log_chunk_rows:
                return
            self.records.spill(self.tp.log_chunk_rows)
        rec[IDX["housekeeping_us"]] = (time.perf_counter_ns() - t0) / 1e3

    # ---- the result ---------------------------------------------------------------------------
    def _result(self, sched: Scheduler | None, periods: int, grants, gcp: GcPolicy) -> LoopResult:
        st = sched.stats if sched is not None else None
        timing = self.records.timing
        budgets = {s: self.tp.budget_ms(s) for s in STAGES}
        over = {}
        for s in STAGES:
            v = timing.col(f"{s}_us")
            over[s] = int(np.count_nonzero(v[np.isfinite(v)] > budgets[s] * 1e3))
        rt: dict[str, object] = {"realtime": self._realtime, "sync": self.rp.sync}
        if grants is not None:
            rt.update(grants.as_dict())
        rt["gc"] = {"frozen": gcp.frozen, "collections_in_slack": gcp.collections}
        if self.caps.clock_stats is not None:
            rt["clock"] = self.caps.clock_stats.stats()
        cam = self.caps.camera_report
        if cam is not None:
            rt["camera_late_renders"] = cam.late_renders
            if cam.realtime_note:
                rt["camera"] = cam.realtime_note
        return LoopResult(
            completed=self.tick.stop_reason == "path completed"
            or (self.operator is not None and self.tick.done),
            state=self.safety.state,
            reason=self.safety.reason,
            ticks=self.records.ticks,
            timing=timing,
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
