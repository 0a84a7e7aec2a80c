"""Pure image -> measurement code (paper section III-A): mean shift, fast template matching,
MSFTM, heading from moments, whole-frame acquisition and the Kalman pose estimator.

Imports only hal, numpy, opencv and filterpy. Everything is in image pixels except the
estimator, which works in world millimetres (hal.CameraCalibration maps between them).
"""

from tracker.acquire import find_swimmer
from tracker.estimator import EstimatorParams, PoseEstimator
from tracker.mean_shift import MeanShift
from tracker.msftm import MSFTM
from tracker.params import MSFTMParams
from tracker.result import TrackResult
from tracker.target import TrackerInitError

__all__ = [
    "MSFTM",
    "EstimatorParams",
    "MSFTMParams",
    "MeanShift",
    "PoseEstimator",
    "TrackResult",
    "TrackerInitError",
    "find_swimmer",
]
