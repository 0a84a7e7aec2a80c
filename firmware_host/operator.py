"""The loop side of the operator console: one command, polled before the stages of a tick,
applied here and answered with an Ack naming that tick (firmware_host.commands).

    ESTOP         Safety.trip("operator e-stop") now: the record of this tick shows SAFE and
                  zero currents
    REARM         SAFE -> ARMED, only from SAFE
    START         ARMED -> RUNNING (the swimmer must be selected), or resume from PAUSE
    PAUSE         RUNNING, field to zero (phase "hold")
    STOP          STOPPED: the run ends normally
    SELECT_BOX    the tracker re-initialised on that box of the newest frame, the filter reset
    SELECT_POINT  the same around a point (MSFTM.init_at_point where the tracker has it, else a
                  box of the template's size centred on the point)
    SET_PATH      a named figure or drawn points, validated inside the dish like a CSV path and
                  saved in the run folder as path_<n>.csv; not while RUNNING on a path
    MANUAL        on: the operator's field instead of the path follower; off: back to it
    MANUAL_INPUT  (b_gauss, direction_rad, f_hz, dead_man_held) within [servo]; B = 0 when the
                  dead-man is released or nothing came for run.console_heartbeat_ms
    HEARTBEAT     the page is alive
    RECORD        on: every tracked frame goes to the console (the sink), not every Nth, until
                  off; the server writes them (console/recorder.py): the loop never encodes

A command that fails validation is answered ok=False and changes nothing. Not RT-safe in
general (a selection re-initialises the tracker, a path is written to disk), but these are
rare operator actions; polling with nothing pending is RT-safe.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from firmware_host.commands import Ack, Command, CommandSource, Kind
from firmware_host.safety import Safety, State
from firmware_host.startup import init_target
from firmware_host.tick import HOLD, MANUAL, PATH, Tick
from firmware_host.watchdog import Watchdog
from hal import FieldCommand
from servo.path_files import load_csv_path
from servo.shapes import KNOWN_PATHS, make_path

MAX_PATH_POINTS = 10_000  # a drawn or uploaded path: more is a mistake, not a path
_MIN_BOX_PX = 4


class Operator:
    def __init__(
        self,
        *,
        source: CommandSource,
        tick: Tick,
        safety: Safety,
        watchdog: Watchdog,
        servo_params,
        safety_params,
        run_params,
        log,
        make_servo: Callable | None = None,
    ) -> None:
        self.source = source
        self.tick = tick
        self.safety = safety
        self.wd = watchdog
        self.sp = servo_params
        self.region_mm = safety_params.region_radius_mm
        self.heartbeat_ns = round(run_params.console_heartbeat_ms * 1e6)
        self.log = log
        self.make_servo = make_servo
        self.heading_hint_rad = 0.0  # the path's start heading: a selection's heading branch
        self.manual_on = False
        self.recording = False  # RECORD on: the loop publishes every tracked frame
        self._last_input_ns: int | None = None  # loop time of the last input or heartbeat
        self._paths = 0

    def poll(self, now_ns: int) -> None:
        """Before the stages of the tick at now_ns: the heartbeat rule, then at most one
        command, applied and acknowledged."""
        if (
            self.tick.manual is not None
            and self._last_input_ns is not None
            and now_ns - self._last_input_ns > self.heartbeat_ns
        ):
            self.tick.manual = None  # the page went quiet: B = 0 from this tick on
            self.log.event(f"manual: no input for {(now_ns - self._last_input_ns) / 1e6:.0f} ms")
        cmd = self.source.poll()
        if cmd is None:
            return
        try:
            ok, message = self._apply(cmd, now_ns)
        except Exception as e:  # a command must never end the loop; it is refused
            ok, message = False, f"{cmd.kind.name} failed: {type(e).__name__}: {e}"
        if cmd.kind not in (Kind.HEARTBEAT, Kind.MANUAL_INPUT) or not ok:
            self.log.event(f"operator {cmd.kind.name}: {'ok' if ok else 'refused'}: {message}")
        self.source.ack(Ack(cmd.seq, ok, message, tick=self.tick.records.n))

    # ---- one command --------------------------------------------------------------------------
    def _apply(self, cmd: Command, now_ns: int) -> tuple[bool, str]:
        k = cmd.kind
        state = self.safety.state
        if k is Kind.ESTOP:
            self.tick.manual = None
            self.safety.trip("operator e-stop")
            return True, "e-stop: coils at zero"
        if k is Kind.REARM:
            if state is not State.SAFE:
                return False, f"re-arm only from SAFE (state is {state.value})"
            why = self.safety.reason
            self.safety.rearm()
            return True, f"re-armed after: {why}"
        if k is Kind.START:
            return self._start(now_ns)
        if k is Kind.PAUSE:
            if state is not State.RUNNING:
                return False, f"pause only while RUNNING (state is {state.value})"
            self.tick.mode = HOLD
            return True, "paused: field at zero"
        if k is Kind.STOP:
            self.tick.stop_reason = self.tick.stop_reason or "operator stop"
            self.safety.stop("operator stop")
            return True, "stopped"
        if k in (Kind.SELECT_BOX, Kind.SELECT_POINT):
            return self._select(cmd)
        if k is Kind.SET_PATH:
            return self._set_path(cmd, now_ns)
        if k is Kind.MANUAL:
            return self._manual(cmd, now_ns)
        if k is Kind.MANUAL_INPUT:
            return self._manual_input(cmd, now_ns)
        if k is Kind.HEARTBEAT:
            self._last_input_ns = now_ns
            return True, "alive"
        if k is Kind.RECORD:
            if len(cmd.args) != 1:
                return False, "RECORD needs (on,)"
            self.recording = bool(cmd.args[0])
            on = self.recording
            return True, "recording: every frame to the console" if on else "recording off"
        return False, f"{k.name} is not available in this loop"

    def _start(self, now_ns: int) -> tuple[bool, str]:
        state, tick = self.safety.state, self.tick
        if state is State.RUNNING and tick.mode != HOLD:
            return True, "already running"
        if state not in (State.ARMED, State.RUNNING):
            return False, f"start from {state.value}: " + (
                "re-arm first" if state is State.SAFE else "the run has ended"
            )
        if not tick.targeted:
            return False, "select the swimmer first"
        if not self.manual_on and tick.done:
            return False, "the path is completed: set a new path first"
        if state is State.ARMED:
            self.safety.run()
        tick.mode = MANUAL if self.manual_on else PATH
        self.wd.restart_progress(now_ns)
        return True, f"running: {tick.mode}"

    def _select(self, cmd: Command) -> tuple[bool, str]:
        frame = self.tick.last_frame
        if frame is None:
            return False, "no camera frame yet"
        if self.safety.state is State.STOPPED:
            return False, "the run has ended"
        h_px, w_px = frame.image.shape[:2]
        tracker = self.tick.tracker
        point = None
        if cmd.kind is Kind.SELECT_POINT:
            if len(cmd.args) != 2:
                return False, "SELECT_POINT needs (u_px, v_px)"
            u, v = (float(a) for a in cmd.args)
            if not (0.0 <= u < w_px and 0.0 <= v < h_px):
                return False, f"point ({u:.0f}, {v:.0f}) px is outside the {w_px}x{h_px} frame"
            if hasattr(tracker, "init_at_point"):  # a command, not a tick: looked up here
                point, box = (u, v), None
            else:
                p = tracker.params  # a square that holds the body at any heading, and water
                side = p.body_length_px + 2 * p.template_pad_px
                box = (u - side / 2, v - side / 2, side, side)
                box = _clip_box(box, w_px, h_px)
        else:
            if len(cmd.args) != 4:
                return False, "SELECT_BOX needs (u_px, v_px, w_px, h_px)"
            box = tuple(float(a) for a in cmd.args)
            u, v, bw, bh = box
            if not all(math.isfinite(a) for a in box) or bw < _MIN_BOX_PX or bh < _MIN_BOX_PX:
                return False, f"box {_fmt(box)} is not a box of at least {_MIN_BOX_PX} px"
            if u < 0 or v < 0 or u + bw > w_px or v + bh > h_px:
                return False, f"box {_fmt(box)} px is not inside the {w_px}x{h_px} frame"
        prior = self.heading_hint_rad
        if self.tick.targeted:
            prior = self.tick.est.pose().heading_rad
        m = init_target(tracker, self.tick.est, self.tick.cam_map, frame, box, prior, point)
        self.tick.targeted = True
        self.tick.frame_t_ns = frame.t_ns
        self.wd.clear_lost()
        where = f"({m.x_mm:.2f}, {m.y_mm:.2f}) mm"
        return True, f"swimmer selected at {where}" + (" (lost)" if m.lost else "")

    def _set_path(self, cmd: Command, now_ns: int) -> tuple[bool, str]:
        tick = self.tick
        if self.make_servo is None:
            return False, "this run cannot change its path"
        if self.safety.state is State.RUNNING and tick.mode == PATH and not tick.done:
            return False, "the swimmer is following a path: pause or stop first"
        self._paths += 1
        out = self.log.dir / f"path_{self._paths}.csv"
        try:
            if cmd.points_mm is not None:
                pts = np.asarray(cmd.points_mm, dtype=float)
                if pts.ndim != 2 or pts.shape[1] != 2:
                    raise ValueError(f"points_mm must be (k, 2), got shape {pts.shape}")
                if len(pts) > MAX_PATH_POINTS:
                    raise ValueError(f"{len(pts)} points: at most {MAX_PATH_POINTS}")
                if not np.isfinite(pts).all():
                    raise ValueError("a point is not finite")
                _write_path(out, pts)
                path = load_csv_path(out, name=f"drawn{self._paths}")  # validated as a CSV
            elif cmd.name in KNOWN_PATHS:
                path = make_path(cmd.name)
            else:
                known = ", ".join(KNOWN_PATHS)
                raise ValueError(f"unknown path {cmd.name!r}; known: {known}, or points_mm")
            path.check_inside(self.region_mm)
        except ValueError as e:
            out.unlink(missing_ok=True)
            self._paths -= 1
            return False, str(e)
        if cmd.points_mm is None:
            _write_path(out, path.points_mm)
        tick.servo = self.make_servo(path)
        tick.done = False
        if self.safety.state is State.RUNNING and tick.mode == PATH:
            self.wd.restart_progress(now_ns)
        return True, f"path {path.name}: {path.length_mm:.1f} mm, saved as {out.name}"

    def _manual(self, cmd: Command, now_ns: int) -> tuple[bool, str]:
        if len(cmd.args) != 1:
            return False, "MANUAL needs (on,)"
        on = bool(cmd.args[0])
        self.manual_on = on
        self.tick.manual = None  # B = 0 until the first input
        tick = self.tick
        if self.safety.state is State.RUNNING and tick.mode != HOLD:
            tick.mode = MANUAL if on else (HOLD if tick.done else PATH)
            if tick.mode == PATH:
                self.wd.restart_progress(now_ns)
        return True, "manual on" if on else "manual off"

    def _manual_input(self, cmd: Command, now_ns: int) -> tuple[bool, str]:
        if not self.manual_on:
            return False, "manual mode is off"
        if len(cmd.args) != 4:
            return False, "MANUAL_INPUT needs (b_gauss, direction_rad, f_hz, dead_man_held)"
        b, direction, f, held = (float(a) for a in cmd.args)
        sp = self.sp
        if not all(math.isfinite(a) for a in (b, direction, f)):
            return False, "manual input is not finite"
        if not 0.0 <= b <= sp.b_max_gauss:
            return False, f"B {b:g} G outside 0 .. servo.b_max_gauss {sp.b_max_gauss:g} G"
        if not sp.f_min_hz <= f <= sp.f_max_hz:
            return False, (
                f"f {f:g} Hz outside servo.f_min_hz {sp.f_min_hz:g} .. "
                f"servo.f_max_hz {sp.f_max_hz:g} Hz"
            )
        self._last_input_ns = now_ns
        self.tick.manual = FieldCommand(b, f, direction) if held else None
        return True, "field" if held else "dead-man released: B = 0"


def _write_path(out, pts: np.ndarray) -> None:
    lines = ["x_mm,y_mm"] + [f"{x:.6f},{y:.6f}" for x, y in pts.tolist()]
    out.write_text("\n".join(lines) + "\n")


def _clip_box(box, w_px: int, h_px: int):
    u, v, bw, bh = box
    u0, v0 = max(0.0, u), max(0.0, v)
    return (u0, v0, min(w_px, u + bw) - u0, min(h_px, v + bh) - v0)


def _fmt(box) -> str:
    return "(" + ", ".join(f"{a:.0f}" for a in box) + ")"


__all__ = ["MAX_PATH_POINTS", "Operator"]
