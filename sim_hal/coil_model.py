"""Coil pairs behind current amplifiers, and the field they make.

Model, per axis: a series R-L load driven by a current amplifier (HEA-1050-like) whose closed
current loop is first order with bandwidth f_bw, an output voltage limit v_max and a current
limit i_limit. In the real domain, with the current reference c(t):

    di/dt = w_bw (c - i)                  (the closed current loop)
    v     = R i + L di/dt                 (the voltage that takes)

Every signal here is a sinusoid at the carrier, so the model works on complex envelopes
(phasors): x(t) = Re(X exp(j theta)), d theta/dt = w = 2 pi f. Then

    dI/dt = w_bw C - (w_bw + j w) I       ->  steady state I = H(jw) C,  H = w_bw / (w_bw + j w)
    V     = R I + L w_bw (C - I)           (the envelope of v)

which is solved exactly over a step (|I - H C| decays with time constant 1 / w_bw). When the
needed |V| would exceed v_max the amplifier saturates: the step is split into sub-steps with
the voltage held at v_max in the direction the loop asks for, and the R-L envelope equation

    dI/dt = (V - Z I) / L,  Z = R + j w L   ->  I' = V/Z + (I - V/Z) exp(-Z dt / L)

is solved exactly for each. The reference is clipped to i_limit (the amplifier's current
limit). Harmonics from clipping are ignored: the envelope model keeps the sinusoid's shape.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

from hal.coil_calibration import CoilCalibration
from sim_hal.params import AmplifierParams

_TWO_PI = 2.0 * math.pi
_SAT_SUBSTEPS = 8


@dataclass(frozen=True, slots=True)
class FieldState:
    """The rotating field the coils actually make.

    b_gauss:       magnitude of the component rotating from the horizontal direction
                   (cos phi, sin phi, 0) towards +z (the sense FieldCommand defines), G.
    f_hz:          carrier frequency, Hz.
    direction_rad: horizontal direction phi of the rotation plane, rad (world frame).
    phase_rad:     rotation angle of that component at this instant (0 = along phi), rad.
    """

    b_gauss: float
    f_hz: float
    direction_rad: float
    phase_rad: float

    @staticmethod
    def zero() -> FieldState:
        return FieldState(0.0, 0.0, 0.0, 0.0)


def rotating_field(
    phasors_gauss: tuple[complex, complex, complex], f_hz: float, carrier_phase_rad: float
) -> FieldState:
    """The rotating component of a field B(t) = Re(P exp(j theta)). RT-safe.

    The ideal field of FieldCommand has P = B (cos phi, sin phi, -j): the horizontal part leads
    z by a quarter turn. So the horizontal phasors are referred to z turned by +90 deg; their
    real part points along phi. The co-rotating circular part in the (phi, z) plane is
    c+ = (P_phi + j P_z) / 2 with P_phi = P_x cos phi + P_y sin phi; b = |c+|. A reversed
    rotation reads as phi + pi (the swimmer swims the other way). With no z field the
    horizontal oscillation's axis is used, and b is half its amplitude (its co-rotating part).
    """
    px, py, pz = phasors_gauss
    b, phi, phase = rotating_parts(px, py, pz, carrier_phase_rad)
    return FieldState(b, f_hz, phi, phase)


def rotating_parts(
    px: complex, py: complex, pz: complex, carrier_phase_rad: float
) -> tuple[float, float, float]:
    """rotating_field's (b_gauss, direction_rad, phase_rad) without the FieldState. RT-safe.

    The bench calls this every physics step (a frozen dataclass costs ~0.5 us to build)."""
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


def _saturated_step(
    i_a: complex, lwc: complex, r_lw: float, vmax: float, z: complex, a_l: complex
) -> tuple[complex, complex]:
    """A step whose voltage would leave +-vmax, in _SAT_SUBSTEPS sub-steps with the voltage
    V = L w_bw C + (R - L w_bw) I clipped to vmax and held over each (lwc = L w_bw C,
    r_lw = R - L w_bw): the current and the voltage at the step's end. RT-safe."""
    i = i_a
    v = 0j
    for _ in range(_SAT_SUBSTEPS):
        v = lwc + r_lw * i
        av = abs(v)
        if av > vmax:
            v *= vmax / av
        # I' = V/Z + (I - V/Z) exp(-Z h / L), V held over the sub-step
        i_ss = v / z
        i = i_ss + (i - i_ss) * a_l
    return i, v


