"""The physics sub-step as it was at 42c857a, kept as the reference the fast one is held to.

A verbatim copy of that commit's SwimmerModel.step (with its noise and wall), AmplifierAxis
/ CoilModel.step, rotating_field and SimBench._step, minus docstrings. Do not optimise it:
tests/sim_hal/test_physics_reference.py runs it beside sim_hal's integrator over a long run
with turns, voltage saturation and current clipping, and asserts they agree.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

from hal.current_limits import CurrentLimits
from hal.messages import wrap_angle
from sim_hal.coil_driver import SimCoilDriver
from sim_hal.params import AmplifierParams, SimParams, SwimmerParams

_DEG = math.pi / 180.0
_TWO_PI = 2.0 * math.pi
_NOISE_BLOCK = 1024
_SAT_SUBSTEPS = 8


def eq7_speed_mm_s(b_gauss: float, f_hz: float, p: SwimmerParams) -> float:
    if b_gauss <= 0.0 or f_hz <= 0.0:
        return 0.0
    h_mm = p.deflection_gain_mm_per_gauss * b_gauss
    r = 1.0 if f_hz < p.natural_freq_hz else (p.natural_freq_hz / f_hz) ** 2
    v = 2.0 * math.pi**2 / (3.0 * p.block_length_mm) * (0.5 * h_mm * r) ** 2 * f_hz
    return p.speed_gain * v


class RefSwimmer:
    def __init__(self, params: SimParams, start_pose, rng: np.random.Generator) -> None:
        self.p, self.d = params.swimmer, params.disturbance
        self._rng = rng
        self.wall_radius_mm = max(0.0, params.dish_radius_mm - 0.5 * self.p.body_length_mm)
        self._noise = np.empty(0)
        self._k = 0
        x, y, h = start_pose
        sd = self.d.drift_random_mm_s
        self.x_mm, self.y_mm, self.heading_rad = float(x), float(y), wrap_angle(float(h))
        self.drift_x_mm_s, self.drift_y_mm_s = sd * self._normal(), sd * self._normal()
        self.speed_mm_s = self.vx_mm_s = self.vy_mm_s = self.turn_rate_rad_s = 0.0
        self._wall()
        c = self.d.drift_dir_deg * _DEG
        self._drift_const = (self.d.drift_mm_s * math.cos(c), self.d.drift_mm_s * math.sin(c))

    def _normal(self) -> float:
        if self._k >= self._noise.size:
            self._noise = self._rng.standard_normal(3 * _NOISE_BLOCK)
            self._k = 0
        v = float(self._noise[self._k])
        self._k += 1
        return v

    def _wall(self) -> None:
        r = math.hypot(self.x_mm, self.y_mm)
        if r > self.wall_radius_mm:
            k = self.wall_radius_mm / r
            self.x_mm *= k
            self.y_mm *= k

    def step(self, dt_s: float, b_gauss: float, f_hz: float, direction_rad: float) -> None:
        s, p, d = self, self.p, self.d
        th0 = s.heading_rad
        if f_hz > 0.0 and b_gauss >= p.min_field_gauss and b_gauss > 0.0:
            v = eq7_speed_mm_s(b_gauss, f_hz, p)
            lag = p.heading_lag_s
            e_ss = p.heading_bias_deg_s * _DEG * lag
            e0 = wrap_angle(th0 - direction_rad)
            th1 = direction_rad + e_ss + (e0 - e_ss) * math.exp(-dt_s / lag)
            dth = wrap_angle(th1 - th0)
        else:
            v = 0.0
            dth = 0.0
        th_mid = th0 + 0.5 * dth
        dth += d.heading_noise_deg_sqrt_s * _DEG * math.sqrt(dt_s) * self._normal()
        a = math.exp(-dt_s / d.drift_random_tau_s)
        q = d.drift_random_mm_s * math.sqrt(max(0.0, 1.0 - a * a))
        ux = a * s.drift_x_mm_s + q * self._normal()
        uy = a * s.drift_y_mm_s + q * self._normal()
        cx, cy = self._drift_const
        vx = v * math.cos(th_mid) + cx + 0.5 * (s.drift_x_mm_s + ux)
        vy = v * math.sin(th_mid) + cy + 0.5 * (s.drift_y_mm_s + uy)
        x0, y0 = s.x_mm, s.y_mm
        s.x_mm = x0 + vx * dt_s
        s.y_mm = y0 + vy * dt_s
        self._wall()
        s.heading_rad = wrap_angle(th0 + dth)
        s.drift_x_mm_s, s.drift_y_mm_s = ux, uy
        s.speed_mm_s = v
        s.vx_mm_s = (s.x_mm - x0) / dt_s
        s.vy_mm_s = (s.y_mm - y0) / dt_s
        s.turn_rate_rad_s = dth / dt_s


def rotating_field(phasors_gauss, f_hz: float, carrier_phase_rad: float):
    """(b_gauss, direction_rad, phase_rad) as 42c857a's rotating_field computed them."""
    px, py, pz = phasors_gauss
    az = abs(pz)
    if az > 1e-12:
        ref = -1j * pz.conjugate() / az
    else:
        big = px if abs(px) >= abs(py) else py
        ab = abs(big)
        if ab <= 1e-12:
            return 0.0, 0.0, carrier_phase_rad
        ref = big.conjugate() / ab
    phi = math.atan2((py * ref).real, (px * ref).real)
    c_plus = 0.5 * (px * math.cos(phi) + py * math.sin(phi) + 1j * pz)
    b = abs(c_plus)
    phase = carrier_phase_rad + (cmath.phase(c_plus) if b > 0.0 else 0.0)
    return b, phi, math.remainder(phase, _TWO_PI)


