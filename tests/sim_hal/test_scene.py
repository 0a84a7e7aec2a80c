from dataclasses import replace

import numpy as np
import pytest

from hal import CameraCalibration
from sim_hal import SimCameraParams, build_static_scene
from sim_hal.scene import _make_scene

CAM = SimCameraParams(width_px=96, height_px=64)
CAL = CameraCalibration(px_per_mm=4.0, u0_px=48.0, v0_px=32.0)


def _arrays(s):
    return (s.background_u8, s.vignette_f32, s.noise_pos_u8, s.noise_neg_u8)


def test_a_repeated_scene_is_shared_and_leaves_the_generator_where_a_build_would():
    rng_a = np.random.default_rng(5)
    a = build_static_scene(CAM, CAL, 10.0, rng_a)
    after_a = rng_a.standard_normal(3)
    rng_b = np.random.default_rng(5)
    b = build_static_scene(CAM, CAL, 10.0, rng_b)
    assert b is a  # the second bench of one config does not build it again
    assert np.array_equal(rng_b.standard_normal(3), after_a)
    # what it shares is what a build makes, and nobody can change it
    fresh = _make_scene(CAM, CAL, 10.0, np.random.default_rng(5))
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(fresh), strict=True))
    with pytest.raises(ValueError):
        a.background_u8[0, 0] = 0


@pytest.mark.parametrize(
    "other",
    [
        dict(rng=np.random.default_rng(6)),
        dict(cam=replace(CAM, noise_sigma=5.0)),
        dict(cal=replace(CAL, u0_px=40.0)),
        dict(radius=11.0),
    ],
)
def test_a_scene_of_other_arguments_or_generator_state_is_built_anew(other):
    base = build_static_scene(CAM, CAL, 10.0, np.random.default_rng(5))
    s = build_static_scene(
        other.get("cam", CAM),
        other.get("cal", CAL),
        other.get("radius", 10.0),
        other.get("rng", np.random.default_rng(5)),
    )
    assert s is not base
    assert not all(np.array_equal(x, y) for x, y in zip(_arrays(s), _arrays(base), strict=True))


def test_the_noise_bank_in_one_modular_plane_and_its_extremes():
    s = build_static_scene(CAM, CAL, 10.0, np.random.default_rng(5))
    n = s.noise_pos_u8.astype(int) - s.noise_neg_u8.astype(int)
    assert np.array_equal(s.noise_mod_u8, (n % 256).astype(np.uint8))
    assert s.noise_max_gray == (n.max(), -n.min())
    assert s.background_range_u8 == (s.background_u8.min(), s.background_u8.max())
