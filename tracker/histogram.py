"""Kernel-weighted gray histograms and the Bhattacharyya coefficient (paper eqs. 8-10).

The Epanechnikov profile k(x) = 1 - x for x < 1 (0 outside) is used throughout; its
derivative is constant, so g = -k' in eq. (11) is 1 inside the kernel and 0 outside.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12
# the 256 gray levels of a uint8 pixel (bin_lut runs on every update: made once)
_GRAY_LEVELS = np.arange(256, dtype=np.float32)


def epanechnikov(r2: np.ndarray) -> np.ndarray:
    """Epanechnikov profile k(||(Y - X_i) / h||^2) for squared normalized radii. RT-safe."""
    return np.maximum(1.0 - r2, 0.0)


def bin_lut(bins: int, gain: float = 1.0) -> np.ndarray:
    """uint8 -> bin index table b(X_i), with the gray level multiplied by gain first.

    The gain puts a frame taken under other illumination back on the first frame's gray scale
    (the histograms of eqs. 8 and 9 are then comparable). RT-safe (256 entries)."""
    levels = _GRAY_LEVELS * np.float32(gain * bins / 256.0)
    return np.minimum(levels.astype(np.intp), bins - 1).astype(np.uint8)


def kernel_histogram(b: np.ndarray, k: np.ndarray, bins: int) -> np.ndarray:
    """Q_u (eq. 8) or P_u(Y) (eq. 9): sum of kernel weights per bin, normalized (C, C_1).

    b: bin index per pixel, k: kernel weight per pixel (same shape). An all-zero weight gives
    an all-zero histogram (no target pixels), never NaN. RT-safe."""
    # Q_u = C sum_i k(||(X - X_i)/h||^2) delta[b(X_i) - u]
    h = np.bincount(b.ravel(), weights=k.ravel(), minlength=bins)
    s = h.sum()
    return h / s if s > _EPS else h


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya coefficient rho = sum_u sqrt(P_u Q_u) (eq. 10); 1 for identical
    normalized histograms, 0 for disjoint ones. RT-safe."""
    # P'(Y) = sum_u sqrt(P_u(Y) Q_u)
    return float(np.sqrt(p * q).sum())


def background_weights(o: np.ndarray) -> np.ndarray:
    """Background-weighted histogram factors v_u = min(O* / O_u, 1) (Comaniciu; Ning et al.,
    corrected BWH), O* the smallest non-zero background bin.

    Bins common in the water around the target get small v_u, so that the few dark pixels of
    a thin body dominate the model even though the water fills most of its kernel."""
    nz = o[o > 0]
    if nz.size == 0:
        return np.ones_like(o)
    o_star = nz.min()
    return np.where(o > 0, np.minimum(o_star / np.maximum(o, _EPS), 1.0), 1.0)


def weighted_model(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Q'_u = C' v_u Q_u: the target model with the background bins damped, normalized."""
    qv = q * v
    s = qv.sum()
    return qv / s if s > _EPS else qv
