"""One tick, left to right (DESIGN.md), into one record:

    camera.read -> track -> estimate -> control -> actuate

`Tick.step(deadline_ns)` makes the five calls, times each with time.perf_counter_ns, and
returns the tick's record (a firmware_host.ticklog row): what was measured, estimated,
commanded and the state the tick ended in. The watchdog judges the values the stages
computed; any fault or exception trips firmware_host.safety in this very tick, so the record
of the tick that saw it already shows SAFE and zero currents. Truth (the simulated bench
only) is logged for scoring after the stages, never fed to one.

What the loop around it owns (firmware_host.loop): deadlines, the scheduling columns of the
record (start_late_us, slack_us, skipped, housekeeping_us), start-up and teardown. What the
operator may change between ticks (firmware_host.operator): `mode`, `manual`, `servo`,
`targeted`.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable

import numpy as np

from firmware_host.devices import FiniteCamera
from firmware_host.safety import Safety, State
from firmware_host.ticklog import IDX, PHASE_NAMES, STATE_NAMES, TickLog
from firmware_host.watchdog import Watchdog
from hal import Camera, Clock, CoilCalibration, FieldCommand, Frame, Measurement, Pose
from tracker.measurement import to_measurement

_STATE = {n: i for i, n in enumerate(STATE_NAMES)}
_PHASE = {n: i for i, n in enumerate(PHASE_NAMES)}
_DEG = 180.0 / math.pi
_NAN = math.nan
_COMMAND = tuple(
    IDX[c] for c in ("b_gauss", "f_hz", "direction_deg", "i_x_amp", "i_y_amp", "i_z_amp")
)
_RUNNING = State.RUNNING

# What the control stage does while RUNNING (the operator switches it; "path" otherwise).
PATH, MANUAL, HOLD = "path", "manual", "hold"
_PHASE_HOLD, _PHASE_MANUAL = _PHASE[HOLD], _PHASE[MANUAL]

# The record's fields as plain ints, looked up once (a dict lookup per write costs more than
# the write): rec[_B] = ...
(_TICK, _T_NS, _STATE_I, _FRAME_SEQ, _FRAME_T_NS) = (
    IDX[c] for c in ("tick", "t_ns", "state", "frame_seq", "frame_t_ns")
)
(_MEAS_X, _MEAS_Y, _MEAS_H, _SCORE, _LOST, _BOX_U, _BOX_V, _BOX_W, _BOX_H) = (
    IDX[c] for c in ("meas_x_mm", "meas_y_mm", "meas_heading_deg", "track_score", "lost",
                     "box_u_px", "box_v_px", "box_w_px", "box_h_px")
)  # fmt: skip
(_EST_X, _EST_Y, _EST_H) = (IDX[c] for c in ("est_x_mm", "est_y_mm", "est_heading_deg"))
(_REF_X, _REF_Y, _REF_H, _S, _CROSS, _HERR, _PHASE_I) = (
    IDX[c] for c in ("ref_x_mm", "ref_y_mm", "ref_heading_deg", "s_mm", "cross_track_mm",
                     "heading_err_deg", "phase")
)  # fmt: skip
(_B, _F, _DIR, _IX, _IY, _IZ, _SX, _SY, _SZ) = (
    IDX[c] for c in ("b_gauss", "f_hz", "direction_deg", "i_x_amp", "i_y_amp", "i_z_amp",
                     "sense_x_amp", "sense_y_amp", "sense_z_amp")
)  # fmt: skip
(_TRUE_X, _TRUE_Y, _TRUE_H, _FTRUE_X, _FTRUE_Y) = (
    IDX[c] for c in ("true_x_mm", "true_y_mm", "true_heading_deg", "frame_true_x_mm",
                     "frame_true_y_mm")
)  # fmt: skip
(_CAMERA_US, _TRACK_US, _ESTIMATE_US, _CONTROL_US, _ACTUATE_US, _TICK_US, _CPU_US) = (
    IDX[c] for c in ("camera_us", "track_us", "estimate_us", "control_us", "actuate_us",
                     "tick_us", "tick_cpu_us")
)  # fmt: skip
(_LATENCY_US, _PAGE_FAULTS, _CTX_SWITCHES) = (
    IDX[c] for c in ("latency_us", "page_faults", "ctx_switches")
)


def track_frame(tracker, est, camera_map, frame: Frame) -> tuple[object, Measurement]:
    """Track one frame from the filter's prediction at its capture: (TrackResult,
    Measurement). Shared by the tick and start-up. RT-safe."""
    p = est.predict_ahead(frame.t_ns)
    r = tracker.update(frame.image, camera_map.to_px(p.x_mm, p.y_mm))
    return r, to_measurement(r, camera_map, p.heading_rad, frame.t_ns)


def stage_fault(stage: str, e: Exception) -> str:
    """The reason a trip gives for an exception raised in a stage."""
    if stage == "camera":
        return f"camera error: {type(e).__name__}: {e}"
    if stage in ("coil write", "coil sense"):
        return f"coil driver error: {type(e).__name__}: {e}"
    return f"exception in {stage}: {type(e).__name__}: {e}"


class Tick:
    """The stages of one tick, wired once (capabilities resolved by the caller)."""

    def __init__(
        self,
        *,
        clock: Clock,
        camera: Camera,
        tracker,
        estimator,
        servo,
        coil_cal: CoilCalibration,
        camera_map,
        safety: Safety,
        watchdog: Watchdog,
        records: TickLog,
        delay_ns: int,
        sense: Callable[[], tuple[float, float, float] | None] | None = None,
        pet: Callable[[], None] | None = None,
        truth: Callable[[], object] | None = None,
        frame_truth: Callable[[int], tuple[float, float]] | None = None,
        stop_at_end: bool = True,
        finite_camera: FiniteCamera | None = None,
    ) -> None:
        self.clock = clock
        self.camera = camera
        self.tracker = tracker
        self.est = estimator
        self.servo = servo
        self.cal = coil_cal
        self.cam_map = camera_map
        self.safety = safety
        self.wd = watchdog
        self.records = records
        self.delay_ns = int(delay_ns)
        self._sense = sense  # CurrentSense.measured_amp_a, or None
        self._pet = pet  # DeadMan.pet, or None
        self._truth = truth
        self._frame_truth = frame_truth
        # Without an operator the run ends STOPPED at the end of the path; with one, the field
        # goes to zero there and the loop waits for the operator's next path.
        self.stop_at_end = stop_at_end
        # a replayed video: its normal end stops the run (STOPPED), console or not
        self._finite = finite_camera
        self.mode = PATH
        self.manual: FieldCommand | None = None  # the operator's field in manual mode
        self.targeted = True  # a swimmer is being tracked (False: acquisition failed)
        self.done = False  # the servo reached the end of its path
        self.stop_reason: str | None = None
        self.prev_deadline_ns = 0
        self.frame_t_ns: int | None = None  # the newest frame the estimator has seen
        self.tick_frame_t_ns: int | None = None  # this tick's new frame, if any
        self.last_frame: Frame | None = None  # the newest frame read (operator, console)
        self._s_mm = _NAN  # this tick's progress along the path (the watchdog's), NaN: none

    # ---- the tick -----------------------------------------------------------------------------
    def step(self, deadline_ns: int) -> np.ndarray:
        """One tick; returns its record. Never raises: a fault or an exception trips SAFE in
        this very tick. RT-safe: no allocation beyond small objects, no I/O but the devices."""
        pc = time.perf_counter_ns
        rec = self.records.new_record()
        # thread_time_ns for CPU time: getrusage's utime/stime come in scheduler ticks here
        ru0 = resource.getrusage(resource.RUSAGE_THREAD)
        cpu0 = time.thread_time_ns()
        t0 = pc()
        t1 = t2 = t3 = t4 = -1
        rec[_TICK] = self.records.n - 1
        rec[_T_NS] = deadline_ns
        self.tick_frame_t_ns = None
        self._s_mm = _NAN
        stage = "camera"
        fault = None
        wrote = False
        try:
            frame = self.camera.read()
            t1 = pc()
            stage = "track"
            fault, meas = self._track(deadline_ns, frame, rec)
            t2 = pc()
            stage = "estimate"
            pose = self._estimate(deadline_ns, meas, rec)
            t3 = pc()
            stage = "control"
            cmd = self._control(deadline_ns, pose, rec)
            t4 = pc()
            stage = "actuate"
            fault = fault or self._check(deadline_ns, meas, pose)
            if fault is None:
                stage = "coil write"
                wrote = self._actuate(deadline_ns, cmd, rec)
                stage = "coil sense"
                self._read_sense(rec)
        except Exception as e:  # any exception -> SAFE, in this tick
            fault = stage_fault(stage, e)
        self._end(rec, fault, wrote)
        t5 = pc()
        cpu5 = time.thread_time_ns()
        ru5 = resource.getrusage(resource.RUSAGE_THREAD)
        self._log_truth(rec)
        if t4 >= 0:  # every stage ran (their ends are set in order)
            rec[_CAMERA_US] = (t1 - t0) / 1e3
            rec[_TRACK_US] = (t2 - t1) / 1e3
            rec[_ESTIMATE_US] = (t3 - t2) / 1e3
            rec[_CONTROL_US] = (t4 - t3) / 1e3
            rec[_ACTUATE_US] = (t5 - t4) / 1e3
        else:  # an exception cut the tick short: the stages that ended (the rest stay NaN)
            if t1 >= 0:
                rec[_CAMERA_US] = (t1 - t0) / 1e3
            if t2 >= 0:
                rec[_TRACK_US] = (t2 - t1) / 1e3
            if t3 >= 0:
                rec[_ESTIMATE_US] = (t3 - t2) / 1e3
        rec[_TICK_US] = (t5 - t0) / 1e3
        rec[_CPU_US] = (cpu5 - cpu0) / 1e3
        rec[_PAGE_FAULTS] = ru5.ru_minflt - ru0.ru_minflt + ru5.ru_majflt - ru0.ru_majflt
        rec[_CTX_SWITCHES] = ru5.ru_nvcsw - ru0.ru_nvcsw + ru5.ru_nivcsw - ru0.ru_nivcsw
        return rec

    def rehearse(self) -> None:
        """Idle work before a deadline (firmware_host.realtime.RealtimeClock lends it the wait):
        the tracker rehearses its update on the newest frame, so that the track stage finds
        its code and data in the caches, not gone cold over the sleep. RT-safe."""
        f = self.last_frame
        if f is not None and self.targeted:
            self.tracker.rehearse(f.image)

    # ---- the stages ---------------------------------------------------------------------------
    def _track(self, deadline_ns: int, frame: Frame | None, rec: np.ndarray):
        """The camera's verdict (watchdog) and, on a good new frame, the measurement."""
        fault = self.wd.frame(deadline_ns, frame)
        if frame is None:
            return fault, None
        self.last_frame = frame
        rec[_FRAME_SEQ] = frame.seq
        rec[_FRAME_T_NS] = frame.t_ns
        if fault is not None:
            return fault, None
        self.frame_t_ns = self.tick_frame_t_ns = frame.t_ns
        if not self.targeted:  # nothing to track until the operator selects the swimmer
            return None, None
        r, meas = track_frame(self.tracker, self.est, self.cam_map, frame)
        rec[_MEAS_X] = meas.x_mm
        rec[_MEAS_Y] = meas.y_mm
        h = meas.heading_rad
        rec[_MEAS_H] = _NAN if h is None else h * _DEG
        rec[_SCORE] = r.score
        rec[_LOST] = 1.0 if r.lost else 0.0
        # the tracker's box (x, y, w, h) px, for the console's live view (NaN: no box)
        rec[_BOX_U], rec[_BOX_V], rec[_BOX_W], rec[_BOX_H] = r.bbox
        return None, meas

    def _estimate(self, deadline_ns: int, meas: Measurement | None, rec: np.ndarray):
        if not self.targeted:
            return None
        if meas is not None:
            self.est.update(meas)
        # Latency compensation: control the pose at the moment the new field takes effect.
        pose = self.est.predict_ahead(deadline_ns + self.delay_ns)
        rec[_EST_X] = pose.x_mm
        rec[_EST_Y] = pose.y_mm
        rec[_EST_H] = pose.heading_rad * _DEG
        return pose

    def _control(self, deadline_ns: int, pose: Pose | None, rec: np.ndarray):
        """The field to command this tick, or None when nothing may be written (not RUNNING,
        or the path ended and the run stops)."""
        dt_s = (deadline_ns - self.prev_deadline_ns) * 1e-9  # > period after a skip
        self.prev_deadline_ns = deadline_ns
        if self.safety.state is not _RUNNING:
            rec[_PHASE_I] = _PHASE_HOLD
            return None
        mode = self.mode
        if mode == MANUAL:
            rec[_PHASE_I] = _PHASE_MANUAL
            return self.manual if self.manual is not None else self._zero_field()
        if mode == HOLD:
            rec[_PHASE_I] = _PHASE_HOLD
            return self._zero_field()
        out = self.servo.step(pose, dt_s)
        rec[_REF_X] = out.x_d_mm
        rec[_REF_Y] = out.y_d_mm
        rec[_REF_H] = out.theta_d_rad * _DEG
        rec[_S] = self._s_mm = out.s_mm
        rec[_CROSS] = out.cross_track_mm
        rec[_HERR] = out.heading_error_rad * _DEG
        rec[_PHASE_I] = _PHASE.get(out.phase, 0)
        if out.done:
            self.done = True
            return None if self.stop_at_end else self._zero_field()
        return out.cmd

    def _check(self, deadline_ns: int, meas, pose: Pose | None) -> str | None:
        """The watchdog on what the stages computed; only what drives the coils is judged."""
        wd = self.wd
        lost = wd.tracking(deadline_ns, meas) if self.targeted else None
        running = self.safety.state is _RUNNING
        fault = None
        if running and self.mode != HOLD:  # driving the coils
            fault = lost or wd.pose(pose)
            # progress is judged while a path is being followed; a console run whose path is
            # done waits at B = 0 for the next one, and a drifting swimmer is no fault then
            if fault is None and self.mode == PATH and not self.done:
                fault = wd.progress(deadline_ns, self._s_mm)
        if fault is None and running:  # ARMED / SAFE: at zero
            fault = wd.running_time(self.clock.now_ns() - deadline_ns)
        return fault

    def _actuate(self, deadline_ns: int, cmd: FieldCommand | None, rec: np.ndarray) -> bool:
        if self._pet is not None:  # the hardware dead-man: the host is alive
            self._pet()
        if cmd is None:
            return False
        currents = self.cal.currents_for(cmd)
        t_apply = deadline_ns + self.delay_ns
        if not self.safety.write(currents, t_apply):
            return False
        # the command takes effect at t_apply, or at once if written after it
        if self.frame_t_ns is not None:
            t_effect = max(t_apply, self.clock.now_ns())
            rec[_LATENCY_US] = (t_effect - self.frame_t_ns) / 1e3
        rec[_B] = cmd.b_gauss
        rec[_F] = cmd.f_hz
        rec[_DIR] = cmd.direction_rad * _DEG
        rec[_IX], rec[_IY], rec[_IZ] = currents.amp_a
        return True

    def _read_sense(self, rec: np.ndarray) -> None:
        if self._sense is None:
            return
        amp = self._sense()  # what the coils carry now
        if amp is not None:
            rec[_SX], rec[_SY], rec[_SZ] = amp

    # ---- the end of the tick ------------------------------------------------------------------
    def _end(self, rec: np.ndarray, fault: str | None, wrote: bool) -> None:
        if fault is not None:
            self.safety.trip(fault)
        elif self.done and self.stop_at_end and self.stop_reason is None:
            self.stop_reason = "path completed"  # zero the coils in this very tick
            self.safety.stop(self.stop_reason)
        elif (
            self._finite is not None
            and self._finite.finished
            and self.stop_reason is None
            and self.safety.state in (State.RUNNING, State.ARMED)
        ):
            # The last frame of a replay was read (in this tick): a normal end, not a camera
            # timeout later. A cut-short file raised in its read, so it tripped SAFE above.
            self.stop_reason = f"replay ended after {self._finite.frames_delivered} frames"
            self.safety.stop(self.stop_reason)
        state = self.safety.state
        if not wrote or state is not _RUNNING:
            zero_command(rec)
        rec[_STATE_I] = _STATE[state.value]

    def trip(self, rec: np.ndarray, reason: str) -> None:
        """A fault found after the tick (hard limit, miss streak): SAFE, and this tick's
        record says so. Never raises."""
        self.safety.trip(reason)
        zero_command(rec)
        rec[_STATE_I] = _STATE[self.safety.state.value]

    def _log_truth(self, rec: np.ndarray) -> None:
        """Scoring only: never fed back, but a failure here is a fault like any other."""
        try:
            if self._truth is not None:
                tr = self._truth()
                rec[_TRUE_X] = tr.x_mm
                rec[_TRUE_Y] = tr.y_mm
                rec[_TRUE_H] = tr.heading_rad * _DEG
            seq = rec[_FRAME_SEQ]
            if self._frame_truth is not None and not math.isnan(seq):
                rec[_FTRUE_X], rec[_FTRUE_Y] = self._frame_truth(int(seq))
        except Exception as e:
            self.trip(rec, f"exception in truth logging: {type(e).__name__}: {e}")

    def _zero_field(self) -> FieldCommand:
        """B = 0 while RUNNING (hold, manual with the dead-man released): written every tick
        so the coils carry zero whatever they carried before."""
        return FieldCommand(0.0, 0.0, 0.0)


def zero_command(rec: np.ndarray) -> None:
    """The coils are commanded to zero this tick. RT-safe."""
    for i in _COMMAND:
        rec[i] = 0.0