class AmplifierAxis:
    """One coil pair and its amplifier, as complex envelopes (see the module doc)."""

    def __init__(self, p: AmplifierParams) -> None:
        self.p = p
        self.r_ohm = p.resistance_ohm
        self.l_h = p.inductance_mh * 1e-3
        self.w_bw = _TWO_PI * p.bandwidth_hz
        self.current_a: complex = 0j  # envelope of the coil current, A
        self.voltage_v: complex = 0j  # envelope of the amplifier output voltage (last step), V
        self.saturated = False  # the voltage limit acted in the last step
        self._key: tuple[float, float] | None = None
        self._k: tuple[complex, complex, complex, complex] = (0j, 0j, 0j, 0j)

    def gain(self, omega_rad_s: float) -> complex:
        """Closed-loop steady-state current gain H(jw) = w_bw / (w_bw + jw)."""
        return self.w_bw / (self.w_bw + 1j * omega_rad_s)

    def impedance(self, omega_rad_s: float) -> complex:
        """Load impedance Z = R + jwL, ohm."""
        return self.r_ohm + 1j * omega_rad_s * self.l_h

    def _consts(self, omega: float, dt_s: float) -> tuple[complex, complex, complex, complex]:
        key = (omega, dt_s)
        if key != self._key:
            z = self.impedance(omega)
            h = dt_s / _SAT_SUBSTEPS
            self._k = (
                self.gain(omega),
                cmath.exp(-(self.w_bw + 1j * omega) * dt_s),  # loop decay over dt
                z,
                cmath.exp(-z * h / self.l_h),  # R-L decay over one saturated sub-step
            )
            self._key = key
        return self._k

    def step(self, command_a: complex, omega_rad_s: float, dt_s: float) -> None:
        """Advance the current envelope by dt_s under the reference envelope command_a. RT-safe."""
        p = self.p
        c = command_a
        ac = abs(c)
        if ac > p.i_limit_amp:
            c *= p.i_limit_amp / ac
        h, a_bw, z, a_l = self._consts(omega_rad_s, dt_s)
        i0 = self.current_a
        lw = self.l_h * self.w_bw
        r = self.r_ohm
        vmax = p.v_max_v
        # I' = H C + (I - H C) exp(-(w_bw + jw) dt)
        i_t = h * c
        i1 = i_t + (i0 - i_t) * a_bw
        # V = R I + L w_bw (C - I), at both ends of the step
        v0 = lw * c + (r - lw) * i0
        v1 = lw * c + (r - lw) * i1
        if abs(v0) <= vmax and abs(v1) <= vmax:
            self.current_a = i1
            self.voltage_v = v1
            self.saturated = False
        else:
            self.current_a, self.voltage_v = _saturated_step(i0, lw * c, r - lw, vmax, z, a_l)
            self.saturated = True
        ai = abs(self.current_a)
        if ai > p.i_limit_amp:
            self.current_a *= p.i_limit_amp / ai


