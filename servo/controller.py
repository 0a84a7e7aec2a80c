"""Path following (paper Fig. 7): PI on heading, PID on position, eq. 7 as feedforward.

One step, from the estimator's pose to a rotating-field command:

1. Corners (path.corners(corner_angle_rad)): a turn in place starts when the progress comes
   within corner_lead_mm of the next corner. While turning (phase "turn") the reference waits
   at the corner, the field is b_turn_gauss, the integrals are frozen, and the field leads
   the heading by  lead = (1 + turn_kp) e + I  (e = wrap(theta_d - theta), I the heading
   integral, which holds the swimmer's own turning bias), at most phi_lead_max. With
   turn_kp = 0 the field points at the outgoing heading, phi = theta_d + I, and the heading
   settles on theta_d at its own lag without overshoot whatever the estimator's transient;
   turn_kp > 0 turns faster. The turn ends once the heading error is below turn_done_rad
   and the estimated turn rate below turn_settle_rate_rad_s, both for turn_settle_s: the
   "follow" phase starts with the heading settled (the estimator's heading overshoots a
   fast turn by up to ~10 deg and takes a few tenths of a second to come back).
2. Progress s: the closest point on the path, searched only near the last progress and never
   past a corner that has not been turned yet nor back behind one that has (servo.paths).
3. Desired heading theta_d: integral line of sight on the low-passed cross-track error
   (servo.guidance). While turning, theta_d is the same law on the outgoing segment's line
   (no integral), so theta_d is continuous when the turn ends.
4. Position: a reference point s_ref moves along the path at the speed profile's v_ref(s)
   (servo.speed_profile: v_nom = v(b_nominal, f) from eq. 7 on straights, slower on tight
   curves, v_corner at corners), at most max_lead_mm ahead of the swimmer and never past the
   next corner or the end. The wanted model speed is
       v_cmd = m * (v_ref + kp * (s_ref - s) + kd * d/dt (s_ref - s))
   where m (the PID's integral, ratio of model speed to true speed) learns how far the real
   swimmer is from the model: m' = ki * (s_ref - s) * v_ref / v_nom^2 (at v_nom it is the
   textbook ki; scaled by v_ref because a ratio only shows while moving). v_cmd becomes
   (B, f) through the inverse of eq. 7 (servo.field_law), with B in [b_min, b_max], f fixed
   or scheduled, slew limits on both. m is frozen while B is saturated in the direction the
   error pushes (anti-windup) and kept in [speed_scale_min, speed_scale_max].
5. Heading PI -> field direction  phi = theta_d + PI(wrap(theta_d - theta)).
   The swimmer's heading follows phi with a first-order lag (~0.3 s) and turns a few deg/s
   on its own; the PI integral learns that bias (and the lag on curves) and cancels it.
   phi stays within phi_lead_max_rad of the measured heading, so the field never points
   behind the swimmer.
6. Done when s is within arrival_tolerance_mm of the path's end: zero field from then on.

Mode "fixed" (speed characterization): B = b_nominal_gauss and f = f_hz held (slew-limited
from zero at the start), no position PID; guidance, heading PI, corners and arrival as above.

A pose with a NaN or inf gives a zero field (and the slew limiter restarts from zero);
nothing this class returns is ever NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.messages import FieldCommand, Pose, wrap_angle
from servo.field_law import FieldLaw
from servo.guidance import LineOfSight, cross_track_and_tangent
from servo.paths import Path
from servo.pid import PID
from servo.servo_params import ServoParams
from servo.speed_model import SpeedModel
from servo.speed_profile import SpeedProfile

FOLLOW, TURN, DONE = "follow", "turn", "done"
PHASES = (FOLLOW, TURN, DONE)


@dataclass(frozen=True, slots=True)
class ServoOutput:
    """One control step's command and the quantities behind it (for the tick log).

    cmd:              the rotating field to apply (zero once done or on a bad pose).
    x_d_mm, y_d_mm:   the moving reference point at s_ref on the path.
    theta_d_rad:      desired heading.
    s_mm:             the swimmer's progress (arc length of its closest point).
    cross_track_mm:   signed offset from the path's tangent line at s (> 0: right of travel).
    along_error_mm:   s_ref - s.
    heading_error_rad: wrap(theta_d - measured heading).
    phase:            "follow", "turn" or "done".
    v_ref_mm_s:       the speed profile at s_ref (0 while turning or done).
    speed_scale:      learned model speed / true speed (1 = the model is right).
    """

    cmd: FieldCommand
    x_d_mm: float
    y_d_mm: float
    theta_d_rad: float
    s_mm: float
    cross_track_mm: float
    along_error_mm: float
    heading_error_rad: float
    phase: str
    done: bool
    v_ref_mm_s: float = 0.0
    speed_scale: float = 1.0


class PathFollower:
    """Follow one path once, from its start to its end (a closed path: one lap).

    Progress is searched from s = 0, so a swimmer placed away from the start first joins the
    path within search_window_mm of the start. Not thread-safe; one instance per run.
    """

    def __init__(self, params: ServoParams, path: Path, model: SpeedModel | None = None) -> None:
        self.params = params
        self.path = path
        self.model = model if model is not None else SpeedModel.from_params(params.model)
        p = params
        self._fixed = p.mode == "fixed"
        self._v_nom = self.model.speed_mm_s(p.b_nominal_gauss, p.f_hz)
        self._corners = tuple(c for c in path.corners(p.corner_angle_rad) if c > 0.0)
        self.profile = SpeedProfile(
            path,
            self._v_nom,
            self._corners,
            v_corner_mm_s=p.v_corner_mm_s,
            accel_mm_s2=p.accel_mm_s2,
            turn_rate_max_rad_s=p.turn_rate_max_rad_s,
        )
        self._field = FieldLaw(p, self.model)
        self._heading_pi = PID(
            p.heading_kp,
            p.heading_ki_per_s,
            0.0,
            -p.heading_correction_max_rad,
            p.heading_correction_max_rad,
            integral_limit=p.heading_integral_limit_rad,
        )
        # P and D of the along-track law; its integral is the speed scale m (step 4)
        self._position_pd = PID(
            p.position_kp_per_s, 0.0, p.position_kd, derivative_tau_s=p.position_d_tau_s
        )
        self._los = LineOfSight(
            p.lookahead_mm, p.cross_track_ki_per_s, p.cross_track_integral_limit_mm,
            p.cross_track_tau_s,
        )  # fmt: skip
        self.reset()

    def reset(self) -> None:
        """Back to the start of the path."""
        self._heading_pi.reset()
        self._position_pd.reset()
        self._los.reset()
        self._field.reset()
        self._phase = FOLLOW
        self._s = 0.0
        self._s_ref = 0.0
        self._m = 1.0
        self._corner_i = 0
        self._settled_s = 0.0
        # A closed path may be entered slightly behind its start (s < 0 across the seam).
        self._s_floor = -self.params.search_window_mm if self.path.closed else 0.0
        self._turn_sign = 1.0
        x0, y0, th0 = self.path.start_pose()
        self._last = (x0, y0, th0, 0.0, 0.0, 0.0, 0.0)  # x_d, y_d, th_d, e_c, e_a, e_h, v_ref

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def done(self) -> bool:
        return self._phase == DONE

    @property
    def nominal_speed_mm_s(self) -> float:
        """Speed the reference moves at on straights: eq. 7 at b_nominal_gauss, f_hz."""
        return self._v_nom

    @property
    def speed_scale(self) -> float:
        """The learned ratio of model speed to true speed (step 4)."""
        return self._m

    def ideal_time_s(self) -> float:
        """Path length / nominal speed: the time to beat (the issue's "ideal time")."""
        return self.path.length_mm / self._v_nom

    def _next_corner(self) -> float | None:
        return self._corners[self._corner_i] if self._corner_i < len(self._corners) else None

    def _output(self, cmd: FieldCommand) -> ServoOutput:
        x_d, y_d, th_d, e_c, e_a, e_h, v_ref = self._last
        done = self._phase == DONE
        return ServoOutput(
            cmd, x_d, y_d, th_d, self._s, e_c, e_a, e_h, self._phase, done, v_ref, self._m
        )

    def _start_turn(self, corner: float) -> None:
        self._phase = TURN
        self._s_ref = corner
        self._settled_s = 0.0
        self._turn_sign = 1.0 if self.path.turn_angle_rad_at(corner) >= 0.0 else -1.0
        self._los.reset()  # the outgoing line: a new cross-track signal, a new drift
        self._position_pd.reset()

    def _end_turn(self, corner: float) -> None:
        self._phase = FOLLOW
        self._s_floor = corner
        self._s = max(self._s, corner)
        self._corner_i += 1
        self._los.reset(keep_filter=True)  # theta_d continuous into the follow phase

    def step(self, pose: Pose, dt_s: float) -> ServoOutput:
        """One control step: pose (world mm, rad) and the time since the last step. RT-safe."""
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"PathFollower.step: dt_s = {dt_s!r} must be finite and > 0")
        if self._phase == DONE:
            return self._output(FieldCommand.zero())
        x, y, th = pose.x_mm, pose.y_mm, pose.heading_rad
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
            self._field.zero()  # zero field now; ramp up again from zero when the pose is back
            return self._output(FieldCommand.zero())
        p = self.path
        prm = self.params
        corner = self._next_corner()

        if self._phase == TURN and corner is not None:
            # 1, 3. turning in place: theta_d on the outgoing line, the reference waits
            e_cross, gamma = cross_track_and_tangent(p, corner, x, y)
            theta_d = self._los.heading_rad(gamma, e_cross, dt_s, False)
            e_h = wrap_angle(theta_d - th)
            w = pose.turn_rate_rad_s
            still = abs(e_h) < prm.turn_done_rad and abs(w) < prm.turn_settle_rate_rad_s
            self._settled_s = self._settled_s + dt_s if still else 0.0
            if not still or self._settled_s < prm.turn_settle_s:
                return self._turn_command(theta_d, th, e_h, e_cross, corner, dt_s)
            self._end_turn(corner)
            corner = self._next_corner()
        ceiling = p.length_mm if corner is None else corner

        # 2. progress, never past an unturned corner nor behind a turned one
        w_s = prm.search_window_mm
        lo = max(self._s - w_s, self._s_floor)
        hi = max(min(self._s + w_s, ceiling), lo)
        s, _ = p.closest_in(x, y, lo, hi)
        self._s = s

        # 1. a turn starts when the swimmer comes within corner_lead of the next corner
        if corner is not None and s >= corner - prm.corner_lead_mm:
            self._start_turn(corner)
            e_cross, gamma = cross_track_and_tangent(p, corner, x, y)
            theta_d = self._los.heading_rad(gamma, e_cross, dt_s, False)
            return self._turn_command(theta_d, th, wrap_angle(theta_d - th), e_cross, corner, dt_s)

        # 6. arrival
        if s >= p.length_mm - prm.arrival_tolerance_mm:
            self._phase = DONE
            self._field.zero()
            self._last = (*p.end_point(), *self._last[2:6], 0.0)
            return self._output(FieldCommand.zero())

        # 3. desired heading: integral line of sight
        e_cross, gamma = cross_track_and_tangent(p, s, x, y)
        theta_d = self._los.heading_rad(gamma, e_cross, dt_s)

        # 4. speed -> field
        if self._fixed:
            self._s_ref = s
            v_ref = 0.0
            b_t, f_t = prm.b_nominal_gauss, prm.f_hz
        else:
            b_t, f_t, v_ref = self._position(s, ceiling, dt_s)
        b, f = self._field.slew(b_t, f_t, dt_s)

        # 5. heading PI -> field direction
        e_h = wrap_angle(theta_d - th)
        corr = self._heading_pi.update(e_h, dt_s)
        lead = min(max(e_h + corr, -prm.phi_lead_max_rad), prm.phi_lead_max_rad)
        phi = wrap_angle(th + lead)

        x_d, y_d = p.point_at(self._s_ref)
        self._last = (x_d, y_d, theta_d, e_cross, self._s_ref - s, e_h, v_ref)
        return self._output(FieldCommand(b, f, phi))

    def _position(self, s: float, ceiling: float, dt_s: float) -> tuple[float, float, float]:
        """Step 4: the reference point and the along-track law -> (B target, f target,
        v_ref). RT-safe."""
        prm = self.params
        v_ref = self.profile.speed_at(self._s_ref)
        s_ref = min(self._s_ref + v_ref * dt_s, s + prm.max_lead_mm, ceiling)
        self._s_ref = s_ref
        # at a corner the profile is v_corner: the swimmer keeps coming until the turn starts
        v_ff = self.profile.speed_at(s_ref) if s_ref < self.path.length_mm else 0.0
        e_a = s_ref - s
        law = self._field
        v_lo, v_hi = law.speed_range()
        m = self._m
        pd = self._position_pd
        lo = v_lo / m - v_ff
        pd.set_output_limits(lo, max(v_hi / m - v_ff, lo))
        # v_cmd = m (v_ref + kp e + kd e'): the true speed wanted, in model speed
        v_cmd = m * (v_ff + pd.update(e_a, dt_s))
        b_t, f_t = law.target(v_cmd)
        # m' = ki e v_ff / v_nom^2, frozen into a saturated B (anti-windup)
        inc = prm.position_ki_per_s2 * e_a * dt_s * v_ff / (self._v_nom * self._v_nom)
        saturated = (inc > 0.0 and b_t >= prm.b_max_gauss and v_cmd >= v_hi) or (
            inc < 0.0 and b_t <= prm.b_min_gauss and v_cmd <= v_lo
        )
        if not saturated:
            self._m = min(max(self._m + inc, prm.speed_scale_min), prm.speed_scale_max)
        return b_t, f_t, v_ff

    def _turn_command(
        self, theta_d: float, th: float, e_h: float, e_cross: float, corner: float, dt_s: float
    ) -> ServoOutput:
        """Step 1: the field points at the outgoing heading (+ the frozen bias integral),
        at most phi_lead_max from the heading, turning the corner's way. RT-safe."""
        prm = self.params
        e_turn = e_h
        if e_h * self._turn_sign < -0.5 * math.pi:
            # more than 90 deg the "wrong" way round: keep turning the corner's way, so
            # noise near +-180 deg cannot flip the direction of a sharp turn
            e_turn = e_h + self._turn_sign * 2.0 * math.pi
        bias = self._heading_pi.integral
        lead = e_turn * (1.0 + prm.turn_kp) + bias
        lead = min(max(lead, -prm.phi_lead_max_rad), prm.phi_lead_max_rad)
        phi = wrap_angle(th + lead)
        b, f = self._field.slew(prm.b_turn_gauss, prm.f_hz, dt_s)
        x_d, y_d = self.path.point_at(corner)
        self._last = (x_d, y_d, theta_d, e_cross, corner - self._s, e_h, 0.0)
        return self._output(FieldCommand(b, f, phi))
