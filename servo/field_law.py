"""From a wanted swim speed to the rotating field's magnitude B and frequency f (eq. 7 inverted),
within limits and slew rates.

    fixed f:      f = f_hz,  B = clamp(B_7(v, f), b_min, b_max)
    scheduled f:  B_7(v, f_hz) above b_max -> raise f so that v(b_max, f) = v (v ~ f below f_n),
                  at most f_max (and never above the model's f_n, where v falls as f^-3);
                  below b_min -> lower f so that v(b_min, f) = v, at least f_min;
                  then B = clamp(B_7(v, f), b_min, b_max)
    slew:         |dB/dt| <= b_rate_limit,  |df/dt| <= f_rate_limit

B_7 is SpeedModel.b_for_speed (eq. 7 solved for B). speed_range() is the reachable interval,
which the caller uses as its PID's output limits (so the clamp is also its anti-windup).
"""

from __future__ import annotations

from servo.servo_params import ServoParams
from servo.speed_model import SpeedModel


class FieldLaw:
    """Speed -> (B, f) with limits and slew; state: the last B and f sent."""

    __slots__ = ("p", "model", "_f_top", "_range", "_b", "_f")

    def __init__(self, params: ServoParams, model: SpeedModel) -> None:
        self.p = params
        self.model = model
        # the speed rises with f only below f_n: never schedule past it
        self._f_top = min(params.f_max_hz, model.natural_freq_hz * (1.0 - 1e-9))
        self._range = self._speed_range()  # fixed by the parameters: computed once
        self.reset()

    def reset(self) -> None:
        """Start from zero field (the slew limit ramps B up from 0)."""
        self._b = 0.0
        self._f = self.p.f_hz

    @property
    def b_gauss(self) -> float:
        return self._b

    @property
    def f_hz(self) -> float:
        return self._f

    def speed_range(self) -> tuple[float, float]:
        """(lowest, highest) model speed the law can command while following, mm/s. RT-safe."""
        return self._range

    def _speed_range(self) -> tuple[float, float]:
        p, m = self.p, self.model
        if not p.f_schedule:
            return m.speed_mm_s(p.b_min_gauss, p.f_hz), m.speed_mm_s(p.b_max_gauss, p.f_hz)
        hi_f = max(self._f_top, p.f_hz)
        return m.speed_mm_s(p.b_min_gauss, p.f_min_hz), m.speed_mm_s(p.b_max_gauss, hi_f)

    def target(self, v_mm_s: float) -> tuple[float, float]:
        """(B, f) that give model speed v_mm_s, limits applied, no slew. RT-safe."""
        p, m = self.p, self.model
        f = p.f_hz
        if p.f_schedule:
            b = m.b_for_speed(v_mm_s, f)
            if b > p.b_max_gauss:
                # v ~ f below f_n: v(b_max, f) = v  ->  f = f_hz * v / v(b_max, f_hz)
                f = min(f * v_mm_s / m.speed_mm_s(p.b_max_gauss, f), max(self._f_top, p.f_hz))
            elif b < p.b_min_gauss:
                v_lo = m.speed_mm_s(p.b_min_gauss, f)
                f = max(f * max(v_mm_s, 0.0) / v_lo, p.f_min_hz) if v_lo > 0.0 else f
        b = m.b_for_speed(v_mm_s, f)
        return min(max(b, p.b_min_gauss), p.b_max_gauss), f

    def slew(self, b_target: float, f_target: float, dt_s: float) -> tuple[float, float]:
        """Move the sent (B, f) towards the targets within the slew limits. RT-safe."""
        db = self.p.b_rate_limit_gauss_s * dt_s
        self._b = min(max(b_target, self._b - db), self._b + db)
        df = self.p.f_rate_limit_hz_s * dt_s
        self._f = min(max(f_target, self._f - df), self._f + df)
        return self._b, self._f

    def zero(self) -> None:
        """The field went to zero (bad pose, done): ramp up from zero next time."""
        self._b = 0.0
