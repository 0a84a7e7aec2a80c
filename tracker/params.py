"""Parameter table of the image trackers (MSFTM and its mean-shift baseline), PX4 style.

Every field carries unit, default, range and doc (hal.params.param), so firmware_host can
validate a [tracker] TOML section against this dataclass without knowing the tracker.
"""

from __future__ import annotations

from dataclasses import dataclass

from hal.params import param


@dataclass(frozen=True)
class MSFTMParams:
    """[tracker] in the config. Pixel units are image pixels of the full-resolution frame."""

    # --- target model, paper eqs. (8)-(10) ---
    bins: int = param(32, "1", 4, 256, "m: gray-level histogram bins (eqs. 8, 9)")
    bandwidth_scale: float = param(
        1.1, "1", 0.6, 3.0, "kernel bandwidth h = scale * half the body diagonal (eq. 8)"
    )
    background_weighted: bool = param(
        True, "bool", doc="corrected background-weighted histogram: damp the water's bins"
    )
    background_scale: float = param(
        2.0, "1", 1.2, 4.0, "background histogram box = scale * h around the target"
    )
    normalize_illumination: bool = param(
        True, "bool", doc="rescale each ROI so the local water level matches the first frame"
    )
    # --- mean shift, eq. (11) ---
    max_iterations: int = param(10, "1", 1, 100, "mean-shift iteration cap per frame")
    shift_tolerance_px: float = param(0.1, "px", 0.001, 5.0, "stop when the shift is smaller")
    reach_px: float = param(24.0, "px", 2.0, 200.0, "max mean-shift travel from the seed")
    # --- fast template matching ---
    epsilon: float = param(0.6, "1", -1.0, 1.0, "accept X_p when NCC N > epsilon")
    search_margin_px: int = param(6, "px", 1, 64, "search window S(k) = template +- margin")
    template_pad_px: int = param(6, "px", 0, 32, "water kept around the body in the template")
    template_update_threshold: float = param(
        0.9, "1", -1.0, 1.0, "update the template only when N is at least this"
    )
    template_blend: float = param(0.2, "1", 0.0, 1.0, "running template <- blend of new patch")
    template_anchor: float = param(
        0.5, "1", 0.0, 1.0, "weight of the first template in T_k (drift guard)"
    )
    # --- body pixels: polarity and contrast ---
    polarity: str = param(
        "auto", "-", doc="body darker (dark) or brighter (bright) than the water, or measured"
        " at init from the box (auto)", choices=("auto", "dark", "bright"),
    )  # fmt: skip
    contrast_fraction: float = param(
        0.35, "1", 0.05, 0.95,
        "a pixel is body when its contrast to the local water is this fraction of the body's"
        " contrast measured at init",
    )  # fmt: skip
    min_contrast_gray: float = param(
        15.0, "gray", 1.0, 255.0, "init refuses a box whose body contrast is below this"
    )
    # --- heading from second-order moments of the body pixels ---
    min_elongation: float = param(
        2.0, "1", 1.0, 100.0, "eigenvalue ratio below which no heading is reported"
    )
    # --- direction of the symmetric body (the 180-degree ambiguity) ---
    direction_from_motion: bool = param(
        True, "bool", doc="flip the heading when the body moves backwards along it"
    )
    direction_decay: float = param(
        0.98, "1", 0.0, 0.9999, "per-frame decay of the along-heading displacement sum"
    )
    direction_flip_px: float = param(
        4.0, "px", 0.1, 100.0, "flip when the decayed along-heading displacement is below -this"
    )
    # --- loss and re-acquisition ---
    lost_bhattacharyya: float = param(0.5, "1", 0.0, 1.0, "low similarity: rho below this")
    lost_ncc: float = param(0.4, "1", -1.0, 1.0, "low similarity: N below this")
    lost_frames: int = param(3, "frames", 1, 1000, "consecutive low frames before lost=True")
    # --- whole-frame acquisition (find_swimmer) ---
    body_length_px: float = param(
        70.0, "px", 4.0, 1000.0, "expected swimmer length (first acquisition; init measures it)"
    )
    body_width_px: float = param(20.0, "px", 2.0, 500.0, "expected swimmer width")
    acquire_downsample: int = param(4, "1", 1, 16, "coarse acquisition scale factor")
    acquire_contrast: float = param(
        0.3, "1", 0.05, 0.95, "min darkening (fraction of the local water level) of a blob"
    )
