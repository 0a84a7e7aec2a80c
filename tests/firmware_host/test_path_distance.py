"""PathDistance: the distance of many points to a path, through the grid index, is the one of
comparing every segment (bit for bit) and the one of Path.distance_to."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_host.path_distance import PathDistance
from servo import make_path
from servo.paths import Path


@pytest.mark.parametrize("name", ["O", "square", "N", "line", "figure8"])
def test_grid_distances_are_those_of_every_segment_and_of_distance_to(name):
    path = make_path(name)
    pd = PathDistance(path)
    rng = np.random.default_rng(4)
    pts = path.points_mm
    c, r = pts.mean(axis=0), float(np.ptp(pts, axis=0).max())
    near = pts[rng.integers(0, len(pts), 400)] + rng.normal(0.0, 0.5, (400, 2))
    spread = c + rng.normal(0.0, 0.6 * r, (400, 2))  # some outside the grid
    x = np.concatenate([near[:, 0], spread[:, 0], [c[0], 1e5, np.nan, 3.0]])
    y = np.concatenate([near[:, 1], spread[:, 1], [c[1], -1e5, 0.0, np.inf]])
    d = pd(x, y)
    ok = np.isfinite(x) & np.isfinite(y)
    assert np.isnan(d[~ok]).all()
    every = np.sqrt(pd._d2_all(x[ok], y[ok]).min(axis=1))
    np.testing.assert_array_equal(d[ok], every)
    ref = np.array([path.distance_to(a, b) for a, b in zip(x[ok], y[ok], strict=True)])
    np.testing.assert_allclose(d[ok], ref, rtol=0, atol=1e-12)


def test_for_path_builds_one_index_per_path_and_gives_the_same_distances():
    from firmware_host import path_distance

    o, o_again, n = make_path("O"), make_path("O"), make_path("N")
    assert o is not o_again
    pd = path_distance.for_path(o)
    assert path_distance.for_path(o_again) is pd  # the same points: indexed once
    assert path_distance.for_path(n) is not pd
    x, y = np.array([0.0, 19.0, 40.0, np.nan]), np.array([0.0, 1.0, -3.0, 0.0])
    np.testing.assert_array_equal(pd(x, y), PathDistance(o)(x, y))
    for k in range(path_distance._KEPT + 1):  # a bounded cache: the oldest goes first
        path_distance.for_path(Path(np.array([[0.0, float(k)], [10.0, float(k)]])))
    assert path_distance.for_path(o) is not pd
