"""Swimmer physics on the water surface: pure, stepped with dt by the bench.

The true swimmer is deliberately not the controller's model: it swims at speed_gain times the
paper's eq. 7, its heading lags the field direction and turns on its own (bias), and the water
carries it (constant surface drift plus an Ornstein-Uhlenbeck random drift). A rotating field
in the vertical plane of direction phi drives it along its body axis (the heading).

Per step (constant field over the step, so every update below is exact for that step):
    heading, while driven:   d theta/dt = wrap(phi - theta) / lag + bias
    heading, always:         + random walk, sigma_h * sqrt(dt) * N(0, 1)
    speed:                   v = speed_gain * eq. 7 (b, f)
    drift:                   u' = a u + sigma_d sqrt(1 - a^2) N(0, 1),  a = exp(-dt / tau)
    position:                p += (v * (cos, sin)(theta_mid) + drift) dt, then the dish wall
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hal.messages import wrap_angle
from sim_hal.params import DisturbanceParams, SwimmerParams

_DEG = math.pi / 180.0
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_NOISE_BLOCK = 1024  # steps of random draws fetched at once (3 normals a step)


def eq7_speed_mm_s(b_gauss: float, f_hz: float, p: SwimmerParams) -> float:
    """True swim speed, mm/s: speed_gain * paper eq. 7. RT-safe.

    v = 2 pi^2 / (3 L) * (h R / 2)^2 * f,  h = deflection_gain * B,
    R = 1 for f < f_n, (f_n / f)^2 for f >= f_n.
    """
    if b_gauss <= 0.0 or f_hz <= 0.0:
        return 0.0
    h_mm = p.deflection_gain_mm_per_gauss * b_gauss
    r = 1.0 if f_hz < p.natural_freq_hz else (p.natural_freq_hz / f_hz) ** 2
    # eq. 7
    v = 2.0 * math.pi**2 / (3.0 * p.block_length_mm) * (0.5 * h_mm * r) ** 2 * f_hz
    return p.speed_gain * v


@dataclass(slots=True)
class SwimmerState:
    """Where the swimmer truly is (the un-wobbled body centre) and how it moves."""

    x_mm: float
    y_mm: float
    heading_rad: float
    drift_x_mm_s: float = 0.0  # Ornstein-Uhlenbeck part of the water drift
    drift_y_mm_s: float = 0.0
    speed_mm_s: float = 0.0  # swim speed along the heading, last step
    vx_mm_s: float = 0.0  # centre velocity over the last step (swim + drift + wall)
    vy_mm_s: float = 0.0
    turn_rate_rad_s: float = 0.0


class SwimmerModel:
    """The swimmer's rigid-body motion on the water surface."""

    def __init__(
        self,
        swimmer: SwimmerParams,
        disturbance: DisturbanceParams,
        dish_radius_mm: float,
        start_pose: tuple[float, float, float],
        rng: np.random.Generator,
    ) -> None:
        self.p = swimmer
        self.d = disturbance
        self._rng = rng
        # The body must stay whole inside the dish: its centre within R - half length.
        self.wall_radius_mm = max(0.0, dish_radius_mm - 0.5 * swimmer.body_length_mm)
        # normals as Python floats: indexing a list is ~10x cheaper than a numpy scalar
        self._noise: list[float] = []
        self._k = 0
        x, y, h = start_pose
        sd = disturbance.drift_random_mm_s
        # Start the random drift in its stationary distribution, not at rest.
        self.state = SwimmerState(
            float(x), float(y), wrap_angle(float(h)), sd * self._normal(), sd * self._normal()
        )
        self._wall(self.state)
        c = disturbance.drift_dir_deg * _DEG
        self._drift_const = (
            disturbance.drift_mm_s * math.cos(c),
            disturbance.drift_mm_s * math.sin(c),
        )
        # eq. 7's factor 2 pi^2 / (3 L), and the steady heading error bias * lag
        self._eq7_k = 2.0 * math.pi**2 / (3.0 * swimmer.block_length_mm)
        self._e_ss = swimmer.heading_bias_deg_s * _DEG * swimmer.heading_lag_s
        self._dt_key = -1.0
        self._dt_consts = (0.0, 0.0, 0.0, 0.0)

    def _normal(self) -> float:
        if self._k >= len(self._noise):
            self._noise = self._rng.standard_normal(3 * _NOISE_BLOCK).tolist()
            self._k = 0
        v = self._noise[self._k]
        self._k += 1
        return v

    def _consts(self, dt_s: float) -> tuple[float, float, float, float]:
        """Per-dt factors of the exact step: heading decay, heading noise scale, OU a and q."""
        if dt_s != self._dt_key:
            d = self.d
            a = math.exp(-dt_s / d.drift_random_tau_s)
            self._dt_consts = (
                math.exp(-dt_s / self.p.heading_lag_s),
                d.heading_noise_deg_sqrt_s * _DEG * math.sqrt(dt_s),
                a,
                d.drift_random_mm_s * math.sqrt(max(0.0, 1.0 - a * a)),
            )
            self._dt_key = dt_s
        return self._dt_consts

    def _wall(self, s: SwimmerState) -> bool:
        r = math.hypot(s.x_mm, s.y_mm)
        if r > self.wall_radius_mm:
            k = self.wall_radius_mm / r
            s.x_mm *= k
            s.y_mm *= k
            return True
        return False

    def driven(self, b_gauss: float, f_hz: float) -> bool:
        """Whether a field of this rotating magnitude and frequency steers and propels."""
        return f_hz > 0.0 and b_gauss >= self.p.min_field_gauss and b_gauss > 0.0

    def step(self, dt_s: float, b_gauss: float, f_hz: float, direction_rad: float) -> None:
        """Advance by dt_s under a constant rotating field (b_gauss, f_hz, direction_rad).

        RT-safe (three normal draws, no allocation but a block refill every 1024 steps).
        Plain float arithmetic in the order of the module doc's equations (each one exact
        over the step); wrap_angle and eq7_speed_mm_s are written out here (~2 us a step
        in all: this runs ten times per camera frame)."""
        s, p = self.state, self.p
        decay_h, sig_h, a, q = self._consts(dt_s)
        th0 = s.heading_rad
        if f_hz > 0.0 and b_gauss >= p.min_field_gauss and b_gauss > 0.0:
            # eq. 7 (eq7_speed_mm_s): v = speed_gain * 2 pi^2/(3L) * (h R / 2)^2 * f
            h_mm = p.deflection_gain_mm_per_gauss * b_gauss
            fn = p.natural_freq_hz
            r = 1.0 if f_hz < fn else (fn / f_hz) ** 2
            v = p.speed_gain * (self._eq7_k * (0.5 * h_mm * r) ** 2 * f_hz)
            # d theta/dt = (phi - theta)/lag + bias, solved exactly over dt:
            # e(t) = e_ss + (e0 - e_ss) exp(-t/lag), e = theta - phi, e_ss = bias * lag
            e_ss = self._e_ss
            e0 = (th0 - direction_rad + _PI) % _TWO_PI - _PI  # wrap_angle, inlined
            if e0 >= _PI:
                e0 = -_PI
            th1 = direction_rad + e_ss + (e0 - e_ss) * decay_h
            dth = (th1 - th0 + _PI) % _TWO_PI - _PI
            if dth >= _PI:
                dth = -_PI
        else:
            v = 0.0
            dth = 0.0
        th_mid = th0 + 0.5 * dth
        k = self._k
        noise = self._noise
        if k + 3 <= len(noise):
            n_h, n_x, n_y = noise[k], noise[k + 1], noise[k + 2]
            self._k = k + 3
        else:  # a block refill falls inside this step's three draws
            n_h = self._normal()
            n_x = self._normal()
            n_y = self._normal()
        dth += sig_h * n_h

        # Ornstein-Uhlenbeck drift, exact: u' = a u + sigma sqrt(1 - a^2) n
        ux0, uy0 = s.drift_x_mm_s, s.drift_y_mm_s
        ux = a * ux0 + q * n_x
        uy = a * uy0 + q * n_y
        cx, cy = self._drift_const
        vx = v * math.cos(th_mid) + cx + 0.5 * (ux0 + ux)
        vy = v * math.sin(th_mid) + cy + 0.5 * (uy0 + uy)

        x0, y0 = s.x_mm, s.y_mm
        x1 = x0 + vx * dt_s
        y1 = y0 + vy * dt_s
        rw = self.wall_radius_mm
        # the dish wall (_wall): the cheap test has a margin so that it never misses a
        # centre that hypot puts outside by a rounding error
        if x1 * x1 + y1 * y1 > rw * rw * (1.0 - 1e-9):
            r = math.hypot(x1, y1)
            if r > rw:
                kw = rw / r
                x1 *= kw
                y1 *= kw
        s.x_mm = x1
        s.y_mm = y1
        h1 = (th0 + dth + _PI) % _TWO_PI - _PI
        s.heading_rad = -_PI if h1 >= _PI else h1
        s.drift_x_mm_s = ux
        s.drift_y_mm_s = uy
        s.speed_mm_s = v
        s.vx_mm_s = (x1 - x0) / dt_s
        s.vy_mm_s = (y1 - y0) / dt_s
        s.turn_rate_rad_s = dth / dt_s

    def field_scale(self, b_gauss: float) -> float:
        """h / h_ref = B / reference_field_gauss: scales the seen wobble and bend."""
        return b_gauss / self.p.reference_field_gauss
