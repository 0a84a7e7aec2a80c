"""A PID controller with small, explicit state; time is an argument (simple-pid / PX4 style).

The paper (Fig. 7) closes position with a PID and heading with a PI; a PI is this class with
kd = 0.

    u = P + I + D
    P = kp * e
    I = I + ki * e * dt            (backward rectangle: the newest error is integrated)
    D = kd * de/dt, low-pass filtered with time constant derivative_tau_s,
        or D = -kd * feedback_rate when the caller passes the measured rate
        ("derivative on measurement": no kick when the setpoint steps)

Anti-windup: the output limits are the anti-windup mechanism. The integral is only integrated
while the output is not saturated in the direction the new error would push it (conditional
integration, "clamping"), and it is kept inside +-integral_limit.
So a long saturation does not charge the integral, and the output leaves the limit as soon as
the error changes sign.
"""

from __future__ import annotations

import math


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class PID:
    """PID with output limits as anti-windup. State: integral, previous error, filtered
    derivative, last output."""

    __slots__ = (
        "kp",
        "ki",
        "kd",
        "integral_limit",
        "derivative_tau_s",
        "_out_min",
        "_out_max",
        "_integral",
        "_prev_error",
        "_d_filtered",
        "_last_output",
        "_saturated",
    )

    def __init__(
        self,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        out_min: float = -math.inf,
        out_max: float = math.inf,
        integral_limit: float = math.inf,
        derivative_tau_s: float = 0.0,
    ) -> None:
        for name, v in (("kp", kp), ("ki", ki), ("kd", kd)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"PID {name} = {v!r} must be finite and >= 0")
        if not integral_limit >= 0.0:
            raise ValueError(f"PID integral_limit = {integral_limit!r} must be >= 0")
        if not (math.isfinite(derivative_tau_s) and derivative_tau_s >= 0.0):
            raise ValueError(f"PID derivative_tau_s = {derivative_tau_s!r} must be >= 0")
        self.kp = float(kp)
        self.ki = float(ki)
        self.kd = float(kd)
        self.integral_limit = float(integral_limit)
        self.derivative_tau_s = float(derivative_tau_s)
        self._out_min = -math.inf
        self._out_max = math.inf
        self.set_output_limits(out_min, out_max)
        self.reset()

    def set_output_limits(self, out_min: float, out_max: float) -> None:
        """Change the output limits (e.g. when a feedforward term moves the headroom). RT-safe."""
        if math.isnan(out_min) or math.isnan(out_max) or out_min > out_max:
            raise ValueError(f"PID output limits [{out_min!r}, {out_max!r}] are not a range")
        self._out_min = float(out_min)
        self._out_max = float(out_max)

    @property
    def output_limits(self) -> tuple[float, float]:
        return (self._out_min, self._out_max)

    def reset(self, integral: float = 0.0) -> None:
        """Forget the history; optionally preload the integral term (output units)."""
        self._integral = _clamp(float(integral), -self.integral_limit, self.integral_limit)
        self._prev_error: float | None = None
        self._d_filtered = 0.0
        self._last_output = 0.0
        self._saturated = False

    @property
    def integral(self) -> float:
        """The integral term I, in output units."""
        return self._integral

    @property
    def last_output(self) -> float:
        return self._last_output

    @property
    def saturated(self) -> bool:
        """True when the last output was clipped by a limit."""
        return self._saturated

    def update(
        self,
        error: float,
        dt_s: float,
        feedback_rate: float | None = None,
        integrate: bool = True,
    ) -> float:
        """One control step. RT-safe.

        error:         setpoint - measurement.
        dt_s:          time since the previous step, s (> 0).
        feedback_rate: d(measurement)/dt if known; then D = -kd * feedback_rate.
        integrate:     False freezes the integral for this step (caller's conditional
                       integration, e.g. during a manoeuvre the integral must not learn).
        """
        if not 0.0 < dt_s < math.inf:  # False for NaN too
            raise ValueError(f"PID dt_s = {dt_s!r} must be finite and > 0")
        if not -math.inf < error < math.inf:
            raise ValueError(f"PID error = {error!r} must be finite")
        lo, hi = self._out_min, self._out_max

        # D: on the measured rate if given, else on the error difference (skipped on the
        # first step, so a fresh controller has no derivative kick).
        if feedback_rate is not None:
            d_raw = -feedback_rate
        elif self._prev_error is not None:
            d_raw = (error - self._prev_error) / dt_s
        else:
            d_raw = 0.0
        self._prev_error = error
        # first-order low pass: d_f += dt / (tau + dt) * (d_raw - d_f)
        self._d_filtered += dt_s / (self.derivative_tau_s + dt_s) * (d_raw - self._d_filtered)
        d_term = self.kd * self._d_filtered

        p_term = self.kp * error
        i_new = self._integral
        if integrate:
            # I = I + ki e dt, kept inside +-integral_limit
            inc = self.ki * error * dt_s
            lim = self.integral_limit
            i_try = i_new + inc
            i_try = -lim if i_try < -lim else lim if i_try > lim else i_try  # _clamp, inline
            u_free = p_term + i_try + d_term
            # Conditional integration: do not integrate further into a saturated output.
            if not ((u_free > hi and inc > 0.0) or (u_free < lo and inc < 0.0)):
                i_new = i_try
        self._integral = i_new

        u_free = p_term + i_new + d_term
        u = lo if u_free < lo else hi if u_free > hi else u_free  # _clamp, inline
        self._saturated = u != u_free
        self._last_output = u
        return u