class RefAxis:
    def __init__(self, p: AmplifierParams) -> None:
        self.p = p
        self.r_ohm = p.resistance_ohm
        self.l_h = p.inductance_mh * 1e-3
        self.w_bw = _TWO_PI * p.bandwidth_hz
        self.current_a: complex = 0j
        self.voltage_v: complex = 0j
        self.saturated = False

    def step(self, command_a: complex, omega: float, dt_s: float) -> None:
        p = self.p
        c = command_a
        ac = abs(c)
        if ac > p.i_limit_amp:
            c *= p.i_limit_amp / ac
        z = self.r_ohm + 1j * omega * self.l_h
        h = self.w_bw / (self.w_bw + 1j * omega)
        a_bw = cmath.exp(-(self.w_bw + 1j * omega) * dt_s)
        a_l = cmath.exp(-z * (dt_s / _SAT_SUBSTEPS) / self.l_h)
        i0 = self.current_a
        lw = self.l_h * self.w_bw
        r = self.r_ohm
        vmax = p.v_max_v
        i_t = h * c
        i1 = i_t + (i0 - i_t) * a_bw
        v0 = lw * c + (r - lw) * i0
        v1 = lw * c + (r - lw) * i1
        if abs(v0) <= vmax and abs(v1) <= vmax:
            self.current_a, self.voltage_v, self.saturated = i1, v1, False
        else:
            i = i0
            v = v0
            for _ in range(_SAT_SUBSTEPS):
                v = lw * c + (r - lw) * i
                av = abs(v)
                if av > vmax:
                    v *= vmax / av
                i_ss = v / z
                i = i_ss + (i - i_ss) * a_l
            self.current_a, self.voltage_v, self.saturated = i, v, True
        ai = abs(self.current_a)
        if ai > p.i_limit_amp:
            self.current_a *= p.i_limit_amp / ai


class RefWorld:
    """SimBench._step of 42c857a on its own coil driver: coils, field, swimmer."""

    def __init__(self, params: SimParams, coil_cal, start_pose) -> None:
        rng_swimmer, _, _ = np.random.default_rng(params.seed).spawn(3)
        self.dt_ns = params.physics_dt_ns
        self.dt_s = self.dt_ns * 1e-9
        self.t_ns = 0
        self.swimmer = RefSwimmer(params, start_pose, rng_swimmer)
        self.axes = tuple(RefAxis(p) for p in params.amplifiers)
        self.gauss_per_amp = tuple(float(c) for c in coil_cal.gauss_per_amp)
        self.coils = SimCoilDriver(limits=CurrentLimits.from_calibration(coil_cal, params.f_max_hz))
        self.coils.open()
        self.coils.arm()
        self.field = (0.0, 0.0, 0.0)  # b_gauss, direction_rad, phase_rad

    def step(self) -> None:
        commands, f_hz = self.coils.tick(self.t_ns, self.dt_s)
        w = _TWO_PI * f_hz
        for ax, c in zip(self.axes, commands, strict=True):
            ax.step(c, w, self.dt_s)
        ph = tuple(k * ax.current_a for k, ax in zip(self.gauss_per_amp, self.axes, strict=True))
        self.field = rotating_field(ph, f_hz, self.coils.carrier_phase_rad)
        b, phi, _ = self.field
        self.swimmer.step(self.dt_s, b, f_hz, phi)
        self.t_ns += self.dt_ns
