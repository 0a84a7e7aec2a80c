"""Parameter tables of the simulated bench ([sim] in the config).

The defaults are the *reference scenario* that later work (tracker, servo, loop) is measured
against: a swimmer that is slower than the paper's eq. 7 predicts (speed_gain), turns a little
on its own (heading_bias), drifts with the water and is seen by a noisy, slowly flickering
camera one frame late.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.messages import wrap_angle
from hal.params import param, section


@dataclass(frozen=True)
class SwimmerParams:
    """[sim.swimmer]: the true swimmer (what a perfect identification would find)."""

    speed_gain: float = param(
        0.75, "-", 0.0, 10.0, "true speed / paper eq. 7 model speed (model error)"
    )
    heading_lag_s: float = param(
        0.3, "s", 0.001, 100.0, "first-order lag of the heading behind the field direction"
    )
    heading_bias_deg_s: float = param(
        4.0, "deg/s", -360.0, 360.0, "constant turn rate while swimming (asymmetric body)"
    )
    deflection_gain_mm_per_gauss: float = param(
        0.0136, "mm/G", 0.0, 1.0, "tail deflection per field, h = gain * B (eq. 7)"
    )
    natural_freq_hz: float = param(
        32.5, "Hz", 0.1, 1000.0, "natural frequency f_n; R = (f_n/f)^2 above it (eq. 7)"
    )
    block_length_mm: float = param(
        3.0, "mm", 0.1, 50.0, "length of one magnetic block; also L in eq. 7"
    )
    joint_length_mm: float = param(1.0, "mm", 0.1, 50.0, "unbent length of the silicone joint")
    width_mm: float = param(2.0, "mm", 0.1, 50.0, "body width (blocks and joint)")
    wobble_mm: float = param(
        0.1, "mm", 0.0, 10.0, "side-to-side amplitude of the seen body at reference_field_gauss"
    )
    bend_foreshortening: float = param(
        0.3, "-", 0.0, 0.9, "fraction the joint's seen length shrinks at full bend"
    )
    reference_field_gauss: float = param(
        60.0, "G", 1.0, 1000.0, "field at which wobble_mm applies and the bend is full"
    )
    min_field_gauss: float = param(
        1.0, "G", 0.0, 1000.0, "below this rotating field the heading is not steered"
    )

    @property
    def body_length_mm(self) -> float:
        """Unbent length, tip to tip: two blocks and the joint."""
        return 2.0 * self.block_length_mm + self.joint_length_mm

    @property
    def effective_deflection_gain_mm_per_gauss(self) -> float:
        """The deflection gain a perfect calibration of eq. 7 would fit.

        v is proportional to h^2 = (gain B)^2, so a speed error speed_gain is the same as a
        deflection gain of gain * sqrt(speed_gain)."""
        return self.deflection_gain_mm_per_gauss * math.sqrt(self.speed_gain)


@dataclass(frozen=True)
class DisturbanceParams:
    """[sim.disturbance]: what pushes the swimmer besides the field."""

    drift_mm_s: float = param(0.2, "mm/s", 0.0, 100.0, "constant surface drift speed")
    drift_dir_deg: float = param(30.0, "deg", -360.0, 360.0, "direction of the constant drift")
    drift_random_mm_s: float = param(
        0.05, "mm/s", 0.0, 100.0, "stationary std of the Ornstein-Uhlenbeck drift, per axis"
    )
    drift_random_tau_s: float = param(
        2.0, "s", 0.001, 1000.0, "correlation time of the Ornstein-Uhlenbeck drift"
    )
    heading_noise_deg_sqrt_s: float = param(
        2.0, "deg/sqrt(s)", 0.0, 360.0, "heading random walk intensity (always on)"
    )


@dataclass(frozen=True)
class SimCameraParams:
    """[sim.camera]: the synthetic top-view camera (Mako U-130B-like, Mono8)."""

    fps: float = param(100.0, "Hz", 1.0, 1000.0, "frame rate; captures at multiples of 1/fps")
    latency_frames: int = param(1, "frames", 0, 100, "delay from capture to read()")
    noise_sigma: float = param(4.0, "gray", 0.0, 50.0, "sensor noise std")
    illumination_amplitude: float = param(
        0.2, "-", 0.0, 0.9, "relative amplitude of the slow illumination change"
    )
    illumination_period_s: float = param(
        20.0, "s", 0.01, 1e6, "period of the slow illumination change"
    )
    exposure_ms: float = param(2.0, "ms", 0.0, 100.0, "exposure time (motion blur)")
    width_px: int = param(1280, "px", 64, 8192, "image width")
    height_px: int = param(1024, "px", 64, 8192, "image height")
    water_gray: float = param(170.0, "gray", 0.0, 255.0, "water brightness at gain 1")
    # appearance: body_gray above water_gray draws a bright swimmer on dark water; close to
    # it, a low-contrast one
    body_gray: float = param(
        50.0, "gray", 0.0, 255.0, "magnetic block brightness (above water_gray: a bright body)"
    )
    joint_gray: float = param(110.0, "gray", 0.0, 255.0, "silicone joint brightness")
    helix_pitch_mm: float = param(
        0.0, "mm", 0.0, 50.0, "0: the two-block body; > 0: a helix, a capsule of the body's"
        " length with helical bands (body_gray to joint_gray) of this pitch",
    )  # fmt: skip
    # a transparent body (hydrogel): only its rim is seen, body_gray, the water shows through
    outline_px: float = param(
        0.0, "px", 0.0, 50.0, "0: a solid body; > 0: a transparent body seen as an outline this"
        " wide (the joint is not drawn)",
    )  # fmt: skip
    texture_gray: float = param(
        6.0, "gray", 0.0, 100.0, "std of the smooth water texture (reflections, dirt)"
    )
    texture_scale_mm: float = param(3.0, "mm", 0.1, 100.0, "feature size of the water texture")
    vignetting: float = param(
        0.25, "-", 0.0, 0.9, "relative darkening at the image corners (cos^4-like falloff)"
    )
    rim_gray: float = param(35.0, "gray", 0.0, 255.0, "brightness of the dark dish rim")
    rim_width_mm: float = param(3.0, "mm", 0.0, 100.0, "width of the dark dish rim")
    outside_gray: float = param(120.0, "gray", 0.0, 255.0, "brightness outside the dish")
    blur_samples: int = param(
        3, "-", 1, 64, "min body renders averaged over the exposure (more if it moves > 1 px)"
    )


@dataclass(frozen=True)
class AmplifierParams:
    """[sim.amplifier_<axis>]: one coil pair behind its current amplifier (HEA-1050-like)."""

    resistance_ohm: float = param(2.0, "ohm", 0.01, 1000.0, "coil pair series resistance")
    inductance_mh: float = param(10.0, "mH", 0.001, 10000.0, "coil pair series inductance")
    bandwidth_hz: float = param(
        300.0, "Hz", 1.0, 100000.0, "closed-loop current bandwidth (first order)"
    )
    v_max_v: float = param(50.0, "V", 0.1, 1000.0, "output voltage limit (compliance)")
    i_limit_amp: float = param(10.0, "A", 0.01, 1000.0, "output current limit (peak)")


@dataclass(frozen=True)
class SimParams:
    """[sim]: the whole simulated bench. Amplifiers are per axis, the same by default."""

    seed: int = param(1, "-", 0, 2**32 - 1, "seed of the one Generator the bench splits")
    physics_dt_ms: float = param(
        1.0, "ms", 0.01, 10.0, "fixed physics step; coil commands take effect on this grid"
    )
    dish_radius_mm: float = param(50.0, "mm", 5.0, 1000.0, "inner radius of the dish")
    f_max_hz: float = param(
        100.0,
        "Hz",
        0.0,
        1000.0,
        "highest carrier frequency the simulated DAQ accepts (like nidaq.f_max_hz); the "
        "per-axis current limits are the [coils] i_max_amp_*",
    )
    # Where the swimmer is put down, as a lab puts it: off the path's start by start_offset_mm
    # in the direction start_offset_deg, facing start_heading_deg; both angles from the
    # path's start direction, turning as the world frame does (towards +y, i.e. clockwise in
    # the image: 90 = to the right of travel). 0, 0, 0: exactly on the start (start_pose_on)
    start_offset_mm: float = param(
        0.0, "mm", 0.0, 100.0, "swimmer placed this far from the path's start (0: on it)"
    )
    start_offset_deg: float = param(
        0.0, "deg", -360.0, 360.0,
        "direction of the start offset, from the path's start direction (90: right of travel)",
    )  # fmt: skip
    start_heading_deg: float = param(
        0.0, "deg", -360.0, 360.0,
        "the swimmer's heading at the start, from the path's start direction (0: along it)",
    )  # fmt: skip
    swimmer: SwimmerParams = section(SwimmerParams)
    disturbance: DisturbanceParams = section(DisturbanceParams)
    camera: SimCameraParams = section(SimCameraParams)
    amplifier_x: AmplifierParams = section(AmplifierParams)
    amplifier_y: AmplifierParams = section(AmplifierParams)
    amplifier_z: AmplifierParams = section(AmplifierParams)

    @property
    def amplifiers(self) -> tuple[AmplifierParams, AmplifierParams, AmplifierParams]:
        return (self.amplifier_x, self.amplifier_y, self.amplifier_z)

    @property
    def physics_dt_ns(self) -> int:
        return round(self.physics_dt_ms * 1_000_000)

    def start_pose_on(self, path_start: tuple[float, float, float]) -> tuple[float, float, float]:
        """The swimmer's start (x_mm, y_mm, heading_rad) for a path starting at path_start
        (x_mm, y_mm, heading_rad): path_start itself unless start_offset_* / start_heading_deg
        move it. Not RT-safe (start-up only)."""
        x0, y0, g = path_start
        if self.start_offset_mm == 0.0 and self.start_heading_deg == 0.0:
            return (x0, y0, g)  # bit for bit today's start: a run on the path is unchanged
        a = g + math.radians(self.start_offset_deg)
        h = g + math.radians(self.start_heading_deg)
        r = self.start_offset_mm
        return (x0 + r * math.cos(a), y0 + r * math.sin(a), wrap_angle(h))
