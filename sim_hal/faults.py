"""Fault injection: wrappers that make a healthy device fail on cue, for the watchdog tests
and for rehearsing a bench's failure modes.

A Trigger says when a fault begins: at loop time at_ns, or after_start_ns after the first
coil write (the moment the loop starts driving the coils: "0.3 s into the run"). The
wrappers pass every call through until then; a fault begins at the first call at or after
that time, and the wrapper's fired_ns records that call's clock time, so a test can find the
tick it happened in. On a virtual clock a fault fires at the same tick every run.

    FaultyCamera(kind=)   "freeze"  read() returns None from then on (camera timeout)
                          "stale"   read() returns the last frame again (stale frame)
                          "error"   read() raises OSError (a backend error)
                          "blank"   frames without the swimmer (the tracker loses it)
                          "stall"   read() takes stall_ns longer, for `count` reads
                                    (deadline misses, a tick over the hard limit)
                          "push"    the true swimmer is moved push_mm outward per read
                                    (it leaves the allowed region)
                          "hold"    the true swimmer is held where it was when the fault
                                    began, free to turn (stuck on debris: no progress)
                          "signal"  the process sends itself signum once (SIGINT/SIGTERM)
                          "none"    no fault (a wrapper that only watches the start)
    FaultyCoils           passes writes through and starts the trigger's after_start
                          clock; with fail=True, write() raises OSError once the fault is due
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np

from hal.messages import Frame, SinusoidSet
from hal.protocols import Camera, Clock, CoilDriver, ZeroReport


class Trigger:
    """When a fault begins (see the module doc). at_ns or after_start_ns, not both."""

    def __init__(
        self, clock: Clock, *, at_ns: int | None = None, after_start_ns: int | None = None
    ) -> None:
        if (at_ns is None) == (after_start_ns is None):
            raise ValueError("give exactly one of at_ns, after_start_ns")
        self.clock = clock
        self.at_ns = at_ns
        self.after_start_ns = after_start_ns

    def started(self) -> None:
        """The loop wrote to the coils: an after_start fault is now timed from here."""
        if self.at_ns is None:
            self.at_ns = self.clock.now_ns() + self.after_start_ns

    def due(self) -> bool:
        return self.at_ns is not None and self.clock.now_ns() >= self.at_ns


CAMERA_FAULTS = ("freeze", "stale", "error", "blank", "stall", "push", "hold", "signal", "none")


class FaultyCamera:
    """hal.Camera wrapper that injects one kind of fault once its trigger is due."""

    def __init__(
        self,
        camera: Camera,
        trigger: Trigger,
        kind: str,
        *,
        stall_ns: int = 0,
        count: int = 1,
        blank_image: np.ndarray | None = None,
        swimmer=None,
        push_mm: float = 0.5,
        signum: int = signal.SIGTERM,
    ) -> None:
        if kind not in CAMERA_FAULTS:
            raise ValueError(f"unknown camera fault {kind!r}; one of {', '.join(CAMERA_FAULTS)}")
        if kind == "blank" and blank_image is None:
            raise ValueError("a blank fault needs blank_image (e.g. the scene's background)")
        if kind in ("push", "hold") and swimmer is None:
            raise ValueError(f"a {kind} fault needs the bench's swimmer (SimBench.swimmer)")
        self.camera = camera
        self.trigger = trigger
        self.clock = trigger.clock
        self.kind = kind
        self.stall_ns = int(stall_ns)
        self.count = int(count)
        self.blank_image = blank_image
        self.swimmer = swimmer
        self.push_mm = float(push_mm)
        self.signum = signum
        self.fired_ns: int | None = None
        self.fired_reads = 0
        self._last: Frame | None = None
        self._held: tuple[float, float] | None = None

    def open(self) -> None:
        self.camera.open()

    def close(self) -> None:
        self.camera.close()

    def _active(self) -> bool:
        if self.kind == "none":
            return False
        if self.fired_ns is None:
            if not self.trigger.due():
                return False
            self.fired_ns = self.clock.now_ns()
        self.fired_reads += 1
        return True

    def read(self) -> Frame | None:
        if not self._active():
            f = self.camera.read()
            if f is not None:
                self._last = f
            return f
        k = self.kind
        if k == "freeze":
            return None
        if k == "error":
            raise OSError("camera: transfer failed (injected)")
        if k == "stale":
            return self._last
        if k == "signal":
            if self.fired_reads == 1:
                os.kill(os.getpid(), self.signum)
            return self.camera.read()
        if k == "stall":
            if self.fired_reads <= self.count:
                self.clock.sleep_until(self.clock.now_ns() + self.stall_ns)
            return self.camera.read()
        if k == "push":
            s = self.swimmer.state
            r = math.hypot(s.x_mm, s.y_mm)
            ux, uy = (s.x_mm / r, s.y_mm / r) if r > 0.0 else (1.0, 0.0)
            s.x_mm += self.push_mm * ux
            s.y_mm += self.push_mm * uy
            return self.camera.read()
        if k == "hold":
            s = self.swimmer.state
            if self._held is None:
                self._held = (s.x_mm, s.y_mm)
            s.x_mm, s.y_mm = self._held
            return self.camera.read()
        f = self.camera.read()  # blank: the frame's timing, without the swimmer
        return None if f is None else Frame(self.blank_image.copy(), f.t_ns, f.seq)


class FaultyCoils:
    """hal.CoilDriver wrapper: starts the trigger's after_start clock at the first write, and
    with fail=True makes write() raise once the trigger is due."""

    def __init__(self, coils: CoilDriver, trigger: Trigger, fail: bool = False) -> None:
        self.coils = coils
        self.trigger = trigger
        self.fail = fail
        self.fired_ns: int | None = None

    def open(self) -> None:
        self.coils.open()

    def arm(self) -> None:
        self.coils.arm()

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        self.trigger.started()
        if self.fail and self.trigger.due():
            if self.fired_ns is None:
                self.fired_ns = self.trigger.clock.now_ns()
            raise OSError("amplifier: over-temperature (injected)")
        self.coils.write(currents, t_apply_ns)

    def measured_amp_a(self):
        sense = getattr(self.coils, "measured_amp_a", None)
        return None if sense is None else sense()

    def safe(self) -> ZeroReport | None:
        return self.coils.safe()  # the wrapped driver's confirmation, unchanged

    def close(self) -> None:
        self.coils.close()


def inject(
    bench,
    camera: Camera,
    coils: CoilDriver,
    cam_kind: str,
    cam_kw: dict,
    *,
    coil_fail: bool,
    after_start_ns: int,
) -> tuple[Trigger, FaultyCamera, FaultyCoils]:
    """The simulated bench's camera and coils wrapped with one injected fault, both armed by
    one Trigger `after_start_ns` after the loop first drives the coils. cam_kind is one of
    CAMERA_FAULTS (cam_kw: its parameters); "blank" and "push"/"hold" take what they need
    from the bench (its empty scene, its swimmer). coil_fail: the coils' write fails too."""
    if cam_kind not in CAMERA_FAULTS:
        raise ValueError(f"unknown camera fault {cam_kind!r}; known: {', '.join(CAMERA_FAULTS)}")
    trigger = Trigger(bench.clock, after_start_ns=after_start_ns)
    args = dict(cam_kw)
    if cam_kind == "blank":
        args["blank_image"] = bench.renderer.scene.background_u8
    if cam_kind in ("push", "hold"):
        args["swimmer"] = bench.swimmer
    faulty_camera = FaultyCamera(camera, trigger, cam_kind, **args)
    return trigger, faulty_camera, FaultyCoils(coils, trigger, fail=coil_fail)
