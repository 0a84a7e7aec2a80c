"""The simulated bench: swimmer, coils and camera in one lazily advanced world.

The world advances only when someone looks or acts: camera.read(), coils.write(),
coils.safe() and truth() first step the physics up to clock.now_ns(), in fixed physics_dt
steps on an integer-ns grid. Per step (start t):
    coil driver: apply commands due at t, advance the carrier  (coil_driver.SimCoilDriver)
    amplifiers:  current envelopes over the step               (coil_model.CoilModel)
    field:       rotating component, direction, phase          (coil_model.rotating_field)
    swimmer:     heading, speed (eq. 7), drift, wall           (swimmer.SwimmerModel)
    camera:      snapshot at every capture instant in (t, t + dt]
So the same params, seed and call sequence give identical frames and truth, byte for byte.

Randomness: one Generator from params.seed, split with spawn() into one child per component
(swimmer, scene texture and noise bank, per-frame draws), so more draws in one component
never shift another's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hal.camera_calibration import CameraCalibration
from hal.coil_calibration import CoilCalibration
from hal.current_limits import CurrentLimits
from hal.messages import wrap_angle
from hal.protocols import Clock
from sim_hal.camera import SimCamera
from sim_hal.camera_process import ProcessCamera
from sim_hal.clock import VirtualClock, WallClock
from sim_hal.coil_driver import SimCoilDriver
from sim_hal.coil_model import CoilModel
from sim_hal.params import SimParams
from sim_hal.render import SceneFeature, SwimmerRenderer
from sim_hal.swimmer import SwimmerModel
from sim_hal.truth import FrameTruth, TrueState

_TWO_PI = 2.0 * math.pi


class SimBench:
    """The whole simulated bench behind hal's Protocols.

    .clock (VirtualClock, or WallClock when realtime, or the clock given), .camera
    (SimCamera, or ProcessCamera rendering in its own process when camera_process),
    .coils (SimCoilDriver), .truth() (TrueState now: scoring and logging only)."""

    def __init__(
        self,
        params: SimParams,
        coil_cal: CoilCalibration,
        camera_cal: CameraCalibration,
        start_pose: tuple[float, float, float],
        realtime: bool = False,
        features: Sequence[SceneFeature] = (),
        clock: Clock | None = None,
        camera_process: bool = False,
    ) -> None:
        self.params = params
        rng_swimmer, rng_scene, rng_frames = np.random.default_rng(params.seed).spawn(3)
        self._dt_ns = params.physics_dt_ns
        self._dt_s = self._dt_ns * 1e-9
        self._t_ns = 0
        self.swimmer = SwimmerModel(
            params.swimmer, params.disturbance, params.dish_radius_mm, start_pose, rng_swimmer
        )
        self.coil_model = CoilModel(params.amplifiers, coil_cal)
        # the same limits as a real backend built from this calibration (firmware_host.devices)
        limits = CurrentLimits.from_calibration(coil_cal, params.f_max_hz)
        self.coils = SimCoilDriver(
            self._advance, sense=lambda: self.coil_model.i_amp, limits=limits
        )
        self.renderer = SwimmerRenderer(
            params.camera, params.swimmer, camera_cal, params.dish_radius_mm, rng_scene, features
        )
        # The clock starts after the slow set-up, so a realtime run does not begin behind.
        if clock is None:
            clock = WallClock() if realtime else VirtualClock()
        self.clock: Clock = clock
        if camera_process:  # a virtual clock does not move while a render is awaited
            self.camera: SimCamera | ProcessCamera = ProcessCamera(
                self.renderer,
                self.clock,
                params.camera,
                rng_frames,
                self._advance,
                wait_for_render=isinstance(clock, VirtualClock),
            )
        else:
            self.camera = SimCamera(
                self.renderer, self.clock, params.camera, rng_frames, self._advance
            )
        self._collect = self.camera.collect if camera_process else None
        self._fb = self._ff = self._fphi = self._fphase = 0.0  # the field (FieldState.zero())
        self._next_seq = 0
        self._next_cap_ns = 0
        s = self.swimmer.state
        self._capture_due(s.x_mm, s.y_mm, s.heading_rad)

    @property
    def physics_time_ns(self) -> int:
        """Time the world has been advanced to (a multiple of physics_dt)."""
        return self._t_ns

    def truth(self) -> TrueState:
        """The true state at the last physics step <= clock.now_ns(). Scoring/logging only."""
        self._advance()
        return self._state(self._t_ns, 1.0, 0.0, 0.0, 0.0)

    def frame_truth(self, seq: int) -> FrameTruth | None:
        """Truth of a recently delivered frame (see SimCamera.frame_truth)."""
        return self.camera.frame_truth(seq)

    def idle(self) -> None:
        """The world's catch-up while the loop waits for its next deadline (the wall clock
        lends it the wait: firmware_host.realtime.RealtimeClock): physics up to now and the
        render process's answers, so that a tick's camera.read() finds a step or two left, as
        a real camera's read finds a frame. The same world as catching up in read(): steps
        are on a fixed grid, commands apply from their t_apply, and nothing runs past now.
        RT-safe."""
        self._advance()
        if self._collect is not None:
            self._collect()

    def _advance(self) -> None:
        """Step the physics up to clock.now_ns(). RT-safe (cost ~ steps taken, ~5 us each)."""
        now = self.clock.now_ns()
        while self._t_ns + self._dt_ns <= now:
            self._step()

    def _step(self) -> None:
        t0 = self._t_ns
        s = self.swimmer.state
        x0, y0, h0 = s.x_mm, s.y_mm, s.heading_rad
        dt_s = self._dt_s
        coils = self.coils
        commands, f_hz = coils.tick(t0, dt_s)
        cm = self.coil_model
        cm.step(commands, f_hz, dt_s)
        b, phi, phase = cm.field_parts(coils.carrier_phase_rad)
        self.swimmer.step(dt_s, b, f_hz, phi)
        # the field as plain floats: a FieldState is built only when a state is asked for
        self._fb, self._ff, self._fphi, self._fphase = b, f_hz, phi, phase
        self._t_ns = t = t0 + self._dt_ns
        if self._next_cap_ns <= t:
            self._capture_due(x0, y0, h0)

    def _capture_due(self, x0: float, y0: float, h0: float) -> None:
        """Snapshot every capture instant in (t - dt, t] (t = physics time)."""
        cam = self.camera
        while (t_cap := cam.capture_time_ns(self._next_seq)) <= self._t_ns:
            # fraction of the last step at the capture instant (1 on a shared grid)
            w = 1.0 - (self._t_ns - t_cap) / self._dt_ns
            st = self._state(t_cap, w, x0, y0, h0)
            s = self.swimmer.state
            cam.add_capture(
                self._next_seq,
                st,
                s.vx_mm_s,
                s.vy_mm_s,
                s.turn_rate_rad_s,
                self.swimmer.field_scale(st.b_gauss),
            )
            self._next_seq += 1
        self._next_cap_ns = cam.capture_time_ns(self._next_seq)

    def _state(self, t_ns: int, w: float, x0: float, y0: float, h0: float) -> TrueState:
        """State at t_ns, a fraction w into the last step (linear between its ends)."""
        s = self.swimmer.state
        if w >= 1.0:
            x, y, h = s.x_mm, s.y_mm, s.heading_rad
        else:
            x = x0 + w * (s.x_mm - x0)
            y = y0 + w * (s.y_mm - y0)
            h = wrap_angle(h0 + w * wrap_angle(s.heading_rad - h0))
        # the field phase runs back from the step's end at 2 pi f
        back_s = (self._t_ns - t_ns) * 1e-9
        phase = wrap_angle(self._fphase - _TWO_PI * self._ff * back_s)
        return TrueState(
            t_ns,
            x,
            y,
            h,
            self._fb,
            self._ff,
            self._fphi,
            self.coil_model.i_amp,
            phase,
            s.speed_mm_s,
        )
