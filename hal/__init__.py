"""Hardware vocabulary, device Protocols and coil calibration. Backends live in hal.backends
and import their driver packages lazily."""

from hal.camera_calibration import CameraCalibration
from hal.coil_calibration import CoilCalibration, CoilParams
from hal.messages import AXES, FieldCommand, Frame, Measurement, Pose, SinusoidSet, wrap_angle
from hal.protocols import (
    Camera,
    Clock,
    CoilDriver,
    CurrentSense,
    DeadMan,
    Diagnostics,
    ZeroReport,
)

__all__ = [
    "AXES",
    "Camera",
    "CameraCalibration",
    "Clock",
    "CoilCalibration",
    "CoilDriver",
    "CoilParams",
    "CurrentSense",
    "DeadMan",
    "Diagnostics",
    "FieldCommand",
    "Frame",
    "Measurement",
    "Pose",
    "SinusoidSet",
    "wrap_angle",
    "ZeroReport",
]
