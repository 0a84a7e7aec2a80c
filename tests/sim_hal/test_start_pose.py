"""sim.start_offset_mm / start_offset_deg / start_heading_deg: where the swimmer is put down."""

from __future__ import annotations

import math

import pytest

from firmware_host import config
from firmware_host.bench_config import BenchConfig
from firmware_host.config import ConfigError
from sim_hal.params import SimParams


def test_the_default_start_is_the_path_start_bit_for_bit():
    start = (19.87, 0.31, 1.5707)
    assert SimParams().start_pose_on(start) == start


def test_the_offset_and_heading_turn_with_the_path_start_direction():
    # a path starting at (10, 0) heading +y (down in the image): 90 deg is right of travel,
    # i.e. -x in the y-down world frame (the guidance's cross-track sign)
    p = SimParams(start_offset_mm=5.0, start_offset_deg=90.0, start_heading_deg=180.0)
    x, y, h = p.start_pose_on((10.0, 0.0, math.pi / 2))
    assert (x, y) == pytest.approx((5.0, 0.0), abs=1e-12)
    assert h == pytest.approx(-math.pi / 2)  # facing back along the path, wrapped
    x, y, _ = SimParams(start_offset_mm=5.0).start_pose_on((10.0, 0.0, math.pi / 2))
    assert (x, y) == pytest.approx((10.0, 5.0))  # 0 deg: ahead, along the path


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("start_offset_mm", "-1", "sim.start_offset_mm = -1"),
        ("start_offset_mm", "150", "[0.0, 100.0]"),
        ("start_heading_deg", "400", "sim.start_heading_deg = 400"),
    ],
)
def test_the_start_keys_are_validated_with_their_range(key, value, words):
    with pytest.raises(ConfigError) as e:
        config.load(BenchConfig, "configs/sim.toml", [f"sim.{key}={value}"])
    assert words in str(e.value)


def test_params_lists_the_start_keys_with_unit_and_range():
    lines = "\n".join(config.describe(BenchConfig))
    assert "sim.start_offset_mm = 0.0  (float in [0.0, 100.0] mm)" in lines
    assert "sim.start_offset_deg = 0.0  (float in [-360.0, 360.0] deg)" in lines
    assert "sim.start_heading_deg = 0.0  (float in [-360.0, 360.0] deg)" in lines
