"""Shared set-ups for the sim_hal tests: quiet worlds, clean cameras, a blob centroid."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from hal import CameraCalibration, CoilCalibration
from sim_hal import DisturbanceParams, SimBench, SimCameraParams, SimParams

COIL_CAL = CoilCalibration(gauss_per_amp=(20.0, 20.0, 20.0), i_max_amp=(5.0, 5.0, 5.0))
CAM_CAL = CameraCalibration()
QUIET = DisturbanceParams(drift_mm_s=0.0, drift_random_mm_s=0.0, heading_noise_deg_sqrt_s=0.0)
# A clean frame: uniform water everywhere (no texture, rim, vignetting, flicker or noise).
CLEAN_CAMERA = SimCameraParams(
    noise_sigma=0.0,
    illumination_amplitude=0.0,
    texture_gray=0.0,
    vignetting=0.0,
    rim_gray=170.0,
    outside_gray=170.0,
)


def quiet_params(**swimmer) -> SimParams:
    """No drift, no heading noise; swimmer fields overridden by keyword."""
    p = SimParams(disturbance=QUIET)
    return replace(p, swimmer=replace(p.swimmer, **swimmer)) if swimmer else p


def make_bench(params: SimParams | None = None, pose=(0.0, 0.0, 0.0), realtime=False) -> SimBench:
    """A bench with coils armed and the camera open."""
    b = SimBench(params or SimParams(), COIL_CAL, CAM_CAL, pose, realtime=realtime)
    b.coils.open()
    b.coils.arm()
    b.camera.open()
    return b


def darkest_blob_centroid(img: np.ndarray, water_gray: float) -> tuple[float, float]:
    """Centroid (u, v) of the connected dark blob holding the darkest pixel, weighted by
    darkness (water - I), so partly covered edge pixels count by their coverage."""
    mask = (img < water_gray - 10).astype(np.uint8)
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    v_min, u_min = np.unravel_index(int(np.argmin(img)), img.shape)
    blob = labels == labels[v_min, u_min]
    # the sums over the blob's bounding box (every other pixel weighs 0): a swimmer's
    # window, not float64 arrays of the whole frame (~18 -> ~3 ms a call at 1280 x 1024)
    u0, v0, bw, bh = cv2.boundingRect(blob.view(np.uint8))
    win = np.s_[v0 : v0 + bh, u0 : u0 + bw]
    w = np.where(blob[win], water_gray - img[win].astype(np.float64), 0.0)
    s = w.sum()
    us = np.arange(u0, u0 + bw, dtype=np.float64)
    vs = np.arange(v0, v0 + bh, dtype=np.float64)
    return float((w.sum(axis=0) @ us) / s), float((w.sum(axis=1) @ vs) / s)
