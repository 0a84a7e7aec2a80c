"""The points of a sweep: a grid, or a Latin hypercube; each run's seed. Pure (numpy only).

Seeds: run i of n gets `numpy.random.SeedSequence(root).spawn(n)[i]`, as one uint32 (sim.seed's
range). The Latin hypercube draws from its own stream, SeedSequence([root, _LHS_TAG]), so that
the points and the runs' seeds never share draws.

Latin hypercube (McKay, Beckman & Conover 1979): for n runs each axis is cut into n equal
strata of probability; every stratum holds one run, at a uniform place inside it, and the
strata are paired across axes by independent permutations. A value list of k entries is
stratified the same way (entry floor(u k)), so each entry gets n/k runs to within one.
"""

from __future__ import annotations

import itertools
import math
from statistics import NormalDist
from typing import Any

import numpy as np

from tools.sweep.spec import Axis, SweepSpec

_LHS_TAG = 0x5EE9  # the sampler's stream, apart from the runs' seeds
_SIG_DIGITS = 6  # a sampled float is rounded so that its --set text is short and exact


def run_seeds(root: int, n: int) -> list[int]:
    """sim.seed of each of n runs: SeedSequence(root).spawn(n), one uint32 each."""
    return [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(root).spawn(n)]


def lhs_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """(n, d) points in [0, 1): in every column each of the n strata [k/n, (k+1)/n) holds
    exactly one point."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def _round(v: float) -> float:
    return float(f"{v:.{_SIG_DIGITS}g}")


def value_at(axis: Axis, u: float) -> Any:
    """The axis's value at probability u in [0, 1) (its inverse CDF)."""
    if axis.kind == "values":
        return axis.values[min(int(u * len(axis.values)), len(axis.values) - 1)]
    if axis.kind == "uniform":
        v = axis.lo + u * (axis.hi - axis.lo)
    elif axis.kind == "loguniform":
        v = math.exp(math.log(axis.lo) + u * (math.log(axis.hi) - math.log(axis.lo)))
    else:  # normal, cut to [lo, hi]: u spans the CDF between the cuts
        nd = NormalDist(axis.mu, axis.sigma)
        a = nd.cdf(axis.lo) if math.isfinite(axis.lo) else 0.0
        b = nd.cdf(axis.hi) if math.isfinite(axis.hi) else 1.0
        p = min(max(a + u * (b - a), 1e-12), 1.0 - 1e-12)
        v = min(max(nd.inv_cdf(p), axis.lo), axis.hi)
    if axis.integer:
        return int(min(max(round(v), math.ceil(axis.lo)), math.floor(axis.hi)))
    return _round(v)


def points(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every run's value of every axis, in run order (a grid: the product in axis order,
    each point `repeats` times in a row)."""
    if spec.sampling == "grid":
        grid = itertools.product(*(a.values for a in spec.axes))
        return [
            dict(zip([a.key for a in spec.axes], p, strict=True))
            for p in grid
            for _ in range(spec.runs)
        ]
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, _LHS_TAG]))
    u = lhs_unit(spec.runs, len(spec.axes), rng)
    return [
        {a.key: value_at(a, float(u[i, j])) for j, a in enumerate(spec.axes)}
        for i in range(spec.runs)
    ]