class CoilModel:
    """Three coil pairs (x, y, z) and the field at the dish centre (CoilCalibration)."""

    def __init__(
        self,
        amplifiers: tuple[AmplifierParams, AmplifierParams, AmplifierParams],
        coil_cal: CoilCalibration,
    ) -> None:
        self.axes = tuple(AmplifierAxis(p) for p in amplifiers)
        self.cal = coil_cal
        self._c = tuple(float(c) for c in coil_cal.gauss_per_amp)
        self._key: tuple[float, float] | None = None
        self._axis_consts: list[tuple] = []
        # per axis (axis, H C, loop decay, Z, R-L decay, L w_bw C, R - L w_bw, v_max, i_limit)
        # for the command tuple _prep_cmds under the constants _prep_consts
        self._prep: list[tuple] = []
        self._prep_cmds: tuple | None = None
        self._prep_consts: list[tuple] | None = None

    def _consts(self, omega: float, dt_s: float) -> list[tuple]:
        """Per axis: (axis, H, loop decay, Z, R-L decay, L w_bw, R - L w_bw, v_max, i_limit)."""
        key = (omega, dt_s)
        if key != self._key:
            out = []
            for ax in self.axes:
                h, a_bw, z, a_l = ax._consts(omega, dt_s)
                lw = ax.l_h * ax.w_bw
                out.append((ax, h, a_bw, z, a_l, lw, ax.r_ohm - lw, ax.p.v_max_v, ax.p.i_limit_amp))
            self._axis_consts = out
            self._key = key
        return self._axis_consts

    def step(self, commands_a: tuple[complex, complex, complex], f_hz: float, dt_s: float) -> None:
        """Advance all three axes by dt_s under these reference envelopes. RT-safe.

        AmplifierAxis.step for each axis, written out with its constants made once per
        (f, dt) and its command terms once per command (the driver holds one tuple while a
        command is active): the same arithmetic in the same order, ~2 us for the three."""
        consts = self._consts(_TWO_PI * f_hz, dt_s)
        if commands_a is not self._prep_cmds or consts is not self._prep_consts:
            prep = []
            for (ax, h, a_bw, z, a_l, lw, r_lw, vmax, ilim), c in zip(
                consts, commands_a, strict=True
            ):
                ac = abs(c)
                if ac > ilim:  # the reference is clipped to the amplifier's current limit
                    c *= ilim / ac
                prep.append((ax, h * c, a_bw, z, a_l, lw * c, r_lw, vmax, ilim))
            self._prep, self._prep_cmds, self._prep_consts = prep, commands_a, consts
        for ax, i_t, a_bw, z, a_l, lwc, r_lw, vmax, ilim in self._prep:
            i0 = ax.current_a
            # I' = H C + (I - H C) exp(-(w_bw + jw) dt)   (i_t = H C)
            i1 = i_t + (i0 - i_t) * a_bw
            # V = R I + L w_bw (C - I), at both ends of the step   (lwc = L w_bw C)
            v0 = lwc + r_lw * i0
            v1 = lwc + r_lw * i1
            if abs(v0) <= vmax and abs(v1) <= vmax:
                i = i1
                ax.voltage_v = v1
                ax.saturated = False
            else:
                i, ax.voltage_v = _saturated_step(i0, lwc, r_lw, vmax, z, a_l)
                ax.saturated = True
            ai = abs(i)
            if ai > ilim:
                i *= ilim / ai
            ax.current_a = i

    @property
    def currents_a(self) -> tuple[complex, complex, complex]:
        a, b, c = self.axes
        return (a.current_a, b.current_a, c.current_a)

    @property
    def i_amp(self) -> tuple[float, float, float]:
        """Per-axis actual current amplitude, A."""
        a, b, c = self.axes
        return (abs(a.current_a), abs(b.current_a), abs(c.current_a))

    def field_phasors_gauss(self) -> tuple[complex, complex, complex]:
        cx, cy, cz = self._c
        a, b, c = self.axes
        return (cx * a.current_a, cy * b.current_a, cz * c.current_a)

    def field(self, f_hz: float, carrier_phase_rad: float) -> FieldState:
        """The actual rotating field now. RT-safe."""
        return rotating_field(self.field_phasors_gauss(), f_hz, carrier_phase_rad)

    def field_parts(self, carrier_phase_rad: float) -> tuple[float, float, float]:
        """field()'s (b_gauss, direction_rad, phase_rad), no FieldState built. RT-safe."""
        cx, cy, cz = self._c
        a, b, c = self.axes
        return rotating_parts(
            cx * a.current_a, cy * b.current_a, cz * c.current_a, carrier_phase_rad
        )
